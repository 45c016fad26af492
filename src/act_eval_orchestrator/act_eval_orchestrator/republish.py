"""`act-eval replay BAG --publish`: republish an episode bag's topics with their timing.

Before ROS starts, the bag passes the audit's guards (`core/replay.py` `check_publishable`):
episode.json, metadata.yaml and the .mcap are regular files (a FIFO is refused unopened), the
storage is one uncompressed MCAP as the harness writes it (nothing is inflated, in memory or in
TMPDIR), and every message deserializes and carries a step of the contract; otherwise a
ValueError of one line and nothing is published. Every message is then published as the
serialized CDR bytes stored in the bag (rclpy publishes `bytes` as they are), on its recorded
topic and with its recorded type, at the recorded log-time offsets divided by `rate`, with no
wait between two messages longer than `max_gap_s` (longer gaps are shortened and counted), for
RViz, Foxglove or `ros2 topic echo`. Only the bag's known message types are published (nothing
named in a bag is imported); other topics are skipped with a warning. Publishers are reliable
and transient local (depth 10), like the sim's observations, so a viewer that joins late still
gets the latest message of each topic. SIGTERM raises `Terminated` (SIGINT KeyboardInterrupt)
in the main thread; either way the node is destroyed and the ROS context shut down, which
removes the participant's Fast DDS shared-memory segments from /dev/shm.
"""
from __future__ import annotations

import contextlib
import math
import pathlib
import signal
import threading
import time
from typing import Any, Dict

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray, String

from .core.bagfile import TYPESTORE
from .core.replay import check_publishable, playback_wait_s

#: The recorded types this republisher knows (bag type name -> rclpy message class).
KNOWN_TYPES = {"sensor_msgs/msg/JointState": JointState, "sensor_msgs/msg/Image": Image,
               "std_msgs/msg/Int32MultiArray": Int32MultiArray,
               "std_msgs/msg/Float64MultiArray": Float64MultiArray, "std_msgs/msg/String": String}
REPUBLISH_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
DEFAULT_MAX_GAP_S = 1.0   # s of playback: the longest wait between two messages


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived during `republish_bag` (an interrupt, like SIGINT's KeyboardInterrupt)."""


class BagRepublisher(Node):
    """Opens the bag and makes one publisher per known topic in __init__; `play()` publishes.

    Args:
        bag_dir: episode folder (episode.json + rosbag2 metadata.yaml + .mcap), already
            checked by `check_publishable`.
        rate: playback speed, 1.0 = the recorded timing, 2.0 = twice as fast.
        wait_for_subscribers_s: before playing, wait up to this long for a first subscriber
            (discovery takes a moment; 0 = start at once).
        max_gap_s: the longest wait between two consecutive messages, s of playback.
    """

    def __init__(self, bag_dir, rate: float = 1.0, wait_for_subscribers_s: float = 2.0,
                 max_gap_s: float = DEFAULT_MAX_GAP_S, context=None):
        super().__init__("act_eval_replay", context=context)
        from rosbags.rosbag2 import Reader

        self.bag_dir, self.rate, self.wait_s = pathlib.Path(bag_dir), float(rate), float(wait_for_subscribers_s)
        self.max_gap_s = float(max_gap_s)
        self.gaps_shortened = 0
        self.counts: Dict[str, int] = {}
        self.reader = Reader(self.bag_dir)
        try:
            self.reader.open()
        except Exception as exc:  # rosbags' errors for missing or corrupt files
            raise ValueError(f"{bag_dir}: unreadable bag ({' '.join(str(exc).split())})") from None
        self.publishers_by_topic = {}
        for conn in self.reader.connections:
            pytype = KNOWN_TYPES.get(conn.msgtype)
            if pytype is None:
                self.get_logger().warn(f"skipping {conn.topic}: type {conn.msgtype} not republished")
            elif conn.topic not in self.publishers_by_topic:
                self.publishers_by_topic[conn.topic] = self.create_publisher(pytype, conn.topic, REPUBLISH_QOS)

    def _wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.wait_s
        while time.monotonic() < deadline:
            if any(p.get_subscription_count() for p in self.publishers_by_topic.values()):
                # The others (one viewer, several topics) match about together, and the viewer's
                # side of the match completes a little later than ours: 0.2 s once lost the
                # first messages in a suite run (tests/test_audit.py).
                time.sleep(1.0)
                return
            time.sleep(0.05)
        if self.wait_s > 0:
            self.get_logger().warn(f"no subscriber within {self.wait_s:g} s; playing anyway (a late "
                                   f"subscriber gets only the last {REPUBLISH_QOS.depth} messages per topic)")

    def play(self) -> Dict[str, int]:
        """Publish every message at its recorded offset / rate, no wait longer than max_gap_s;
        returns {topic: count}. A message that no longer deserializes (the file changed since
        the check) stops the replay with a ValueError."""
        self._wait_for_subscribers()
        previous = None
        due = time.monotonic()
        conns = [c for c in self.reader.connections if c.topic in self.publishers_by_topic]
        for conn, timestamp, raw in self.reader.messages(connections=conns):
            if previous is not None:
                wait_s = playback_wait_s(timestamp - previous, self.rate, self.max_gap_s)
                if (timestamp - previous) / 1e9 / self.rate > self.max_gap_s:
                    if not self.gaps_shortened:
                        self.get_logger().warn(f"a gap of {(timestamp - previous) / 1e9:.3g} s between messages "
                                               f"shortened to {self.max_gap_s:g} s (--max-gap)")
                    self.gaps_shortened += 1
                due += wait_s
            previous = timestamp
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            try:
                TYPESTORE.deserialize_cdr(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001  (rosbags raises many types for bad bytes)
                raise ValueError(f"{self.bag_dir}: a {conn.topic} message no longer deserializes "
                                 f"({type(exc).__name__}); the bag changed during the replay") from None
            self.publishers_by_topic[conn.topic].publish(bytes(raw))
            self.counts[conn.topic] = self.counts.get(conn.topic, 0) + 1
        return dict(self.counts)

    def close(self) -> None:
        self.reader.close()


def check_settings(rate: float, wait_for_subscribers_s: float, max_gap_s: float) -> None:
    """ValueError (one line) for a playback setting that is not a finite number in range."""
    if not (rate > 0 and math.isfinite(rate)):
        raise ValueError(f"--rate must be a finite number > 0, got {rate}")
    if not (wait_for_subscribers_s >= 0 and math.isfinite(wait_for_subscribers_s)):
        raise ValueError(f"--wait-for-subscriber must be a finite number >= 0, got {wait_for_subscribers_s}")
    if not (max_gap_s >= 0 and math.isfinite(max_gap_s)):
        raise ValueError(f"--max-gap must be a finite number >= 0, got {max_gap_s}")


@contextlib.contextmanager
def _sigterm_raises_terminated():
    """SIGTERM raises `Terminated` in the main thread while inside (elsewhere: no change)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise Terminated(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _signals_ignored():
    """SIGINT and SIGTERM ignored while inside, so a second signal cannot cut a shutdown short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def republish_bag(bag_dir, rate: float = 1.0, wait_for_subscribers_s: float = 2.0,
                  linger_s: float = 1.0, max_gap_s: float = DEFAULT_MAX_GAP_S) -> Dict[str, Any]:
    """Republish one checked bag in a ROS context of its own; stays `linger_s` after the last
    message so reliable subscribers get everything.

    Returns {"counts": {topic: messages published}, "gaps_shortened": gaps over max_gap_s}.
    Raises ValueError (one line) for bad settings or a bag that fails `check_publishable`
    (before ROS starts), `Terminated` on SIGTERM and KeyboardInterrupt on SIGINT (after the
    node and the context are shut down).
    """
    check_settings(rate, wait_for_subscribers_s, max_gap_s)
    with _sigterm_raises_terminated():
        check_publishable(bag_dir)
        context = rclpy.Context()
        node = None
        try:
            rclpy.init(context=context)
            node = BagRepublisher(bag_dir, rate, wait_for_subscribers_s, max_gap_s, context=context)
            counts = node.play()
            time.sleep(linger_s)
            return {"counts": counts, "gaps_shortened": node.gaps_shortened}
        finally:
            with _signals_ignored():
                if node is not None:
                    node.close()
                    node.destroy_node()
                if context.ok():
                    context.shutdown()
