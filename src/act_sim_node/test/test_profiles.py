"""The contract's QoS profiles as data (contract/profiles.py) and as rclpy builds them (qos.py)."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from act_sim_node.contract import profiles, qos


def test_rclpy_profiles_are_the_data_ones():
    expected = {"OBSERVATION_QOS": (1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
                "CONTROLLER_QOS": (10, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
                "COMMAND_QOS": (100, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
                "CLOCK_QOS": (1, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE),
                "RECORDER_QOS": (2000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)}
    for name, (depth, reliability, durability) in expected.items():
        profile = getattr(qos, name)
        assert (profile.depth, profile.reliability, profile.durability, profile.history) == \
            (depth, reliability, durability, HistoryPolicy.KEEP_LAST), name


def test_offered_profile_of_each_contract_topic():
    assert profiles.offered_profile("/joint_states") is profiles.OBSERVATION
    assert profiles.offered_profile("/camera/left_wrist/image_raw") is profiles.OBSERVATION
    assert profiles.offered_profile("/joint_command") is profiles.COMMAND
    assert profiles.offered_profile("/clock") is profiles.CLOCK
    for foreign in ("/camera//image_raw", "/camera/top/image_raw/x", "camera/top/image_raw", "/tf", ""):
        assert profiles.offered_profile(foreign) is None, foreign
