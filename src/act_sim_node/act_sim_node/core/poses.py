"""Initial object poses of a task: sampling and validation, from its registry entry.

A pose is a flat float vector of 7 values per object (tasks.Task.objects, in order): position
xyz (m, world frame) then orientation quaternion (w, x, y, z). Transfer Cube has one object
(the cube, 7 values); Insertion has two (peg then socket, 14 values). Positions are drawn
uniformly from the task's ranges (those of the original ACT sampler), orientations are the
identity. Every function takes a Task or a registered task name.
"""
from __future__ import annotations

from typing import Union

import numpy as np

from .constants import QPOS_PER_OBJECT
from .tasks import Task, as_task

IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)
_TOLERANCE = 1e-9


class PoseError(ValueError):
    """An initial pose that is malformed or outside the task's sampling ranges."""


def sample_initial_pose(task: Union[str, Task], rng: np.random.Generator) -> np.ndarray:
    """Draw one pose uniformly from the task's ranges, identity orientation.

    Args:
        task: a Task or a registered task name.
        rng: the generator to draw from (the caller owns the seed); 3 uniform draws per object.
    Returns:
        (pose_length,) float64 pose vector ((7,) for transfer_cube, (14,) for insertion).
    """
    parts = []
    for obj in as_task(task).objects:
        lo = np.array([r[0] for r in obj.ranges_m])
        hi = np.array([r[1] for r in obj.ranges_m])
        parts.append(rng.uniform(lo, hi))
        parts.append(np.array(IDENTITY_QUAT))
    return np.concatenate(parts).astype(np.float64)


def sample_initial_poses(task: Union[str, Task], count: int, seed: int) -> np.ndarray:
    """`count` poses from a generator seeded with `seed`: (count, pose_length) float64."""
    rng = np.random.default_rng(seed)
    return np.stack([sample_initial_pose(task, rng) for _ in range(count)])


def validate_initial_pose(task: Union[str, Task], pose) -> np.ndarray:
    """Check a pose against the task's layout and ranges.

    Returns:
        the pose as a (pose_length,) float64 array.
    Raises:
        PoseError: wrong length, non-finite values, a position outside its range, or an
            orientation other than the identity quaternion; the message names the value.
    """
    spec = as_task(task)
    task = spec.name
    try:
        arr = np.asarray(pose, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PoseError(f"{task} pose is not a list of numbers: {exc}") from None
    want = spec.pose_length
    if arr.size != want:
        raise PoseError(
            f"{task} pose needs {want} values ({', '.join(spec.object_names)}: xyz + quat wxyz each), "
            f"got {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise PoseError(f"{task} pose has non-finite values: {arr.tolist()}")
    for i, obj in enumerate(spec.objects):
        name, start = obj.name, QPOS_PER_OBJECT * i
        xyz, quat = arr[start: start + 3], arr[start + 3: start + 7]
        for axis, value, (lo, hi) in zip("xyz", xyz, obj.ranges_m, strict=True):
            if not (lo - _TOLERANCE <= value <= hi + _TOLERANCE):
                raise PoseError(
                    f"{task} {name} {axis}={value:.6g} m is outside the sampling range "
                    f"[{lo:g}, {hi:g}]"
                )
        if not np.allclose(quat, IDENTITY_QUAT, atol=1e-6):
            raise PoseError(
                f"{task} {name} orientation {quat.tolist()} is not the identity quaternion "
                f"[1, 0, 0, 0] used by the task's sampler"
            )
    return arr
