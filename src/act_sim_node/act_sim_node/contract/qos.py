"""QoS profiles of the interface contract (docs/interfaces.md); imports only rclpy.qos."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Observations are latched: a late subscriber gets the current one at once.
OBSERVATION_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: For controllers that answer each observation (policy nodes, SimClient): the same
#: reliability and durability, but a reader queue deeper than the writers' 1. On a keyless
#: topic the reader's history is shared by all its writers, so with depth 1 a message from a
#: second publisher on the same topic (a stray or hostile one) that arrives together with the
#: sim's - as latched messages do at discovery - can evict the sim's observation before it is
#: taken, and the lockstep then waits forever for a step it will never see again.
CONTROLLER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Commands are kept too (so one sent before discovery completes is still delivered), 100
#: deep so that a burst is not collapsed to its last message (every command gets a verdict)
#: and a briefly stalled observer (the recorder) can still be re-sent what it missed.
COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT)

#: For passive observers that must see every message (the recorder): same reliability and
#: durability as OBSERVATION_QOS, but a deep reader queue so that a slow reader does not
#: lose samples it has not taken yet.
RECORDER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
