"""WaypointTrajectory: a task's scripted waypoint plan as end-effector commands per step.

The open-loop end-effector trajectory that the scripted demonstrations follow in the
end-effector scene (demos.py); the closed-loop policy object that the scripted node and the
audit serve is act_policy_node.core.scripted.ScriptedPolicy, built on top of the demonstrations.

Each arm follows the list of waypoints of its task's plan (waypoints.py, named by the task's
registry entry): time step, mocap xyz, quaternion, gripper opening, linearly interpolated
between waypoints, as in the original ACT scripted policies.
"""
from __future__ import annotations

from typing import List, Optional, Union

import numpy as np

from .tasks import Task, as_task, planted_choice_tasks
from .waypoints import Waypoint


def _interpolate(a: Waypoint, b: Waypoint, step: int):
    frac = (step - a.step) / (b.step - a.step)
    return (a.xyz + (b.xyz - a.xyz) * frac, a.quat + (b.quat - a.quat) * frac,
            a.gripper + (b.gripper - a.gripper) * frac)


class WaypointTrajectory:
    """End-effector commands for every step of one episode, from the initial object pose.

    Args:
        task: a Task or a registered task name.
        initial_pose: the episode's object pose, (pose_length,) ((7,) or (14,)).
        planted_choice: None for the task's original plan, else an index into the task's
            planted_choice_z_m (Transfer Cube: 0 = low (0.20 m), 1 = high (0.30 m) handover).
    Raises:
        ValueError: a planted choice for a task without that variant, or out of range.
    """

    def __init__(self, task: Union[str, Task], initial_pose, planted_choice: Optional[int] = None):
        task = as_task(task)
        pose = np.asarray(initial_pose, dtype=np.float64)
        if planted_choice is not None:
            if not task.planted_choice_z_m:
                raise ValueError(f"planted_choice exists only for {', '.join(planted_choice_tasks())}")
            if not 0 <= int(planted_choice) < len(task.planted_choice_z_m):
                raise ValueError(f"planted_choice of {task.name}: must be in "
                                 f"0..{len(task.planted_choice_z_m) - 1}, got {planted_choice}")
        self.left, self.right = task.waypoints_fn(pose, planted_choice)

    @staticmethod
    def _arm(waypoints: List[Waypoint], step: int):
        last = waypoints[-1]
        if step >= last.step:
            return last.xyz, last.quat, last.gripper
        for a, b in zip(waypoints[:-1], waypoints[1:], strict=True):
            if a.step <= step < b.step:
                return _interpolate(a, b, step)
        raise ValueError(f"step {step} before the first waypoint")

    def __call__(self, step: int) -> np.ndarray:
        """(16,) command for control step `step`: left xyz, quat, gripper, then right."""
        lx, lq, lg = self._arm(self.left, step)
        rx, rq, rg = self._arm(self.right, step)
        return np.concatenate([lx, lq, [lg], rx, rq, [rg]])
