"""LockstepController: the ROS side every policy node shares (contract: docs/interfaces.md).

It assembles each observation from its topics - `joint_states`, `reward` and every camera a
policy needs, all with the same (episode, step) - and once complete, and not yet answered,
calls `compute_command(episode, step, qpos, images)` and publishes the command with the
observation's stamp and frame_id. A new episode id triggers `reset_episode()` first. The
final observation (`done`) is not answered.
"""
from __future__ import annotations

from typing import Dict, Optional, Sequence, Tuple

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray

from act_sim_node import convert
from act_sim_node.core.constants import N_JOINTS
from act_sim_node.qos import COMMAND_QOS, CONTROLLER_QOS

Key = Tuple[int, int]
#: Images larger than this on either side are refused (a guard against hostile publishers).
MAX_IMAGE_SIDE_PX = 4096


class LockstepController(Node):
    """Base class: subclasses implement `reset_episode()` and `compute_command(...)`."""

    def __init__(self, name: str, cameras: Sequence[str] = (), want_sim_state: bool = False):
        super().__init__(name)
        self.cameras = []
        self._pending: Dict[Key, dict] = {}
        self._answered: Optional[Key] = None
        self._episode: Optional[int] = None
        #: How many malformed observation messages were refused (each is also logged).
        self.refused_messages = 0
        self.create_subscription(JointState, "joint_states", self._on_joint_states, CONTROLLER_QOS)
        self.create_subscription(Int32MultiArray, "reward", self._on_reward, CONTROLLER_QOS)
        self.add_camera_subscriptions(cameras)
        self.want_sim_state = want_sim_state
        if want_sim_state:
            self.create_subscription(Float64MultiArray, "sim_state", self._on_sim_state, CONTROLLER_QOS)
        self.pub_command = self.create_publisher(JointState, "joint_command", COMMAND_QOS)

    def add_camera_subscriptions(self, cameras: Sequence[str]) -> None:
        """Also wait for these cameras' images before answering a step."""
        for cam in cameras:
            if cam in self.cameras:
                continue
            self.cameras.append(cam)
            self.create_subscription(Image, f"camera/{cam}/image_raw",
                                     lambda m, c=cam: self._on_image(c, m), CONTROLLER_QOS)

    # Subclass interface ----------------------------------------------------------------
    def reset_episode(self) -> None:
        raise NotImplementedError

    def compute_command(self, episode: int, step: int, qpos: np.ndarray,
                        images: Dict[str, np.ndarray], sim_state: Optional[np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    # Assembly ----------------------------------------------------------------------------
    @staticmethod
    def _key(msg) -> Optional[Key]:
        episode = convert.episode_from_frame_id(msg.header.frame_id)
        step = convert.step_for_stamp(msg.header.stamp)
        return None if episode is None or step is None else (episode, step)

    def _slot(self, key: Optional[Key]) -> Optional[dict]:
        if key is None or (self._answered is not None and key <= self._answered):
            return None  # malformed, or already answered / older
        return self._pending.setdefault(key, {"images": {}})

    def _drop(self, what: str, why: str) -> None:
        self.refused_messages += 1
        self.get_logger().error(f"ignored malformed {what}: {why}")

    # Malformed messages are refused (and logged) before their stamp is looked at, so a bad
    # message is reported whatever step it claims, even one that arrives after that step.
    def _on_joint_states(self, msg: JointState) -> None:
        qpos = np.array(msg.position, dtype=np.float64)
        if qpos.shape != (N_JOINTS,) or not np.all(np.isfinite(qpos)):
            return self._drop("joint_states", f"{qpos.size} positions, want {N_JOINTS} finite")
        key = self._key(msg)
        slot = self._slot(key)
        if slot is not None:
            slot["qpos"] = qpos
            self._try_answer(key)

    def _on_image(self, camera: str, msg: Image) -> None:
        if not (0 < msg.height <= MAX_IMAGE_SIDE_PX and 0 < msg.width <= MAX_IMAGE_SIDE_PX):
            return self._drop(f"{camera} image", f"size {msg.height}x{msg.width}")
        try:
            image = convert.image_to_array(msg)
        except ValueError as exc:  # wrong encoding, or data length not height*step
            return self._drop(f"{camera} image", str(exc))
        key = self._key(msg)
        slot = self._slot(key)
        if slot is not None:
            slot["images"][camera] = image
            self._try_answer(key)

    def _on_reward(self, msg: Int32MultiArray) -> None:
        r = convert.reward_from_msg(msg)
        key = (r["episode"], r["step"])
        slot = self._slot(key)
        if slot is not None:
            slot["done"] = bool(r["done"])
            self._try_answer(key)

    def _on_sim_state(self, msg: Float64MultiArray) -> None:
        key = (int(msg.data[0]), int(msg.data[1]))
        slot = self._slot(key)
        if slot is not None:
            slot["sim_state"] = np.array(msg.data[2:], dtype=np.float64)
            self._try_answer(key)

    def _try_answer(self, key: Key) -> None:
        slot = self._pending.get(key)
        if slot is None or "qpos" not in slot or "done" not in slot:
            return
        if any(c not in slot["images"] for c in self.cameras):
            return
        if self.want_sim_state and "sim_state" not in slot:
            return
        episode, step = key
        # Everything older is moot now.
        self._pending = {k: v for k, v in self._pending.items() if k > key}
        self._answered = key
        if slot["done"]:
            return
        if episode != self._episode:
            self._episode = episode
            self.reset_episode()
        try:
            command = self.compute_command(episode, step, slot["qpos"], slot["images"], slot.get("sim_state"))
        except Exception as exc:  # a policy failure must be visible, not a silent hang
            self.get_logger().error(f"episode {episode} step {step}: policy failed: {exc}")
            raise
        self.pub_command.publish(convert.command_msg(episode, step, command))
