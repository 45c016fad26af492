import json
import math

import pytest

from act_eval_orchestrator.cli import main
from act_eval_orchestrator.core.report import ReportError, build_results, collect_episodes
from act_eval_orchestrator.core.experiment import ExperimentConfig, experiment_hash
from orchestrator_test_utils import REPO_ROOT, write_episode, write_yaml

SUCCESS = [0, 1, 2, 3, 4]
FAIL = [0, 1, 2, 2, 1]  # reaches stages 1 and 2 only
# successes out of 4 poses, per arm and seed
CUBE_SUCCESSES = {"with_encoder": {0: 4, 1: 3, 2: 2}, "without_encoder": {0: 2, 1: 2, 2: 1}}
INSERTION_SUCCESSES = {"with_encoder": {0: 1, 1: 2, 2: 1}, "without_encoder": {0: 1, 1: 0, 2: 1}}


def make_experiment(folder, successes, task="transfer_cube", name="ablation", compare=True):
    for arm, by_seed in successes.items():
        for seed, n_success in by_seed.items():
            for pose in range(4):
                write_episode(folder, arm, seed, pose, SUCCESS if pose < n_success else FAIL,
                              task=task, experiment=name)
    if compare:
        write_yaml(folder / "experiment.yaml", {"name": name,
                                                "compare": ["with_encoder", "without_encoder"]})
    return folder


def test_collect_skips_partial_and_checks_records(tmp_path):
    folder = make_experiment(tmp_path / "ablation", CUBE_SUCCESSES)
    write_episode(folder, "with_encoder", 9, 0, SUCCESS, folder="with_encoder/seed9/pose0.partial")
    write_episode(folder, "with_encoder", 0, 1, SUCCESS,
                  folder="with_encoder/seed0/.staging-7/pose1")
    episodes = collect_episodes(folder)
    assert len(episodes) == 24 and all(e["seed"] != 9 for e in episodes)
    write_episode(folder, "with_encoder", 0, 5, FAIL, max_reward=4)
    with pytest.raises(ReportError, match="max_reward 4 disagrees with its rewards"):
        collect_episodes(folder)


def test_report_end_to_end(tmp_path, capsys):
    folder = make_experiment(tmp_path / "bags/ablation", CUBE_SUCCESSES)
    assert main(["report", str(folder)]) == 0
    results = json.loads((folder / "results.json").read_text())
    cube = results["tasks"]["transfer_cube"]
    assert cube["compare"] == ["with_encoder", "without_encoder"]
    arm = cube["arms"]["with_encoder"]
    assert arm["per_seed"]["1"]["success_rate"] == 0.75
    assert arm["per_seed"]["1"]["stage_reach_rates"] == [1.0, 1.0, 0.75, 0.75]
    assert arm["mean"] == pytest.approx(0.75) and arm["sd"] == pytest.approx(0.25)
    assert cube["arms"]["without_encoder"]["mean"] == pytest.approx(5 / 12)
    diff = cube["difference"]
    assert diff["per_seed"] == {"0": 0.5, "1": 0.25, "2": 0.25}
    sd = math.sqrt(1 / 48)
    half = 4.302652729911275 * sd / math.sqrt(3)
    assert diff["mean"] == pytest.approx(1 / 3) and diff["sd"] == pytest.approx(sd)
    assert diff["ci"] == [pytest.approx(1 / 3 - half), pytest.approx(1 / 3 + half)]
    assert results["aggregate"] is None
    prov = cube["provenance"]
    assert prov["episodes_per_arm_seed"]["with_encoder"] == {"0": 4, "1": 4, "2": 4}
    assert prov["checkpoint_sha256"]["without_encoder"]["2"] == "without_encoder-2"
    assert prov["code_revisions"] == ["abc123"] and prov["pose_suite_hash"] == "p" * 64
    assert prov["experiment_hash"] == "e" * 64

    md = (folder / "results.md").read_text()
    assert "| Arm | Transfer Cube |" in md
    assert "| with_encoder | 75.0 (25.0), n=3 |" in md
    assert "| without_encoder | 41.7 (14.4), n=3 |" in md
    assert "with_encoder minus without_encoder" in md
    assert f"| Transfer Cube | +33.3 | 14.4 | [{100 * (1/3 - half):+.1f}, " in md
    assert (folder / "results.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = capsys.readouterr()
    assert "| with_encoder | 75.0 (25.0), n=3 |" in out.out and "results.png" in out.out
    assert out.err == ""


def test_report_two_tasks_aggregate_and_compare_flag(tmp_path, capsys):
    cube = make_experiment(tmp_path / "cube", CUBE_SUCCESSES)
    insertion = make_experiment(tmp_path / "ins", INSERTION_SUCCESSES, task="insertion",
                                name="ablation_ins")
    out_dir = tmp_path / "report"
    assert main(["report", str(cube), str(insertion), "--out", str(out_dir),
                 "--compare", "without_encoder", "with_encoder"]) == 0
    results = json.loads((out_dir / "results.json").read_text())
    assert results["experiments"] == ["ablation", "ablation_ins"]
    agg = results["aggregate"]
    # with_encoder: cube mean 0.75, insertion mean (0.25 + 0.5 + 0.25) / 3 = 1/3.
    assert agg["arms"]["with_encoder"]["mean"] == pytest.approx((0.75 + 1 / 3) / 2)
    # Per seed, without minus with, averaged over tasks: seed 0 (-0.5 + 0) / 2, ...
    assert agg["difference"]["per_seed"] == {"0": pytest.approx(-0.25), "1": -0.375,
                                             "2": pytest.approx(-0.125)}
    assert agg["difference"]["mean"] == pytest.approx(-0.25)
    assert agg["difference"]["sd"] == pytest.approx(0.125)
    md = (out_dir / "results.md").read_text()
    assert "| Arm | Transfer Cube | Bimanual Insertion | Aggregate |" in md
    assert "without_encoder minus with_encoder" in md and "| Aggregate | -25.0 | 12.5 |" in md
    assert (out_dir / "results.png").stat().st_size > 1000
    assert not (cube / "results.json").exists()


def test_incomplete_grid_warns(tmp_path, capsys):
    folder = make_experiment(tmp_path / "ablation", CUBE_SUCCESSES)
    for pose in (2, 3):
        (folder / f"without_encoder/seed2/pose{pose}/episode.json").unlink()
    assert main(["report", str(folder)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "incomplete grid" in err[0] and "without_encoder/seed2: 2" in err[0]


def write_experiment_record(folder):
    """The experiment.json `act-eval run` writes: two arms x seeds 0-2 x poses 0-3 (24 episodes)."""
    cfg = ExperimentConfig(
        name="ablation", task="transfer_cube", pose_indices=[0, 1, 2, 3],
        pose_suite=str(REPO_ROOT / "config/poses/transfer_cube_50.yaml"),
        compare=["with_encoder", "without_encoder"], episode_length_steps=5,
        arms=[{"name": a, "policy": "act", "n_action_steps": 100,
               "checkpoints": {s: f"runs/{a}_s{s}/best" for s in (0, 1, 2)}}
              for a in ("with_encoder", "without_encoder")])
    exp_hash = experiment_hash(cfg)
    (folder / "experiment.json").write_text(json.dumps({"experiment_hash": exp_hash, **cfg.to_dict()}))
    for path in folder.rglob("episode.json"):    # the runner's records carry the record's hash
        path.write_text(json.dumps(dict(json.loads(path.read_text()), experiment_hash=exp_hash)))
    return exp_hash


def test_seeds_not_run_yet_are_reported_against_the_experiment_grid(tmp_path, capsys):
    """An experiment run seed by seed (act-eval run --seed): the report says what is missing."""
    folder = make_experiment(tmp_path / "ablation", {arm: {s: n for s, n in by_seed.items() if s < 2}
                                                     for arm, by_seed in CUBE_SUCCESSES.items()})
    write_experiment_record(folder)
    assert main(["report", str(folder)]) == 0
    err = capsys.readouterr().err
    assert "16 of 24 grid episodes recorded; missing episodes of with_encoder/seed2, " \
           "without_encoder/seed2" in err
    results = json.loads((folder / "results.json").read_text())
    assert results["tasks"]["transfer_cube"]["provenance"]["grid"] == {
        "grid_episodes": 24, "recorded": 16,
        "not_run": [["with_encoder", 2], ["without_encoder", 2]]}
    assert "**Incomplete**: 16 of 24 episodes" in (folder / "results.md").read_text()


def test_one_missing_pose_with_an_experiment_record_warns_once(tmp_path, capsys):
    """The grid check names the missing cell; the per-cell count check does not repeat it."""
    folder = make_experiment(tmp_path / "ablation", CUBE_SUCCESSES)
    write_experiment_record(folder)
    (folder / "without_encoder/seed1/pose3/episode.json").unlink()
    assert main(["report", str(folder)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "23 of 24 grid episodes recorded" in err[0] \
        and "without_encoder/seed1" in err[0], err


def test_a_recorded_compare_arm_without_episodes_gives_no_difference(tmp_path, capsys):
    """act-eval run --arm A on a fresh folder: the report covers A and says why there is no
    difference; naming a missing arm with --compare is still an error."""
    folder = make_experiment(tmp_path / "ablation", {"with_encoder": CUBE_SUCCESSES["with_encoder"]})
    assert main(["report", str(folder)]) == 0
    err = capsys.readouterr().err
    assert "no paired difference yet: compare arm(s) without_encoder have no episodes" in err
    results = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]
    assert results["difference"] is None and list(results["arms"]) == ["with_encoder"]
    assert main(["report", str(folder), "--compare", "with_encoder", "nope"]) == 2


def test_no_compare_record_with_two_arms_warns(tmp_path, capsys):
    folder = make_experiment(tmp_path / "ablation", CUBE_SUCCESSES, compare=False)
    results = build_results([folder], warn=print)
    assert results["tasks"]["transfer_cube"]["compare"] == ["with_encoder", "without_encoder"]
    assert "no compare arms recorded" in capsys.readouterr().out


def test_report_refuses_empty_folder(tmp_path, capsys):
    folder = tmp_path / "empty"
    write_episode(folder, "a", 0, 0, SUCCESS, folder="a/seed0/pose0.partial-123")
    assert main(["report", str(folder)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no finished episodes" in err
    assert not (folder / "results.json").exists()
    assert main(["report", str(tmp_path / "missing")]) == 2


def test_unpaired_seed_warns_and_is_left_out(tmp_path):
    folder = make_experiment(tmp_path / "ablation", CUBE_SUCCESSES)
    for pose in range(4):
        (folder / f"without_encoder/seed2/pose{pose}/episode.json").unlink()
    warnings = []
    results = build_results([folder], warn=warnings.append)
    assert results["tasks"]["transfer_cube"]["difference"]["per_seed"] == {0: 0.5, 1: 0.25}
    assert len(warnings) == 1 and "the difference uses the seeds both have" in warnings[0]


def test_only_finished_bags_of_the_grid_count(tmp_path, capsys):
    """A bag-less episode.json, one outside the grid and one of another arm's settings are left
    out and named; the grid's finished bags are reported as before."""
    folder = make_experiment(tmp_path / "ablation", CUBE_SUCCESSES)
    exp_hash = write_experiment_record(folder)
    write_episode(folder, "with_encoder", 0, 9, SUCCESS, experiment_hash=exp_hash)   # pose 9: not in the grid
    (folder / "without_encoder/seed0/pose0/pose0.mcap").unlink()            # bag-less
    write_episode(folder, "without_encoder", 1, 0, SUCCESS, n_action_steps=50,
                  experiment_hash=exp_hash)                                  # other settings
    assert main(["report", str(folder)]) == 0
    err = capsys.readouterr().err
    assert "with_encoder/seed0/pose9 not counted: with_encoder/seed0/pose9 is not in the experiment's grid" in err
    assert "without_encoder/seed0/pose0 not counted: no finished bag (pose0.mcap does not exist)" in err
    assert "without_encoder/seed1/pose0 not counted: n_action_steps: recorded 50" in err
    cells = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]["arms"]
    assert cells["with_encoder"]["per_seed"]["0"]["n_episodes"] == 4
    assert cells["without_encoder"]["per_seed"]["0"]["n_episodes"] == 3
    assert cells["without_encoder"]["per_seed"]["1"]["n_episodes"] == 3


def test_report_refuses_to_overwrite_another_experiments_results(tmp_path, capsys):
    cube = make_experiment(tmp_path / "cube", CUBE_SUCCESSES)
    other = make_experiment(tmp_path / "other", CUBE_SUCCESSES, name="other")
    assert main(["report", str(cube)]) == 0 and main(["report", str(cube)]) == 0   # its own: fine
    before = (cube / "results.json").read_bytes()
    capsys.readouterr()
    assert main(["report", str(other), "--out", str(cube)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--force" in err
    assert "holds results of ablation (config eeeeeeeeeeee), not of other" in err
    assert (cube / "results.json").read_bytes() == before
    assert main(["report", str(other), "--out", str(cube), "--force"]) == 0
    assert json.loads((cube / "results.json").read_text())["experiments"] == ["other"]
