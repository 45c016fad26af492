"""`scripted_policy`: the scripted waypoint policy as a swappable lockstep controller.

    ros2 run act_policy_node scripted_policy --ros-args -p task:=transfer_cube

At step 0 of each episode it reads the objects' initial pose from `sim_state`, rolls the
scripted waypoint policy out in the end-effector scene (in process, no rendering) and then
answers step k with that rollout's joint positions at k - exactly the commands the scripted
demonstrations replay, so its success rate should match the demonstrations' keep rate.
"""
from __future__ import annotations


from act_sim_node.core.config import SimConfig
from act_sim_node.core.demos import scripted_joint_targets
from act_sim_node.core.sim import AlohaEESim
from act_sim_node.spin import spin_node

from .lockstep import LockstepController


class ScriptedPolicyNode(LockstepController):
    def __init__(self):
        super().__init__("scripted_policy", cameras=(), want_sim_state=True)
        self.task = self.declare_parameter("task", "transfer_cube").value
        self.horizon_steps = int(self.declare_parameter("episode_length_steps", 400).value)
        self.ee_sim = AlohaEESim(SimConfig(task=self.task, cameras=[]))
        self._nq = self.ee_sim.model.nq
        self.targets = None
        self.get_logger().info(f"scripted {self.task} policy ready")

    def reset_episode(self) -> None:
        self.targets = None

    def compute_command(self, episode, step, qpos, images, sim_state):
        if self.targets is None:
            if step != 0:
                raise RuntimeError(f"joined episode {episode} at step {step}; the scripted "
                                   f"policy plans from step 0 (reset the sim)")
            object_pose = sim_state[1:1 + self._nq][16:]  # mjSTATE_INTEGRATION: time, qpos, ...
            self.targets, _ = scripted_joint_targets(self.ee_sim, self.task, object_pose, self.horizon_steps)
        return self.targets[min(step, len(self.targets) - 1)]


def main(args=None) -> int:
    return spin_node(ScriptedPolicyNode, "scripted_policy", args)


if __name__ == "__main__":
    raise SystemExit(main())
