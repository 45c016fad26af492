"""Pose suites: initial object poses drawn once, stored with a content hash, shared by every arm.

A suite file (config/poses/NAME.yaml) is data:

    format: act-pose-suite/1
    task: transfer_cube
    seed: 1000                      # seed of the generator the poses were drawn with
    count: 50
    sampler: original ACT ranges
    content_hash: <sha256 hex>      # of canonical JSON {task, poses}, see `suite_content_hash`
    poses:
    - [x, y, z, qw, qx, qy, qz]     # 7 floats per object (m, quaternion wxyz); 14 for insertion

The hash covers only what an episode depends on (task and poses), so two suites with the same
poses have the same identity however they were produced. Floats are stored with their shortest
round-trip form (repr), so loading gives back exactly the sampled float64 values.

Bounds (act_sim_node/core/safe_files.py): at most MAX_POSES poses, drawn or loaded; a suite
file of at most MAX_POSE_SUITE_BYTES, its YAML nesting and aliases bounded, refused before its
poses are checked one by one.
"""
from __future__ import annotations

import hashlib
import json
import pathlib
from typing import Any, Dict, List, Optional, Sequence

import yaml

from act_sim_node.core import safe_files
from act_sim_node.core.poses import PoseError, sample_initial_poses, validate_initial_pose
from act_sim_node.core.tasks import get_task

SUITE_FORMAT = "act-pose-suite/1"
SAMPLER_NAME = "original ACT ranges"
SUITE_KEYS = ("format", "task", "seed", "count", "sampler", "content_hash", "poses")


class SuiteError(ValueError):
    """A pose suite that cannot be written or loaded; the message is one line naming the file."""


def _canonical_json(task: str, poses: Sequence[Sequence[float]]) -> str:
    """Canonical JSON of {task, poses}: sorted keys, no spaces, floats as repr (exact)."""
    as_floats = [[float(value) for value in pose] for pose in poses]
    return json.dumps({"poses": as_floats, "task": task}, sort_keys=True,
                      separators=(",", ":"), allow_nan=False)


def suite_content_hash(task: str, poses: Sequence[Sequence[float]]) -> str:
    """sha256 hex of the canonical JSON of {task, poses} (the suite's identity)."""
    return hashlib.sha256(_canonical_json(task, poses).encode("utf-8")).hexdigest()


def generate_pose_suite(task: str, count: int, seed: int) -> Dict[str, Any]:
    """Draw `count` poses for `task` from the original ranges with a generator seeded `seed`.

    Returns:
        the suite mapping (keys SUITE_KEYS); `poses` is a list of `count` lists of 7 (transfer
        cube) or 14 (insertion) floats.
    Raises:
        SuiteError: unknown task, count < 1 or over safe_files.MAX_POSES, or a non-integer seed.
    """
    try:
        get_task(task)
    except ValueError as exc:
        raise SuiteError(str(exc)) from None
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise SuiteError(f"count must be a positive integer, got {count!r}")
    safe_files.check_count(count, safe_files.MAX_POSES, "pose count", SuiteError)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SuiteError(f"seed must be a non-negative integer, got {seed!r}")
    poses = [[float(v) for v in pose] for pose in sample_initial_poses(task, count, seed)]
    return {
        "format": SUITE_FORMAT,
        "task": task,
        "seed": seed,
        "count": count,
        "sampler": SAMPLER_NAME,
        "content_hash": suite_content_hash(task, poses),
        "poses": poses,
    }


def dump_pose_suite(suite: Dict[str, Any]) -> str:
    """The YAML text of a suite: a comment line, the header fields, then one pose per line."""
    header = (f"# Pose suite: {suite['count']} {suite['task']} initial poses drawn once "
              f"(seed {suite['seed']}); every arm of an experiment runs all of them.\n"
              f"# Each pose: xyz (m) + quaternion wxyz per object. Do not edit: the content "
              f"hash covers task and poses.\n")
    ordered = {key: suite[key] for key in SUITE_KEYS}
    # default_flow_style=None: mappings in block style, the innermost lists (poses) in flow style.
    body = yaml.safe_dump(ordered, sort_keys=False, default_flow_style=None, width=200)
    return header + body


def write_pose_suite(suite: Dict[str, Any], path) -> pathlib.Path:
    """Write `suite` as YAML to `path` (parents created); never overwrites an existing file.

    Raises:
        SuiteError: the file already exists.
    """
    path = pathlib.Path(path)
    text = dump_pose_suite(suite)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with open(path, "x", encoding="utf-8") as handle:  # "x": fails if the file exists
            handle.write(text)
    except FileExistsError:
        raise SuiteError(f"{path}: already exists; pose suites are never overwritten "
                         f"(choose another name or delete it on purpose)") from None
    return path


def _load_mapping(path: pathlib.Path) -> Dict[str, Any]:
    if not path.is_file():
        raise SuiteError(f"{path}: no such pose suite file")
    try:
        text = safe_files.read_text(path, safe_files.MAX_POSE_SUITE_BYTES, SuiteError, follow_symlinks=True)
        loaded = safe_files.parse_yaml(text, str(path), SuiteError, max_bytes=safe_files.MAX_POSE_SUITE_BYTES)
    except yaml.constructor.ConstructorError as exc:
        tag = getattr(exc, "problem", "") or "unsupported tag"
        raise SuiteError(f"{path}: refused, YAML tags are not allowed in a pose suite "
                         f"({' '.join(tag.split())})") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0] if str(exc) else "parse error"
        raise SuiteError(f"{path}: malformed YAML ({first})") from None
    if not isinstance(loaded, dict):
        raise SuiteError(f"{path}: expected a pose suite mapping, got {type(loaded).__name__}")
    return loaded


def load_pose_suite(path, expected_task: Optional[str] = None) -> Dict[str, Any]:
    """Load and check a suite file (safe YAML only).

    Checks: format tag, known keys, task (and `expected_task` when given), count equals the
    number of poses, content hash matches the poses, every pose is within the task's sampling
    ranges with identity orientation.

    Returns:
        the suite mapping, `poses` as a list of lists of floats.
    Raises:
        SuiteError: one line naming the file and what is wrong.
    """
    path = pathlib.Path(path)
    suite = _load_mapping(path)
    if suite.get("format") != SUITE_FORMAT:
        raise SuiteError(f"{path}: format is {suite.get('format')!r}, expected {SUITE_FORMAT!r}")
    unknown = sorted(set(suite) - set(SUITE_KEYS))
    missing = [key for key in SUITE_KEYS if key not in suite]
    if unknown:
        raise SuiteError(f"{path}: unknown key(s) {', '.join(map(str, unknown))}")
    if missing:
        raise SuiteError(f"{path}: missing key(s) {', '.join(missing)}")
    task = suite["task"]
    try:
        get_task(task)
    except ValueError as exc:
        raise SuiteError(f"{path}: {exc}") from None
    if expected_task is not None and task != expected_task:
        raise SuiteError(f"{path}: pose suite is for task {task!r}, expected {expected_task!r}")
    poses = suite["poses"]
    if not isinstance(poses, list) or not poses:
        raise SuiteError(f"{path}: poses must be a non-empty list of pose lists")
    try:
        safe_files.check_count(len(poses), safe_files.MAX_POSES, "pose count", SuiteError)
    except SuiteError as exc:
        raise SuiteError(f"{path}: {exc}") from None
    if suite["count"] != len(poses):
        raise SuiteError(f"{path}: count is {suite['count']!r} but the file holds "
                         f"{len(poses)} poses")
    checked: List[List[float]] = []
    for index, pose in enumerate(poses):
        if not isinstance(pose, list) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in pose):
            raise SuiteError(f"{path}: pose {index} is not a list of numbers")
        try:
            validate_initial_pose(task, pose)
        except PoseError as exc:
            raise SuiteError(f"{path}: pose {index}: {exc}") from None
        checked.append([float(v) for v in pose])
    actual = suite_content_hash(task, checked)
    if suite["content_hash"] != actual:
        raise SuiteError(f"{path}: content hash {str(suite['content_hash'])[:16]}... does not "
                         f"match its poses ({actual[:16]}...); the file was edited")
    suite["poses"] = checked
    return suite
