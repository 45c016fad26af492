"""Initial object poses of the two tasks: layout, sampling ranges, validation.

A pose is a flat float vector of 7 values per object: position xyz (m, world frame) then
orientation quaternion (w, x, y, z). Transfer Cube has one object (the cube, 7 values);
Insertion has two (peg then socket, 14 values). Ranges are those of the original ACT sampler.
"""
from __future__ import annotations

from typing import Dict, Tuple

import numpy as np

TASKS = ("transfer_cube", "insertion")

#: task -> ordered {object: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi))}, metres.
POSE_RANGES_M: Dict[str, Dict[str, Tuple[Tuple[float, float], ...]]] = {
    "transfer_cube": {"cube": ((0.0, 0.2), (0.4, 0.6), (0.05, 0.05))},
    "insertion": {
        "peg": ((0.1, 0.2), (0.4, 0.6), (0.05, 0.05)),
        "socket": ((-0.2, -0.1), (0.4, 0.6), (0.05, 0.05)),
    },
}
IDENTITY_QUAT = (1.0, 0.0, 0.0, 0.0)
_TOLERANCE = 1e-9


class PoseError(ValueError):
    """An initial pose that is malformed or outside the task's sampling ranges."""


def check_task(task: str) -> str:
    """Return `task` if known, else raise ValueError naming the known tasks."""
    if task not in POSE_RANGES_M:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    return task


def pose_length(task: str) -> int:
    """Number of floats in a pose of `task` (7 per object)."""
    return 7 * len(POSE_RANGES_M[check_task(task)])


def pose_objects(task: str) -> Tuple[str, ...]:
    """Object names of `task` in pose order."""
    return tuple(POSE_RANGES_M[check_task(task)])


def sample_initial_pose(task: str, rng: np.random.Generator) -> np.ndarray:
    """Draw one pose uniformly from the original ranges, identity orientation.

    Args:
        task: "transfer_cube" or "insertion".
        rng: the generator to draw from (the caller owns the seed).
    Returns:
        (7,) or (14,) float64 pose vector.
    """
    parts = []
    for ranges in POSE_RANGES_M[check_task(task)].values():
        lo = np.array([r[0] for r in ranges])
        hi = np.array([r[1] for r in ranges])
        parts.append(rng.uniform(lo, hi))
        parts.append(np.array(IDENTITY_QUAT))
    return np.concatenate(parts).astype(np.float64)


def sample_initial_poses(task: str, count: int, seed: int) -> np.ndarray:
    """`count` poses from a generator seeded with `seed`: (count, pose_length) float64."""
    rng = np.random.default_rng(seed)
    return np.stack([sample_initial_pose(task, rng) for _ in range(count)])


def validate_initial_pose(task: str, pose) -> np.ndarray:
    """Check a pose against the task's layout and ranges.

    Returns:
        the pose as a (pose_length,) float64 array.
    Raises:
        PoseError: wrong length, non-finite values, a position outside its range, or an
            orientation other than the identity quaternion; the message names the value.
    """
    objects = POSE_RANGES_M[check_task(task)]
    try:
        arr = np.asarray(pose, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise PoseError(f"{task} pose is not a list of numbers: {exc}") from None
    want = 7 * len(objects)
    if arr.size != want:
        raise PoseError(
            f"{task} pose needs {want} values ({', '.join(objects)}: xyz + quat wxyz each), "
            f"got {arr.size}"
        )
    if not np.all(np.isfinite(arr)):
        raise PoseError(f"{task} pose has non-finite values: {arr.tolist()}")
    for i, (name, ranges) in enumerate(objects.items()):
        xyz, quat = arr[7 * i: 7 * i + 3], arr[7 * i + 3: 7 * i + 7]
        for axis, value, (lo, hi) in zip("xyz", xyz, ranges):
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
