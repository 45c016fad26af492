"""Scripted waypoint policies of the two tasks, for the end-effector scenes.

Each arm follows a list of waypoints (time step, mocap xyz, quaternion, gripper opening),
linearly interpolated between waypoints, as in the original ACT scripted policies. The
waypoint timings and offsets are the original's (REFERENCE section 2). The planted-choice
variant of Transfer Cube moves the handover (meeting) point up or down by a coin flip.
"""
from __future__ import annotations

import dataclasses
from typing import List, Optional

import mujoco
import numpy as np

from . import constants as C
from .poses import check_task

TRANSFER_MEET_XYZ = np.array([0.0, 0.5, 0.25])
INSERTION_MEET_XYZ = np.array([0.0, 0.5, 0.15])
INSERTION_RIGHT_LIFT_M = 0.00715
#: Planted-choice handover heights (z of the meeting point, m): index 0 = low, 1 = high.
PLANTED_HANDOVER_Z_M = (0.20, 0.30)


@dataclasses.dataclass
class Waypoint:
    step: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float


def _axis_angle_quat(axis, degrees: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), np.deg2rad(degrees))
    return quat


def _mul_quat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _interpolate(a: Waypoint, b: Waypoint, step: int):
    frac = (step - a.step) / (b.step - a.step)
    return (a.xyz + (b.xyz - a.xyz) * frac, a.quat + (b.quat - a.quat) * frac,
            a.gripper + (b.gripper - a.gripper) * frac)


def transfer_cube_waypoints(cube_xyz: np.ndarray, meet_xyz: np.ndarray = TRANSFER_MEET_XYZ):
    """(left, right) waypoint lists: right arm picks the cube, hands it to the left."""
    left_start = Waypoint(0, C.MOCAP_LEFT_START_XYZ, C.MOCAP_START_QUAT, 0.0)
    right_start = Waypoint(0, C.MOCAP_RIGHT_START_XYZ, C.MOCAP_START_QUAT, 0.0)
    pick_quat = _mul_quat(C.MOCAP_START_QUAT, _axis_angle_quat([0, 1, 0], -60))
    meet_left_quat = _axis_angle_quat([1, 0, 0], 90)
    v = np.array
    right = [
        right_start,
        Waypoint(90, cube_xyz + v([0, 0, 0.08]), pick_quat, 1.0),      # above the cube
        Waypoint(130, cube_xyz + v([0, 0, -0.015]), pick_quat, 1.0),   # down
        Waypoint(170, cube_xyz + v([0, 0, -0.015]), pick_quat, 0.0),   # close
        Waypoint(200, meet_xyz + v([0.05, 0, 0]), C.MOCAP_START_QUAT, 0.0),  # approach meet
        Waypoint(220, meet_xyz, C.MOCAP_START_QUAT, 0.0),              # at meet
        Waypoint(310, meet_xyz, C.MOCAP_START_QUAT, 1.0),              # open (hand over)
        Waypoint(360, meet_xyz + v([0.1, 0, 0]), C.MOCAP_START_QUAT, 1.0),   # retreat
        Waypoint(400, meet_xyz + v([0.1, 0, 0]), C.MOCAP_START_QUAT, 1.0),   # stay
    ]
    left = [
        left_start,
        Waypoint(100, meet_xyz + v([-0.1, 0, -0.02]), meet_left_quat, 1.0),  # approach meet
        Waypoint(260, meet_xyz + v([0.02, 0, -0.02]), meet_left_quat, 1.0),  # at meet
        Waypoint(310, meet_xyz + v([0.02, 0, -0.02]), meet_left_quat, 0.0),  # close
        Waypoint(360, meet_xyz + v([-0.1, 0, -0.02]), meet_left_quat, 0.0),  # retreat
        Waypoint(400, meet_xyz + v([-0.1, 0, -0.02]), meet_left_quat, 0.0),  # stay
    ]
    return left, right


def insertion_waypoints(peg_xyz: np.ndarray, socket_xyz: np.ndarray):
    """(left, right) waypoint lists: left grasps the socket, right the peg, then insert."""
    meet = INSERTION_MEET_XYZ
    lift = INSERTION_RIGHT_LIFT_M
    left_quat = _mul_quat(C.MOCAP_START_QUAT, _axis_angle_quat([0, 1, 0], 60))
    right_quat = _mul_quat(C.MOCAP_START_QUAT, _axis_angle_quat([0, 1, 0], -60))
    v = np.array
    left = [
        Waypoint(0, C.MOCAP_LEFT_START_XYZ, C.MOCAP_START_QUAT, 0.0),
        Waypoint(120, socket_xyz + v([0, 0, 0.08]), left_quat, 1.0),
        Waypoint(170, socket_xyz + v([0, 0, -0.03]), left_quat, 1.0),
        Waypoint(220, socket_xyz + v([0, 0, -0.03]), left_quat, 0.0),
        Waypoint(285, meet + v([-0.1, 0, 0]), left_quat, 0.0),
        Waypoint(340, meet + v([-0.05, 0, 0]), left_quat, 0.0),
        Waypoint(400, meet + v([-0.05, 0, 0]), left_quat, 0.0),
    ]
    right = [
        Waypoint(0, C.MOCAP_RIGHT_START_XYZ, C.MOCAP_START_QUAT, 0.0),
        Waypoint(120, peg_xyz + v([0, 0, 0.08]), right_quat, 1.0),
        Waypoint(170, peg_xyz + v([0, 0, -0.03]), right_quat, 1.0),
        Waypoint(220, peg_xyz + v([0, 0, -0.03]), right_quat, 0.0),
        Waypoint(285, meet + v([0.1, 0, lift]), right_quat, 0.0),
        Waypoint(340, meet + v([0.05, 0, lift]), right_quat, 0.0),
        Waypoint(400, meet + v([0.05, 0, lift]), right_quat, 0.0),
    ]
    return left, right


class ScriptedPolicy:
    """End-effector commands for every step of one episode, from the initial object pose.

    Args:
        task: "transfer_cube" or "insertion".
        initial_pose: the episode's object pose (7,) or (14,).
        planted_choice: Transfer Cube only: None for the original meeting height, 0 for the
            low (0.20 m) or 1 for the high (0.30 m) handover.
        noise_rng: if given, uniform +-noise_m xyz noise is added to both arms every step.
    """

    def __init__(self, task: str, initial_pose, planted_choice: Optional[int] = None,
                 noise_rng: Optional[np.random.Generator] = None, noise_m: float = 0.01):
        pose = np.asarray(initial_pose, dtype=np.float64)
        if check_task(task) == "transfer_cube":
            meet = TRANSFER_MEET_XYZ.copy()
            if planted_choice is not None:
                meet[2] = PLANTED_HANDOVER_Z_M[int(planted_choice)]
            self.left, self.right = transfer_cube_waypoints(pose[:3], meet)
        else:
            if planted_choice is not None:
                raise ValueError("planted_choice exists only for transfer_cube")
            self.left, self.right = insertion_waypoints(pose[:3], pose[7:10])
        self.noise_rng, self.noise_m = noise_rng, noise_m

    @staticmethod
    def _arm(waypoints: List[Waypoint], step: int):
        last = waypoints[-1]
        if step >= last.step:
            return last.xyz, last.quat, last.gripper
        for a, b in zip(waypoints[:-1], waypoints[1:]):
            if a.step <= step < b.step:
                return _interpolate(a, b, step)
        raise ValueError(f"step {step} before the first waypoint")

    def __call__(self, step: int) -> np.ndarray:
        """(16,) command for control step `step`: left xyz, quat, gripper, then right."""
        lx, lq, lg = self._arm(self.left, step)
        rx, rq, rg = self._arm(self.right, step)
        if self.noise_rng is not None:
            lx = lx + self.noise_rng.uniform(-self.noise_m, self.noise_m, 3)
            rx = rx + self.noise_rng.uniform(-self.noise_m, self.noise_m, 3)
        return np.concatenate([lx, lq, [lg], rx, rq, [rg]])
