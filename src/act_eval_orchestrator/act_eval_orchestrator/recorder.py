"""EpisodeRecorder: a ROS node that keeps every message of an episode as it crossed ROS.

It subscribes with `raw=True`, so what it keeps are the serialized CDR bytes received from
DDS, and parses each message only to learn its (episode, step). Messages are grouped by
episode id; the runner takes one episode's messages once it is finished.
"""
from __future__ import annotations

import hashlib
import time
from collections import defaultdict
from typing import Dict, List, Sequence

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray

from act_sim_node import convert
from act_sim_node.qos import RECORDER_QOS


class EpisodeRecorder(Node):
    """Records joint states, images, rewards, sim states and commands, per episode.

    Args:
        cameras: camera topics to record.
        image_mode: "all", "every_k" (frames of steps divisible by `every_k`) or "none";
            a sha256 of every frame's pixel data is kept in all modes.
    """

    def __init__(self, cameras: Sequence[str], image_mode: str = "all", every_k: int = 1,
                 name: str = "act_eval_recorder", context=None):
        super().__init__(name, context=context)
        self.image_mode, self.every_k = image_mode, max(1, int(every_k))
        self.messages: Dict[int, List[tuple]] = defaultdict(list)
        self.rewards: Dict[int, Dict[int, dict]] = defaultdict(dict)
        self.frame_sha256: Dict[int, Dict[str, Dict[int, str]]] = defaultdict(lambda: defaultdict(dict))
        #: episode -> topic -> steps seen (whether or not the message itself is kept)
        self.seen: Dict[int, Dict[str, set]] = defaultdict(lambda: defaultdict(set))
        self.subscriptions_by_topic = {}
        self.last_activity = time.monotonic()
        self._sub("joint_states", JointState, "sensor_msgs/msg/JointState", RECORDER_QOS, self._header_key)
        self._sub("joint_command", JointState, "sensor_msgs/msg/JointState", RECORDER_QOS, self._header_key)
        self._sub("reward", Int32MultiArray, "std_msgs/msg/Int32MultiArray", RECORDER_QOS, self._reward_key)
        self._sub("sim_state", Float64MultiArray, "std_msgs/msg/Float64MultiArray", RECORDER_QOS,
                  lambda m: (int(m.data[0]), int(m.data[1])))
        for cam in cameras:
            self._sub(f"camera/{cam}/image_raw", Image, "sensor_msgs/msg/Image", RECORDER_QOS,
                      lambda m, c=cam: self._image_key(c, m))

    def _sub(self, topic, pytype, typename, qos, key_fn):
        resolved = self.resolve_topic_name(topic)

        def callback(data: bytes):
            msg = deserialize_message(data, pytype)
            key = key_fn(msg)
            if key is None:
                return
            episode, step, keep = key if len(key) == 3 else (key[0], key[1], True)
            self.last_activity = time.monotonic()
            self.seen[episode][resolved].add(step)
            if keep:
                self.messages[episode].append((resolved, typename, time.time_ns(), data))

        self.subscriptions_by_topic[resolved] = self.create_subscription(pytype, topic, callback, qos, raw=True)

    def connected(self) -> bool:
        """Every recorded topic has a matched publisher (so nothing is missed from the start)."""
        return all(sub.get_publisher_count() > 0 for sub in self.subscriptions_by_topic.values())

    @staticmethod
    def _header_key(msg):
        episode = convert.episode_from_frame_id(msg.header.frame_id)
        step = convert.step_for_stamp(msg.header.stamp)
        return None if episode is None or step is None else (episode, step)

    def _reward_key(self, msg):
        r = convert.reward_from_msg(msg)
        self.rewards[r["episode"]][r["step"]] = r
        return r["episode"], r["step"]

    def _image_key(self, camera, msg):
        key = self._header_key(msg)
        if key is None:
            return None
        episode, step = key
        self.frame_sha256[episode][camera][step] = hashlib.sha256(bytes(msg.data)).hexdigest()
        keep = self.image_mode == "all" or (self.image_mode == "every_k" and step % self.every_k == 0)
        return episode, step, keep

    def missing(self, episode: int, steps: int) -> Dict[str, list]:
        """topic -> steps not yet seen (observations 0..steps, commands 0..steps-1)."""
        out = {}
        for topic in self.subscriptions_by_topic:
            want = steps if topic.endswith("joint_command") else steps + 1
            lacking = sorted(set(range(want)) - self.seen[episode][topic])
            if lacking:
                out[topic] = lacking
        return out

    def finished(self, episode: int, steps: int) -> bool:
        """Every message of the episode seen: all observations 0..steps, commands 0..steps-1."""
        final = self.rewards[episode].get(steps)
        return bool(final and final["done"]) and not self.missing(episode, steps)

    def take(self, episode: int) -> dict:
        """Remove and return an episode's messages, rewards and frame hashes."""
        data = {"messages": self.messages.pop(episode, []), "rewards": self.rewards.pop(episode, {}),
                "seen": self.seen.pop(episode, {}),
                "frame_sha256": {c: dict(v) for c, v in self.frame_sha256.pop(episode, {}).items()}}
        return data

    def clear(self) -> None:
        """Forget everything (after the nodes were restarted: episode ids start over)."""
        for store in (self.messages, self.rewards, self.frame_sha256, self.seen):
            store.clear()

    def discard_before(self, episode: int) -> None:
        for store in (self.messages, self.rewards, self.frame_sha256, self.seen):
            for old in [e for e in list(store) if e < episode]:
                store.pop(old, None)
