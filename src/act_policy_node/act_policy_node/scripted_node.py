"""`scripted_policy`: the scripted waypoint policy as a swappable lockstep controller.

    ros2 run act_policy_node scripted_policy --ros-args -p task:=transfer_cube

At step 0 of each episode it reads the objects' initial pose from `sim_state` and plans the
episode with `core.scripted.ScriptedPolicy` (the scripted waypoint policy rolled out in the
end-effector scene, in process, no rendering); step k is then answered with that rollout's
joint positions at k - exactly the commands the scripted demonstrations replay, so its
success rate should match the demonstrations' keep rate.
"""
from __future__ import annotations

import numpy as np

from act_sim_node.contract.spin import spin_node
from act_sim_node.core.tasks import get_task, object_pose_from_state, task_names

from .core.scripted import ScriptedPolicy
from .lockstep import LockstepController


class ScriptedPolicyNode(LockstepController):
    def __init__(self):
        super().__init__("scripted_policy", cameras=(), want_sim_state=True, start=False)
        self.declare_parameter("task", task_names()[0])
        self.declare_parameter("episode_length_steps", 0)   # 0: the task's episode length
        self.policy = None
        self.planned = False
        self.start()

    def configure_controller(self) -> None:
        task = self.get_parameter("task").value
        default_steps = get_task(task).episode_length_steps   # ValueError: unknown task
        steps = self.get_parameter("episode_length_steps").value
        if not isinstance(steps, int) or isinstance(steps, bool) or steps < 0:
            raise ValueError(f"parameter episode_length_steps: {steps!r} is not a step count >= 0 "
                             f"(0: the task's {default_steps})")
        self.horizon_steps = steps or default_steps
        self.task, self.policy = task, ScriptedPolicy(task, self.horizon_steps)
        self.get_logger().info(f"scripted {self.task} policy ready ({self.horizon_steps} steps)")

    def cleanup_controller(self) -> None:
        self.policy = None

    def reset_episode(self) -> None:
        self.planned = False

    def compute_command(self, episode, step, qpos, images, sim_state):
        if not self.planned:
            if step != 0:
                raise RuntimeError(f"joined episode {episode} at step {step}; the scripted "
                                   f"policy plans from step 0 (reset the sim)")
            # object_pose_from_state length-checks the state (ValueError: a counted failure).
            self.policy.reset(object_pose_from_state(self.task, np.asarray(sim_state, np.float64)))
            self.planned = True
        return self.policy.act(step)


def main(args=None) -> int:
    return spin_node(ScriptedPolicyNode, "scripted_policy", args)


if __name__ == "__main__":
    raise SystemExit(main())
