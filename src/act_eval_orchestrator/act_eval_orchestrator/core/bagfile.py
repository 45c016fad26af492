"""Episode bags: rosbag2 directories (metadata.yaml + one .mcap) written with `rosbags`.

Messages are stored as the serialized CDR bytes that crossed ROS, under their ROS type names,
so `rosbags`, `mcap` + `mcap-ros2-support` and `ros2 bag` can all read them. A bag is written
into `<parent>/.staging-<host>-<pid>/<name>` (unique also on a bags folder shared by several
hosts, see docs/scaling.md) and renamed to `<parent>/<name>` only when complete, with `episode.json`
(the episode's metadata and result) beside the rosbag2 files and also inside the bag as the
last message on `/harness/episode` (std_msgs/String).
"""
from __future__ import annotations

import os
import pathlib
import shutil
import socket
from typing import Dict, Iterable, List, Tuple

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .episode_record import EPISODE_FILE, record_message_text, with_bag, write_episode_record

EPISODE_TOPIC = "/harness/episode"
STAGING_PREFIX = ".staging-"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

#: (topic, ROS type name, log time ns, serialized CDR bytes)
RawMessage = Tuple[str, str, int, bytes]


def write_episode_bag(final_dir, messages: Iterable[RawMessage], episode: Dict) -> pathlib.Path:
    """Write one episode; returns the final directory. Refuses to replace an existing one."""
    final_dir = pathlib.Path(final_dir)
    if final_dir.exists():
        raise FileExistsError(f"{final_dir}: already recorded; not overwriting")
    final_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = final_dir.parent / f"{STAGING_PREFIX}{socket.gethostname()}-{os.getpid()}"
    partial = staging / final_dir.name   # the .mcap is named after this folder: <name>.mcap
    if partial.exists():
        shutil.rmtree(partial)
    staging.mkdir(exist_ok=True)
    connections = {}
    last_time = 0
    try:
        with Writer(partial, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            for topic, msgtype, log_time_ns, data in messages:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=TYPESTORE)
                writer.write(connections[topic], int(log_time_ns), bytes(data))
                last_time = max(last_time, int(log_time_ns))
            mcap_files = sorted(p.name for p in partial.glob("*.mcap"))
            episode = with_bag(episode, mcap_files[0] if mcap_files else None)
            String = TYPESTORE.types["std_msgs/msg/String"]
            conn = writer.add_connection(EPISODE_TOPIC, "std_msgs/msg/String", typestore=TYPESTORE)
            payload = record_message_text(episode)
            writer.write(conn, last_time + 1, TYPESTORE.serialize_cdr(String(data=payload), "std_msgs/msg/String"))
        write_episode_record(partial, episode)
        os.replace(partial, final_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return final_dir


def read_bag_messages(bag_dir, topics=None) -> List[Tuple[str, str, int, object]]:
    """[(topic, msgtype, log time ns, deserialized message)] in log-time order."""
    out = []
    with Reader(pathlib.Path(bag_dir)) as reader:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        for conn, timestamp, raw in reader.messages(connections=conns):
            out.append((conn.topic, conn.msgtype, timestamp, TYPESTORE.deserialize_cdr(raw, conn.msgtype)))
    return out


def is_finished_episode(path) -> bool:
    """A complete episode folder (bags appear only complete, so existence is the test)."""
    path = pathlib.Path(path)
    return (path / EPISODE_FILE).is_file() and (path / "metadata.yaml").is_file()


def remove_staging(folder) -> None:
    """Drop leftovers of interrupted writes under `folder` (never a finished bag)."""
    for stale in pathlib.Path(folder).glob(f"{STAGING_PREFIX}*"):
        shutil.rmtree(stale, ignore_errors=True)
