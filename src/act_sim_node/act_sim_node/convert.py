"""ROS message <-> numpy for the simulation node (the only module here that knows messages).

Conventions (docs/interfaces.md): the observation of control step k of episode n carries
header.stamp = k * 0.02 s exactly and header.frame_id = "episode_<n>"; a command answers it by
echoing both. Integer nanoseconds avoid any float rounding in the stamps.
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray, MultiArrayDimension

from .core.constants import CONTROL_PERIOD_S, JOINT_NAMES

CONTROL_PERIOD_NS = int(round(CONTROL_PERIOD_S * 1e9))
REWARD_FIELDS = ("episode", "step", "reward", "max_reward", "done")


def stamp_for_step(step: int) -> Time:
    """builtin_interfaces/Time of control step `step` (k * 20 ms, exact)."""
    total_ns = int(step) * CONTROL_PERIOD_NS
    return Time(sec=total_ns // 1_000_000_000, nanosec=total_ns % 1_000_000_000)


def step_for_stamp(stamp: Time) -> Optional[int]:
    """Control step whose stamp is exactly `stamp`, or None if it is not a multiple of 20 ms."""
    total_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    step, remainder = divmod(total_ns, CONTROL_PERIOD_NS)
    return int(step) if remainder == 0 and step >= 0 else None


def episode_frame_id(episode: int) -> str:
    return f"episode_{int(episode)}"


def episode_from_frame_id(frame_id: str) -> Optional[int]:
    prefix = "episode_"
    if frame_id.startswith(prefix) and frame_id[len(prefix):].isdigit():
        return int(frame_id[len(prefix):])
    return None


def joint_state_msg(episode: int, step: int, position: np.ndarray, velocity: np.ndarray,
                    effort: np.ndarray) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp_for_step(step)
    msg.header.frame_id = episode_frame_id(episode)
    msg.name = list(JOINT_NAMES)
    msg.position = np.asarray(position, np.float64).tolist()
    msg.velocity = np.asarray(velocity, np.float64).tolist()
    msg.effort = np.asarray(effort, np.float64).tolist()
    return msg


def image_msg(episode: int, step: int, image: np.ndarray) -> Image:
    """(H, W, 3) uint8 RGB -> sensor_msgs/Image, encoding rgb8."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    msg = Image()
    msg.header.stamp = stamp_for_step(step)
    msg.header.frame_id = episode_frame_id(episode)
    msg.height, msg.width = int(image.shape[0]), int(image.shape[1])
    msg.encoding = "rgb8"
    msg.is_bigendian = 0
    msg.step = int(image.shape[1]) * 3
    msg.data = image.tobytes()
    return msg


def image_to_array(msg: Image) -> np.ndarray:
    """sensor_msgs/Image rgb8 -> (H, W, 3) uint8 (a copy)."""
    if msg.encoding != "rgb8":
        raise ValueError(f"expected rgb8 image, got {msg.encoding!r}")
    if msg.step < 3 * msg.width or len(msg.data) != msg.height * msg.step:
        raise ValueError(f"image data of {len(msg.data)} bytes does not match {msg.height} rows "
                         f"of step {msg.step} for width {msg.width}")
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    return buf.reshape(msg.height, msg.step)[:, : msg.width * 3].reshape(msg.height, msg.width, 3).copy()


def reward_msg(episode: int, step: int, reward: int, max_reward: int, done: bool) -> Int32MultiArray:
    msg = Int32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=",".join(REWARD_FIELDS), size=len(REWARD_FIELDS),
                                          stride=len(REWARD_FIELDS))]
    msg.data = [int(episode), int(step), int(reward), int(max_reward), int(bool(done))]
    return msg


def reward_from_msg(msg: Int32MultiArray) -> Dict[str, int]:
    return dict(zip(REWARD_FIELDS, (int(v) for v in msg.data)))


def sim_state_msg(episode: int, step: int, state: np.ndarray) -> Float64MultiArray:
    """Full MuJoCo state of step k as [episode, step, state...] (float64, exact)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="episode,step,mjSTATE_INTEGRATION", size=2 + state.size,
                                          stride=2 + state.size)]
    msg.data = np.concatenate([[episode, step], np.asarray(state, np.float64)]).tolist()
    return msg


def clock_msg(step: int) -> Clock:
    return Clock(clock=stamp_for_step(step))


def command_msg(episode: int, step: int, command: Sequence[float]) -> JointState:
    """The joint command answering observation (episode, step): stamp and frame_id echoed."""
    msg = JointState()
    msg.header.stamp = stamp_for_step(step)
    msg.header.frame_id = episode_frame_id(episode)
    msg.name = list(JOINT_NAMES)
    msg.position = np.asarray(command, np.float64).tolist()
    # Ignored by the sim, but filled: rosbags cannot read Fast CDR's encoding of an EMPTY
    # float64[] back from a bag.
    msg.velocity = [0.0] * len(msg.position)
    msg.effort = [0.0] * len(msg.position)
    return msg
