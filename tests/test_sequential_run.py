"""`act-eval run --stop-when-decided` end to end through real nodes: the scripted planner
(succeeds) against a tiny 2-step ACT (fails), one seed, a 6-pose suite in rounds of 2, alpha
0.5 (threshold 2: reached at the 4th pose of a clear difference). The run stops after round 2,
the report says so, a rerun takes the same decision from the bags without recording, an
interrupted run (a round-2 episode missing) redoes only that episode, and other settings on
resume are refused in one line."""
import json
import shutil
import subprocess

import pytest

from nodeproc import ROOT
from tiny_policy import H, W, train_tiny

POSES = [0, 1, 2, 3, 4, 5]


def act_eval(*args, cwd):
    return subprocess.run(["act-eval", *args], capture_output=True, text=True, cwd=cwd, timeout=900)


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("seq")
    checkpoint = train_tiny(tmp, "encoder", 0)
    (tmp / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    exp = {"name": "seq", "task": "transfer_cube",
           "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"), "pose_indices": POSES,
           "sim_config": str(tmp / "sim.yaml"), "record_images": "none",
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]},
                    {"name": "tiny_act", "policy": "act", "checkpoints": {0: str(checkpoint)}}],
           "compare": ["scripted", "tiny_act"]}
    (tmp / "exp.yaml").write_text(json.dumps(exp))
    out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp / "bags"), "--quiet",
                   "--stop-when-decided", "--alpha", "0.5", "--round-poses", "2", cwd=tmp)
    assert out.returncode == 0, out.stderr[-2000:]
    return tmp, out


def recorded(tmp):
    return sorted(p.parent.relative_to(tmp / "bags" / "seq")
                  for p in (tmp / "bags" / "seq").glob("*/seed*/pose*/episode.json"))


def test_the_run_stops_after_the_round_that_decides(experiment):
    tmp, out = experiment
    assert [str(p) for p in recorded(tmp)] == [f"{arm}/seed0/pose{p}" for arm in
                                               ("scripted", "tiny_act") for p in range(4)]
    assert "recorded 8 episode(s)" in out.stdout
    assert "sequential test: decided after 4 of 6 poses (round 2 of 3" in out.stdout
    assert "4 episode(s) of the grid not run" in out.stdout
    record = json.loads((tmp / "bags/seq/sequential.json").read_text())
    assert record["round_poses"] == 2 and record["alpha"] == 0.5 and record["seeds"] == [0]


def test_the_report_says_it_stopped_early_and_why(experiment):
    tmp, _ = experiment
    folder = tmp / "bags" / "seq"
    block = json.loads((folder / "results.json").read_text())["tasks"]["transfer_cube"]["sequential"]
    assert block["status"] == "decided" and block["stopped_early"] and block["winner"] == "scripted"
    assert block["poses_used"] == 4 and block["decided_at_pose"] == 4
    assert block["e_value"] == pytest.approx((1.5 * 5 / 3 * 1.75 + 1) / 2)    # 2.6875
    md = (folder / "results.md").read_text()
    assert "Sequential evaluation (Transfer Cube): stopped early" in md
    assert "scripted succeeds more often than tiny_act" in md
    rerun = act_eval("report", str(folder), "--out", str(tmp / "again"), cwd=tmp)
    assert rerun.returncode == 0, rerun.stderr
    again = json.loads((tmp / "again/results.json").read_text())["tasks"]["transfer_cube"]
    assert again["sequential"] == block      # recomputed from the bags, the same decision


def test_a_rerun_decides_from_the_bags_and_redoes_only_a_missing_episode(experiment):
    tmp, _ = experiment
    before = {p: (tmp / "bags/seq" / p / "episode.json").read_text() for p in recorded(tmp)}
    out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp / "bags"), "--quiet",
                   "--stop-when-decided", "--alpha", "0.5", "--round-poses", "2", cwd=tmp)
    assert out.returncode == 0 and "recorded 0 episode(s)" in out.stdout, out.stderr[-2000:]
    assert "decided after 4 of 6 poses" in out.stdout
    victim = tmp / "bags/seq/tiny_act/seed0/pose3"      # as if interrupted in round 2
    shutil.rmtree(victim)
    out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp / "bags"), "--quiet",
                   "--stop-when-decided", "--alpha", "0.5", "--round-poses", "2", cwd=tmp)
    assert out.returncode == 0 and "recorded 1 episode(s)" in out.stdout, out.stderr[-2000:]
    assert "decided after 4 of 6 poses" in out.stdout
    after = {p: (tmp / "bags/seq" / p / "episode.json").read_text() for p in recorded(tmp)}
    assert set(after) == set(before)
    assert json.loads(after[victim.relative_to(tmp / "bags/seq")])["rewards"] == \
        json.loads(before[victim.relative_to(tmp / "bags/seq")])["rewards"]


def test_other_settings_on_resume_are_refused_in_one_line(experiment):
    tmp, _ = experiment
    n = len(recorded(tmp))
    for extra, needle in ((["--round-poses", "3"], "round_poses 2 not 3"),
                          (["--alpha", "0.05"], "alpha 0.5 not 0.05")):
        out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp / "bags"), "--quiet",
                       "--stop-when-decided", *(["--alpha", "0.5"] if "--alpha" not in extra else []),
                       *extra, cwd=tmp)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and needle in lines[0], out.stderr
    out = act_eval("run", str(tmp / "exp.yaml"), "--bags", str(tmp / "bags"), "--alpha", "0.1",
                   cwd=tmp)
    assert out.returncode == 2 and "belong to --stop-when-decided" in out.stderr
    assert len(recorded(tmp)) == n


@pytest.mark.parametrize("extra, needle", [
    (["--shard", "0/2"], "cannot be combined with --shard"),
    (["--arm", "a"], "select both arms"),
    (["--round-poses", "0"], "--round-poses must be a positive integer"),
])
def test_impossible_sequential_runs_fail_in_one_line_before_recording(tmp_path, extra, needle):
    exp = {"name": "seqbad", "task": "transfer_cube",
           "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"), "pose_indices": [0, 1],
           "episode_length_steps": 5, "sim_config": str(ROOT / "config/sim_cpu.yaml"),
           "arms": [{"name": "a", "policy": "scripted", "seeds": [0]},
                    {"name": "b", "policy": "scripted", "seeds": [0]}], "compare": ["a", "b"]}
    (tmp_path / "exp.yaml").write_text(json.dumps(exp))
    out = act_eval("run", str(tmp_path / "exp.yaml"), "--bags", str(tmp_path / "bags"),
                   "--stop-when-decided", *extra, cwd=tmp_path)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and needle in lines[0], out.stderr
    assert not list(tmp_path.glob("bags/seqbad/*/seed0/pose*/episode.json"))
