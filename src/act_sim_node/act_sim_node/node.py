"""`sim`: the ALOHA simulation as a lockstep ROS 2 node (contract: docs/interfaces.md).

    ros2 run act_sim_node sim --ros-args -p task:=insertion -p image_height_px:=120 ...

After publishing the observation of step k it waits for the joint command of step k (same
stamp and frame_id), applies it, steps 0.02 s and publishes step k+1. It never steps without
a command and rejects stale, malformed or late commands: each is counted per kind and logged
(the first of each kind and every power of ten, with the count); no message can raise here.
"""
from __future__ import annotations

import dataclasses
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

from .contract import cdr
from .contract import messages as convert
from .contract import stamps
from .contract.drops import DropLog
from .contract.qos import CLOCK_QOS, COMMAND_QOS, OBSERVATION_QOS
from .contract.spin import guard, spin_node
from .contract.timing import now_ns, process_timing
from .core.config import ConfigError, SimConfig, load_sim_config
from .core.constants import JOINT_NAMES
from .core.poses import PoseError, sample_initial_pose, validate_initial_pose
from .core.sim import AlohaSim, CommandError, check_joint_command
from .core.typed_config import from_ros_params, to_ros_params

#: The SimConfig fields, each a ROS parameter (typed_config.to_ros_params: 0 = the task's
#: episode length, [""] = no cameras).
_SIM_FIELDS = tuple(f.name for f in dataclasses.fields(SimConfig))
#: Largest `first_episode_id`: leaves a billion resets before the int32 episode id of the
#: contract (stamps.MAX_EPISODE) would overflow.
MAX_FIRST_EPISODE_ID = stamps.MAX_EPISODE - 10**9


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
        values = {name: self.declare_parameter(name, default).value
                  for name, default in to_ros_params(base).items()}
        self.config = from_ros_params(SimConfig, values, "sim parameters")
        self.declare_parameter("initial_pose", [0.0])   # [0.0] (unset) = draw one with pose_seed
        self.declare_parameter("pose_seed", 0)
        # The id of the episode published at start-up; later resets count up from it. A runner
        # that replaces a dead sim starts the new one above every id the old one used, so a
        # late message of the old episode can never carry the id of a new one.
        first_episode = self.declare_parameter("first_episode_id", 0).value
        if type(first_episode) is not int or not 0 <= first_episode <= MAX_FIRST_EPISODE_ID:
            raise ConfigError(f"first_episode_id={first_episode!r}: expected an integer in "
                              f"0..{MAX_FIRST_EPISODE_ID}")
        self.add_on_set_parameters_callback(self._check_parameters)

        self.sim = AlohaSim(self.config)
        self.episode = first_episode - 1
        #: Per-step timing, kept only when ACT_TIMING_DIR is set (scripts/bench_eval.py).
        self.timing = process_timing("sim")
        self._render_ns = 0
        if self.timing.enabled:
            self.sim.render = self._timed(self.sim.render)
        #: Rejected commands per kind ("unparsable key", "not awaited", "finished", "names",
        #: "positions", "internal"), logged as errors; stale ones (an earlier step) as warnings.
        self.rejections = DropLog(self.get_logger(), "command rejected:", severity="error")
        self.stale_commands = DropLog(self.get_logger(), "command ignored:", severity="warning")
        self.pub_joint_states = self.create_publisher(JointState, "joint_states", OBSERVATION_QOS)
        self.pub_images = {cam: self.create_publisher(Image, f"camera/{cam}/image_raw", OBSERVATION_QOS)
                           for cam in self.config.cameras}
        self.pub_reward = self.create_publisher(Int32MultiArray, "reward", OBSERVATION_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, "sim_state", OBSERVATION_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.create_subscription(JointState, "joint_command",
                                 guard(self._on_command, self.rejections, "internal"), COMMAND_QOS)
        self.create_service(Trigger, "reset", self._on_reset)
        ok, message = self._reset_episode()
        if not ok:
            raise PoseError(message)
        self.get_logger().info(
            f"{self.config.task}: {self.config.episode_steps} steps/episode, cameras "
            f"{self.config.cameras} at {self.config.image_height_px}x{self.config.image_width_px}"
            f"{'' if self.config.image_period_steps == 1 else f' every {self.config.image_period_steps} steps'}; "
            f"waiting for commands on {self.resolve_topic_name('joint_command')}")

    def _timed(self, render):
        def timed_render():
            started = now_ns()
            images = render()
            self._render_ns = now_ns() - started
            return images
        return timed_render

    # ------------------------------------------------------------ parameters
    def _pose_from_parameters(self, pose_param=None):
        pose = list(pose_param if pose_param is not None else self.get_parameter("initial_pose").value)
        if pose == [0.0] or not pose:
            rng = np.random.default_rng(int(self.get_parameter("pose_seed").value))
            return sample_initial_pose(self.config.task, rng)
        return validate_initial_pose(self.config.task, pose)

    def _check_parameters(self, params) -> SetParametersResult:
        try:
            return self._check_parameters_or_raise(params)
        except Exception as exc:  # e.g. a value of another type: refused, the node goes on
            return SetParametersResult(successful=False, reason=f"{type(exc).__name__}: {exc}")

    def _check_parameters_or_raise(self, params) -> SetParametersResult:
        for param in params:
            if param.name == "initial_pose":
                try:
                    self._pose_from_parameters(param.value)
                except PoseError as exc:
                    self.get_logger().error(f"initial_pose refused: {exc}")
                    return SetParametersResult(successful=False, reason=str(exc))
            elif param.name in _SIM_FIELDS or param.name in ("config", "first_episode_id"):
                return SetParametersResult(successful=False,
                                           reason=f"{param.name} is fixed at launch; restart the node")
        return SetParametersResult(successful=True)

    # ----------------------------------------------------------------- reset
    def _reset_episode(self):
        try:
            pose = self._pose_from_parameters()
        except PoseError as exc:
            return False, str(exc)
        if self.episode >= 0:
            self.timing.value(f"steps of episode {self.episode} at its reset", self.sim.step_index)
        self.episode += 1
        obs = self.sim.reset(pose)
        self._publish(obs)
        return True, json.dumps({"episode": self.episode, "task": self.config.task,
                                 "initial_pose": pose.tolist(), "episode_steps": self.config.episode_steps})

    def _on_reset(self, request, response):
        try:
            ok, message = self._reset_episode()
        except Exception as exc:  # a service call must not end the node either
            ok, message = False, f"reset failed: {type(exc).__name__}: {exc}"
        if not ok:
            self.get_logger().error(f"reset refused: {message}")
        response.success, response.message = ok, message
        return response

    # --------------------------------------------------------------- publish
    def _publish(self, obs) -> None:
        """Publish step k's observation. The messages go out as CDR bytes written by
        contract/cdr.py (the fields of contract/messages.py's builders, without building
        message objects for rclpy to convert: docs/performance.md)."""
        ep, k = self.episode, obs.step
        started = now_ns()
        for cam, image in obs.images.items():
            data = cdr.image_cdr(ep, k, image)
            self.timing.mark("sim publishes images", (ep, k))
            self.pub_images[cam].publish(data)
        self.pub_state.publish(cdr.sim_state_cdr(ep, k, self.sim.full_state()))
        self.pub_reward.publish(cdr.reward_cdr(ep, k, obs.reward, obs.max_reward, self.sim.done))
        self.pub_clock.publish(cdr.clock_cdr(k))
        # Joint states last: a client that waits for them knows the step's other topics are out.
        data = cdr.joint_state_cdr(ep, k, obs.qpos, obs.qvel, self.sim.joint_efforts())
        self.timing.mark("sim publishes joint_states", (ep, k))
        self.pub_joint_states.publish(data)
        self.timing.add("sim publish", (ep, k), now_ns() - started)

    # --------------------------------------------------------------- command
    @property
    def rejected_commands(self) -> int:
        """Commands not applied (rejected or stale), all kinds together."""
        return self.rejections.total + self.stale_commands.total

    def _reject(self, kind: str, why: str) -> None:
        self.rejections.drop(kind, f"{why}; still waiting for step {self.sim.step_index} of "
                                   f"episode {self.episode}")

    def _on_command(self, msg: JointState) -> None:
        received = now_ns()
        key = convert.header_key(msg)
        self.timing.mark("sim received command", key, received)
        awaited = (self.episode, self.sim.step_index)
        if key != awaited:
            stamp = msg.header.stamp
            where = f"frame_id {msg.header.frame_id[:40]!r} stamp {stamp.sec}.{stamp.nanosec:09d}"
            if key is None:
                self._reject("unparsable key", f"{where} is no (episode, step)")
            elif key < awaited:
                self.stale_commands.drop("stale", f"episode {key[0]} step {key[1]} is before the awaited "
                                                  f"episode {awaited[0]} step {awaited[1]}")
            else:
                self._reject("not awaited", f"{where} is not episode {self.episode} step "
                                            f"{self.sim.step_index}")
            return
        if self.sim.done:
            self._reject("finished", f"episode {self.episode} already finished at step {self.sim.step_index}")
            return
        if len(msg.name) and list(msg.name) != list(JOINT_NAMES):
            self._reject("names", f"{len(msg.name)} joint names differ from {list(JOINT_NAMES)}")
            return
        try:
            command = check_joint_command(msg.position)
        except CommandError as exc:
            self._reject("positions", str(exc))
            return
        started = now_ns()
        self._render_ns = 0   # stays 0 at a step the config does not render (image_period_steps)
        obs = self.sim.step(command)
        stepped = now_ns()
        following = (self.episode, obs.step)
        self.timing.add("sim command check", following, started - received)
        self.timing.add("sim physics", following, stepped - started - self._render_ns)
        if obs.images:
            self.timing.add("sim render", following, self._render_ns)
        self._publish(obs)

    def close(self) -> None:
        if self.rejected_commands:
            self.get_logger().info(f"commands not applied: {self.rejections.summary()}; "
                                   f"stale: {self.stale_commands.summary()}")
        self.sim.close()
        self.timing.write()


def main(args=None) -> int:
    return spin_node(SimNode, "sim", args, config_errors=(ConfigError, PoseError, ValueError))


if __name__ == "__main__":
    raise SystemExit(main())
