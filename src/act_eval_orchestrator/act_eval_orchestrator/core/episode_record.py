"""The episode record: `episode.json` beside each bag and the same JSON on `/harness/episode`.

One module makes, writes, reads and validates it. `FIELDS` is the one key list: every key with
its type and bounds; a record has exactly these keys (`bag`, the .mcap's name, is added by the
bag writer; `host` and `numerics` are absent from records made before they existed, and
`numerics` from the records of policies that run no torch).
`make_episode_record(**fields)` validates a new record; `read_episode_record(folder)` refuses
anything that is not a regular file of at most MAX_RECORD_BYTES, not JSON, or has a
missing, unknown, wrong-typed or out-of-bounds field, raising `EpisodeRecordError` (one line)
before any field is used. Cross-field bounds: `rewards` has episode_length_steps entries and
every camera's `frame_sha256` list episode_length_steps + 1 (steps 0..T), so nothing is sized by
a number the file merely claims. Whether the values are the experiment's is the audit's check.

Units: steps are 50 Hz control steps; `initial_pose` in m and quaternions (the task's object
pose layout); `wall_time_s` seconds; rewards are reward stages 0..4.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import re
from typing import Any, Callable, Dict, NamedTuple, Optional, Tuple

from act_sim_node.core import safe_files

from .policy_kinds import policy_kind, policy_names, recorded_executions

FORMAT = "act-episode/1"
EPISODE_FILE = "episode.json"
#: Bounds: an episode of at most this many control steps (2000 s at 50 Hz); records this large.
MAX_EPISODE_STEPS = 100_000
MAX_RECORD_BYTES = 64 * 1024 * 1024
MAX_TEXT = 4096          # characters of a path or name
MAX_POSE_VALUES = 64     # values of an initial pose
RECORD_IMAGE_MODES = ("all", "every_k", "none")
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_HEX64 = re.compile(r"[0-9a-f]{64}")


class EpisodeRecordError(ValueError):
    """An episode record that cannot be used; the message is one line naming file and field."""


# ------------------------------------------------------------------ field checks
# Each returns None when the value is acceptable, else what is wrong with it.
def _int(lo: int, hi: int, optional: bool = False) -> Callable[[Any], Optional[str]]:
    def check(v):
        if v is None and optional:
            return None
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            return f"must be an integer in [{lo}, {hi}]" + (" or null" if optional else "")
        return None
    return check


def _text(max_len: int = MAX_TEXT, optional: bool = False, pattern=None, choices=None):
    def check(v):
        if v is None and optional:
            return None
        if not isinstance(v, str) or not 0 < len(v) <= max_len:
            return f"must be a string of 1..{max_len} characters" + (" or null" if optional else "")
        if choices is not None and v not in choices:
            return f"must be one of {', '.join(choices)}"
        if pattern is not None and not pattern.fullmatch(v):
            return f"must match {pattern.pattern}"
        return None
    return check


def _number(v) -> Optional[str]:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "must be a finite number"
    return None


def _nonneg_number(v) -> Optional[str]:
    return _number(v) or (None if v >= 0 else "must be >= 0")


def _bool(v) -> Optional[str]:
    return None if isinstance(v, bool) else "must be true or false"


def _pose(v) -> Optional[str]:
    if not isinstance(v, list) or not 0 < len(v) <= MAX_POSE_VALUES or any(_number(x) for x in v):
        return f"must be a list of 1..{MAX_POSE_VALUES} finite numbers"
    return None


def _rewards(v) -> Optional[str]:
    if not isinstance(v, list) or len(v) > MAX_EPISODE_STEPS or any(_int(0, 4)(r) for r in v):
        return f"must be a list of at most {MAX_EPISODE_STEPS} integers in [0, 4]"
    return None


def _stages(v) -> Optional[str]:
    if not isinstance(v, list) or len(v) != 4 or any(_bool(s) for s in v):
        return "must be a list of 4 booleans"
    return None


def _policy(v) -> Optional[str]:
    return _text(64, choices=policy_names())(v)


def _execution(v) -> Optional[str]:
    return _text(32, choices=recorded_executions())(v)


def _task(v) -> Optional[str]:
    from act_sim_node.core.tasks import task_names

    return _text(64, choices=tuple(task_names()))(v)


def _frames(v) -> Optional[str]:
    if not isinstance(v, dict) or len(v) > 16:
        return "must be a mapping of at most 16 cameras to lists of sha256 hex (or null)"
    for cam, hashes in v.items():
        if not _SAFE_NAME.fullmatch(cam) or not isinstance(hashes, list) or len(hashes) > MAX_EPISODE_STEPS + 1:
            return f"camera {cam[:40]!r}: must be a camera name with a list of at most {MAX_EPISODE_STEPS + 1} hashes"
        if any(h is not None and not (isinstance(h, str) and _HEX64.fullmatch(h)) for h in hashes):
            return f"camera {cam}: every hash must be 64 lowercase hex digits or null"
    return None


def _host(v) -> Optional[str]:
    if not isinstance(v, dict) or set(v) != {"model", "native_bf16", "torch_cpu_capability"}:
        return "must be a mapping of model, native_bf16 and torch_cpu_capability"
    for key, check in (("model", _text(256, optional=True)), ("torch_cpu_capability", _text(32)),
                       ("native_bf16", lambda x: None if x is None else _bool(x))):
        problem = check(v[key])
        if problem:
            return f"{key} {problem}"
    return None


NUMERICS_KEYS = ("profile", "torch", "torch_cpu_capability", "onednn_isa", "mkl_cnr")


def _numerics(v) -> Optional[str]:
    from act_policy_node.core.numerics import PROFILES

    if not isinstance(v, dict) or set(v) != set(NUMERICS_KEYS):
        return f"must be a mapping of {', '.join(NUMERICS_KEYS)}"
    if v["profile"] is not None and v["profile"] not in PROFILES:
        return f"profile must be one of {', '.join(PROFILES)} or null"
    for key in NUMERICS_KEYS[1:]:
        problem = _text(128, optional=True)(v[key])
        if problem:
            return f"{key} {problem}"
    return None


def _sim_config(v) -> Optional[str]:
    from act_sim_node.core.config import SimConfig

    if not isinstance(v, dict):
        return "must be a mapping of SimConfig settings"
    known = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = sorted(str(k)[:40] for k in set(v) - known)
    if unknown:
        return f"has unknown key(s) {', '.join(unknown)}"
    if not isinstance(v.get("cameras", []), list) or len(v.get("cameras", [])) > 16:
        return "cameras must be a list of at most 16 names"
    steps = v.get("episode_length_steps")
    if steps is not None and _int(1, MAX_EPISODE_STEPS)(steps):
        return f"episode_length_steps must be null or an integer in [1, {MAX_EPISODE_STEPS}]"
    for key in ("human_length", "render_shadows"):
        if key in v and _bool(v[key]):
            return f"{key} must be true or false"
    try:
        SimConfig(**v)
    except (ValueError, TypeError) as exc:   # ConfigError is a ValueError
        return f"is not a valid SimConfig ({' '.join(str(exc).split())[:200]})"
    return None


class Field(NamedTuple):
    """One key of the record: its name, its check (value -> None or what is wrong), and what it is."""

    name: str
    check: Callable[[Any], Optional[str]]
    doc: str


#: The one key list, in the order of the runner's record.
FIELDS: Tuple[Field, ...] = (
    Field("format", _text(32, choices=(FORMAT,)), "record format and version"),
    Field("experiment", _text(64, pattern=_SAFE_NAME), "experiment name"),
    Field("experiment_hash", _text(128), "sha256 hex of the experiment's resolved config"),
    Field("task", _task, "task name"),
    Field("arm", _text(64, pattern=_SAFE_NAME), "arm name"),
    Field("seed", _int(0, 2**31 - 1), "training seed"),
    Field("pose_index", _int(0, 10**6), "index into the pose suite"),
    Field("initial_pose", _pose, "the objects' initial pose (task layout; m, quaternion)"),
    Field("pose_suite", _text(), "pose-suite path as written in the experiment config"),
    Field("pose_suite_hash", _text(128), "the suite's content hash"),
    Field("policy", _policy, "policy kind (core/policy_kinds.py)"),
    Field("checkpoint", _text(optional=True), "checkpoint path as in the config; null if none"),
    Field("checkpoint_sha256", _text(128, optional=True), "sha256 of the checkpoint; null if none"),
    Field("execution", _execution, "execution mode (policy_kinds.recorded_executions: 'scripted' for scripted)"),
    Field("n_action_steps", _int(1, MAX_EPISODE_STEPS, optional=True), "chunked: steps per query; null = chunk"),
    Field("ensemble_k", _number, "temporal ensemble weight decay k"),
    Field("episode_length_steps", _int(1, MAX_EPISODE_STEPS), "control steps T"),
    Field("code_revision", _text(128), "git revision, '<sha>' or '<sha>-dirty' (or 'unknown')"),
    Field("rewards", _rewards, "reward stage at steps 1..T"),
    Field("max_reward", _int(0, 4), "highest reward stage reached"),
    Field("success", _bool, "max_reward reached the task's top stage"),
    Field("stages_reached", _stages, "stage k reached, k = 1..4"),
    Field("wall_time_s", _nonneg_number, "episode wall time, seconds"),
    Field("sim_episode_id", _int(0, 2**63 - 1), "the sim's episode counter"),
    Field("record_images", _text(16, choices=RECORD_IMAGE_MODES), "which frames the bag stores"),
    Field("record_every_k", _int(1, MAX_EPISODE_STEPS), "k for record_images=every_k"),
    Field("frame_sha256", _frames, "{camera: sha256 hex of frames 0..T}"),
    Field("sim_config", _sim_config, "the SimConfig the sim ran with (as a dict)"),
    Field("host", _host, "the CPU of the process that recorded the episode, where its nodes ran "
                         "(act_policy_node.core.host.host_cpu; with --attach the policy may run elsewhere)"),
    Field("numerics", _numerics, "the numerics profile and float32 kernels the policy ran with "
                                 "(act_policy_node.core.numerics.kernels; absent for policies without "
                                 "torch and in records made before profiles existed)"),
    Field("bag", _text(256, optional=True), "the .mcap file's name (added by the bag writer)"),
)
KEYS: Tuple[str, ...] = tuple(f.name for f in FIELDS)
#: Keys a record may lack: records written before the key existed are still records.
OPTIONAL_KEYS: Tuple[str, ...] = ("host", "numerics")
#: Keys `make_episode_record` takes (the bag writer adds `bag`).
MADE_KEYS: Tuple[str, ...] = tuple(k for k in KEYS if k != "bag")


def validate_episode_record(record: Any, where: str = "episode record",
                            keys: Tuple[str, ...] = KEYS) -> Dict[str, Any]:
    """Check `record` (parsed JSON) has exactly `keys`, each of its type and in bounds, and the
    cross-field lengths; returns it. Raises EpisodeRecordError naming `where` and the field."""
    if not isinstance(record, dict):
        raise EpisodeRecordError(f"{where}: not a JSON object")
    missing = [k for k in keys if k not in record and k not in OPTIONAL_KEYS]
    if missing:
        raise EpisodeRecordError(f"{where}: lacks {', '.join(missing)}")
    unknown = sorted(str(k)[:40] for k in set(record) - set(keys))
    if unknown:
        raise EpisodeRecordError(f"{where}: unknown key(s) {', '.join(unknown)}")
    for field in FIELDS:
        if field.name in record:
            problem = field.check(record[field.name])
            if problem:
                raise EpisodeRecordError(f"{where}: {field.name} {problem}")
    steps = record["episode_length_steps"]
    if len(record["rewards"]) != steps:
        raise EpisodeRecordError(f"{where}: rewards has {len(record['rewards'])} entries, "
                                 f"episode_length_steps is {steps}")
    for cam, hashes in record["frame_sha256"].items():
        if len(hashes) != steps + 1:
            raise EpisodeRecordError(f"{where}: frame_sha256[{cam}] has {len(hashes)} entries, "
                                     f"expected {steps + 1} (steps 0..{steps})")
    return record


def make_episode_record(**fields) -> Dict[str, Any]:
    """A new record from exactly the MADE_KEYS fields (keyword arguments), validated; the dict
    keeps the keys in FIELDS order. Raises EpisodeRecordError naming a bad field."""
    record = {k: fields[k] for k in MADE_KEYS if k in fields}
    record.update({k: v for k, v in fields.items() if k not in record})
    return validate_episode_record(record, "new episode record", MADE_KEYS)


def with_bag(record: Dict[str, Any], bag_name: Optional[str]) -> Dict[str, Any]:
    """The record as stored: `record` plus `bag` (the .mcap's file name)."""
    return dict(record, bag=bag_name)


def record_file_text(record: Dict[str, Any]) -> str:
    """episode.json's text: indented JSON, keys sorted, newline-terminated."""
    return json.dumps(record, indent=1, sort_keys=True) + "\n"


def record_message_text(record: Dict[str, Any]) -> str:
    """The `/harness/episode` std_msgs/String payload: compact-separator JSON, keys sorted."""
    return json.dumps(record, sort_keys=True)


def write_episode_record(folder, record: Dict[str, Any]) -> pathlib.Path:
    """Write `folder`/episode.json; returns its path."""
    path = pathlib.Path(folder) / EPISODE_FILE
    path.write_text(record_file_text(record), encoding="utf-8")
    return path


def regular_file_problem(path) -> Optional[str]:
    """None if `path` is a regular file (not a symlink, FIFO, device, folder), else why not.
    Uses lstat only: nothing is opened."""
    return safe_files.regular_file_problem(path)


def read_record_text(path, max_bytes: int = MAX_RECORD_BYTES) -> str:
    """The UTF-8 text of a small regular file (not a symlink), refused (EpisodeRecordError)
    without being opened when it is not a regular file, and without being read when over
    `max_bytes` (times safe_files' ACT_FILE_LIMITS_SCALE)."""
    return safe_files.read_text(path, max_bytes, EpisodeRecordError)


def parse_episode_record(text: str, where: str, keys: Tuple[str, ...] = KEYS) -> Dict[str, Any]:
    """Parse and validate a record's JSON text (e.g. the `/harness/episode` payload)."""
    try:
        record = safe_files.parse_json(text, where, EpisodeRecordError, parse_constant=_no_constant)
    except EpisodeRecordError:
        raise
    except (ValueError, RecursionError):   # JSONDecodeError is a ValueError
        raise EpisodeRecordError(f"{where}: not valid JSON") from None
    return validate_episode_record(record, where, keys)


def read_episode_record(folder, keys: Tuple[str, ...] = KEYS) -> Dict[str, Any]:
    """episode.json of an episode folder, validated (see the module docstring).

    Args:
        folder: the episode folder.
        keys: the keys the record must have, exactly (default all of FIELDS).
    Raises:
        EpisodeRecordError: one line naming the file and what is wrong.
    """
    path = pathlib.Path(folder) / EPISODE_FILE
    if not os.path.lexists(path):
        raise EpisodeRecordError(f"{folder}: no {EPISODE_FILE} (the episode was never finished)")
    return parse_episode_record(read_record_text(path), str(path), keys)


def _no_constant(name: str):
    raise ValueError(f"{name} is not JSON")


def experiment_disagreements(record: Dict[str, Any], cfg, sim_config: Optional[Dict[str, Any]],
                             check_pose_suite: bool = True) -> list:
    """What of a validated record is not the experiment's: ["field: recorded X, experiment Y"].

    Args:
        record: the episode record (validated).
        cfg: the ExperimentConfig of experiment.json.
        sim_config: the experiment's SimConfig as a dict (its sim_config file with the task set),
            or None when it could not be loaded (then sim_config is not compared).
        check_pose_suite: also compare the pose-suite path as written.
    Compared: experiment, task, pose suite, the numerics profile (when recorded), the arm's
    policy kind, its checkpoint for the seed,
    execution settings, episode length, record mode, and the sim config (cameras included) with
    the cameras of frame_sha256. An arm not in the experiment is named alone.
    """
    try:
        arm = cfg.arm(record["arm"])
    except KeyError:
        return [f"arm {record['arm']!r} is not in the experiment"]
    if record["seed"] not in arm.seeds:
        return [f"seed {record['seed']} is not a training seed of arm {arm.name} ({arm.seeds})"]
    steps = cfg.episode_length_steps
    if steps is None and sim_config is not None:
        steps = sim_config.get("episode_length_steps")
    kind = policy_kind(arm.policy)
    want = {"experiment": cfg.name, "task": cfg.task, "pose_suite": cfg.pose_suite,
            "policy": arm.policy, "checkpoint": kind.checkpoint(arm, record["seed"]),
            **arm.execution_config.to_record(), "execution": kind.execution_record(arm),
            "episode_length_steps": steps,
            "record_images": cfg.record_images, "record_every_k": cfg.record_every_k}
    if sim_config is not None:
        want["sim_config"] = sim_config
    if steps is None:
        del want["episode_length_steps"]
    if not check_pose_suite:
        del want["pose_suite"]
    out = [f"{key}: recorded {_short(record[key])}, the experiment's is {_short(value)}"
           for key, value in want.items() if record[key] != value]
    recorded_profile = (record.get("numerics") or {}).get("profile", "absent")
    if "numerics" in record and recorded_profile != cfg.numerics:
        out.append(f"numerics: recorded {recorded_profile}, the experiment's is {cfg.numerics}")
    cameras = record["sim_config"].get("cameras", [])
    if sorted(record["frame_sha256"]) != sorted(cameras):
        out.append(f"frame_sha256 holds cameras {sorted(record['frame_sha256'])}, the sim config "
                   f"renders {sorted(cameras)}")
    return out


def _short(value: Any, limit: int = 120) -> str:
    text = json.dumps(value, sort_keys=True)
    return text if len(text) <= limit else text[:limit] + "..."
