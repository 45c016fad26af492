"""`act-eval audit` and `act-eval replay` on a real recording: the runner records a small
experiment through real processes (a scripted arm and a tiny trained ACT arm, 2 poses, 30
steps, every frame stored); the audit passes on it, with --repolicy too; then copies of it are
tampered with (one command, one reward, the pose, a truncated .mcap, a deleted episode, an
episode duplicated under another pose name, bags that are not the experiment's, another
policy's commands in a bag without images, records of the wrong type) and each must fail with
the right kind of problem. Replay writes an mp4 from stored and from re-rendered frames, and republishes a bag."""
import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import re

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


def change_command(folder, step=10, delta=1e-6):
    def edit(topic, msg):
        if topic == "/joint_command" and step_of(msg) == step:
            msg.position = msg.position.copy()   # deserialized arrays are read-only views
            msg.position[0] += delta   # rad: 1e-6 is far below anything a viewer would notice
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
    from act_policy_node.core import numerics

    act = json.loads((recorded / "act/seed0/pose0/episode.json").read_text())
    assert act["numerics"] == numerics.probe("portable") and act["numerics"]["torch_cpu_capability"] == "AVX2"
    assert "numerics" not in json.loads((recorded / "scripted/seed0/pose0/episode.json").read_text())
    assert json.loads((recorded / "experiment.json").read_text())["numerics_kernels"] == act["numerics"]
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
    report = audit_experiment(copy, repolicy=True, tolerance=0.0)     # bit for bit
    by_bag = {(p.bag, p.kind): p.message for p in report.problems}
    assert set(by_bag) == {("act/seed0/pose0", "resim"), ("act/seed0/pose0", "repolicy"),
                           ("scripted/seed0/pose1", "resim"), ("scripted/seed0/pose1", "repolicy")}
    assert by_bag[("act/seed0/pose0", "resim")].startswith("step 11:")    # the state after it
    assert by_bag[("act/seed0/pose0", "repolicy")].startswith("step 10:")
    assert by_bag[("scripted/seed0/pose1", "repolicy")].startswith("step 20:")
    # recorded here: the messages name no machine
    assert not any("recorded on" in m for m in by_bag.values()), by_bag
    # At the default tolerance a 1e-6 rad edit is rounding to the re-policy; the physics, bit for
    # bit, still fails it. A 0.01 rad edit (a forgery of the size the margins were measured for)
    # fails the re-policy too.
    report = audit_experiment(copy, repolicy=True)
    assert {(p.bag, p.kind) for p in report.problems} == {("act/seed0/pose0", "resim"),
                                                          ("scripted/seed0/pose1", "resim")}
    assert report.summary["repolicy_within_tolerance"] == 2
    assert 0 < report.summary["largest_within_tolerance"] <= 2e-6
    change_command(copy / "act/seed0/pose1", step=12, delta=0.01)
    report = audit_experiment(copy, repolicy=True)
    by_bag = {(p.bag, p.kind): p.message for p in report.problems}
    assert by_bag[("act/seed0/pose1", "repolicy")].startswith("step 12: recorded command differs"), by_bag
    assert "tolerance 0.0001" in by_bag[("act/seed0/pose1", "repolicy")]
    assert report.summary["repolicy_differs"] == 1


def test_a_recorded_profile_other_than_the_experiments_is_a_finding(recorded, tmp_path):
    copy = tampered_copy(recorded, tmp_path)
    folder = copy / "act/seed0/pose0"
    kernels = json.loads((folder / "episode.json").read_text())["numerics"]
    patch_record(folder, numerics=dict(kernels, profile="native"))
    report = audit_experiment(copy)
    assert [(p.bag, p.kind) for p in report.problems] == [("act/seed0/pose0", "experiment")]
    assert "numerics: recorded native, the experiment's is portable" in report.problems[0].message


def test_the_tolerance_is_checked_and_the_verdicts_are_counted(recorded, capsys):
    from act_eval_orchestrator.core.audit import MAX_TOLERANCE

    for bad in (-1e-9, float("nan"), MAX_TOLERANCE, 1.0):
        with pytest.raises(ValueError, match="--tolerance"):
            audit_experiment(recorded, repolicy=True, tolerance=bad)
        assert cli.main(["audit", str(recorded), "--repolicy", f"--tolerance={bad}"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "act-eval audit: error: --tolerance" in err
    report = audit_experiment(recorded, repolicy=True, tolerance=0.0)
    s = report.summary
    assert s["repolicy_identical"] == 4 and s["repolicy_within_tolerance"] == s["repolicy_differs"] == 0
    assert s["command_differences"] == {bag: 0.0 for bag in ("act/seed0/pose0", "act/seed0/pose1",
                                                             "scripted/seed0/pose0", "scripted/seed0/pose1")}
    assert cli.main(["audit", str(recorded), "--repolicy", "--quiet"]) == 0
    assert "4 bag(s) identical, 0 within tolerance, 0 differ" in capsys.readouterr().out


def test_other_kernels_are_rounding_within_the_tolerance(recorded):
    """The bags were recorded under the portable profile (the default); auditing them under
    this machine's native kernels (in a fresh process: kernels are chosen when torch loads)
    emulates an auditor on another kind of CPU. The ACT bags then pass as identical or within
    the tolerance; bit for bit (--tolerance 0) they fail exactly when some differ."""
    env = dict(os.environ)
    done = subprocess.run([sys.executable, "-m", "act_eval_orchestrator.cli", "audit", str(recorded),
                           "--repolicy", "--numerics", "native", "--quiet"], env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    line = next(x for x in done.stdout.splitlines() if x.startswith("repolicy (numerics native"))
    identical, within = (int(x) for x in
                         re.search(r"(\d+) bag\(s\) identical, (\d+) within", line).groups())
    assert identical + within == 4, line
    strict = subprocess.run([sys.executable, "-m", "act_eval_orchestrator.cli", "audit", str(recorded),
                             "--repolicy", "--numerics", "native", "--tolerance", "0", "--quiet"], env=env,
                            capture_output=True, text=True, timeout=600)
    assert strict.returncode == (1 if within else 0), strict.stdout
    if within:
        assert "numerics portable recorded, native here" in strict.stdout


def test_a_difference_on_a_bag_from_another_kind_of_cpu_names_both(recorded, tmp_path):
    """Float32 results differ in the last bits between instruction sets, so a re-run that
    differs on a bag recorded on another kind of CPU (or before records named one) says so."""
    from act_policy_node.core.host import describe, this_host

    here = this_host()
    assert json.loads((recorded / "act/seed0/pose0/episode.json").read_text())["host"] == here
    copy = tampered_copy(recorded, tmp_path)
    other = {"model": "Some Other CPU", "native_bf16": True, "torch_cpu_capability": "AVX512"}
    patch_record(copy / "act/seed0/pose0", host=other)
    change_command(copy / "act/seed0/pose0", step=10)
    patch_record(copy / "act/seed0/pose1", host=other)        # passes: nothing differs
    path = copy / "scripted/seed0/pose1/episode.json"
    record = json.loads(path.read_text())
    record.pop("host")                                         # a record made before `host` existed
    path.write_text(json.dumps(record, indent=1, sort_keys=True))
    rewrite_bag(copy / "scripted/seed0/pose1", lambda topic, msg: "keep")
    change_command(copy / "scripted/seed0/pose1", step=20)
    report = audit_experiment(copy, repolicy=True, tolerance=0.0)
    by_bag = {(p.bag, p.kind): p.message for p in report.problems}
    assert set(by_bag) == {("act/seed0/pose0", "resim"), ("act/seed0/pose0", "repolicy"),
                           ("scripted/seed0/pose1", "resim"), ("scripted/seed0/pose1", "repolicy")}
    note = f"recorded on Some Other CPU (AVX512), audited on {describe(here)}"
    assert note in by_bag[("act/seed0/pose0", "repolicy")] and note in by_bag[("act/seed0/pose0", "resim")]
    assert f"recorded on an unrecorded CPU, audited on {describe(here)}" in by_bag[("scripted/seed0/pose1", "repolicy")]


def patch_record(folder: pathlib.Path, bag_too: bool = True, **changes) -> None:
    """Change episode.json fields; with `bag_too` also inside the bag (/harness/episode), as a
    forger would, so the two still agree."""
    path = folder / "episode.json"
    episode = json.loads(path.read_text())
    episode.update(changes)
    path.write_text(json.dumps(episode, indent=1, sort_keys=True))
    if bag_too:
        rewrite_bag(folder, lambda topic, msg: "keep")


def change_experiment(exp_dir: pathlib.Path, **changes) -> str:
    """Rewrite experiment.json with `changes` and its new hash; returns the hash."""
    from act_eval_orchestrator.core.experiment import ExperimentConfig, experiment_hash

    path = exp_dir / "experiment.json"
    values = {k: v for k, v in json.loads(path.read_text()).items() if k != "experiment_hash"}
    values.update(changes)
    new_hash = experiment_hash(ExperimentConfig.from_record(values))
    path.write_text(json.dumps({"experiment_hash": new_hash, **values}, indent=1, sort_keys=True) + "\n")
    return new_hash


def bags_of(exp_dir: pathlib.Path):
    return sorted(p.parent for p in exp_dir.glob("*/seed*/pose*/episode.json"))


def test_repolicy_without_images_catches_another_policy(recorded, tmp_path, capsys):
    """Re-policy runs in closed loop on re-simulated frames: an experiment recorded with
    record_images=none passes it, and a scripted bag dressed up as the ACT arm's (every field
    patched to the experiment's) passes everything but it. A dirty revision is a note only."""
    copy = tampered_copy(recorded, tmp_path)
    new_hash = change_experiment(copy, record_images="none")
    dirty = "0123456789abcdef0123456789abcdef01234567-dirty"
    for folder in bags_of(copy):
        patch_record(folder, bag_too=False, record_images="none", experiment_hash=new_hash,
                     code_revision=dirty)
        rewrite_bag(folder, lambda topic, msg: "drop" if topic.startswith("/camera/") else "keep")
    report = audit_experiment(copy, repolicy=True)
    assert report.problems == [] and report.summary["repolicy_checked"] == 4
    assert report.summary["dirty"] == 4
    forged = copy / "act/seed0/pose0"
    act_record = json.loads((forged / "episode.json").read_text())
    shutil.rmtree(forged)
    shutil.copytree(copy / "scripted/seed0/pose0", forged)
    patch_record(forged, **{k: act_record[k] for k in ("arm", "policy", "checkpoint", "checkpoint_sha256",
                                                        "execution", "n_action_steps", "ensemble_k")})
    assert audit_experiment(copy).problems == []      # the bag is self-consistent ...
    assert cli.main(["audit", str(copy), "--repolicy"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert any(line.startswith("repolicy   act/seed0/pose0: step 0: recorded command differs") for line in out), out
    assert "note: 4 bag(s) were recorded from a checkout with uncommitted changes" in "\n".join(out)
    assert "FAIL: 3 of 4 bag(s) pass" in out[-1]


def test_bags_that_are_not_the_experiments_fail(recorded, tmp_path, capsys):
    """Checked against experiment.json, not against themselves: a scripted bag in the ACT arm's
    folder (only arm and checkpoint patched), a bag with no cameras; records of the wrong type
    are per-bag findings and the audit still ends with its summary; the report leaves the
    foreign bags out and names them."""
    from act_eval_orchestrator.core.report import build_results

    copy = tampered_copy(recorded, tmp_path)
    act_record = json.loads((copy / "act/seed0/pose0/episode.json").read_text())
    shutil.rmtree(copy / "act/seed0/pose0")
    shutil.copytree(copy / "scripted/seed0/pose0", copy / "act/seed0/pose0")
    patch_record(copy / "act/seed0/pose0", arm="act", checkpoint=act_record["checkpoint"])
    no_cams = copy / "scripted/seed0/pose1"
    episode = json.loads((no_cams / "episode.json").read_text())
    patch_record(no_cams, bag_too=False, frame_sha256={},
                 sim_config=dict(episode["sim_config"], cameras=[]))
    rewrite_bag(no_cams, lambda topic, msg: "drop" if topic.startswith("/camera/") else "keep")
    warnings = []
    results = build_results([copy], warn=warnings.append)["tasks"]["transfer_cube"]
    assert results["arms"]["act"]["per_seed"][0]["n_episodes"] == 1
    assert results["arms"]["scripted"]["per_seed"][0]["n_episodes"] == 1
    assert any("act/seed0/pose0 not counted: policy" in w for w in warnings), warnings
    assert any("scripted/seed0/pose1 not counted: sim_config" in w for w in warnings), warnings
    bad = {"pose10": {"sim_config": "top"}, "pose11": {"sim_config": dict(episode["sim_config"], fps=5)},
           "pose12": {"episode_length_steps": "abc"}, "pose13": {"episode_length_steps": 10**12},
           "pose14": {"seed": -1}}
    for name, changes in bad.items():
        shutil.copytree(copy / "scripted/seed0/pose0", copy / "scripted/seed0" / name)
        patch_record(copy / "scripted/seed0" / name, bag_too=False, **changes)
    report = audit_experiment(copy)
    by_bag = {}
    for p in report.problems:
        by_bag.setdefault(p.bag, set()).add(p.kind)
    assert by_bag.pop("act/seed0/pose0") >= {"experiment"}
    assert by_bag.pop("scripted/seed0/pose1") >= {"experiment"}
    assert by_bag == {f"scripted/seed0/{n}": {"metadata"} for n in bad}, report.problems
    assert report.summary["passed"] == 2 and report.summary["resimulated"] == 2
    assert cli.main(["audit", str(copy)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert "episode_length_steps must be an integer" in "\n".join(out)
    assert out[-1].startswith("audit aud: FAIL: 2 of 9 bag(s) pass")


def test_a_longer_episode_than_the_experiments_fails(recorded, tmp_path):
    """Bags of 30 steps under an experiment of 20 (only experiment_hash patched in them)."""
    copy = tampered_copy(recorded, tmp_path)
    new_hash = change_experiment(copy, episode_length_steps=20)
    for folder in bags_of(copy):
        patch_record(folder, experiment_hash=new_hash)
    report = audit_experiment(copy)
    assert {(p.bag, p.kind) for p in report.problems} >= {(str(f.relative_to(copy)), "experiment")
                                                          for f in bags_of(copy)}
    assert all("episode_length_steps: recorded 30, the experiment's is 20" in p.message
               for p in report.problems if p.kind == "experiment")


def test_scripted_bags_audited_before_act_ones(recorded, tmp_path):
    """The ACT arm renamed so that its bags come after the scripted ones: MuJoCo's renderer is
    loaded before the policy core's checkpoint code (once a native crash); in a subprocess."""
    copy = tampered_copy(recorded, tmp_path)
    values = json.loads((copy / "experiment.json").read_text())
    arms = [dict(a, name="z_act") if a["name"] == "act" else a for a in values["arms"]]
    new_hash = change_experiment(copy, arms=arms, compare=["z_act", "scripted"])
    (copy / "act").rename(copy / "z_act")
    for folder in bags_of(copy):
        patch_record(folder, experiment_hash=new_hash,
                     **({"arm": "z_act"} if folder.parent.parent.name == "z_act" else {}))
    result = subprocess.run([sys.executable, "-m", "act_eval_orchestrator.cli", "audit", str(copy),
                             "--repolicy"], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-800:] + result.stderr[-800:]
    assert "PASS: 4 of 4 bag(s) pass" in result.stdout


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


def test_replay_reports_a_painted_over_stored_frame(recorded, tmp_path, capsys):
    copy = tmp_path / "pose0"
    shutil.copytree(recorded / "act/seed0/pose0", copy)

    def paint(topic, msg):
        if topic.startswith("/camera/") and step_of(msg) == 7:
            msg.data = msg.data.copy()
            msg.data[:] = 255
            return "changed"
        return "keep"
    rewrite_bag(copy, paint)
    assert cli.main(["replay", str(copy), "--video", str(tmp_path / "painted.mp4")]) == 1
    out = capsys.readouterr().out
    assert "0 differing from the recorded hashes, 1 stored images differing" in out, out


def test_replay_publish_republishes_every_message(recorded):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32MultiArray

    from act_eval_orchestrator.launch import claim_ros_domain

    # A domain of this test's own: in the suite's shared domain the republisher twice started
    # before this listener had matched (the first 21 messages lost, in full-suite runs only; most
    # likely another participant's /reward subscriber counted as the first subscriber).
    domain = claim_ros_domain()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain.domain)
    try:
        node = rclpy.create_node("audit_test_listener", context=context)
        got = []
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        node.create_subscription(Int32MultiArray, "/reward", lambda m: got.append(list(m.data)), qos)
        proc = subprocess.Popen([sys.executable, "-m", "act_eval_orchestrator.cli", "replay",
                                 str(recorded / "scripted/seed0/pose0"), "--publish", "--rate", "2",
                                 "--wait-for-subscriber", "20"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=dict(os.environ, ROS_DOMAIN_ID=str(domain.domain)))
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        out = proc.communicate(timeout=10)[0]
        executor.spin_once(timeout_sec=0.2)
        assert proc.returncode == 0, out
        assert "republished" in out
        assert [d[1] for d in got] == list(range(STEPS + 1))
    finally:
        context.shutdown()
        domain.release()
