"""Episode bags: rosbag2 directories (metadata.yaml + one .mcap) written with `rosbags`.

Messages are stored as the serialized CDR bytes that crossed ROS, under their ROS type names,
so `rosbags`, `mcap` + `mcap-ros2-support` and `ros2 bag` can all read them. A bag is written
into `<parent>/.staging-<host>-<pid>/<name>` (unique also on a bags folder shared by several
hosts, see docs/scaling.md) and renamed to `<parent>/<name>` only when complete, with `episode.json`
(the episode's metadata and result) beside the rosbag2 files and also inside the bag as the
last message on `/harness/episode` (std_msgs/String).

What `ros2 bag info` / `ros2 bag play` read is as a Jazzy recorder writes it: `ros_distro:
jazzy`, each contract topic's offered QoS profile (act_sim_node.contract.profiles, so a
played-back observation is latched as the sim's is), and the episode's identity in
`custom_data` (BAG_CUSTOM_DATA_KEYS, strings).
"""
from __future__ import annotations

import os
import pathlib
import re
import shutil
import socket
from typing import Dict, Iterable, List, Tuple

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from act_sim_node.contract.profiles import OBSERVATION, offered_profile

from .episode_record import EPISODE_FILE, record_message_text, with_bag, write_episode_record

EPISODE_TOPIC = "/harness/episode"
STAGING_PREFIX = ".staging-"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
ROS_DISTRO = "jazzy"
#: The episode record's fields that a bag's metadata carries in `custom_data` (as strings).
BAG_CUSTOM_DATA_KEYS = ("experiment", "experiment_hash", "arm", "seed", "pose_index", "policy",
                        "checkpoint_sha256", "execution", "success")
#: ROS 2's "infinite" duration as rosbag2 writes it (deadline, lifespan, lease).
_INFINITE = QosTime(sec=9223372036, nsec=854775807)
_DISTRO_LINE = re.compile(r"^(\s*ros_distro: )rosbags$", re.MULTILINE)


def offered_qos(topic: str) -> List[Qos]:
    """The offered QoS profiles a bag records for `topic`: the contract's publisher's, the
    episode topic latched like an observation; [] for a topic the contract does not name."""
    spec = OBSERVATION if topic == EPISODE_TOPIC else offered_profile(topic)
    if spec is None:
        return []
    return [Qos(history=QosHistory[spec.history.upper()], depth=spec.depth,
                reliability=QosReliability[spec.reliability.upper()],
                durability=QosDurability[spec.durability.upper()], deadline=_INFINITE,
                lifespan=_INFINITE, liveliness=QosLiveliness.AUTOMATIC,
                liveliness_lease_duration=_INFINITE, avoid_ros_namespace_conventions=False)]


def bag_custom_data(episode: Dict) -> Dict[str, str]:
    """{key: str} of the episode's identity for the bag's `custom_data` (null -> "none",
    booleans -> "true"/"false")."""
    def text(v) -> str:
        return "none" if v is None else ("true" if v is True else "false" if v is False else str(v))
    return {key: text(episode.get(key)) for key in BAG_CUSTOM_DATA_KEYS}


def _as_jazzy(metadata_text: str) -> str:
    """rosbags writes `ros_distro: rosbags`; the bag is a Jazzy bag (its types are Jazzy's)."""
    text, n = _DISTRO_LINE.subn(rf"\g<1>{ROS_DISTRO}", metadata_text)
    if n != 1:
        raise RuntimeError(f"bag metadata: expected one 'ros_distro: rosbags' line, found {n}")
    return text


def _say_jazzy(writer: Writer) -> None:
    """Make an open rosbags writer store Jazzy's distro in the .mcap's metadata record
    (metadata.yaml is rewritten after close: _mark_metadata_yaml)."""
    storage_close = writer.storage.close
    writer.storage.close = lambda version, metadata: storage_close(version, _as_jazzy(metadata))


def _mark_metadata_yaml(bag_dir: pathlib.Path) -> None:
    path = bag_dir / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(_as_jazzy(path.read_text(encoding="utf-8")), encoding="utf-8")
    os.replace(tmp, path)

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
            _say_jazzy(writer)
            for topic, msgtype, log_time_ns, data in messages:
                if topic not in connections:
                    connections[topic] = writer.add_connection(topic, msgtype, typestore=TYPESTORE,
                                                               offered_qos_profiles=offered_qos(topic))
                writer.write(connections[topic], int(log_time_ns), bytes(data))
                last_time = max(last_time, int(log_time_ns))
            mcap_files = sorted(p.name for p in partial.glob("*.mcap"))
            episode = with_bag(episode, mcap_files[0] if mcap_files else None)
            String = TYPESTORE.types["std_msgs/msg/String"]
            conn = writer.add_connection(EPISODE_TOPIC, "std_msgs/msg/String", typestore=TYPESTORE,
                                         offered_qos_profiles=offered_qos(EPISODE_TOPIC))
            payload = record_message_text(episode)
            writer.write(conn, last_time + 1, TYPESTORE.serialize_cdr(String(data=payload), "std_msgs/msg/String"))
            for key, value in bag_custom_data(episode).items():
                writer.set_custom_data(key, value)
        _mark_metadata_yaml(partial)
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
