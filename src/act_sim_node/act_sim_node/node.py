"""`sim`: the ALOHA simulation as a lockstep ROS 2 node (contract: docs/interfaces.md).

    ros2 run act_sim_node sim --ros-args -p task:=insertion -p image_height_px:=120 ...

After publishing the observation of step k it waits for the joint command of step k (same
stamp and frame_id), applies it, steps 0.02 s and publishes step k+1. It never steps without
a command and rejects stale, malformed or late commands with a logged error.
"""
from __future__ import annotations

import json
import os
import pathlib

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray
from std_srvs.srv import Trigger

from . import convert
from .spin import spin_node
from .qos import CLOCK_QOS, COMMAND_QOS, OBSERVATION_QOS
from .core.config import ConfigError, SimConfig, load_sim_config
from .core.constants import JOINT_NAMES
from .core.poses import PoseError, sample_initial_pose, validate_initial_pose
from .core.sim import AlohaSim, CommandError, check_joint_command

_SIM_FIELDS = ("task", "episode_length_steps", "human_length", "cameras", "image_height_px",
               "image_width_px", "render_shadows", "render_offscreen_samples")


def _default_config_path() -> str:
    root = os.environ.get("ACT_HARNESS_ROOT")
    if root and (pathlib.Path(root) / "config/sim.yaml").is_file():
        return str(pathlib.Path(root) / "config/sim.yaml")
    return ""


class SimNode(Node):
    """Wraps one `AlohaSim`; parameters mirror SimConfig plus the pose to reset to."""

    def __init__(self):
        super().__init__("act_sim")
        config_path = self.declare_parameter("config", _default_config_path()).value
        base = load_sim_config(config_path) if config_path else SimConfig()
        defaults = base.to_dict()
        defaults["episode_length_steps"] = defaults["episode_length_steps"] or 0  # 0 = task default
        values = {name: self.declare_parameter(name, defaults[name]).value for name in _SIM_FIELDS}
        values["episode_length_steps"] = values["episode_length_steps"] or None
        values["cameras"] = [c for c in values["cameras"] if c]
        self.config = SimConfig(**values)
        self.declare_parameter("initial_pose", [0.0])   # [0.0] (unset) = draw one with pose_seed
        self.declare_parameter("pose_seed", 0)
        self.add_on_set_parameters_callback(self._check_parameters)

        self.sim = AlohaSim(self.config)
        self.episode = -1
        self.rejected_commands = 0
        self.pub_joint_states = self.create_publisher(JointState, "joint_states", OBSERVATION_QOS)
        self.pub_images = {cam: self.create_publisher(Image, f"camera/{cam}/image_raw", OBSERVATION_QOS)
                           for cam in self.config.cameras}
        self.pub_reward = self.create_publisher(Int32MultiArray, "reward", OBSERVATION_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, "sim_state", OBSERVATION_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.create_subscription(JointState, "joint_command", self._on_command, COMMAND_QOS)
        self.create_service(Trigger, "reset", self._on_reset)
        ok, message = self._reset_episode()
        if not ok:
            raise PoseError(message)
        self.get_logger().info(
            f"{self.config.task}: {self.config.episode_steps} steps/episode, cameras "
            f"{self.config.cameras} at {self.config.image_height_px}x{self.config.image_width_px}; "
            f"waiting for commands on {self.resolve_topic_name('joint_command')}")

    # ------------------------------------------------------------ parameters
    def _pose_from_parameters(self, pose_param=None):
        pose = list(pose_param if pose_param is not None else self.get_parameter("initial_pose").value)
        if pose == [0.0] or not pose:
            rng = np.random.default_rng(int(self.get_parameter("pose_seed").value))
            return sample_initial_pose(self.config.task, rng)
        return validate_initial_pose(self.config.task, pose)

    def _check_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "initial_pose":
                try:
                    self._pose_from_parameters(param.value)
                except PoseError as exc:
                    self.get_logger().error(f"initial_pose refused: {exc}")
                    return SetParametersResult(successful=False, reason=str(exc))
            elif param.name in _SIM_FIELDS or param.name == "config":
                return SetParametersResult(successful=False,
                                           reason=f"{param.name} is fixed at launch; restart the node")
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------------- reset
    def _reset_episode(self):
        try:
            pose = self._pose_from_parameters()
        except PoseError as exc:
            return False, str(exc)
        self.episode += 1
        obs = self.sim.reset(pose)
        self._publish(obs)
        return True, json.dumps({"episode": self.episode, "task": self.config.task,
                                 "initial_pose": pose.tolist(), "episode_steps": self.config.episode_steps})

    def _on_reset(self, request, response):
        ok, message = self._reset_episode()
        if not ok:
            self.get_logger().error(f"reset refused: {message}")
        response.success, response.message = ok, message
        return response

    # --------------------------------------------------------------- publish
    def _publish(self, obs) -> None:
        ep, k = self.episode, obs.step
        for cam, image in obs.images.items():
            self.pub_images[cam].publish(convert.image_msg(ep, k, image))
        self.pub_state.publish(convert.sim_state_msg(ep, k, self.sim.full_state()))
        self.pub_reward.publish(convert.reward_msg(ep, k, obs.reward, obs.max_reward, self.sim.done))
        self.pub_clock.publish(convert.clock_msg(k))
        # Joint states last: a client that waits for them knows the step's other topics are out.
        self.pub_joint_states.publish(convert.joint_state_msg(
            ep, k, obs.qpos, obs.qvel, self.sim.joint_efforts()))

    # --------------------------------------------------------------- command
    def _reject(self, why: str) -> None:
        self.rejected_commands += 1
        self.get_logger().error(f"command rejected ({why}); still waiting for step "
                                f"{self.sim.step_index} of episode {self.episode}")

    def _on_command(self, msg: JointState) -> None:
        episode = convert.episode_from_frame_id(msg.header.frame_id)
        step = convert.step_for_stamp(msg.header.stamp)
        if episode != self.episode or step != self.sim.step_index:
            if episode is not None and step is not None and (episode, step) < (self.episode, self.sim.step_index):
                self.get_logger().warn(f"stale command for episode {episode} step {step} ignored")
                self.rejected_commands += 1
                return
            self._reject(f"frame_id {msg.header.frame_id!r} stamp {msg.header.stamp.sec}."
                         f"{msg.header.stamp.nanosec:09d} is not episode {self.episode} step "
                         f"{self.sim.step_index}")
            return
        if self.sim.done:
            self._reject(f"episode {self.episode} already finished at step {self.sim.step_index}")
            return
        if list(msg.name) and list(msg.name) != list(JOINT_NAMES):
            self._reject(f"joint names {list(msg.name)} differ from {list(JOINT_NAMES)}")
            return
        try:
            command = check_joint_command(msg.position)
        except CommandError as exc:
            self._reject(str(exc))
            return
        self._publish(self.sim.step(command))

    def close(self) -> None:
        self.sim.close()


def main(args=None) -> int:
    return spin_node(SimNode, "sim", args, config_errors=(ConfigError, PoseError, ValueError))


if __name__ == "__main__":
    raise SystemExit(main())
