"""Scripted waypoint plans of the tasks, for the end-effector scenes.

A plan is two lists of waypoints (left arm, right arm): time step, mocap xyz (m), quaternion
(w, x, y, z) and normalized gripper opening (0 closed, 1 open). `trajectory.WaypointTrajectory`
interpolates linearly between them, as the original ACT scripted policies do. The waypoint
timings and offsets are the original's (REFERENCE section 2).

Every task's plan function has one signature, `plan(object_pose, planted_choice)`, and is named
by its entry in `tasks.TASKS`. The planted-choice variant of Transfer Cube moves the handover
(meeting) point up or down by a coin flip (`planted_choice` 0 or 1; None = the original plan).
"""
from __future__ import annotations

import dataclasses
from typing import List, Optional, Tuple

import numpy as np

from . import constants as C

TRANSFER_MEET_XYZ = np.array([0.0, 0.5, 0.25])
INSERTION_MEET_XYZ = np.array([0.0, 0.5, 0.15])
INSERTION_RIGHT_LIFT_M = 0.00715
#: Planted-choice handover heights (z of the meeting point, m): index 0 = low, 1 = high.
PLANTED_HANDOVER_Z_M = (0.20, 0.30)


@dataclasses.dataclass
class Waypoint:
    """One arm's target at control step `step`: xyz (3,) m, quat (4,) wxyz, gripper 0..1."""

    step: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float


Plan = Tuple[List[Waypoint], List[Waypoint]]


def _axis_angle_quat(axis, degrees: float) -> np.ndarray:
    import mujoco  # lazily: the registry imports this module, and mujoco takes ~1 s to load

    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), np.deg2rad(degrees))
    return quat


def _mul_quat(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    import mujoco

    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def transfer_cube_waypoints(cube_xyz: np.ndarray, meet_xyz: np.ndarray = TRANSFER_MEET_XYZ) -> Plan:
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


def insertion_waypoints(peg_xyz: np.ndarray, socket_xyz: np.ndarray) -> Plan:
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


def transfer_cube_plan(object_pose: np.ndarray, planted_choice: Optional[int] = None) -> Plan:
    """Transfer Cube plan from its (7,) pose; planted_choice None = the original meeting
    height (0.25 m), 0 = the low (0.20 m), 1 = the high (0.30 m) handover."""
    meet = TRANSFER_MEET_XYZ.copy()
    if planted_choice is not None:
        meet[2] = PLANTED_HANDOVER_Z_M[int(planted_choice)]
    return transfer_cube_waypoints(object_pose[:3], meet)


def insertion_plan(object_pose: np.ndarray, planted_choice: Optional[int] = None) -> Plan:
    """Insertion plan from its (14,) pose (peg then socket). Insertion has no planted variant
    (its registry entry lists no choices, so `WaypointTrajectory` refuses one before calling)."""
    return insertion_waypoints(object_pose[:3], object_pose[7:10])
