"""Reward stages 0-4 of the tasks, from the set of geom pairs in contact, and success.

Pure functions: `contact_pairs` reads a MuJoCo data object, the `*_reward` functions take a
set of unordered geom-name pairs and return an int stage (a task's entry in tasks.TASKS names
its function). The geoms checked are the ones the original ACT code checks: per gripper one
named finger (left arm: its `10_left_gripper_finger`, right arm: its `10_right_gripper_finger`).
Pairs are unordered here (the original matched ordered tuples, which for these box-vs-mesh
pairs is the order MuJoCo reports anyway).

`MAX_REWARD` and `is_success` are the harness's one definition of the top stage and of success
(the orchestrator's scoring imports them).
"""
from __future__ import annotations

from typing import TYPE_CHECKING, FrozenSet, Set

if TYPE_CHECKING:
    import mujoco

#: The top reward stage of every task; an episode succeeds when it reaches it.
MAX_REWARD: int = 4

LEFT_FINGER = "vx300s_left/10_left_gripper_finger"
RIGHT_FINGER = "vx300s_right/10_right_gripper_finger"
CUBE = "red_box"
TABLE = "table"
PEG = "red_peg"
PIN = "pin"
SOCKET_WALLS = ("socket-1", "socket-2", "socket-3", "socket-4")

ContactPairs = Set[FrozenSet[str]]


def contact_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> ContactPairs:
    """Unordered name pairs of all geoms currently in contact (data.contact, after mj_forward)."""
    import mujoco  # lazily: the registry imports this module, and mujoco takes ~1 s to load

    pairs = set()
    for i in range(data.ncon):
        contact = data.contact[i]
        a = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, contact.geom1)
        b = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, contact.geom2)
        pairs.add(frozenset((a, b)))
    return pairs


def _touch(pairs: ContactPairs, a: str, b: str) -> bool:
    return frozenset((a, b)) in pairs


def transfer_cube_reward(pairs: ContactPairs) -> int:
    """Transfer Cube stage.

    1: right gripper touches the cube; 2: and the cube is off the table (lifted by the right);
    3: left gripper touches the cube (transfer attempted); 4: left touches it off the table.
    """
    touch_left = _touch(pairs, CUBE, LEFT_FINGER)
    touch_right = _touch(pairs, CUBE, RIGHT_FINGER)
    on_table = _touch(pairs, CUBE, TABLE)
    reward = 0
    if touch_right:
        reward = 1
    if touch_right and not on_table:
        reward = 2
    if touch_left:
        reward = 3
    if touch_left and not on_table:
        reward = 4
    return reward


def insertion_reward(pairs: ContactPairs) -> int:
    """Bimanual Insertion stage.

    1: left gripper touches the socket and right gripper touches the peg; 2: both grasped and
    neither object touches the table; 3: peg touches the socket while both are off the table;
    4: peg touches the pin inside the socket.
    """
    touch_left = any(_touch(pairs, LEFT_FINGER, wall) for wall in SOCKET_WALLS)
    touch_right = _touch(pairs, PEG, RIGHT_FINGER)
    peg_on_table = _touch(pairs, PEG, TABLE)
    socket_on_table = any(_touch(pairs, wall, TABLE) for wall in SOCKET_WALLS)
    peg_in_socket = any(_touch(pairs, PEG, wall) for wall in SOCKET_WALLS)
    pin_touched = _touch(pairs, PEG, PIN)
    reward = 0
    if touch_left and touch_right:
        reward = 1
    if touch_left and touch_right and not peg_on_table and not socket_on_table:
        reward = 2
    if peg_in_socket and not peg_on_table and not socket_on_table:
        reward = 3
    if pin_touched:
        reward = 4
    return reward


def is_success(max_reward: int) -> bool:
    """An episode succeeds when its maximum reward over all steps reaches the top stage
    (MAX_REWARD = 4)."""
    return int(max_reward) >= MAX_REWARD
