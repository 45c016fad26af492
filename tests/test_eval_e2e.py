"""End to end through real processes: two ACT arms (with / without the CVAE encoder), two
training seeds, two poses, a few steps; bags read back with rosbags and with mcap; every
recorded command equals the in-process policy's output for the recorded observation; a
rerun skips finished episodes and redoes a missing one."""
import argparse
import json
import shutil

import numpy as np
import pytest
import torch

from act_policy_node.core.execution import ExecutionConfig
from act_policy_node.core.inference import ActPolicy
from act_eval_orchestrator.core.bagfile import read_bag_messages
from act_eval_orchestrator.runner import run_main
from nodeproc import ROOT
from tiny_policy import H, W, train_tiny

STEPS = 12


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    checkpoints = {(variant, seed): train_tiny(tmp, variant, seed)
                   for variant in ("encoder", "no_encoder") for seed in (0, 1)}
    (tmp / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    suite = ROOT / "config/poses/transfer_cube_50.yaml"
    exp = {
        "name": "e2e", "task": "transfer_cube", "pose_suite": str(suite), "pose_indices": [0, 1],
        "episode_length_steps": STEPS, "sim_config": str(tmp / "sim.yaml"), "record_images": "all",
        "arms": [
            {"name": "with_encoder", "policy": "act", "execution": "chunked", "n_action_steps": 3,
             "checkpoints": {s: str(checkpoints[("encoder", s)]) for s in (0, 1)}},
            {"name": "without_encoder", "policy": "act", "execution": "temporal_ensemble",
             "checkpoints": {s: str(checkpoints[("no_encoder", s)]) for s in (0, 1)}},
        ],
        "compare": ["with_encoder", "without_encoder"],
    }
    (tmp / "exp.yaml").write_text(json.dumps(exp))
    return tmp, exp


def run(tmp):
    return run_main(argparse.Namespace(config=str(tmp / "exp.yaml"), bags=str(tmp / "bags"), set=[],
                                       attach=False, arm=None, seed=None, quiet=True, no_report=False))


def episode_dirs(tmp):
    return sorted(p.parent for p in (tmp / "bags" / "e2e").glob("*/seed*/pose*/episode.json"))


def test_run_records_every_episode_and_commands_match_the_policy(experiment):
    tmp, exp = experiment
    assert run(tmp) == 0
    dirs = episode_dirs(tmp)
    assert len(dirs) == 8  # 2 arms x 2 seeds x 2 poses
    arms = {a["name"]: a for a in exp["arms"]}
    for d in dirs:
        meta = json.loads((d / "episode.json").read_text())
        assert len(meta["rewards"]) == STEPS and meta["checkpoint_sha256"]
        arm = arms[meta["arm"]]
        msgs = read_bag_messages(d)
        topics = {t for t, *_ in msgs}
        assert {"/joint_states", "/joint_command", "/reward", "/sim_state", "/camera/top/image_raw",
                "/harness/episode"} <= topics
        obs = {}
        for topic, _, _, m in msgs:
            if topic in ("/joint_states", "/camera/top/image_raw", "/joint_command"):
                step = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) // 20_000_000
                obs.setdefault(step, {})[topic] = m
        assert sorted(obs) == list(range(STEPS + 1))
        torch.set_num_threads(1)
        policy = ActPolicy(arm["checkpoints"][meta["seed"]], execution=ExecutionConfig.from_record(meta))
        policy.reset()
        for step in range(STEPS):
            o = obs[step]
            img = o["/camera/top/image_raw"]
            image = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width, 3)
            expected = policy.act(np.array(o["/joint_states"].position), {"top": image})
            np.testing.assert_array_equal(np.array(o["/joint_command"].position), expected)


def test_run_writes_the_paired_report(experiment):
    tmp, _ = experiment
    folder = tmp / "bags" / "e2e"
    results = json.loads((folder / "results.json").read_text())
    text = json.dumps(results)
    assert "with_encoder" in text and "without_encoder" in text
    assert (folder / "results.md").read_text().count("|") > 10
    assert (folder / "results.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((folder / "experiment.json").read_text())["compare"] == ["with_encoder", "without_encoder"]


def test_bags_read_with_the_mcap_library(experiment):
    tmp, _ = experiment
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    d = episode_dirs(tmp)[0]
    mcap_file = next(d.glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        counts = {}
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/joint_states":
                assert len(decoded.position) == 14
    assert counts["/joint_states"] == STEPS + 1 and counts["/joint_command"] == STEPS


def test_bags_carry_what_ros2_bag_reads_distro_offered_qos_and_the_episode_identity(experiment):
    """What `ros2 bag info` / `ros2 bag play` read: ros_distro jazzy (metadata.yaml and the
    .mcap's own rosbag2 metadata record), each topic's offered QoS (latched observations and
    commands, best-effort clock) and the episode's identity in custom_data, read back with the
    mcap library (another implementation than the writer's) and with rosbags."""
    import yaml
    from mcap.reader import make_reader
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2 import Reader

    tmp, _ = experiment
    for d in episode_dirs(tmp):
        record = json.loads((d / "episode.json").read_text())
        info = yaml.safe_load((d / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        with open(next(d.glob("*.mcap")), "rb") as f:
            reader = make_reader(f)
            embedded = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
            channels = {c.topic: c for c in reader.get_summary().channels.values()}
        assert len(embedded) == 1
        inside = yaml.safe_load(embedded[0].metadata["serialized_metadata"])
        for meta in (info, inside):
            assert meta["ros_distro"] == "jazzy"
            assert meta["custom_data"] == {
                "experiment": "e2e", "experiment_hash": record["experiment_hash"], "arm": record["arm"],
                "seed": str(record["seed"]), "pose_index": str(record["pose_index"]), "policy": "act",
                "checkpoint_sha256": record["checkpoint_sha256"], "execution": record["execution"],
                "success": "true" if record["success"] else "false"}
        assert {"/joint_states", "/joint_command", "/camera/top/image_raw", "/harness/episode"} <= set(channels)
        for topic in channels:   # every recorded topic is latched by its publisher
            assert "durability: transient_local" in channels[topic].metadata["offered_qos_profiles"], topic
        with Reader(d) as bag:
            qos = {c.topic: c.ext.offered_qos_profiles for c in bag.connections}
        for topic in ("/joint_states", "/camera/top/image_raw", "/reward", "/sim_state", "/harness/episode"):
            assert [(q.depth, q.reliability, q.durability) for q in qos[topic]] == \
                [(1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL)], topic
        assert [(q.depth, q.durability) for q in qos["/joint_command"]] == [(100, QosDurability.TRANSIENT_LOCAL)]


def test_rerun_skips_finished_and_redoes_missing_episodes(experiment):
    tmp, _ = experiment
    before = {d: (d / "episode.json").read_text() for d in episode_dirs(tmp)}
    victim = sorted(before)[3]
    shutil.rmtree(victim)
    (victim.parent / ".staging-999" / victim.name).mkdir(parents=True)   # an interrupted write
    assert run(tmp) == 0
    after = {d: (d / "episode.json").read_text() for d in episode_dirs(tmp)}
    assert set(after) == set(before)
    for d in before:
        if d != victim:
            assert after[d] == before[d]      # untouched
    redone = json.loads(after[victim])
    assert redone["rewards"] == json.loads(before[victim])["rewards"]   # deterministic
    assert not list(victim.parent.glob(".staging-*"))


def test_ros_rollout_equals_the_in_process_rollout(experiment):
    """Same pose, checkpoint and execution mode: the recorded joint states through ROS equal
    an in-process loop of the sim core and the policy core, bit for bit."""
    from act_eval_orchestrator.core.inprocess import make_sim, rollout_in_process
    from act_sim_node.core.config import load_sim_config

    tmp, exp = experiment
    sim = make_sim("transfer_cube", load_sim_config(tmp / "sim.yaml"), STEPS)
    for arm in exp["arms"]:
        d = tmp / "bags" / "e2e" / arm["name"] / "seed1" / "pose1"
        meta = json.loads((d / "episode.json").read_text())
        torch.set_num_threads(1)
        policy = ActPolicy(arm["checkpoints"][1], execution=ExecutionConfig.from_record(meta))
        local = rollout_in_process(sim, policy, meta["initial_pose"], STEPS)
        recorded = {}
        for _topic, _, _, m in read_bag_messages(d, topics=["/joint_states"]):
            recorded[(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) // 20_000_000] = np.array(m.position)
        np.testing.assert_array_equal(np.stack([recorded[k] for k in range(STEPS + 1)]), local["qpos"])
        assert local["rewards"].tolist() == meta["rewards"]
