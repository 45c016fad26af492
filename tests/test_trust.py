"""What the report, the sequential stop and the outputs trust: only what they verified.

One experiment is recorded per module through real nodes with `act-eval run
--stop-when-decided` (tests/test_sequential_run.py's: the scripted planner against a tiny
2-step ACT, one seed, 6 poses in rounds of 2, alpha 0.5: decided after 4 poses, 8 bags). Copies
of its bags folder are then edited the way the red team did, and the real CLIs run on them:
- sequential.json: the audit passes the honest early stop and fails forged ones (duplicated
  or reordered poses, a malformed bet cap, a deleted bag); the report keeps its other
  statistics and says the block is not verified instead of failing or claiming a decision;
- experiment.json edited without its hash: the report refuses it in one line; a bag outside
  the grid is named in results.md;
- a checkpoint replaced between shards: the next shard is refused before any episode;
- results.md a symlink: neither `act-eval run` nor `act-eval report` writes through it;
- `report --out` another experiment's folder of the same name: refused by config hash.
Pure-core tests cover the record's checks and the atomic writer.
"""
import json
import os
import shutil
import subprocess

import pytest

from nodeproc import ROOT
from tiny_policy import H, W, train_tiny

POSES = [0, 1, 2, 3, 4, 5]
SEQUENTIAL = ["--stop-when-decided", "--alpha", "0.5", "--round-poses", "2"]


def act_eval(*args, cwd):
    return subprocess.run(["act-eval", *args], capture_output=True, text=True, cwd=cwd, timeout=900)


def one_error_line(out, needle):
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and needle in lines[0], (out.returncode, out.stderr[-2000:])


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """(tmp, bags/seq): the sequential run, stopped after round 2 (poses 0-3 of both arms)."""
    tmp = tmp_path_factory.mktemp("trust")
    checkpoint = train_tiny(tmp, "encoder", 0)
    (tmp / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    exp = {"name": "seq", "task": "transfer_cube",
           "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"), "pose_indices": POSES,
           "sim_config": str(tmp / "sim.yaml"), "record_images": "none",
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]},
                    {"name": "tiny_act", "policy": "act", "checkpoints": {0: str(checkpoint)}}],
           "compare": ["scripted", "tiny_act"]}
    (tmp / "exp.yaml").write_text(json.dumps(exp))
    out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp / "bags"), "--quiet", *SEQUENTIAL, cwd=tmp)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "decided after 4 of 6 poses" in out.stdout
    return tmp, tmp / "bags" / "seq"


def copy_of(folder, root):
    """A copy of the experiment folder at root/seq (logs left out); returns it."""
    shutil.copytree(folder, root / "seq", ignore=shutil.ignore_patterns("logs"))
    return root / "seq"


def bags_of(folder):
    return sorted(str(p.parent.relative_to(folder)) for p in folder.glob("*/seed*/pose*/episode.json"))


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def edit_json(path, **changes):
    path.write_text(json.dumps(dict(json.loads(path.read_text()), **changes), indent=1))


def audit(folder, cwd):
    return act_eval("audit", str(folder), "--quiet", cwd=cwd)


# ------------------------------------------------------------------ sequential.json
def test_the_audit_passes_an_honest_early_stop(experiment):
    tmp, folder = experiment
    out = audit(folder, tmp)
    assert out.returncode == 0, out.stdout + out.stderr[-2000:]
    assert "PASS: 8 of 8 bag(s) pass, 0 of 8 grid episode(s) missing" in out.stdout
    assert "decided after 4 of 6 poses" in out.stdout and "4 grid episode(s) after the stop not required" in out.stdout


def test_the_report_does_not_call_an_honest_early_stop_incomplete(experiment, tmp_path):
    tmp, folder = experiment
    out = act_eval("report", str(folder), "--out", str(tmp_path / "report"), cwd=tmp)
    assert out.returncode == 0 and out.stderr == "", out.stderr[-2000:]
    md = (tmp_path / "report/results.md").read_text()
    assert "Sequential evaluation (Transfer Cube): stopped early" in md and "Incomplete" not in md
    assert "4 episode(s) of the experiment's grid, on the poses after the sequential stop, not run" in md


@pytest.mark.parametrize("forgery, report_says", [
    ({"pose_order": [3] * 6}, "pose_order names 3 more than once"),              # one pose counted 6 times
    ({"pose_order": [2, 3, 0, 1, 4, 5]}, "pose_order is not the experiment's pose order"),
    ({"bet_cap": "0.75x"}, "bet_cap must be a number in (0, 1)"),
    ({"compare": ["tiny_act", "scripted"]}, "compare ['tiny_act', 'scripted'] is not the experiment's"),
])
def test_a_forged_sequential_record_fails_the_audit_and_is_not_reported(experiment, tmp_path, forgery,
                                                                        report_says):
    tmp, folder = experiment
    copy = copy_of(folder, tmp_path)
    edit_json(copy / "sequential.json", **forgery)
    out = audit(copy, tmp)
    assert out.returncode == 1 and "FAIL" in out.stdout, out.stdout + out.stderr[-2000:]
    assert any(line.startswith("provenance sequential.json:") and report_says in line
               for line in out.stdout.splitlines()), out.stdout
    assert "4 of 12 grid episode(s) missing" in out.stdout     # no stop honoured: the whole grid
    report = act_eval("report", str(copy), cwd=tmp)
    assert report.returncode == 0, report.stderr[-2000:]
    warnings = [line for line in report.stderr.splitlines() if "no sequential block" in line]
    assert len(warnings) == 1 and report_says in warnings[0], report.stderr
    block = json.loads((copy / "results.json").read_text())["tasks"]["transfer_cube"]
    assert block["sequential"] is None and report_says in block["sequential_problem"]
    md = (copy / "results.md").read_text()
    assert "Sequential evaluation (Transfer Cube): not verified" in md and "stopped early" not in md
    assert block["difference"]["mean"] == 1.0      # the other statistics stand


def test_a_bag_deleted_inside_the_used_poses_fails_the_audit(experiment, tmp_path):
    tmp, folder = experiment
    copy = copy_of(folder, tmp_path)
    shutil.rmtree(copy / "tiny_act/seed0/pose1")
    out = audit(copy, tmp)
    assert out.returncode == 1 and "FAIL" in out.stdout, out.stdout + out.stderr[-2000:]
    assert "missing    tiny_act/seed0/pose1: episode of the experiment grid not recorded" in out.stdout
    assert "5 of 12 grid episode(s) missing" in out.stdout      # the test no longer stopped: all poses


# ------------------------------------------------------------------ experiment.json
def test_an_edited_experiment_record_is_refused_by_the_report(experiment, tmp_path):
    tmp, folder = experiment
    copy = copy_of(folder, tmp_path)
    before = (copy / "results.json").read_bytes()
    edit_json(copy / "experiment.json", pose_indices=[0, 1, 2, 4, 5])     # pose 3 dropped, hash kept
    one_error_line(act_eval("report", str(copy), cwd=tmp), "is not the hash of the config it holds")
    assert (copy / "results.json").read_bytes() == before


def test_a_bag_outside_the_grid_is_named_in_the_report(experiment, tmp_path):
    tmp, folder = experiment
    copy = copy_of(folder, tmp_path)
    (copy / "tiny_act/seed0/pose3").rename(copy / "tiny_act/seed0/pose9")
    edit_json(copy / "tiny_act/seed0/pose9/episode.json", pose_index=9)
    out = act_eval("report", str(copy), cwd=tmp)
    assert out.returncode == 0, out.stderr[-2000:]
    md = (copy / "results.md").read_text()
    assert "**Not verified**: 1 episode folder(s) here are not counted: tiny_act/seed0/pose9" in md
    assert json.loads((copy / "results.json").read_text())["tasks"]["transfer_cube"]["provenance"][
        "not_counted"][0][0] == "tiny_act/seed0/pose9"


# ------------------------------------------------------------------ checkpoints at resume
def test_a_checkpoint_replaced_between_shards_is_refused_before_any_episode(experiment, tmp_path):
    tmp, folder = experiment
    copy = copy_of(folder, tmp_path / "bags")
    weights = tmp / "encoder_s0/final.safetensors"
    kept = weights.read_bytes()
    other = train_tiny(tmp_path, "encoder", 1)          # another valid checkpoint, same shape
    try:
        shutil.copyfile(other.with_name("final.safetensors"), weights)
        out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp_path / "bags"), "--shard", "1/2",
                       "--quiet", "--no-report", cwd=tmp)
    finally:
        weights.write_bytes(kept)
    one_error_line(out, "tiny_act seed 0: checkpoint")
    assert "was replaced since" in out.stderr
    assert bags_of(copy) == bags_of(folder)                       # nothing recorded
    assert not (copy / "logs").exists()                           # no node was started


# ------------------------------------------------------------------ outputs
def test_run_and_report_never_write_through_a_symlinked_results_md(experiment, tmp_path):
    tmp, folder = experiment
    copy = copy_of(folder, tmp_path / "bags")
    victim = tmp_path / "victim.txt"
    victim.write_text("not a report\n")
    (copy / "results.md").unlink()
    (copy / "results.md").symlink_to(victim)
    before = (copy / "results.json").read_bytes()
    out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp_path / "bags"), "--quiet", *SEQUENTIAL,
                   cwd=tmp)
    assert "recorded 0 episode(s)" in out.stdout
    one_error_line(out, "results.md is a symbolic link; refusing to write through it")
    one_error_line(act_eval("report", str(copy), cwd=tmp), "results.md is a symbolic link")
    assert victim.read_text() == "not a report\n" and (copy / "results.md").is_symlink()
    assert (copy / "results.json").read_bytes() == before          # refused before any output changed
    assert leftovers(copy) == []


def test_report_out_refuses_another_config_of_the_same_name(experiment, tmp_path):
    tmp, folder = experiment
    other = copy_of(folder, tmp_path / "other")      # bags/seq of another config under the same name
    values = json.loads((other / "experiment.json").read_text())
    values.update(pose_indices=[0, 1, 2, 3], experiment_hash="f" * 64)
    (other / "experiment.json").write_text(json.dumps(values))
    results = json.loads((other / "results.json").read_text())
    results["tasks"]["transfer_cube"]["provenance"]["experiment_hash"] = "f" * 64
    (other / "results.json").write_text(json.dumps(results))
    before = {name: (other / name).read_bytes() for name in ("results.json", "results.md", "results.png")}
    one_error_line(act_eval("report", str(folder), "--out", str(other), cwd=tmp),
                   "holds results of seq (config ffffffffffff), not of seq (config")
    assert {name: (other / name).read_bytes() for name in before} == before
    for name in before:                              # only its experiment.json says whose it is
        (other / name).unlink()
    one_error_line(act_eval("report", str(folder), "--out", str(other), cwd=tmp),
                   "is the bags folder of another experiment (seq, config ffffffffffff)")
    same = tmp_path / "same"
    for _ in range(2):                               # the same experiment: written, then overwritten
        out = act_eval("report", str(folder), "--out", str(same), cwd=tmp)
        assert out.returncode == 0, out.stderr[-2000:]


# ------------------------------------------------------------------ pure core
def honest_record():
    from act_eval_orchestrator.core import sequential

    return sequential.make_record(["a", "b"], [0], [0, 1, 2, 3, 4, 5], round_poses=2, alpha=0.5)


@pytest.mark.parametrize("change, needle", [
    ({"pose_order": [3] * 6}, "pose_order names 3 more than once"),
    ({"pose_order": [0, 1.5, 2, 3, 4, 5]}, "pose_order must be a non-empty list of non-negative integers"),
    ({"seeds": [True]}, "seeds must be a non-empty list"),
    ({"bet_cap": 2.0}, "bet_cap must be a number in (0, 1)"),
    ({"bet_cap": "0.75"}, "bet_cap must be a number in (0, 1)"),
    ({"prior_second_moment": float("nan")}, "prior_second_moment must be a finite number > 0"),
    ({"round_poses": 0}, "round_poses must be a positive integer"),
    ({"compare": ["a", "a"]}, "compare must name two different arms"),
    ({"decided": True}, "unknown decided"),
])
def test_a_malformed_sequential_record_is_one_line(tmp_path, change, needle):
    from act_eval_orchestrator.core import sequential

    (tmp_path / sequential.RECORD_FILE).write_text(json.dumps({**honest_record(), **change}))
    with pytest.raises(ValueError) as info:
        sequential.read_record(tmp_path)
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_the_record_is_checked_against_the_experiment_and_the_bags(tmp_path):
    from act_eval_orchestrator.core import sequential

    record = honest_record()
    assert sequential.record_disagreements(record, ["a", "b"], [0, 1], [0, 1, 2, 3, 4, 5], [0, 1, 2]) == []
    problems = sequential.record_disagreements(record, ["a", "b"], [1], [0, 1, 2, 3, 4], [7])
    assert [p.split(" ")[0] for p in problems] == ["seeds", "pose_order", "bags"]
    bold = dict(record, bet_cap=0.9)
    assert "bet_cap 0.9" in sequential.record_disagreements(bold, ["a", "b"], [0], [0, 1, 2, 3, 4, 5])[0]


def test_an_early_stop_requires_only_the_poses_the_test_used():
    from act_eval_orchestrator.core import sequential

    record = honest_record()
    outcomes = [(arm, 0, p, arm == "a") for arm in ("a", "b") for p in range(4)]   # a succeeds, b fails
    test = sequential.test_from_outcomes(outcomes, record)
    assert test["status"] == "decided" and test["poses_used"] == 4
    assert sequential.required_poses(test, record) == [0, 1, 2, 3]
    running = sequential.test_from_outcomes(outcomes[:3] + outcomes[4:], record)      # a's pose 3 lost
    assert running["status"] == "continue" and sequential.required_poses(running, record) == [0, 1, 2, 3, 4, 5]


def test_outputs_are_replaced_atomically_and_never_through_a_link(tmp_path):
    from act_eval_orchestrator.core import output_files

    target = tmp_path / "results.md"
    output_files.write_text(target, "one\n")
    output_files.write_text(target, "two\n")
    assert target.read_text() == "two\n" and leftovers(tmp_path) == []

    def broken(handle):
        handle.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        output_files.write_file(target, broken)
    assert target.read_text() == "two\n" and leftovers(tmp_path) == []
    victim = tmp_path / "victim"
    victim.write_text("keep\n")
    link = tmp_path / "results.json"
    os.symlink(victim, link)
    with pytest.raises(output_files.OutputError, match="is a symbolic link"):
        output_files.write_json(link, {"x": 1})
    os.symlink(tmp_path / "absent", tmp_path / "dangling")
    with pytest.raises(output_files.OutputError, match="is a symbolic link"):
        output_files.write_text(tmp_path / "dangling", "x")
    assert victim.read_text() == "keep\n" and not (tmp_path / "absent").exists() and leftovers(tmp_path) == []
