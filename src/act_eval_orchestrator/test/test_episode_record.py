"""The episode record (core/episode_record.py) and the audit on small hand-made bags: every
field typed and bounded before use, non-regular files and storage the harness never writes
refused without being opened, each a per-bag finding with the audit's summary still given."""
import json
import os
import signal

import pytest
import yaml

from act_eval_orchestrator.core import episode_record as er
from act_eval_orchestrator.core.audit import audit_experiment
from act_eval_orchestrator.core.bagfile import write_episode_bag
from act_eval_orchestrator.core.experiment import ExperimentConfig, experiment_hash
from act_eval_orchestrator.core.pose_suite import load_pose_suite
from act_sim_node.core.config import load_sim_config
from orchestrator_test_utils import REPO_ROOT

STEPS = 3
SUITE = str(REPO_ROOT / "config/poses/transfer_cube_50.yaml")


NUMERICS = {"profile": "portable", "torch": "2.14.1", "torch_cpu_capability": "AVX2",
            "onednn_isa": "Intel AVX2", "mkl_cnr": "COMPATIBLE,STRICT"}


def fields(**changes):
    """The fields of a valid 3-step scripted episode of pose 0 (as the runner makes them)."""
    sim_config = load_sim_config(REPO_ROOT / "config/sim_cpu.yaml", {"task": "transfer_cube"}).to_dict()
    suite = load_pose_suite(SUITE)
    values = dict(
        format=er.FORMAT, experiment="hand", experiment_hash="e" * 64, task="transfer_cube",
        arm="scripted", seed=0, pose_index=0, initial_pose=suite["poses"][0], pose_suite=SUITE,
        pose_suite_hash=suite["content_hash"], policy="scripted", checkpoint=None,
        checkpoint_sha256=None, execution="scripted", n_action_steps=None, ensemble_k=0.01,
        episode_length_steps=STEPS, code_revision="0" * 40, rewards=[0] * STEPS, max_reward=0,
        success=False, stages_reached=[False] * 4, wall_time_s=0.5, sim_episode_id=1,
        record_images="every_k", record_every_k=20,
        frame_sha256={c: ["a" * 64] * (STEPS + 1) for c in sim_config["cameras"]}, sim_config=sim_config,
        host={"model": "Hand CPU", "native_bf16": False, "torch_cpu_capability": "AVX2"},
        numerics=dict(NUMERICS))
    values.update(changes)
    return values


def test_make_and_read_round_trip(tmp_path):
    record = er.with_bag(er.make_episode_record(**fields()), "pose0.mcap")
    er.write_episode_record(tmp_path, record)
    assert (tmp_path / "episode.json").read_text() == json.dumps(record, indent=1, sort_keys=True) + "\n"
    assert er.read_episode_record(tmp_path) == record
    assert set(record) == set(er.KEYS)
    with pytest.raises(er.EpisodeRecordError, match="lacks rewards"):
        er.make_episode_record(**{k: v for k, v in fields().items() if k != "rewards"})
    with pytest.raises(er.EpisodeRecordError, match="unknown key"):
        er.make_episode_record(**fields(colour="red"))


@pytest.mark.parametrize("key", ["host", "numerics"])
def test_a_record_from_before_host_or_numerics_existed_is_still_a_record(tmp_path, key):
    values = {k: v for k, v in fields().items() if k != key}
    record = er.with_bag(er.make_episode_record(**values), "pose0.mcap")
    er.write_episode_record(tmp_path, record)
    assert er.read_episode_record(tmp_path) == record and key not in record


@pytest.mark.parametrize("changes, message", [
    ({"host": "AMD"}, "host must be a mapping of model, native_bf16 and torch_cpu_capability"),
    ({"host": {"model": "x", "native_bf16": None}}, "host must be a mapping"),
    ({"host": {"model": 5, "native_bf16": None, "torch_cpu_capability": "AVX2"}},
     "host model must be a string"),
    ({"host": {"model": None, "native_bf16": "yes", "torch_cpu_capability": "AVX2"}},
     "host native_bf16 must be true or false"),
    ({"host": {"model": None, "native_bf16": None, "torch_cpu_capability": "x" * 33}},
     "host torch_cpu_capability must be"),
    ({"numerics": "portable"}, "numerics must be a mapping of profile, torch"),
    ({"numerics": {**NUMERICS, "profile": "fast"}}, "numerics profile must be one of portable, native or null"),
    ({"numerics": {**NUMERICS, "mkl_cnr": 3}}, "numerics mkl_cnr must be a string"),
    ({"numerics": {**NUMERICS, "extra": 1}}, "numerics must be a mapping"),
    ({"sim_config": "top"}, "sim_config must be a mapping"),
    ({"sim_config": {"task": "transfer_cube", "fps": 5}}, "sim_config has unknown key"),
    ({"sim_config": {"task": "transfer_cube", "cameras": "top"}}, "cameras must be a list"),
    ({"episode_length_steps": "abc"}, "episode_length_steps must be an integer"),
    ({"episode_length_steps": 10**12}, "episode_length_steps must be an integer in"),
    ({"episode_length_steps": 4}, "rewards has 3 entries, episode_length_steps is 4"),
    ({"frame_sha256": {"top": ["a" * 64]}}, r"frame_sha256\[top\] has 1 entries"),
    ({"seed": True}, "seed must be an integer"),
    ({"initial_pose": [float("nan")] * 7}, "initial_pose must be"),
    ({"policy": "random"}, "policy must be one of"),
    ({"rewards": [0, 9, 0]}, "rewards must be"),
])
def test_bad_fields_are_named(changes, message):
    with pytest.raises(er.EpisodeRecordError, match=message):
        er.make_episode_record(**fields(**changes))


def test_files_that_are_not_records(tmp_path):
    with pytest.raises(er.EpisodeRecordError, match="never finished"):
        er.read_episode_record(tmp_path)
    (tmp_path / "episode.json").write_text('{"format": NaN}')
    with pytest.raises(er.EpisodeRecordError, match="not valid JSON"):
        er.read_episode_record(tmp_path)
    (tmp_path / "episode.json").unlink()
    (tmp_path / "episode.json").symlink_to("/dev/zero")
    with pytest.raises(er.EpisodeRecordError, match="symbolic link"):
        er.read_episode_record(tmp_path)
    (tmp_path / "episode.json").unlink()
    os.mkfifo(tmp_path / "episode.json")
    signal.alarm(10)   # opening a FIFO for reading would block: fail instead of hanging
    try:
        with pytest.raises(er.EpisodeRecordError, match="not a regular file"):
            er.read_episode_record(tmp_path)
    finally:
        signal.alarm(0)


def hand_experiment(tmp_path, n_bags=4):
    """bags/hand: a 1-arm scripted experiment of poses 0..n-1 with one empty-bodied bag each
    (episode record only: the audit finds the missing topics, it never gets to re-simulate)."""
    cfg = ExperimentConfig(name="hand", task="transfer_cube", pose_suite=SUITE,
                           pose_indices=list(range(n_bags)), episode_length_steps=STEPS,
                           arms=[{"name": "scripted", "policy": "scripted"}])
    exp = tmp_path / "hand"
    exp.mkdir()
    (exp / "experiment.json").write_text(json.dumps({"experiment_hash": experiment_hash(cfg), **cfg.to_dict()}))
    suite = load_pose_suite(SUITE)
    for i in range(n_bags):
        write_episode_bag(exp / f"scripted/seed0/pose{i}", [], fields(
            experiment_hash=experiment_hash(cfg), pose_index=i, initial_pose=suite["poses"][i]))
    return exp


def zstd_mcap(path):
    """An MCAP file whose one chunk is zstd-compressed (the harness writes uncompressed ones)."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start()
        channel = writer.register_channel("/x", "cdr", writer.register_schema("s", "ros2msg", b""))
        writer.add_message(channel, 0, b"\0" * 100_000, 0)
        writer.finish()


def test_storage_the_harness_never_writes_is_refused_unopened(tmp_path):
    exp = hand_experiment(tmp_path, n_bags=5)
    zstd_mcap(exp / "scripted/seed0/pose4/pose4.mcap")
    # pose0: a FIFO in place of the .mcap; pose1: zstd file compression declared, and its data
    # file a FIFO too, so a reader that opened it would block; pose2: another storage id;
    # pose3: two data files; pose4: zstd-compressed MCAP chunks.
    (exp / "scripted/seed0/pose0/pose0.mcap").unlink()
    os.mkfifo(exp / "scripted/seed0/pose0/pose0.mcap")
    meta = exp / "scripted/seed0/pose1/metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"].update(compression_format="zstd", compression_mode="FILE")
    meta.write_text(yaml.safe_dump(info))
    (exp / "scripted/seed0/pose1/pose1.mcap").unlink()
    os.mkfifo(exp / "scripted/seed0/pose1/pose1.mcap")
    meta = exp / "scripted/seed0/pose2/metadata.yaml"
    meta.write_text(meta.read_text().replace("storage_identifier: mcap", "storage_identifier: sqlite3"))
    meta = exp / "scripted/seed0/pose3/metadata.yaml"
    meta.write_text(meta.read_text().replace("  - pose3.mcap", "  - pose3.mcap\n  - pose9.mcap"))
    signal.alarm(60)
    try:
        report = audit_experiment(exp)
    finally:
        signal.alarm(0)
    found = {p.bag: p for p in report.problems}
    assert found["scripted/seed0/pose0"].message == "pose0.mcap is not a regular file; not opened"
    assert "compression_format 'zstd'" in found["scripted/seed0/pose1"].message
    assert "storage_identifier 'sqlite3'" in found["scripted/seed0/pose2"].message
    assert "exactly one file" in found["scripted/seed0/pose3"].message
    assert "chunks compressed with zstd" in found["scripted/seed0/pose4"].message
    assert {p.kind for p in report.problems} == {"corrupt"}
    assert report.summary["bags"] == 5 and report.summary["failed"] == 5


def test_wrong_typed_records_are_per_bag_findings(tmp_path):
    exp = hand_experiment(tmp_path, n_bags=2)
    path = exp / "scripted/seed0/pose0/episode.json"
    path.write_text(path.read_text().replace('"episode_length_steps": 3', '"episode_length_steps": "abc"'))
    (exp / "scripted/seed0/pose1/episode.json").write_text("{")
    report = audit_experiment(exp)
    kinds = {(p.bag, p.kind) for p in report.problems}
    assert ("scripted/seed0/pose0", "metadata") in kinds and ("scripted/seed0/pose1", "corrupt") in kinds
    assert report.summary["bags"] == 2 and report.summary["missing"] == 2   # no usable claim
