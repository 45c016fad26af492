"""EpisodeRecorder: a ROS node that keeps every message of an episode as it crossed ROS.

It subscribes with `raw=True`, so what it keeps are the serialized CDR bytes received from
DDS, and reads from each message only its (episode, step) (and a reward's values, an image's
pixel bytes for their sha256): straight from the bytes (act_sim_node.contract.cdr), or, for
bytes that reader does not verify, by deserializing them with rclpy as before. Messages are
grouped by episode id; the runner takes one episode's messages once it is finished.
"""
from __future__ import annotations

import hashlib
import time
from collections import defaultdict
from typing import Dict, List, Optional, Sequence

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray

from act_sim_node.contract import cdr, messages, stamps
from act_sim_node.contract.drops import DropLog
from act_sim_node.contract.qos import RECORDER_QOS
from act_sim_node.contract.spin import guard
from act_sim_node.contract.timing import now_ns, process_timing

#: Episodes kept at once; a message of a new episode beyond them evicts the largest kept id
#: (or is dropped when it is itself the largest), so foreign episode ids cannot grow memory.
MAX_EPISODES_KEPT = 3


class EpisodeRecorder(Node):
    """Records joint states, images, rewards, sim states and commands, per episode.

    Messages whose (episode, step) does not parse (frame id, stamp, or the first values of
    `reward` - exactly 5 - and `sim_state`), that cannot be deserialized, whose step is beyond
    `max_step` (for commands: at or beyond it, the sim rejects an answer to the final
    observation), whose episode is beyond the MAX_EPISODES_KEPT kept ones, or (with `max_step`)
    that exceed an episode's budget of twice one message per topic and step are dropped:
    counted per kind in `drops.counts` and logged once per kind (and at 10, 100, ...). The
    runner then sees the episode incomplete, or its bag fails the audit, as for any lost message.

    Args:
        cameras: camera topics to record.
        image_mode: "all", "every_k" (frames of steps divisible by `every_k`) or "none";
            a sha256 of every frame's pixel data is kept in all modes.
        max_step: largest step recorded (the episode length in steps); None = no limit.
        image_period_steps: the sim publishes images at the steps divisible by this only
            (SimConfig.image_period_steps), so only those are awaited on camera topics.
        read_bytes: read keys from the CDR bytes where act_sim_node.contract.cdr verifies them
            (the default); False deserializes every message (scripts/bench_recorder.py
            compares the two; what is recorded is the same).
    """

    def __init__(self, cameras: Sequence[str], image_mode: str = "all", every_k: int = 1,
                 name: str = "act_eval_recorder", context=None, max_step: Optional[int] = None,
                 read_bytes: bool = True, image_period_steps: int = 1):
        super().__init__(name, context=context)
        self.image_period_steps = max(1, int(image_period_steps))
        self._camera_topics = set()
        self.read_bytes = bool(read_bytes)
        self.image_mode, self.every_k = image_mode, max(1, int(every_k))
        self.max_step = stamps.MAX_STEP if max_step is None else int(max_step)
        #: Episodes below this id are of nodes replaced after a fault (clear()); dropped.
        self.episode_floor = 0
        self.messages: Dict[int, List[tuple]] = defaultdict(list)
        self.rewards: Dict[int, Dict[int, dict]] = defaultdict(dict)
        self.frame_sha256: Dict[int, Dict[str, Dict[int, str]]] = defaultdict(lambda: defaultdict(dict))
        #: episode -> topic -> steps seen (whether or not the message itself is kept)
        self.seen: Dict[int, Dict[str, set]] = defaultdict(lambda: defaultdict(set))
        self.subscriptions_by_topic = {}
        self.last_activity = time.monotonic()
        #: Dropped messages per kind ("malformed /reward", "foreign episode", ...).
        self.drops = DropLog(self.get_logger(), "recorder ignored", severity="warning")
        #: Per-step timing, kept only when ACT_TIMING_DIR is set (scripts/bench_eval.py).
        self.timing = process_timing("runner")
        self._sub("joint_states", JointState, "sensor_msgs/msg/JointState", _JOINT_STATE)
        self._sub("joint_command", JointState, "sensor_msgs/msg/JointState", _JOINT_STATE)
        self._sub("reward", Int32MultiArray, "std_msgs/msg/Int32MultiArray", _REWARD, self._keep_reward)
        self._sub("sim_state", Float64MultiArray, "std_msgs/msg/Float64MultiArray", _SIM_STATE)
        for cam in cameras:
            self._sub(f"camera/{cam}/image_raw", Image, "sensor_msgs/msg/Image", _IMAGE,
                      lambda pixels, e, k, c=cam: self._keep_image(c, pixels, e, k))
            self._camera_topics.add(self.resolve_topic_name(f"camera/{cam}/image_raw"))

    def _sub(self, topic, pytype, typename, reader, keep_fn=None):
        """Subscribe raw. `reader` = (from_bytes, from_msg): each gives (key, value) with key the
        (episode, step) or None (does not parse), value what `keep_fn` needs; from_bytes gives
        None for bytes it does not verify, which are then deserialized. `keep_fn(value, episode,
        step)` -> whether to keep the bytes (after storing what it needs)."""
        resolved = self.resolve_topic_name(topic)
        from_bytes, from_msg = reader
        # Commands answer observations 0..T-1: one for step T (an answer to the final
        # observation) is rejected by the sim as `finished`, so it is not the episode's.
        last_command = topic == "joint_command" and self.max_step < stamps.MAX_STEP

        def callback(data: bytes):
            received = now_ns()
            read = from_bytes(data) if self.read_bytes else None
            if read is None:
                try:
                    msg = deserialize_message(data, pytype)
                except Exception as exc:  # bytes from a foreign raw writer
                    return self.drops.drop(f"undecodable {resolved}", f"{type(exc).__name__}")
                read = from_msg(msg)
            key, value = read
            if key is None:
                return self.drops.drop(f"malformed {resolved}", "no valid (episode, step)")
            episode, step = key
            if step > self.max_step:
                return self.drops.drop("step beyond the episode", f"{resolved} step {step} > {self.max_step}")
            if last_command and step == self.max_step:
                return self.drops.drop("command after the last step",
                                       f"{resolved} step {step}: the episode ends at it; the sim rejects it")
            if episode < self.episode_floor:
                return self.drops.drop("episode of replaced nodes", f"{resolved} episode {episode} < "
                                       f"{self.episode_floor}")
            if not self._admit(episode):
                return
            if self.max_step < stamps.MAX_STEP and len(self.messages[episode]) >= \
                    2 * (self.max_step + 1) * len(self.subscriptions_by_topic):
                return self.drops.drop("episode over its message budget", f"episode {episode}, {resolved}")
            self.last_activity = time.monotonic()
            self.seen[episode][resolved].add(step)
            if keep_fn is None or keep_fn(value, episode, step):
                self.messages[episode].append((resolved, typename, time.time_ns(), data))
            if self.timing.enabled:
                self.timing.mark(f"recorder received {topic}", key, received)
                self.timing.add("recorder callbacks", key, now_ns() - received)

        self.subscriptions_by_topic[resolved] = self.create_subscription(
            pytype, topic, guard(callback, self.drops, f"internal error ({resolved})"), RECORDER_QOS, raw=True)

    def _admit(self, episode: int) -> bool:
        """Whether `episode` is kept: one already kept, or a new one within MAX_EPISODES_KEPT."""
        kept = set(self.seen)
        if episode in kept or len(kept) < MAX_EPISODES_KEPT:
            return True
        largest = max(kept)
        if episode > largest:
            self.drops.drop("foreign episode", f"episode {episode} while keeping {sorted(kept)}")
            return False
        self.drops.drop("foreign episode", f"episode {largest} evicted by episode {episode}")
        for store in (self.messages, self.rewards, self.frame_sha256, self.seen):
            store.pop(largest, None)
        return True

    def connected(self) -> bool:
        """Every recorded topic has a matched publisher (so nothing is missed from the start)."""
        return all(sub.get_publisher_count() > 0 for sub in self.subscriptions_by_topic.values())

    def _keep_reward(self, reward: dict, episode: int, step: int) -> bool:
        self.rewards[episode][step] = reward
        return True

    def _keep_image(self, camera: str, pixels, episode: int, step: int) -> bool:
        """`pixels`: the image's data bytes (bytes or a memoryview of the message's bytes)."""
        self.frame_sha256[episode][camera][step] = hashlib.sha256(pixels).hexdigest()
        return self.image_mode == "all" or (self.image_mode == "every_k" and step % self.every_k == 0)

    def missing(self, episode: int, steps: int) -> Dict[str, list]:
        """topic -> steps not yet seen (observations 0..steps, images of the rendered ones,
        commands 0..steps-1)."""
        out = {}
        for topic in self.subscriptions_by_topic:
            want = steps if topic.endswith("joint_command") else steps + 1
            period = self.image_period_steps if topic in self._camera_topics else 1
            lacking = sorted(set(range(0, want, period)) - self.seen[episode][topic])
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

    def clear(self, episode_floor: Optional[int] = None) -> None:
        """Forget everything (a discarded attempt); with `episode_floor` (the nodes were
        restarted, the new sim counts from there), drop from now on every message of an
        episode below it: the killed nodes' late messages."""
        for store in (self.messages, self.rewards, self.frame_sha256, self.seen):
            store.clear()
        if episode_floor is not None:
            self.episode_floor = max(self.episode_floor, int(episode_floor))

    def discard_before(self, episode: int) -> None:
        for store in (self.messages, self.rewards, self.frame_sha256, self.seen):
            for old in [e for e in list(store) if e < episode]:
                store.pop(old, None)


# ------------------------------------------------------------- readers: (from_bytes, from_msg)
def _reward_read(values):
    reward = stamps.reward_from_values(values)
    return (None, None) if reward is None else ((reward["episode"], reward["step"]), reward)


def _unless_none(value, read):
    return None if value is None else read(value)


_JOINT_STATE = (lambda data: _unless_none(cdr.joint_state_key(data), lambda r: (r[0], None)),
                lambda msg: (messages.header_key(msg), None))
_IMAGE = (cdr.image_key_and_pixels, lambda msg: (messages.header_key(msg), bytes(msg.data)))
_REWARD = (lambda data: _unless_none(cdr.int32_multiarray_data(data), _reward_read),
           lambda msg: _reward_read(msg.data))
_SIM_STATE = (lambda data: _unless_none(cdr.float64_multiarray_data(data), lambda v: (stamps.key_from_values(v), None)),
              lambda msg: (stamps.key_from_values(msg.data), None))
