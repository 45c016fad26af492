"""`act-eval conditions`: one comparison across experiments that differ in task, execution
mode or checkpoint selection (issue 15), with the conclusion of each row and what changes."""
import json

import pytest

from act_eval_orchestrator.cli import main
from act_eval_orchestrator.core import stats
from act_eval_orchestrator.core.conditions import (build_conditions, checkpoint_implementation,
                                                   checkpoint_selection, clip_interval_points,
                                                   conclusion)
from orchestrator_test_utils import write_checkpoint_files, write_episode, write_yaml

SUCCESS = [0, 1, 2, 3, 4]
FAIL = [0, 1, 2, 2, 1]
ARMS = ("with_encoder", "without_encoder")


def make(root, name, task, successes, execution="chunked", selection="best"):
    """An experiment folder: successes[arm][seed] = successes out of 10 poses; checkpoints
    runs/<arm>_s<seed>/<selection> exist under `root` (our stems)."""
    folder = root / name
    for arm in ARMS:
        for seed, k in successes[arm].items():
            stem = write_checkpoint_files(root, f"runs/{arm}_s{seed}/{selection}")
            for pose in range(10):
                write_episode(folder, arm, seed, pose, SUCCESS if pose < k else FAIL, task=task,
                              experiment=name, execution=execution, checkpoint=stem)
    write_yaml(folder / "experiment.yaml", {"name": name, "compare": list(ARMS)})
    return folder


AHEAD = {"with_encoder": {0: 9, 1: 8, 2: 9}, "without_encoder": {0: 5, 1: 5, 2: 6}}
EVEN = {"with_encoder": {0: 7, 1: 5, 2: 6}, "without_encoder": {0: 6, 1: 6, 2: 6}}


def resolver(root):
    return lambda p: root / p


def test_rows_conclusions_and_a_change_with_execution(tmp_path):
    chunked = make(tmp_path, "cube_chunked", "transfer_cube", AHEAD)
    ensembled = make(tmp_path, "cube_ensembled", "transfer_cube", EVEN, execution="temporal_ensemble")
    table = build_conditions([chunked, ensembled], resolve=resolver(tmp_path))
    assert table["compare"] == list(ARMS)
    rows = {r["execution"]: r for r in table["rows"]}
    assert set(rows) == {"chunked", "temporal_ensemble"}
    first = rows["chunked"]
    assert first["implementation"] == "ours" and first["selection"] == "best"
    assert first["difference"] == pytest.approx((0.4 + 0.3 + 0.3) / 3)
    assert first["t_ci"] == pytest.approx(list(stats.t_interval([0.4, 0.3, 0.3])))
    assert first["conclusion"] == "A ahead" and first["bootstrap_ci"] is not None
    assert first["episodes"] == {"recorded": 60, "grid": None}
    assert rows["temporal_ensemble"]["conclusion"] == "not shown"
    [change] = table["changes"]
    assert change["factor"] == "execution" and change["task"] == "transfer_cube"
    assert change["conclusions"] == ["A ahead", "not shown"] and not change["sign_flip"]
    assert change["fixed"] == {"implementation": "ours", "selection": "best"}


def test_selection_axis_and_equal_weight_aggregate_per_condition(tmp_path):
    dirs = [make(tmp_path, "cube_best", "transfer_cube", AHEAD, selection="best"),
            make(tmp_path, "ins_best", "insertion", EVEN, selection="best"),
            make(tmp_path, "cube_final", "transfer_cube", EVEN, selection="final")]
    table = build_conditions(dirs, resolve=resolver(tmp_path))
    aggregates = [r for r in table["rows"] if r["task"] == "aggregate"]
    [agg] = aggregates                     # only "best" has both tasks
    assert agg["selection"] == "best" and agg["tasks"] == ["insertion", "transfer_cube"]
    cube = [0.4, 0.3, 0.3]
    ins = [0.1, -0.1, 0.0]
    assert agg["per_seed"] == pytest.approx({s: (cube[s] + ins[s]) / 2 for s in range(3)})
    assert agg["difference"] == pytest.approx(sum(cube + ins) / 6)
    assert agg["episodes"]["recorded"] == 120
    changes = [(c["task"], c["factor"], c["from"], c["to"]) for c in table["changes"]]
    assert ("transfer_cube", "selection", "best", "final") in changes
    assert not [c for c in table["changes"] if c["factor"] != "selection"]


def test_a_sign_flip_is_named_even_when_neither_interval_decides(tmp_path):
    up = {"with_encoder": {0: 7, 1: 5, 2: 6}, "without_encoder": {0: 6, 1: 6, 2: 5}}
    down = {"with_encoder": {0: 5, 1: 6, 2: 5}, "without_encoder": {0: 6, 1: 5, 2: 6}}
    table = build_conditions([make(tmp_path, "a", "transfer_cube", up),
                              make(tmp_path, "b", "transfer_cube", down, execution="temporal_ensemble")],
                             resolve=resolver(tmp_path))
    [change] = table["changes"]
    assert change["sign_flip"] and change["conclusions"] == ["not shown", "not shown"]


def test_cli_writes_table_plot_and_refuses_another_table(tmp_path, capsys):
    chunked = make(tmp_path, "cube_chunked", "transfer_cube", AHEAD)
    ensembled = make(tmp_path, "cube_ensembled", "transfer_cube", EVEN, execution="temporal_ensemble")
    out = tmp_path / "table"
    assert main(["conditions", str(chunked), str(ensembled), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| Transfer Cube | unknown | chunked | best | 60 |" in text   # stems not under the repo root
    assert "execution chunked -> with_encoder ahead" in text
    assert (out / "conditions.png").stat().st_size > 0
    assert json.loads((out / "conditions.json").read_text())["folders"] == [str(chunked), str(ensembled)]
    # the same folders again: regenerated; other folders: refused in one line, nothing changed
    assert main(["conditions", str(chunked), str(ensembled), "--out", str(out)]) == 0
    before = (out / "conditions.md").read_text()
    capsys.readouterr()
    assert main(["conditions", str(chunked), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "choose another --out" in err[0]
    assert (out / "conditions.md").read_text() == before


@pytest.mark.parametrize("case, needle", [
    ("twice", "the same experiment folder is given twice"),
    ("same_condition", "the same task and condition"),
    ("one_arm", "no paired difference"),
    ("empty", "no finished episodes"),
])
def test_impossible_tables_fail_in_one_line(tmp_path, capsys, case, needle):
    a = make(tmp_path, "a", "transfer_cube", AHEAD)
    if case == "twice":
        dirs = [a, a]
    elif case == "same_condition":
        dirs = [a, make(tmp_path, "b", "transfer_cube", EVEN)]
    elif case == "one_arm":
        solo = tmp_path / "solo"
        write_episode(solo, "with_encoder", 0, 0, SUCCESS, experiment="solo")
        dirs = [a, solo]
    else:
        (tmp_path / "empty").mkdir()
        dirs = [a, tmp_path / "empty"]
    assert main(["conditions", *map(str, dirs), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert not (tmp_path / "out").exists()


def test_condition_parts():
    assert checkpoint_selection("zoo/cpu_encoder_s0/best") == "best"
    assert checkpoint_selection("runs/x/final") == "final"
    assert checkpoint_selection("outputs/train/checkpoints/last/pretrained_model/") == "last"
    assert checkpoint_selection(None) is None
    assert conclusion([0.01, 0.2]) == "A ahead" and conclusion([-0.3, -0.01]) == "B ahead"
    assert conclusion([-0.1, 0.1]) == "not shown" and conclusion(None) == "not computable"


def test_plotted_intervals_stop_at_the_possible_range_and_say_so():
    """Two seeds' t interval (e.g. [-328, +358] points) is drawn cut at +-100 with both ends
    marked; an interval inside the range is drawn as it is."""
    assert clip_interval_points([-3.281, 3.581]) == (-100.0, 100.0, True, True)
    assert clip_interval_points([-0.19, 0.49]) == (-19.0, 49.0, False, False)
    assert clip_interval_points([0.5, 1.2]) == (50.0, 100.0, False, True)


def test_implementation_is_read_from_the_checkpoint_files(tmp_path):
    ours = write_checkpoint_files(tmp_path, "runs/a/best")
    lerobot = tmp_path / "lr/pretrained_model"
    lerobot.mkdir(parents=True)
    (lerobot / "config.json").write_text("{}")
    (lerobot / "model.safetensors").write_bytes(b"w")
    resolve = resolver(tmp_path)
    assert checkpoint_implementation(ours, resolve) == "ours"
    assert checkpoint_implementation("lr/pretrained_model", resolve) == "lerobot"
    assert checkpoint_implementation("missing/best", resolve) == "unknown"
    assert checkpoint_implementation(None, resolve) == "none"
