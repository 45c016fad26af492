"""The QoS profiles of the interface contract as plain data (no ROS), and which one the
contract's publishers offer on each topic.

`qos.py` builds the rclpy profiles from these; the bag writer (ROS-free) stores a topic's
offered profile in a bag's metadata, as `ros2 bag record` does, so that `ros2 bag play`
re-offers it (a played-back observation is latched as the sim's is).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class QosSpec:
    """One profile: history depth (messages kept per writer / reader) and policies, named as
    ROS 2 names them (`rclpy.qos.*Policy` members, lower case). Deadline, lifespan and
    liveliness lease are ROS's defaults (infinite); liveliness is automatic."""

    depth: int
    reliability: str = "reliable"           # or "best_effort"
    durability: str = "transient_local"     # or "volatile"
    history: str = "keep_last"


#: Observations are latched: a late subscriber gets the current one at once.
OBSERVATION = QosSpec(depth=1)
#: Controllers' reader queue (see qos.CONTROLLER_QOS for why it is deeper than the writers').
CONTROLLER = QosSpec(depth=10)
#: Commands: kept, and 100 deep so that a burst keeps every command.
COMMAND = QosSpec(depth=100)
CLOCK = QosSpec(depth=1, reliability="best_effort", durability="volatile")
#: The recorder's reader queue: deep, so that a slow reader loses nothing.
RECORDER = QosSpec(depth=2000)

#: The contract's topics (absolute names under the root namespace) -> the profile their
#: publisher offers. Camera topics are `/camera/<name>/image_raw`.
OFFERED = {
    "/joint_states": OBSERVATION,
    "/reward": OBSERVATION,
    "/sim_state": OBSERVATION,
    "/joint_command": COMMAND,
    "/clock": CLOCK,
}


def offered_profile(topic: str) -> Optional[QosSpec]:
    """The profile the contract's publisher of `topic` offers; None for a topic not in it."""
    if topic in OFFERED:
        return OFFERED[topic]
    parts = topic.split("/")
    if len(parts) == 4 and parts[0] == "" and parts[1] == "camera" and parts[2] and parts[3] == "image_raw":
        return OBSERVATION
    return None
