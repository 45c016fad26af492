"""The task registry: every fact about a simulated task, in one frozen `Task` per task.

Everything in the harness that differs between tasks reads it from here: the scenes to load,
the objects and their pose sampling ranges, the episode lengths, the reward stages, the
scripted waypoint plan, the planted-choice variant and the qpos layout. A new task is one entry
in `TASKS` plus its scene files, its reward function (rewards.py), its waypoint plan
(waypoints.py) and a pose suite; nothing else names tasks.

Layout of `qpos` in every scene: the robot first (`robot_qpos_size` = 16 values: per arm 6
joints in rad then 2 finger slides in m, left arm first), then one free joint per object in
pose order, 7 values each: position xyz (m, world frame), orientation quaternion (w, x, y, z).
A task's pose vector is exactly its objects' part of qpos.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Dict, Optional, Tuple, Union

import numpy as np

from . import rewards, waypoints
from .constants import QPOS_PER_OBJECT, ROBOT_QPOS_SIZE

Range = Tuple[float, float]


@dataclasses.dataclass(frozen=True)
class TaskObject:
    """One free object of a task.

    Attributes:
        name: the object's name in pose files and messages ("cube", "peg", ...).
        ranges_m: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) of its sampled position, metres,
            world frame; its orientation is always sampled as the identity quaternion.
    """

    name: str
    ranges_m: Tuple[Range, Range, Range]


@dataclasses.dataclass(frozen=True)
class Task:
    """One simulated ALOHA task.

    Attributes:
        name: registry key, used in configs, CLIs, messages and records ("transfer_cube").
        title: human-readable name ("Transfer Cube").
        scene_file: joint-space scene XML in gym-aloha's assets (policies are evaluated here).
        ee_scene_file: end-effector (mocap) scene XML (scripted demonstrations are made here).
        objects: the free objects in pose (and qpos) order.
        episode_length_steps: control steps of a scripted / evaluation episode.
        human_episode_length_steps: control steps with the human demonstrations' length
            (`SimConfig.human_length`).
        reward_fn: contact pairs (rewards.ContactPairs) -> reward stage 0..rewards.MAX_REWARD.
        waypoints_fn: (object_pose (pose_length,) float64, planted_choice: int | None) ->
            (left, right) lists of waypoints.Waypoint.
        planted_choice_z_m: handover heights (m) a planted coin flip picks from, index = the
            choice; () = the task has no planted-choice variant.
        robot_qpos_size: qpos values of the robot before the objects (16 for both arms).
    """

    name: str
    title: str
    scene_file: str
    ee_scene_file: str
    objects: Tuple[TaskObject, ...]
    episode_length_steps: int
    human_episode_length_steps: int
    reward_fn: Callable[[rewards.ContactPairs], int]
    waypoints_fn: Callable[[np.ndarray, Optional[int]], waypoints.Plan]
    planted_choice_z_m: Tuple[float, ...] = ()
    robot_qpos_size: int = ROBOT_QPOS_SIZE

    def __post_init__(self):
        if not self.name or not self.name.isidentifier():
            raise ValueError(f"Task.name: must be an identifier, got {self.name!r}")
        names = [o.name for o in self.objects]
        if not names or len(set(names)) != len(names):
            raise ValueError(f"Task.objects of {self.name}: need one or more distinct names, got {names}")
        for obj in self.objects:
            if len(obj.ranges_m) != 3 or any(len(r) != 2 or r[0] > r[1] for r in obj.ranges_m):
                raise ValueError(f"Task.objects of {self.name}: {obj.name} ranges_m must be 3 "
                                 f"(lo, hi) pairs with lo <= hi, got {obj.ranges_m}")
        for field in ("episode_length_steps", "human_episode_length_steps", "robot_qpos_size"):
            value = getattr(self, field)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"Task.{field} of {self.name}: must be an integer >= 1, got {value!r}")

    @property
    def object_names(self) -> Tuple[str, ...]:
        """Object names in pose order."""
        return tuple(o.name for o in self.objects)

    @property
    def pose_length(self) -> int:
        """Floats in a pose (= the objects' qpos values): 7 per object."""
        return QPOS_PER_OBJECT * len(self.objects)

    @property
    def object_qpos_slice(self) -> slice:
        """Where the objects' pose lies in the scene's qpos."""
        return slice(self.robot_qpos_size, self.robot_qpos_size + self.pose_length)

    @property
    def model_nq(self) -> int:
        """qpos size the task's scenes must have: robot then objects."""
        return self.robot_qpos_size + self.pose_length

    def episode_steps(self, human_length: bool = False) -> int:
        """Episode length in control steps (the human demonstrations' when `human_length`)."""
        return self.human_episode_length_steps if human_length else self.episode_length_steps


TASKS: Dict[str, Task] = {task.name: task for task in (
    Task(
        name="transfer_cube", title="Transfer Cube",
        scene_file="bimanual_viperx_transfer_cube.xml",
        ee_scene_file="bimanual_viperx_end_effector_transfer_cube.xml",
        objects=(TaskObject("cube", ((0.0, 0.2), (0.4, 0.6), (0.05, 0.05))),),
        episode_length_steps=400, human_episode_length_steps=400,
        reward_fn=rewards.transfer_cube_reward, waypoints_fn=waypoints.transfer_cube_plan,
        planted_choice_z_m=waypoints.PLANTED_HANDOVER_Z_M,
    ),
    Task(
        name="insertion", title="Bimanual Insertion",
        scene_file="bimanual_viperx_insertion.xml",
        ee_scene_file="bimanual_viperx_end_effector_insertion.xml",
        objects=(TaskObject("peg", ((0.1, 0.2), (0.4, 0.6), (0.05, 0.05))),
                 TaskObject("socket", ((-0.2, -0.1), (0.4, 0.6), (0.05, 0.05)))),
        episode_length_steps=400, human_episode_length_steps=500,
        reward_fn=rewards.insertion_reward, waypoints_fn=waypoints.insertion_plan,
    ),
)}


def task_names() -> Tuple[str, ...]:
    """Names of the registered tasks, in registry order."""
    return tuple(TASKS)


def get_task(name: str) -> Task:
    """The registered task called `name`; ValueError naming the known tasks otherwise."""
    task = TASKS.get(name) if isinstance(name, str) else None
    if task is None:
        raise ValueError(f"unknown task {name!r}; expected one of {', '.join(TASKS)}")
    return task


def as_task(task: Union[str, Task]) -> Task:
    """`task` itself if it is a Task (registered or not), else the registered task of that name."""
    return task if isinstance(task, Task) else get_task(task)


def planted_choice_tasks() -> Tuple[str, ...]:
    """Names of the registered tasks that have a planted-choice variant."""
    return tuple(name for name, task in TASKS.items() if task.planted_choice_z_m)


def object_pose_from_state(task: Union[str, Task], full_state) -> np.ndarray:
    """The objects' pose in a recorded MuJoCo state.

    Args:
        task: a Task or a registered task name.
        full_state: (n,) float64 state of the task's scene in mjSTATE_INTEGRATION order
            (time, then qpos, then qvel, ...), as `sim.full_state()` returns and bags record.
    Returns:
        (pose_length,) float64 copy: qpos[robot_qpos_size:] of that state (xyz m + quat wxyz
        per object, in pose order).
    Raises:
        ValueError: the state is not a 1-d numeric array long enough to hold time and qpos.
    """
    task = as_task(task)
    try:
        state = np.asarray(full_state, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("sim state is not an array of numbers") from None
    if state.ndim != 1 or state.size < 1 + task.model_nq:
        raise ValueError(f"sim state of {task.name} needs at least {1 + task.model_nq} values "
                         f"(time + qpos), got shape {state.shape}")
    start = 1 + task.robot_qpos_size   # skip time (1 value), then the robot's qpos
    return state[start:start + task.pose_length].copy()
