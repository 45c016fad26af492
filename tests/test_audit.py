"""`act-eval audit` and `act-eval replay` on a real recording: the runner records a small
experiment through real processes (a scripted arm and a tiny trained ACT arm, 2 poses, 30
steps, every frame stored); the audit passes on it, with --repolicy too; then copies of it are
tampered with (one command, one reward, the pose, a truncated .mcap, a deleted episode, an
episode duplicated under another pose name) and each must fail with the right kind of
problem. Replay writes an mp4 from stored and from re-rendered frames, and republishes a bag."""
import argparse
import json
import pathlib
import shutil
import subprocess
import sys
import time

import pytest

from act_eval_orchestrator import cli
from act_eval_orchestrator.core.audit import audit_experiment
from act_eval_orchestrator.core.bagfile import EPISODE_TOPIC, TYPESTORE, write_episode_bag
from act_eval_orchestrator.runner import run_main
from nodeproc import ROOT
from tiny_policy import H, W, train_tiny

STEPS = 30


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """bags/aud recorded once: arms scripted and act (seed 0), poses 0 and 1."""
    tmp = tmp_path_factory.mktemp("audit")
    checkpoint = train_tiny(tmp)
    (tmp / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    exp = {"name": "aud", "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
           "pose_indices": [0, 1], "episode_length_steps": STEPS, "sim_config": str(tmp / "sim.yaml"),
           "record_images": "all", "compare": ["act", "scripted"],
           "arms": [{"name": "scripted", "policy": "scripted"},
                    {"name": "act", "policy": "act", "execution": "chunked", "n_action_steps": 3,
                     "checkpoints": {0: str(checkpoint)}}]}
    (tmp / "exp.yaml").write_text(json.dumps(exp))
    assert run_main(argparse.Namespace(config=str(tmp / "exp.yaml"), bags=str(tmp / "bags"), set=[],
                                       attach=False, arm=None, seed=None, quiet=True, no_report=True)) == 0
    return tmp / "bags" / "aud"


def tampered_copy(exp_dir: pathlib.Path, tmp_path: pathlib.Path) -> pathlib.Path:
    copy = tmp_path / "aud"
    shutil.copytree(exp_dir, copy, ignore=shutil.ignore_patterns("logs"))
    return copy


def step_of(msg) -> int:
    return (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec) // 20_000_000


def rewrite_bag(folder: pathlib.Path, edit, also_from=None) -> None:
    """Rewrite a bag in place: edit(topic, msg) returns "keep", "drop" or "changed" (msg was
    modified in place and is re-serialized); `also_from`: another bag whose messages are added.
    episode.json stays as it was."""
    from rosbags.rosbag2 import Reader

    messages = []
    for source in [folder] + ([also_from] if also_from else []):
        with Reader(source) as reader:
            for conn, timestamp, raw in reader.messages():
                if conn.topic == EPISODE_TOPIC:
                    continue
                msg = TYPESTORE.deserialize_cdr(raw, conn.msgtype)
                verdict = edit(conn.topic, msg)
                if verdict == "changed":
                    raw = TYPESTORE.serialize_cdr(msg, conn.msgtype)
                if verdict != "drop":
                    messages.append((conn.topic, conn.msgtype, timestamp, bytes(raw)))
    messages.sort(key=lambda m: m[2])
    episode = json.loads((folder / "episode.json").read_text())
    episode.pop("bag")
    staging = folder.parent / ".rewrite" / folder.name
    write_episode_bag(staging, messages, episode)
    shutil.rmtree(folder)
    staging.rename(folder)
    staging.parent.rmdir()


def change_command(folder, step=10):
    def edit(topic, msg):
        if topic == "/joint_command" and step_of(msg) == step:
            msg.position = msg.position.copy()   # deserialized arrays are read-only views
            msg.position[0] += 1e-6   # rad: far below anything a viewer would notice
            return "changed"
        return "keep"
    rewrite_bag(folder, edit)


def change_reward(folder, step=5):
    def edit(topic, msg):
        if topic == "/reward" and msg.data[1] == step:
            msg.data = msg.data.copy()
            msg.data[2] = 3 if msg.data[2] != 3 else 2
            return "changed"
        return "keep"
    rewrite_bag(folder, edit)


def change_pose(folder):
    path = folder / "episode.json"
    episode = json.loads(path.read_text())
    episode["initial_pose"][0] += 0.001   # m
    path.write_text(json.dumps(episode, indent=1, sort_keys=True))


def truncate_mcap(folder):
    mcap = next(folder.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])


def add_another_episode(folder):
    """Two episodes inside one bag: pose0's messages plus pose1's (another sim episode id)."""
    rewrite_bag(folder, lambda topic, msg: "keep", also_from=folder.parent / "pose1")


def kinds_of(report, bag=None):
    return {p.kind for p in report.problems if bag is None or p.bag == bag}


def test_audit_passes_on_a_fresh_recording(recorded, capsys):
    report = audit_experiment(recorded, repolicy=True)
    assert report.problems == []
    assert report.summary["bags"] == 4 and report.summary["passed"] == 4
    assert report.summary["resimulated"] == 4 and report.summary["repolicy_checked"] == 4
    assert cli.main(["audit", str(recorded)]) == 0
    assert "PASS: 4 of 4 bag(s) pass" in capsys.readouterr().out


@pytest.mark.parametrize("tamper, bag, kind", [
    (change_reward, "scripted/seed0/pose0", "score"),
    (change_pose, "scripted/seed0/pose1", "provenance"),
    (truncate_mcap, "act/seed0/pose1", "corrupt"),
    (add_another_episode, "act/seed0/pose0", "duplicate"),
    (lambda folder: shutil.rmtree(folder), "act/seed0/pose0", "missing"),
    (lambda folder: shutil.copytree(folder, folder.parent / "pose7"), "scripted/seed0/pose7", "duplicate"),
])
def test_each_tampering_fails_the_audit(recorded, tmp_path, capsys, tamper, bag, kind):
    copy = tampered_copy(recorded, tmp_path)
    tamper(copy / ("scripted/seed0/pose0" if bag.endswith("pose7") else bag))
    report = audit_experiment(copy)
    assert kind in kinds_of(report, bag), report.problems
    assert {p.bag for p in report.problems} == {bag}   # the other bags still pass
    assert cli.main(["audit", str(copy)]) == 1
    out = capsys.readouterr().out
    assert f"{kind:<10} {bag}:" in out and "FAIL" in out.splitlines()[-1]
    if tamper is change_reward:     # the recorded reward is also not what the sim gives
        assert any(p.kind == "resim" and p.message.startswith("step 5:") for p in report.problems)
    if tamper is change_pose:       # re-simulating from the recorded pose differs at once
        assert any(p.kind == "resim" and p.message.startswith("step 0:") for p in report.problems)


def test_seed_selection_limits_the_required_grid(recorded, tmp_path):
    """An experiment run seed by seed (`act-eval run --seed`) is audited the same way."""
    copy = tampered_copy(recorded, tmp_path)
    shutil.rmtree(copy / "act/seed0/pose0")
    assert kinds_of(audit_experiment(copy, seeds=[0])) == {"missing"}
    report = audit_experiment(copy, seeds=[1])     # no cell of seed 1 is required
    assert report.problems == [] and report.summary["grid"] == 0 and report.summary["bags"] == 3


def test_a_changed_command_fails_resimulation_and_repolicy(recorded, tmp_path):
    copy = tampered_copy(recorded, tmp_path)
    change_command(copy / "act/seed0/pose0", step=10)
    change_command(copy / "scripted/seed0/pose1", step=20)
    report = audit_experiment(copy, repolicy=True)
    by_bag = {(p.bag, p.kind): p.message for p in report.problems}
    assert set(by_bag) == {("act/seed0/pose0", "resim"), ("act/seed0/pose0", "repolicy"),
                           ("scripted/seed0/pose1", "resim"), ("scripted/seed0/pose1", "repolicy")}
    assert by_bag[("act/seed0/pose0", "resim")].startswith("step 11:")    # the state after it
    assert by_bag[("act/seed0/pose0", "repolicy")].startswith("step 10:")
    assert by_bag[("scripted/seed0/pose1", "repolicy")].startswith("step 20:")


def test_repolicy_needs_every_frame(recorded, tmp_path):
    copy = tampered_copy(recorded, tmp_path)
    rewrite_bag(copy / "act/seed0/pose1",
                lambda topic, msg: "drop" if topic.startswith("/camera/") and step_of(msg) % 2 else "keep")
    for folder in (copy / "act/seed0/pose1",):
        episode = json.loads((folder / "episode.json").read_text())
        episode.update(record_images="every_k", record_every_k=2)
        (folder / "episode.json").write_text(json.dumps(episode))
    report = audit_experiment(copy, repolicy=True)
    messages = [p.message for p in report.problems if p.bag == "act/seed0/pose1"]
    assert any("record_images=all" in m for m in messages), report.problems


def test_bad_input_exits_2(tmp_path, capsys):
    assert cli.main(["audit", str(tmp_path / "nothing")]) == 2
    assert cli.main(["audit", str(tmp_path)]) == 2
    assert cli.main(["replay", str(tmp_path), "--video", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("act-eval ") for line in err)


def test_replay_writes_a_video_from_stored_and_rerendered_frames(recorded, tmp_path, capsys):
    import imageio.v2 as imageio
    from act_eval_orchestrator.core.replay import render_episode_video

    bag = recorded / "scripted/seed0/pose0"
    assert cli.main(["replay", str(bag), "--video", str(tmp_path / "stored.mp4")]) == 0
    assert "31 frames" in capsys.readouterr().out
    frames = [f for f in imageio.get_reader(tmp_path / "stored.mp4")]
    assert len(frames) == STEPS + 1 and frames[0].shape[0] >= 240 and frames[0].std() > 0
    # Without images in the bag every frame is re-rendered from /sim_state, hashes equal.
    copy = tmp_path / "pose0"
    shutil.copytree(bag, copy)
    rewrite_bag(copy, lambda topic, msg: "drop" if topic.startswith("/camera/") else "keep")
    result = render_episode_video(copy, tmp_path / "rerendered.mp4")
    assert result["rerendered"] == STEPS + 1 and result["hash_mismatches"] == 0
    assert len([f for f in imageio.get_reader(tmp_path / "rerendered.mp4")]) == STEPS + 1


def test_replay_publish_republishes_every_message(recorded):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32MultiArray

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("audit_test_listener", context=context)
        got = []
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(Int32MultiArray, "/reward", lambda m: got.append(list(m.data)), qos)
        proc = subprocess.Popen([sys.executable, "-m", "act_eval_orchestrator.cli", "replay",
                                 str(recorded / "scripted/seed0/pose0"), "--publish", "--rate", "2"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        out = proc.communicate(timeout=10)[0]
        executor.spin_once(timeout_sec=0.2)
        assert proc.returncode == 0, out
        assert "republished" in out
        assert [d[1] for d in got] == list(range(STEPS + 1))
    finally:
        context.shutdown()
