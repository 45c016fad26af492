"""ROS message <-> numpy for the contract: builders for what the sim publishes and the commands
that answer it, and checked readers for everything a node receives.

Builders take (episode, step) and numpy arrays. Readers are total for any message of their
type: they return the parsed value or raise `MalformedMessage` (a ValueError) with a one-line
reason - never anything else, whatever the lengths, values or strings in the message. Key
readers (`header_key`) return None instead. Integer nanoseconds keep stamps exact.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from builtin_interfaces.msg import Time
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray, MultiArrayDimension

from ..core.constants import JOINT_NAMES, N_JOINTS
from .stamps import (CONTROL_PERIOD_NS, REWARD_FIELDS, REWARD_LABEL, SIM_STATE_LABEL, Key,  # noqa: F401
                     episode_frame_id, episode_from_frame_id, key_from_header, key_from_values,
                     reward_from_values, stamp_of_step, step_from_stamp)

#: Images larger than this on either side are refused (a guard against hostile publishers).
MAX_IMAGE_SIDE_PX = 4096


class MalformedMessage(ValueError):
    """A received message that breaks the contract; the text says how (one line)."""


# ------------------------------------------------------------------------------- stamps
def stamp_for_step(step: int) -> Time:
    """builtin_interfaces/Time of control step `step` (k * 20 ms, exact)."""
    sec, nanosec = stamp_of_step(step)
    return Time(sec=sec, nanosec=nanosec)


def header_key(msg) -> Optional[Key]:
    """(episode, step) of a stamped message's header, or None when it does not parse."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    return key_from_header(getattr(header, "frame_id", None), getattr(stamp, "sec", None),
                           getattr(stamp, "nanosec", None))


# ------------------------------------------------------------------------------ readers
def joint_positions_from_msg(msg: JointState) -> np.ndarray:
    """`position` of a joint_states message as (14,) float64 rad; MalformedMessage unless it
    has exactly 14 finite values."""
    n = len(msg.position)
    if n != N_JOINTS:
        raise MalformedMessage(f"{n} positions, want {N_JOINTS} finite")
    qpos = np.array(msg.position, dtype=np.float64)
    if not np.all(np.isfinite(qpos)):
        raise MalformedMessage(f"{N_JOINTS} positions but not all finite")
    return qpos


def image_to_array(msg: Image) -> np.ndarray:
    """sensor_msgs/Image rgb8 -> (H, W, 3) uint8 (a copy); MalformedMessage for a side of 0 or
    over MAX_IMAGE_SIDE_PX, another encoding, or data that is not `height * step` bytes."""
    h, w, row = int(msg.height), int(msg.width), int(msg.step)
    if not (0 < h <= MAX_IMAGE_SIDE_PX and 0 < w <= MAX_IMAGE_SIDE_PX):
        raise MalformedMessage(f"size {h}x{w}")
    if msg.encoding != "rgb8":
        raise MalformedMessage(f"expected rgb8 image, got {msg.encoding[:40]!r}")
    if row < 3 * w or len(msg.data) != h * row:
        raise MalformedMessage(f"image data of {len(msg.data)} bytes does not match {h} rows "
                               f"of step {row} for width {w}")
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    return buf.reshape(h, row)[:, : w * 3].reshape(h, w, 3).copy()


def reward_from_msg(msg: Int32MultiArray) -> Dict[str, int]:
    """{episode, step, reward, max_reward, done} of a `reward` message; MalformedMessage unless
    it has exactly 5 values with episode and step in range and done 0 or 1."""
    reward = reward_from_values(msg.data)
    if reward is None:
        raise MalformedMessage(f"{len(msg.data)} values, want 5 [episode, step, reward, max_reward, done] "
                               f"in range")
    return reward


def sim_state_from_msg(msg: Float64MultiArray) -> Tuple[Key, np.ndarray]:
    """((episode, step), (n,) float64 mjSTATE_INTEGRATION state) of a `sim_state` message;
    MalformedMessage unless it has >= 2 values whose first two are an integral, in-range key."""
    key = key_from_values(msg.data)
    if key is None:
        head = [v if math.isfinite(v) else str(v) for v in list(msg.data[:2])]
        raise MalformedMessage(f"{len(msg.data)} values starting {head}, want [episode, step, state...]")
    return key, np.array(msg.data[2:], dtype=np.float64)


# ----------------------------------------------------------------------------- builders
def joint_state_msg(episode: int, step: int, position: np.ndarray, velocity: np.ndarray,
                    effort: np.ndarray) -> JointState:
    """Observation: (14,) position rad, velocity rad/s, effort N m (grippers normalized)."""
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


def reward_msg(episode: int, step: int, reward: int, max_reward: int, done: bool) -> Int32MultiArray:
    msg = Int32MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=REWARD_LABEL, size=len(REWARD_FIELDS),
                                          stride=len(REWARD_FIELDS))]
    msg.data = [int(episode), int(step), int(reward), int(max_reward), int(bool(done))]
    return msg


def sim_state_msg(episode: int, step: int, state: np.ndarray) -> Float64MultiArray:
    """Full MuJoCo state of step k as [episode, step, state...] (float64, exact)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=SIM_STATE_LABEL, size=2 + state.size,
                                          stride=2 + state.size)]
    msg.data = np.concatenate([[episode, step], np.asarray(state, np.float64)]).tolist()
    return msg


def clock_msg(step: int) -> Clock:
    return Clock(clock=stamp_for_step(step))


def command_msg(episode: int, step: int, command: Sequence[float]) -> JointState:
    """The joint command answering observation (episode, step): stamp and frame_id echoed,
    position = (14,) targets in rad (grippers normalized)."""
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
