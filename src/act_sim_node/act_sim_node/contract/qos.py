"""QoS profiles of the interface contract (docs/interfaces.md) as rclpy profiles, built from
the plain data of `profiles.py` (which says what each is for); imports only rclpy.qos."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import profiles


def to_qos_profile(spec: profiles.QosSpec) -> QoSProfile:
    """The rclpy profile of a `profiles.QosSpec`."""
    return QoSProfile(history=HistoryPolicy[spec.history.upper()], depth=spec.depth,
                      reliability=ReliabilityPolicy[spec.reliability.upper()],
                      durability=DurabilityPolicy[spec.durability.upper()])


#: Observations are latched: a late subscriber gets the current one at once.
OBSERVATION_QOS = to_qos_profile(profiles.OBSERVATION)
#: For controllers that answer each observation (policy nodes, SimClient): the same
#: reliability and durability, but a reader queue deeper than the writers' 1. On a keyless
#: topic the reader's history is shared by all its writers, so with depth 1 a message from a
#: second publisher on the same topic (a stray or hostile one) that arrives together with the
#: sim's - as latched messages do at discovery - can evict the sim's observation before it is
#: taken, and the lockstep then waits forever for a step it will never see again.
CONTROLLER_QOS = to_qos_profile(profiles.CONTROLLER)
#: Commands are kept too (so one sent before discovery completes is still delivered), 100
#: deep so that a burst is not collapsed to its last message (every command gets a verdict)
#: and a briefly stalled observer (the recorder) can still be re-sent what it missed.
COMMAND_QOS = to_qos_profile(profiles.COMMAND)
CLOCK_QOS = to_qos_profile(profiles.CLOCK)
#: For passive observers that must see every message (the recorder): same reliability and
#: durability as OBSERVATION_QOS, but a deep reader queue so that a slow reader does not
#: lose samples it has not taken yet.
RECORDER_QOS = to_qos_profile(profiles.RECORDER)
