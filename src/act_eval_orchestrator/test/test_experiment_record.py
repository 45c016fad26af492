"""experiment.json: one writer, one check, one reader; the hash and the file of every
checked-in experiment config stay byte-identical to the ones recorded before the refactor
(test/fixtures/experiment_records.json, computed from the code at 3330c6a; the two Insertion
ablation configs, added later, from the code at fdcdc45; encoder_ablation_demo.yaml and
insertion_ablation_cpu.yaml updated, and the two Insertion final-checkpoint configs added, when
they gained `image_period_steps: 20` / were written: the entries differ from the old ones in
that field and the hash only; the final-checkpoint and LeRobot ablation configs recorded as written)."""
import json
import pathlib

import pytest

from act_eval_orchestrator.core.experiment import experiment_hash, load_experiment
from act_policy_node.core import numerics
from act_eval_orchestrator.core.experiment_record import (check_experiment_record, experiment_record,
                                                          load_experiment_record, write_experiment_record)

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[2]
RECORDED = json.loads((HERE / "fixtures/experiment_records.json").read_text())


def _config_path(name, entry, tmp_path):
    if "config" in entry:   # synthetic configs covering the other execution settings
        path = tmp_path / name
        path.write_text(json.dumps(entry["config"]))
        return path
    return ROOT / "config/experiments" / name


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_hash_and_record_unchanged(tmp_path, name):
    entry = RECORDED[name]
    cfg = load_experiment(_config_path(name, entry, tmp_path), check_files=False)
    assert experiment_hash(cfg) == entry["experiment_hash"]
    path = write_experiment_record(cfg, tmp_path / "bags" / cfg.name)
    written = json.loads(path.read_text())
    # An experiment with a torch policy also records the kernels its profile gives here (the
    # one addition since those recordings); the rest is byte-identical.
    kernels = written.pop("numerics_kernels", None)
    torch_policy = cfg.runs_torch_policy
    assert kernels == (numerics.probe(cfg.numerics) if torch_policy else None)
    assert json.dumps(written, indent=1, sort_keys=True) + "\n" == entry["experiment_json"]
    if not torch_policy:
        assert path.read_text() == entry["experiment_json"]
    record, again = load_experiment_record(path.parent)
    record.pop("numerics_kernels", None)
    assert record == json.loads(json.dumps(experiment_record(cfg)))
    assert again == cfg and experiment_hash(again) == experiment_hash(cfg)


def test_every_checked_in_config_is_covered():
    assert {p.name for p in (ROOT / "config/experiments").glob("*.yaml")} <= set(RECORDED)


def test_a_different_config_under_the_same_name_is_refused(tmp_path):
    entry = RECORDED["scripted_transfer_cube.yaml"]
    cfg = load_experiment(ROOT / "config/experiments/scripted_transfer_cube.yaml", check_files=False)
    folder = tmp_path / cfg.name
    write_experiment_record(cfg, folder)
    write_experiment_record(cfg, folder)          # same config: kept as it is
    assert (folder / "experiment.json").read_text() == entry["experiment_json"]
    changed = load_experiment(ROOT / "config/experiments/scripted_transfer_cube.yaml",
                              {"episode_length_steps": 10}, check_files=False)
    for call in (check_experiment_record, write_experiment_record):
        with pytest.raises(ValueError, match="different config named 'scripted_transfer_cube'") as err:
            call(changed, folder)
        assert "\n" not in str(err.value)
    check_experiment_record(changed, tmp_path / "elsewhere")    # no record yet: fine


@pytest.mark.parametrize("text, needle", [("{", "not a valid experiment record"),
                                          ('{"name": "x"}', "not a valid experiment record")])
def test_unusable_records_are_one_line_errors(tmp_path, text, needle):
    (tmp_path / "experiment.json").write_text(text)
    with pytest.raises(ValueError, match=needle):
        load_experiment_record(tmp_path)
    with pytest.raises(ValueError, match="no such experiment folder"):
        load_experiment_record(tmp_path / "nope")
