"""Fixed facts of the ALOHA bimanual setup (units in names or docstrings).

Values are those of the original ACT simulation (tonyzhaozh/act) and gym-aloha's assets.
"""
from __future__ import annotations

import numpy as np

#: Control period of one policy step, seconds (50 Hz).
CONTROL_PERIOD_S: float = 0.02
#: MuJoCo physics timestep of the stock scenes, seconds.
PHYSICS_TIMESTEP_S: float = 0.002
#: Physics steps per control step.
PHYSICS_STEPS_PER_CONTROL: int = 10

ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
#: The 14 names of the joint vector, left arm first; `*_gripper` is normalized (0 closed, 1 open).
JOINT_NAMES: tuple = tuple(
    f"{side}_{j}" for side in ("left", "right") for j in ARM_JOINTS + ("gripper",)
)
N_JOINTS: int = 14

#: Puppet finger slide position, metres (open / closed), used for normalization.
PUPPET_GRIPPER_POSITION_OPEN_M: float = 0.05800
PUPPET_GRIPPER_POSITION_CLOSE_M: float = 0.01844
#: Puppet gripper joint angle, rad (open / closed) - the real robot's servo; kept for reference.
PUPPET_GRIPPER_JOINT_OPEN_RAD: float = 1.4910
PUPPET_GRIPPER_JOINT_CLOSE_RAD: float = -0.6213

#: Per-arm start pose, 8 values: 6 arm joints (rad) then left and right finger slides (m).
START_ARM_POSE: tuple = (0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239)
#: qpos (and position actuators) of the robot, both arms, ahead of the objects in every scene: 16.
ROBOT_QPOS_SIZE: int = 2 * len(START_ARM_POSE)
#: qpos values of one free object: position xyz (m) then quaternion (w, x, y, z).
QPOS_PER_OBJECT: int = 7
#: End-effector command: per arm mocap xyz (3), quaternion (4), gripper (1); left arm first.
EE_COMMAND_SIZE: int = 2 * (3 + 4 + 1)

#: Camera names present in the stock scenes.
SCENE_CAMERAS = ("top", "angle", "front_close", "left_pillar", "right_pillar")

#: Initial mocap poses of the end-effector scenes: xyz (m) and quaternion (w, x, y, z).
MOCAP_LEFT_START_XYZ = np.array([-0.31718881 + 0.1, 0.5, 0.29525084])
MOCAP_RIGHT_START_XYZ = np.array([0.31718881 - 0.1, 0.49999888, 0.29525084])
MOCAP_START_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def normalize_gripper_position(finger_m):
    """Finger slide position (m) -> normalized gripper opening (0 closed, 1 open)."""
    return (finger_m - PUPPET_GRIPPER_POSITION_CLOSE_M) / (
        PUPPET_GRIPPER_POSITION_OPEN_M - PUPPET_GRIPPER_POSITION_CLOSE_M
    )


def unnormalize_gripper_position(normalized):
    """Normalized gripper opening (0 closed, 1 open) -> finger slide position (m)."""
    return normalized * (
        PUPPET_GRIPPER_POSITION_OPEN_M - PUPPET_GRIPPER_POSITION_CLOSE_M
    ) + PUPPET_GRIPPER_POSITION_CLOSE_M


def normalize_gripper_velocity(finger_m_per_s):
    """Finger slide velocity (m/s) -> normalized gripper velocity (1/s)."""
    return finger_m_per_s / (PUPPET_GRIPPER_POSITION_OPEN_M - PUPPET_GRIPPER_POSITION_CLOSE_M)

