"""`act-eval replay BAG --publish`: republish an episode bag's topics with their timing.

Every message is published as the serialized CDR bytes stored in the bag (rclpy publishes
`bytes` as they are), on its recorded topic and with its recorded type, at the recorded
log-time offsets divided by `rate`, for RViz, Foxglove or `ros2 topic echo`. Only the bag's
known message types are published (nothing named in a bag is imported); other topics are
skipped with a warning. Publishers are reliable and transient local (depth 10), like the sim's
observations, so a viewer that joins late still gets the latest message of each topic.
"""
from __future__ import annotations

import pathlib
import time
from typing import Dict, Optional

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray, String

#: The recorded types this republisher knows (bag type name -> rclpy message class).
KNOWN_TYPES = {"sensor_msgs/msg/JointState": JointState, "sensor_msgs/msg/Image": Image,
               "std_msgs/msg/Int32MultiArray": Int32MultiArray,
               "std_msgs/msg/Float64MultiArray": Float64MultiArray, "std_msgs/msg/String": String}
REPUBLISH_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


class BagRepublisher(Node):
    """Opens the bag and makes one publisher per known topic in __init__; `play()` publishes.

    Args:
        bag_dir: rosbag2 folder (metadata.yaml + .mcap).
        rate: playback speed, 1.0 = the recorded timing, 2.0 = twice as fast.
        wait_for_subscribers_s: before playing, wait up to this long for a first subscriber
            (discovery takes a moment; 0 = start at once).
    """

    def __init__(self, bag_dir, rate: float = 1.0, wait_for_subscribers_s: float = 2.0, context=None):
        super().__init__("act_eval_replay", context=context)
        from rosbags.rosbag2 import Reader

        if not rate > 0:
            raise ValueError(f"--rate must be > 0, got {rate}")
        self.bag_dir, self.rate, self.wait_s = pathlib.Path(bag_dir), float(rate), float(wait_for_subscribers_s)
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
        """Publish every message at its recorded offset / rate; returns {topic: count}."""
        self._wait_for_subscribers()
        counts: Dict[str, int] = {}
        first: Optional[int] = None
        started = time.monotonic()
        conns = [c for c in self.reader.connections if c.topic in self.publishers_by_topic]
        for conn, timestamp, raw in self.reader.messages(connections=conns):
            first = timestamp if first is None else first
            delay = started + (timestamp - first) / 1e9 / self.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            self.publishers_by_topic[conn.topic].publish(bytes(raw))
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
        return counts

    def close(self) -> None:
        self.reader.close()


def republish_bag(bag_dir, rate: float = 1.0, wait_for_subscribers_s: float = 2.0,
                  linger_s: float = 1.0) -> Dict[str, int]:
    """Republish one bag in a ROS context of its own; returns {topic: messages published}.
    Stays `linger_s` after the last message so reliable subscribers get everything."""
    if not (pathlib.Path(bag_dir) / "metadata.yaml").is_file():
        raise ValueError(f"{bag_dir}: not a rosbag2 bag (no metadata.yaml)")
    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        node = BagRepublisher(bag_dir, rate, wait_for_subscribers_s, context=context)
        counts = node.play()
        time.sleep(linger_s)
        return counts
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if context.ok():
            context.shutdown()
