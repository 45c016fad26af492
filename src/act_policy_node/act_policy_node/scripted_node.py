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

from act_sim_node.spin import spin_node

from .core.scripted import ScriptedPolicy
from .lockstep import LockstepController

try:  # the sim core's task registry (one home of the object qpos layout)
    from act_sim_node.core.tasks import object_pose_from_state as _registry_object_pose
except ImportError:  # before the registry: the objects' qpos follow the 16 robot joints
    _registry_object_pose = None


def object_pose_of(policy: ScriptedPolicy, full_state: np.ndarray) -> np.ndarray:
    """The objects' pose in an (n,) float64 mjSTATE_INTEGRATION state (time, qpos, qvel, ...)."""
    if _registry_object_pose is not None:
        return _registry_object_pose(policy.task, full_state)
    nq = policy.ee_sim.model.nq
    if full_state.shape[0] < 1 + nq:
        raise ValueError(f"sim_state has {full_state.shape[0]} values, want at least {1 + nq}")
    return full_state[1:1 + nq][16:]


class ScriptedPolicyNode(LockstepController):
    def __init__(self):
        super().__init__("scripted_policy", cameras=(), want_sim_state=True)
        self.task = self.declare_parameter("task", "transfer_cube").value
        self.horizon_steps = int(self.declare_parameter("episode_length_steps", 400).value)
        self.policy = ScriptedPolicy(self.task, self.horizon_steps)
        self.planned = False
        self.get_logger().info(f"scripted {self.task} policy ready")

    def reset_episode(self) -> None:
        self.planned = False

    def compute_command(self, episode, step, qpos, images, sim_state):
        if not self.planned:
            if step != 0:
                raise RuntimeError(f"joined episode {episode} at step {step}; the scripted "
                                   f"policy plans from step 0 (reset the sim)")
            self.policy.reset(object_pose_of(self.policy, np.asarray(sim_state, np.float64)))
            self.planned = True
        return self.policy.act(step)


def main(args=None) -> int:
    return spin_node(ScriptedPolicyNode, "scripted_policy", args)


if __name__ == "__main__":
    raise SystemExit(main())
