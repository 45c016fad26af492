"""`act-eval replay BAG --publish` on hostile bags, through real `act-eval` processes and real
MCAP files: a FIFO for the .mcap, zstd bombs (rosbag2 file compression, which rosbags inflates
into TMPDIR, and compressed MCAP chunks, which it inflates in memory), corrupt messages, a
1e17 ns gap between timestamps, and SIGTERM / SIGINT in the middle of a replay. Each bag is a
tiny hand-made 3-step episode (core/bagfile.py's writer, a valid episode.json)."""
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from act_eval_orchestrator.core import episode_record as er
from act_eval_orchestrator.core.bagcheck import check_storage
from act_eval_orchestrator.core.bagfile import TYPESTORE, write_episode_bag
from act_eval_orchestrator.core.pose_suite import load_pose_suite
from act_sim_node.contract import cdr
from act_sim_node.core.config import load_sim_config
from nodeproc import ROOT

STEPS = 3
STEP_NS = 20_000_000
BOMB_BYTES = 32 * 2**20   # inflated size of the zstd bombs (each compresses to a few kB)
SUITE = str(ROOT / "config/poses/transfer_cube_50.yaml")


def episode_fields():
    """A valid 3-step scripted episode record of pose 0 (as the runner makes one)."""
    sim_config = load_sim_config(ROOT / "config/sim_cpu.yaml", {"task": "transfer_cube"}).to_dict()
    suite = load_pose_suite(SUITE)
    return dict(
        format=er.FORMAT, experiment="hand", experiment_hash="e" * 64, task="transfer_cube",
        arm="scripted", seed=0, pose_index=0, initial_pose=suite["poses"][0], pose_suite=SUITE,
        pose_suite_hash=suite["content_hash"], policy="scripted", checkpoint=None,
        checkpoint_sha256=None, execution="scripted", n_action_steps=None, ensemble_k=0.01,
        episode_length_steps=STEPS, code_revision="0" * 40, rewards=[0] * STEPS, max_reward=0,
        success=False, stages_reached=[False] * 4, wall_time_s=0.5, sim_episode_id=1,
        record_images="every_k", record_every_k=20,
        frame_sha256={c: ["a" * 64] * (STEPS + 1) for c in sim_config["cameras"]}, sim_config=sim_config)


def write_bag(folder, step_ns=STEP_NS, joint_states=None, reward_values=None, pad_bytes=0):
    """bags/pose0: /reward and /joint_states for steps 0..3, `step_ns` apart. `joint_states(k)`
    / `reward_values(k)` replace step k's CDR bytes when they return bytes; `pad_bytes` adds
    one message of that many zero bytes on /pad (a type the republisher skips)."""
    messages, t = [], 10**9
    for k in range(STEPS + 1):
        reward = (reward_values and reward_values(k)) or cdr.reward_cdr(1, k, 0, 0, k == STEPS)
        joints = (joint_states and joint_states(k)) or cdr.joint_state_cdr(1, k, *[np.zeros(14)] * 3)
        messages += [("/reward", "std_msgs/msg/Int32MultiArray", t, reward),
                     ("/joint_states", "sensor_msgs/msg/JointState", t + 1, joints)]
        t += step_ns
    if pad_bytes:
        pad = TYPESTORE.types["std_msgs/msg/UInt8MultiArray"](
            layout=TYPESTORE.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
            data=np.zeros(pad_bytes, np.uint8))
        messages.append(("/pad", "std_msgs/msg/UInt8MultiArray", t,
                         TYPESTORE.serialize_cdr(pad, "std_msgs/msg/UInt8MultiArray")))
    return write_episode_bag(pathlib.Path(folder) / "pose0", messages, er.make_episode_record(**episode_fields()))


def zstd_module():
    try:
        from compression import zstd   # Python >= 3.14
    except ImportError:
        from backports import zstd
    return zstd


def rewrite_with_compressed_chunks(bag: pathlib.Path, tmp: pathlib.Path) -> None:
    """Replace the bag's .mcap by the same messages in zstd-compressed MCAP chunks (rosbags'
    STORAGE compression: metadata.yaml still declares no compression)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

    out = tmp / "chunks" / "pose0"
    out.parent.mkdir()
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with Reader(bag) as reader, writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=TYPESTORE) for c in reader.connections}
        for conn, timestamp, raw in reader.messages():
            writer.write(conns[conn.id], timestamp, raw)
    shutil.copyfile(out / "pose0.mcap", bag / "pose0.mcap")


def replay(bag, tmp_path, *args, timeout=60, signal_after=None):
    """Run `act-eval replay BAG --publish --wait-for-subscriber 0 ARGS` with TMPDIR in a folder
    of its own. `signal_after`: (signal, s) sends the signal s seconds after the process has
    mapped its Fast DDS segments (its participant exists, the replay is under way). Returns
    (returncode, stdout, stderr, seconds, max bytes seen in TMPDIR while it ran, the segment
    files mapped when the signal was sent)."""
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir(exist_ok=True)
    err_path = tmp_path / "stderr.txt"
    started = time.monotonic()
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "act_eval_orchestrator.cli", "replay", str(bag),
                                 "--publish", "--wait-for-subscriber", "0", *args],
                                stdout=subprocess.PIPE, stderr=err, text=True,
                                env=dict(os.environ, TMPDIR=str(tmpdir)),
                                # SIGINT at its default even where the test run inherited it
                                # ignored (a background job of a shell without job control)
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        most_in_tmp, segments, mapped_at = 0, set(), None
        try:
            while proc.poll() is None and time.monotonic() - started < timeout:
                most_in_tmp = max(most_in_tmp, sum(p.stat().st_size for p in tmpdir.rglob("*") if p.is_file()))
                if signal_after and mapped_at is None and fastdds_segments(proc.pid):
                    mapped_at = time.monotonic()
                if mapped_at is not None and not segments and time.monotonic() > mapped_at + signal_after[1]:
                    segments = fastdds_segments(proc.pid)
                    proc.send_signal(signal_after[0])
                time.sleep(0.02)
        finally:
            if proc.poll() is None:
                proc.kill()
            out = proc.communicate()[0]
    return proc.returncode, out, err_path.read_text(), time.monotonic() - started, most_in_tmp, segments


def fastdds_segments(pid: int):
    """The per-participant Fast DDS shared-memory files /dev/shm/fastrtps_<hex> (and their
    `_el` lock files) that process `pid` has mapped (not the shared fastrtps_port* files)."""
    try:
        maps = pathlib.Path(f"/proc/{pid}/maps").read_text()
    except OSError:   # exited
        return set()
    names = {line.split()[-1] for line in maps.splitlines() if "/dev/shm/fastrtps_" in line}
    names = {n for n in names if not n.startswith("/dev/shm/fastrtps_port")}
    return {pathlib.Path(p) for n in names for p in (n, n + "_el")}


def error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("act-eval replay:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_a_sound_bag_is_republished(tmp_path):
    bag = write_bag(tmp_path)
    code, out, err, _, most_in_tmp, _ = replay(bag, tmp_path)
    assert code == 0, err
    assert "republished 9 messages on 3 topics" in out and most_in_tmp == 0


def test_a_fifo_in_place_of_the_mcap_is_refused_unopened(tmp_path):
    bag = write_bag(tmp_path)
    (bag / "pose0.mcap").unlink()
    os.mkfifo(bag / "pose0.mcap")
    code, out, err, seconds, _, _ = replay(bag, tmp_path, timeout=30)
    assert code == 2 and seconds < 30, (code, err)
    assert "pose0.mcap is not a regular file; not opened" in error_line(err)


def test_a_file_compressed_zstd_bomb_is_refused_before_anything_is_inflated(tmp_path):
    bag = write_bag(tmp_path, pad_bytes=BOMB_BYTES)   # a valid bag, 32 MiB of it zeros
    data = (bag / "pose0.mcap").read_bytes()
    (bag / "pose0.mcap").write_bytes(zstd_module().compress(data))
    assert (bag / "pose0.mcap").stat().st_size < BOMB_BYTES // 100
    meta = bag / "metadata.yaml"
    info = yaml.safe_load(meta.read_text())
    info["rosbag2_bagfile_information"].update(compression_format="zstd", compression_mode="FILE")
    meta.write_text(yaml.safe_dump(info))
    code, out, err, _, most_in_tmp, _ = replay(bag, tmp_path)
    assert most_in_tmp == 0 and not any((tmp_path / "tmpdir").iterdir())
    assert code == 2, err
    assert "compression_mode 'FILE'" in error_line(err)


def test_a_bag_with_compressed_chunks_is_refused_before_anything_is_inflated(tmp_path):
    bag = write_bag(tmp_path, pad_bytes=BOMB_BYTES)
    rewrite_with_compressed_chunks(bag, tmp_path)
    assert (bag / "pose0.mcap").stat().st_size < BOMB_BYTES // 100
    code, out, err, _, most_in_tmp, _ = replay(bag, tmp_path)
    assert code == 2, err
    assert "chunks compressed with zstd" in error_line(err) and most_in_tmp == 0


def test_compressed_chunks_the_summary_does_not_index_are_refused(tmp_path):
    """rosbags scans (and inflates) the data section's chunks when the summary lists none."""
    from mcap.writer import CompressionType, IndexType, Writer

    bag = write_bag(tmp_path)
    with open(bag / "pose0.mcap", "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD, index_types=IndexType.NONE)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/Int32MultiArray", "ros2msg", b"")
        channel = writer.register_channel("/reward", "cdr", schema)
        writer.add_message(channel, 10**9, bytes(BOMB_BYTES // 8), 10**9)
        writer.finish()
    _, problems = check_storage(bag, "pose0.mcap")
    assert problems and "compressed with 'zstd'" in problems[0][1], problems
    code, out, err, _, _, _ = replay(bag, tmp_path)
    assert code == 2 and "compressed with 'zstd'" in error_line(err), err


def set_chunk_crc(bag: pathlib.Path) -> None:
    """A wrong nonzero CRC in the .mcap's first chunk record (rosbags checks nonzero ones)."""
    from mcap.reader import make_reader

    path = bag / "pose0.mcap"
    with open(path, "rb") as f:
        start = make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset
    with open(path, "r+b") as f:
        f.seek(start + 1 + 8 + 24)   # opcode, record length, start/end time, uncompressed size
        f.write((0xDEADBEEF).to_bytes(4, "little"))


@pytest.mark.parametrize("corruption, message", [
    ("truncated CDR", "unreadable bag"),
    ("not a step", "corrupt message /reward: 1 values"),
    ("chunk CRC", "Chunk checksum mismatch"),
])
def test_a_corrupt_message_is_a_finding_and_nothing_is_republished(tmp_path, corruption, message):
    if corruption == "truncated CDR":
        whole = cdr.joint_state_cdr(1, 2, *[np.zeros(14)] * 3)
        bag = write_bag(tmp_path, joint_states=lambda k: whole[:len(whole) // 2] if k == 2 else None)
    elif corruption == "not a step":
        one_value = TYPESTORE.serialize_cdr(TYPESTORE.types["std_msgs/msg/Int32MultiArray"](
            layout=TYPESTORE.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
            data=np.array([7], np.int32)), "std_msgs/msg/Int32MultiArray")
        bag = write_bag(tmp_path, reward_values=lambda k: one_value if k == 3 else None)
    else:
        bag = write_bag(tmp_path)
        set_chunk_crc(bag)
    code, out, err, _, _, _ = replay(bag, tmp_path)
    assert code == 2, (out, err)
    assert message in error_line(err) and "republished" not in out


def test_playback_waits_are_the_scaled_gaps_clamped():
    from act_eval_orchestrator.core.replay import playback_wait_s

    assert playback_wait_s(20_000_000, 2.0, 1.0) == 0.01
    assert playback_wait_s(-5, 1.0, 1.0) == 0.0
    assert playback_wait_s(10**17, 1.0, 1.0) == 1.0
    assert playback_wait_s(10**17, 0.5, 0.0) == 0.0


def test_a_1e17_ns_gap_is_shortened_to_the_max_gap(tmp_path):
    bag = write_bag(tmp_path, step_ns=10**17)   # 3 gaps of ~3 years each
    code, out, err, seconds, _, _ = replay(bag, tmp_path, timeout=60)
    assert code == 0, err
    assert "3 gap(s) longer than 1 s shortened to it" in out
    assert seconds < 60
    code, out, err, _, _, _ = replay(bag, tmp_path, "--max-gap", "nan")
    assert code == 2 and "--max-gap must be a finite number >= 0" in error_line(err)


@pytest.mark.parametrize("signum, code, name", [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_a_signal_mid_publish_shuts_the_node_down_and_removes_its_shared_memory(tmp_path, signum, code, name):
    bag = write_bag(tmp_path, step_ns=10**17)   # 3 gaps of 1 s each (the default --max-gap), then 1 s linger
    got, out, err, seconds, _, segments = replay(bag, tmp_path, timeout=60, signal_after=(signum, 0.5))
    left = [p for p in segments if p.exists()]
    for path in left:   # a failing run leaves nothing behind either
        path.unlink(missing_ok=True)
    assert segments, f"no Fast DDS segment mapped by the replay: {err}"
    assert got == code and seconds < 60, (got, err)
    assert f"stopped by {name}" in error_line(err)
    assert not left, f"left in /dev/shm: {left}"
