"""ScriptedPolicy: the scripted waypoint planner as a policy object (`reset`, `act`).

`reset(object_pose)` rolls the task's scripted waypoint policy out in the end-effector scene
(in process, no rendering) from the objects' initial pose; `act(step)` then answers control
step `step` with that rollout's joint positions at `step` (grippers: the commanded openings),
exactly the commands the scripted demonstrations replay in the joint-space scene
(`act_sim_node.core.demos.scripted_joint_targets`). The `scripted_policy` node and the
audit's re-policy both serve it, so the two cannot drift apart.

No rclpy; MuJoCo is imported when a ScriptedPolicy is made.
"""
from __future__ import annotations

import numbers
from typing import Optional

import numpy as np


class ScriptedPolicy:
    """The scripted planner of one task for episodes of `horizon_steps` control steps.

    Args:
        task: a sim task name ("transfer_cube", "insertion").
        horizon_steps: control steps (0.02 s each) planned per episode, >= 1; `act` at a later
            step repeats the last planned command.

    Attributes after `reset`: `targets` (horizon_steps, 14) float64 joint commands (rad,
    grippers normalized 0..1) and `ee_max_reward` (the end-effector rollout's max reward).
    """

    def __init__(self, task: str, horizon_steps: int):
        from act_sim_node.core.config import SimConfig
        from act_sim_node.core.sim import AlohaEESim

        if isinstance(horizon_steps, bool) or not isinstance(horizon_steps, numbers.Integral) \
                or horizon_steps < 1:
            raise ValueError(f"horizon_steps must be a positive integer (got {horizon_steps!r})")
        self.task, self.horizon_steps = task, int(horizon_steps)
        self.ee_sim = AlohaEESim(SimConfig(task=task, cameras=[]))
        self.targets: Optional[np.ndarray] = None
        self.ee_max_reward: Optional[int] = None

    def reset(self, object_pose) -> None:
        """Plan an episode from the objects' initial pose: the task's object qpos, e.g. (7,)
        cube xyz (m) + quaternion (w, x, y, z) for transfer_cube, (14,) peg + socket for
        insertion (the layout `act_sim_node.core.poses.sample_initial_pose` returns)."""
        from act_sim_node.core.demos import scripted_joint_targets

        pose = np.asarray(object_pose, dtype=np.float64)
        if pose.ndim != 1 or not np.all(np.isfinite(pose)):
            raise ValueError(f"object pose must be a finite 1-D array (got shape {pose.shape})")
        self.targets = None  # a failed plan leaves no stale one behind
        targets, ee_max_reward = scripted_joint_targets(self.ee_sim, self.task, pose, self.horizon_steps)
        self.targets, self.ee_max_reward = np.asarray(targets, np.float64), int(ee_max_reward)

    def act(self, step: int) -> np.ndarray:
        """(14,) float64 joint command for control step `step` (0-based) of the planned episode."""
        if self.targets is None:
            raise RuntimeError("ScriptedPolicy.act before reset(object_pose)")
        if isinstance(step, bool) or not isinstance(step, numbers.Integral) or step < 0:
            raise ValueError(f"step must be a non-negative integer (got {step!r})")
        return self.targets[min(int(step), len(self.targets) - 1)].copy()
