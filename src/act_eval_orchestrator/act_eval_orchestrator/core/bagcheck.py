"""One episode bag read into per-step arrays, and the checks that need only the bag.

`check_storage` reads metadata.yaml (a regular file of at most MAX_METADATA_BYTES, safe YAML
within the nesting and alias bounds of act_sim_node/core/safe_files.py) and refuses, before
rosbags opens anything, storage features the harness never writes: compression (rosbags would
inflate a zstd file into a temporary folder), other storage ids or versions, several files, a
data file that is not a regular file (a FIFO would block the reader) or is not the one named in
episode.json. `read_episode_bag` reads with rosbags (CDR deserialization only: nothing in a bag
executes code); `check_structure` finds truncated, incomplete or doubled records and metadata that
disagrees with the contents; `check_score` re-scores the recorded /reward messages against
episode.json. Used by `core/audit.py`.
"""
from __future__ import annotations

import collections
import hashlib
import os
import pathlib
import stat
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import yaml

from act_sim_node.contract.stamps import key_from_header, key_from_values, reward_from_values
from act_sim_node.core import safe_files

from .bagfile import EPISODE_TOPIC, TYPESTORE
from .episode_record import EpisodeRecordError, read_record_text, regular_file_problem
from .scoring import score_episode

OBS_TOPICS = {"/joint_states": "sensor_msgs/msg/JointState", "/reward": "std_msgs/msg/Int32MultiArray",
              "/sim_state": "std_msgs/msg/Float64MultiArray"}
COMMAND_TOPIC = "/joint_command"


class BagReadError(ValueError):
    """A bag that rosbags cannot open or deserialize (truncated, corrupt)."""


def sha256_hex(data) -> str:
    return hashlib.sha256(bytes(data)).hexdigest()


#: What the harness writes (core/bagfile.py, rosbags' Writer): rosbag2 metadata version 9, one
#: uncompressed MCAP file. Anything else is refused before the bag is opened.
STORAGE_ID = "mcap"
METADATA_VERSION = 9
MAX_METADATA_BYTES = 1024 * 1024


def check_storage(bag_dir, bag_name: Optional[str]) -> Tuple[Optional[Dict[str, Any]], List[Tuple[str, str]]]:
    """metadata.yaml of `bag_dir` and (kind, message) problems with the bag's storage.

    Args:
        bag_dir: the episode folder.
        bag_name: the .mcap file name episode.json records (its `bag`).
    Returns:
        (metadata mapping or None, problems); the bag may be opened only when problems is [].
    Nothing but metadata.yaml is read; the data file is only lstat'ed.
    """
    folder = pathlib.Path(bag_dir)
    path = folder / "metadata.yaml"
    if not os.path.lexists(path):
        return None, [("incomplete", "no metadata.yaml (not a finished rosbag2 bag)")]
    try:
        metadata = safe_files.parse_yaml(read_record_text(path, MAX_METADATA_BYTES), str(path),
                                         EpisodeRecordError, max_bytes=MAX_METADATA_BYTES)
    except EpisodeRecordError as exc:
        return None, [("corrupt", f"metadata.yaml {str(exc).rsplit(': ', 1)[-1]}")]
    except yaml.YAMLError:
        return None, [("corrupt", "metadata.yaml is not valid YAML")]
    info = metadata.get("rosbag2_bagfile_information") if isinstance(metadata, dict) else None
    if not isinstance(info, dict):
        return None, [("corrupt", "metadata.yaml has no rosbag2_bagfile_information mapping")]
    out = []
    if info.get("version") != METADATA_VERSION:
        out.append(f"version {info.get('version')!r} (the harness writes {METADATA_VERSION})")
    if info.get("storage_identifier") != STORAGE_ID:
        out.append(f"storage_identifier {info.get('storage_identifier')!r} (the harness writes {STORAGE_ID})")
    for key in ("compression_format", "compression_mode"):
        if info.get(key) not in ("", None):
            out.append(f"{key} {info.get(key)!r} (the harness writes uncompressed bags)")
    paths = info.get("relative_file_paths")
    files = info.get("files")
    if not isinstance(paths, list) or len(paths) != 1 or not isinstance(paths[0], str):
        out.append(f"relative_file_paths must name exactly one file "
                   f"(has {len(paths) if isinstance(paths, list) else type(paths).__name__})")
    elif paths[0] != bag_name or "/" in paths[0] or not paths[0].endswith(".mcap"):
        out.append(f"relative_file_paths names {paths[0][:80]!r}, episode.json's bag is {bag_name!r}")
    elif not isinstance(files, list) or len(files) != 1 or not isinstance(files[0], dict) \
            or files[0].get("path") != paths[0]:
        out.append("files must list exactly the one data file")
    if out:
        return None, [("corrupt", "metadata.yaml declares storage the harness never writes: " + "; ".join(out))]
    others = sorted(p.name for p in folder.glob("*.mcap") if p.name != bag_name)
    if others:
        return None, [("corrupt", f"data file(s) besides {bag_name}: {', '.join(others[:3])}")]
    problem = regular_file_problem(folder / bag_name)
    if problem == "does not exist":
        return None, [("incomplete", f"no .mcap file ({bag_name})")]
    if problem:
        return None, [("corrupt", f"{bag_name} {problem}; not opened")]
    compressed = _compressed_chunks(folder / bag_name)
    if compressed:
        return None, [("corrupt", f"{bag_name}: {compressed} (the harness writes uncompressed chunks)")]
    return metadata, []


def _compressed_chunks(path: pathlib.Path) -> Optional[str]:
    """Why the MCAP file's chunks are not as the harness writes them (uncompressed, listed in
    the summary), read from the summary section and the data section's record headers: no
    chunk is decompressed."""
    from mcap.reader import make_reader

    try:
        with _open_regular(path) as f:
            summary = make_reader(f).get_summary()
            if summary is None:
                return "no MCAP summary section"
            kinds = sorted({c.compression for c in summary.chunk_indexes if c.compression})
            return f"chunks compressed with {', '.join(kinds)}" if kinds else _data_section_problem(f)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    except Exception as exc:  # noqa: BLE001  (the mcap reader raises many types for bad bytes)
        return f"no readable MCAP summary ({type(exc).__name__})"


def _open_regular(path: pathlib.Path):
    """`path` opened for binary reading without blocking or following a link; OSError if it is
    (by now) not a regular file."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    f = os.fdopen(fd, "rb")
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        f.close()
        raise OSError(f"{path.name} is not a regular file")
    return f


#: MCAP record opcodes and sizes (https://mcap.dev/spec) used by `_data_section_problem`.
_MCAP_MAGIC_BYTES, _MCAP_FOOTER_BYTES, _MCAP_CHUNK = 8, 1 + 8 + 20, 0x06
#: Records in one data section at most: a harness bag has one chunk per ~1 MiB of messages plus
#: one message index per topic and chunk, far below this.
MAX_DATA_RECORDS = 1_000_000


def _data_section_problem(f) -> Optional[str]:
    """Why the MCAP data section of the open file `f` (from the magic to the summary the
    footer names, the bytes rosbags reads) is not as the harness writes it: a chunk record
    declaring a compression (rosbags inflates chunks in memory, whatever the summary lists), a
    chunk whose sizes disagree, or records that do not tile the section. Reads only each
    record's 9-byte header and each chunk's 40-byte head and compression name; nothing is
    decompressed."""
    size = os.fstat(f.fileno()).st_size
    f.seek(size - _MCAP_MAGIC_BYTES - _MCAP_FOOTER_BYTES)
    footer = f.read(_MCAP_FOOTER_BYTES)
    summary_start = int.from_bytes(footer[9:17], "little")
    end = summary_start or size - _MCAP_MAGIC_BYTES - _MCAP_FOOTER_BYTES
    offset, records = _MCAP_MAGIC_BYTES, 0
    while offset < end:
        records += 1
        if records > MAX_DATA_RECORDS:
            return f"more than {MAX_DATA_RECORDS} records in the MCAP data section"
        f.seek(offset)
        head = f.read(9 + 32)
        if len(head) < 9:
            break
        length = int.from_bytes(head[1:9], "little")
        if head[0] == _MCAP_CHUNK:
            if len(head) < 9 + 32:
                break
            uncompressed = int.from_bytes(head[25:33], "little")
            name_bytes = int.from_bytes(head[37:41], "little")
            if name_bytes:
                name = f.read(min(name_bytes, 32)).decode("utf-8", "replace")
                return f"a chunk at byte {offset} compressed with {name!r}"
            compressed = int.from_bytes(f.read(8), "little")
            if length < 40 or compressed != uncompressed or compressed > length - 40:
                return f"the chunk at byte {offset} declares {uncompressed} bytes in a {length}-byte record"
        offset += 9 + length
    if offset != end:
        return f"MCAP records overrun the data section (byte {offset}, the summary starts at {end})"
    return None


def read_episode_bag(bag_dir, keep_images: bool = False) -> Dict[str, Any]:
    """Read one episode bag with rosbags into per-step arrays.

    Returns: counts {topic: n}, types {topic: msgtype}, steps {topic: [step, ...] as read,
    repeats kept}, episodes {id seen}, joint_states {k: (3, 14) float64 position rad /
    velocity rad/s / effort}, commands {k: (14,) float64}, rewards {k: (reward, max, done)},
    sim_state {k: (n,) float64}, frame_sha256 {cam: {k: hex}}, images {cam: {k: (H, W, 3)
    uint8}} (only with keep_images), harness [str], bad [messages that did not parse].
    Raises BagReadError when the storage cannot be read or a message not deserialized.
    """
    from rosbags.rosbag2 import Reader

    rec: Dict[str, Any] = {"counts": collections.Counter(), "types": {}, "episodes": set(),
                           "steps": collections.defaultdict(list), "joint_states": {},
                           "commands": {}, "rewards": {}, "sim_state": {}, "harness": [], "bad": [],
                           "frame_sha256": collections.defaultdict(dict),
                           "images": collections.defaultdict(dict)}
    try:
        with Reader(pathlib.Path(bag_dir)) as reader:
            for conn, _, raw in reader.messages():
                topic = conn.topic
                rec["counts"][topic] += 1
                rec["types"][topic] = conn.msgtype
                _take(rec, topic, TYPESTORE.deserialize_cdr(raw, conn.msgtype), keep_images)
    except Exception as exc:  # rosbags raises many types for bad bytes; none is fatal here
        raise BagReadError(f"unreadable bag ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    return rec


def _take(rec, topic: str, msg, keep_images: bool) -> None:
    if topic == EPISODE_TOPIC:
        rec["harness"].append(msg.data)
        return
    if topic in ("/reward", "/sim_state"):
        values = np.asarray(msg.data).tolist()
        valid = reward_from_values(values) if topic == "/reward" else key_from_values(values)
        if valid is None:   # the contract's parsers: bounded, integral, never raising
            rec["bad"].append(f"{topic}: {len(values)} values, not [episode, step, ...] of the contract")
            return
        episode, step = key_from_values(values)
    elif hasattr(msg, "header"):
        key = key_from_header(msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec)
        episode, step = key if key is not None else (None, None)
        if key is None:
            rec["bad"].append(f"{topic}: frame_id {msg.header.frame_id!r} / stamp not a step")
            return
    else:
        rec["bad"].append(f"{topic}: unexpected topic")
        return
    rec["episodes"].add(episode)
    rec["steps"][topic].append(step)
    if topic == "/reward":
        rec["rewards"][step] = tuple(int(v) for v in msg.data[2:])
    elif topic == "/sim_state":
        rec["sim_state"][step] = np.asarray(msg.data[2:], np.float64)
    elif topic == "/joint_states":
        rec["joint_states"][step] = np.stack([np.asarray(a, np.float64) for a in
                                              (msg.position, msg.velocity, msg.effort)])
    elif topic == COMMAND_TOPIC:
        rec["commands"][step] = np.asarray(msg.position, np.float64)
    elif topic.startswith("/camera/") and topic.endswith("/image_raw"):
        cam = topic.split("/")[2]
        rec["frame_sha256"][cam][step] = sha256_hex(msg.data)
        if keep_images:
            rec["images"][cam][step] = np.frombuffer(bytes(msg.data), np.uint8).reshape(
                msg.height, msg.step)[:, :msg.width * 3].reshape(msg.height, msg.width, 3)


def _steps_problem(topic: str, seen: List[int], want: List[int]) -> List[Tuple[str, str]]:
    out = []
    repeated = sorted(s for s, n in collections.Counter(seen).items() if n > 1)
    if repeated:
        out.append(("duplicate", f"{topic}: step(s) {_short(repeated)} recorded more than once"))
    lacking = sorted(set(want) - set(seen))
    if lacking:
        out.append(("incomplete", f"{topic}: missing step(s) {_short(lacking)} of {len(want)}"))
    extra = sorted(set(seen) - set(want))
    if extra:
        out.append(("incomplete", f"{topic}: unexpected step(s) {_short(extra)}"))
    return out


def _short(values: List[int]) -> str:
    return ", ".join(map(str, values[:5])) + (f" ... ({len(values)} in all)" if len(values) > 5 else "")


def check_structure(rec, episode: Dict[str, Any], metadata: Dict[str, Any]) -> List[Tuple[str, str]]:
    """(kind, message) for everything wrong with the bag's contents as a record of `episode`."""
    out: List[Tuple[str, str]] = [("corrupt", f"message {b}") for b in rec["bad"][:3]]
    info = (metadata or {}).get("rosbag2_bagfile_information") or {}
    try:
        declared = {str(t["topic_metadata"]["name"]): int(t["message_count"])
                    for t in info.get("topics_with_message_count") or []}
    except (KeyError, TypeError, ValueError, AttributeError):
        return out + [("corrupt", "metadata.yaml topics_with_message_count is malformed")]
    if declared != dict(rec["counts"]):
        diff = {t: (declared.get(t), rec["counts"].get(t)) for t in set(declared) | set(rec["counts"])
                if declared.get(t) != rec["counts"].get(t)}
        fewer = any((rec["counts"].get(t) or 0) < (n or 0) for t, n in declared.items())
        out.append(("incomplete" if fewer else "metadata", f"metadata.yaml message counts differ from the .mcap "
                                  f"(topic: (declared, read)) {diff}"))
    steps = int(episode["episode_length_steps"])
    cams = list(episode["sim_config"].get("cameras") or [])
    want_obs = list(range(steps + 1))
    for topic, msgtype in {**OBS_TOPICS, COMMAND_TOPIC: "sensor_msgs/msg/JointState"}.items():
        if topic in rec["types"] and rec["types"][topic] != msgtype:
            out.append(("metadata", f"{topic} has type {rec['types'][topic]}, expected {msgtype}"))
        out += _steps_problem(topic, rec["steps"].get(topic, []),
                              want_obs[:-1] if topic == COMMAND_TOPIC else want_obs)
    mode, every_k = episode["record_images"], max(1, int(episode["record_every_k"] or 1))
    # the sim renders the steps divisible by its image_period_steps only (SimConfig)
    period = episode["sim_config"].get("image_period_steps", 1)
    period = period if isinstance(period, int) and not isinstance(period, bool) and period >= 1 else 1
    rendered = [k for k in want_obs if k % period == 0]
    want_img = {"all": rendered, "every_k": [k for k in rendered if k % every_k == 0]}.get(mode, [])
    for cam in cams:
        out += _steps_problem(f"/camera/{cam}/image_raw", rec["steps"].get(f"/camera/{cam}/image_raw", []), want_img)
        hashes = (episode["frame_sha256"] or {}).get(cam) or []
        if len(hashes) != steps + 1 or any((h is None) != (k % period != 0) for k, h in enumerate(hashes)):
            out.append(("incomplete", f"episode.json frame_sha256[{cam}] does not hold one hash per rendered "
                                      f"frame ({sum(h is not None for h in hashes)} hashes, {len(rendered)} "
                                      f"frames rendered of {steps + 1} steps)"))
    if len(rec["episodes"]) > 1:
        out.append(("duplicate", f"two or more episodes inside one bag (ids {sorted(rec['episodes'])})"))
    elif rec["episodes"] and rec["episodes"] != {episode["sim_episode_id"]}:
        out.append(("metadata", f"bag holds episode id {min(rec['episodes'])}, episode.json says "
                                f"{episode['sim_episode_id']}"))
    if len(rec["harness"]) != 1:
        out.append(("duplicate" if rec["harness"] else "incomplete",
                    f"{len(rec['harness'])} {EPISODE_TOPIC} messages, expected 1"))
    else:
        try:
            inside = safe_files.parse_json(rec["harness"][0], EPISODE_TOPIC, ValueError)
        except ValueError:   # not JSON, or nested beyond the bound
            inside = None
        if inside != episode:
            keys = sorted(k for k in set(inside or {}) | set(episode)
                          if (inside or {}).get(k) != episode.get(k)) if isinstance(inside, dict) else ["all"]
            out.append(("metadata", f"episode.json differs from the bag's {EPISODE_TOPIC} in {', '.join(keys)}"))
    return out


def check_score(rec, episode: Dict[str, Any]) -> List[str]:
    """Messages for a recorded result that the recorded /reward messages do not give."""
    steps = int(episode["episode_length_steps"])
    recorded = [rec["rewards"].get(k, (None,))[0] for k in range(1, steps + 1)]
    out = []
    if recorded != list(episode["rewards"]):
        first = next((k for k, (a, b) in enumerate(zip(recorded, episode["rewards"], strict=False), 1) if a != b),
                     min(len(recorded), len(episode["rewards"])) + 1)
        out.append(f"/reward differs from episode.json rewards, first at step {first} "
                   f"(bag {recorded[first - 1] if first <= len(recorded) else None}, "
                   f"episode.json {episode['rewards'][first - 1] if first <= len(episode['rewards']) else None})")
    running = 0
    for k in range(steps + 1):
        reward, max_reward, done = rec["rewards"].get(k, (0, 0, int(k == steps)))
        running = max(running, reward) if k > 0 else 0
        if max_reward != running or done != int(k == steps):
            out.append(f"/reward step {k}: max_reward {max_reward} / done {done} inconsistent "
                       f"with the rewards (expected {running} / {int(k == steps)})")
            break
    try:
        score = score_episode([r if r is not None else -1 for r in recorded])
    except ValueError as exc:
        return out + [f"/reward cannot be scored: {exc}"]
    for key in ("max_reward", "success", "stages_reached"):
        if score[key] != episode[key]:
            out.append(f"re-scored {key} = {score[key]}, episode.json says {episode[key]}")
    return out
