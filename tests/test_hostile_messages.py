"""Hostile and foreign ROS messages (issue 10): real sim, scripted-policy and recorder nodes drop
each one with a logged, counted reason, stay alive, and a normal episode then still succeeds.

The hostile publishers live in this test process in a ROS context of their own; the sim and
the policy are real node processes, the recorder a real node in this process (as in the runner).
"""
import json
import pathlib
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray

from act_eval_orchestrator.recorder import EpisodeRecorder
from act_policy_node.lockstep import (MAX_OUTSIDE_KEYS, PENDING_WINDOW_STEPS, RESYNC_AFTER_S,
                                     LockstepController)
from act_sim_node.client import SimClient
from act_sim_node.contract import messages
from act_sim_node.contract.qos import COMMAND_QOS
from nodeproc import NodeProcess, wait_for

STEPS = 400  # Transfer Cube's length: the scripted policy reaches reward 4 at its end
SIM_PARAMS = {"cameras": "['']", "episode_length_steps": STEPS, "pose_seed": 0}
HOSTILE_FRAME_IDS = ["episode_" + "9" * 5000, "episode_\u0663", "episode_\u00b2", "episode_-1", "episode_07"]


def _context_node(name):
    context = rclpy.Context()
    rclpy.init(context=context)
    return Node(name, context=context), context


class Rig:
    """The sim process, a SimClient, a recorder in a context of its own, and a hostile node."""

    def __init__(self, folder: pathlib.Path):
        self.folder = folder
        self.sim = NodeProcess("act_sim_node", "sim", SIM_PARAMS, folder / "sim.log")
        self.policy = None
        self.client = SimClient(name="hostile_test_client", cameras=())
        self.recorder_context = rclpy.Context()
        rclpy.init(context=self.recorder_context)
        self.recorder = EpisodeRecorder([], image_mode="none", context=self.recorder_context, max_step=STEPS)
        self.executor = SingleThreadedExecutor(context=self.recorder_context)
        self.executor.add_node(self.recorder)
        self.hostile, self.hostile_context = _context_node("hostile")
        # Reliable, transient local and 100 deep: matches every reader, and a burst reaches
        # each of them whole.
        self.pubs = {topic: self.hostile.create_publisher(msg_type, topic, COMMAND_QOS) for topic, msg_type in
                     (("joint_command", JointState), ("joint_states", JointState),
                      ("reward", Int32MultiArray), ("sim_state", Float64MultiArray))}

    def spin(self, period=0.02):
        self.client.spin(period)
        # The recorder takes one message per spin_once: drain up to 200 (an idle call costs
        # microseconds), so that it keeps up with the sim on a busy machine, where a writer
        # that holds only its last sample would otherwise overwrite what it has not taken.
        for _ in range(200):
            self.executor.spin_once(timeout_sec=0)

    def matched(self, topic, n):
        """Wait until `n` readers (sim/policy, recorder, client) matched the hostile `topic`."""
        assert wait_for(lambda: self.pubs[topic].get_subscription_count() >= n, 20, self.spin), topic

    def start_policy(self):
        self.policy = NodeProcess("act_policy_node", "scripted_policy", {"episode_length_steps": STEPS},
                                  self.folder / "policy.log")

    def alive(self):
        return self.sim.proc.poll() is None and (self.policy is None or self.policy.proc.poll() is None)

    def normal_episode(self, timeout=60):
        """Reset and let the scripted policy drive one episode; it must reach reward 4 and be
        recorded completely. Returns the episode id."""
        reply = self.client.reset()
        assert reply.success, reply.message
        episode = json.loads(reply.message)["episode"]
        self.recorder.discard_before(episode)   # as the runner does
        assert wait_for(lambda: (episode, STEPS) in self.client.rewards, timeout, self.spin), \
            f"episode {episode} did not finish\n{self.policy.log()[-3000:]}"
        final = self.client.rewards[(episode, STEPS)]
        assert final["done"] == 1 and final["max_reward"] == 4, final
        assert wait_for(lambda: self.recorder.finished(episode, STEPS), 10, self.spin), \
            self.recorder.missing(episode, STEPS)
        self.recorder.take(episode)
        return episode

    def close(self):
        for proc in (self.policy, self.sim):
            if proc is not None:
                proc.stop()
        self.client.close()
        self.recorder.destroy_node()
        self.hostile.destroy_node()
        for context in (self.recorder_context, self.hostile_context):
            context.shutdown()


@pytest.fixture(scope="module")
def rig(tmp_path_factory, ros_context):
    rig = Rig(tmp_path_factory.mktemp("hostile"))
    try:
        assert rig.client.wait_obs(0, 0, timeout=60) is not None, rig.sim.log()
        yield rig
    finally:
        rig.close()


@pytest.fixture(scope="module")
def driven(rig):
    """The rig with the scripted policy running; it has driven episode 0 to its end."""
    rig.start_policy()
    assert wait_for(lambda: (0, STEPS) in rig.client.rewards, 90, rig.spin), rig.policy.log()
    return rig


def _command(frame_id, sec=0, nanosec=0):
    msg = messages.command_msg(0, 0, np.zeros(14))
    msg.header.frame_id, msg.header.stamp = frame_id, Time(sec=sec, nanosec=nanosec)
    return msg


def test_sim_drops_commands_with_unparsable_keys_and_keeps_waiting(rig):
    rig.matched("joint_command", 2)   # the sim and the recorder
    for frame_id in HOSTILE_FRAME_IDS:
        rig.pubs["joint_command"].publish(_command(frame_id))
    rig.pubs["joint_command"].publish(_command("episode_0", sec=-1))          # negative stamp
    rig.pubs["joint_command"].publish(_command("episode_0", sec=2**31 - 1))   # beyond MAX_STEP
    rig.pubs["joint_command"].publish(_command("episode_0", sec=1000))        # a far future step
    empty = _command("episode_0")
    empty.position = []
    rig.pubs["joint_command"].publish(empty)
    assert wait_for(lambda: "[positions: 1 so far" in rig.sim.log(), 10, rig.spin), rig.sim.log()
    log = rig.sim.log()
    assert rig.alive(), log
    assert "command rejected: unparsable key" in log and "[unparsable key: 1 so far" in log
    assert "command rejected: not awaited" in log     # step 50000 parses but is not awaited
    assert (0, 1) not in rig.client.joint_states      # nothing was applied
    assert rig.recorder.drops.counts["malformed /joint_command"] >= 1 and rig.alive()


def test_empty_reward_and_sim_state_are_dropped_by_policy_and_recorder(driven):
    rig = driven
    for topic in ("reward", "sim_state"):
        rig.matched(topic, 3)
    rig.pubs["reward"].publish(Int32MultiArray(data=[]))
    rig.pubs["sim_state"].publish(Float64MultiArray(data=[]))
    rig.pubs["reward"].publish(Int32MultiArray(data=[1, 0, 0, 0]))             # 4 values
    rig.pubs["sim_state"].publish(Float64MultiArray(data=[float("nan"), 0.0, 1.0]))
    assert wait_for(lambda: "ignored malformed sim_state" in rig.policy.log()
                    and "ignored malformed reward" in rig.policy.log(), 10, rig.spin), rig.policy.log()
    assert wait_for(lambda: rig.recorder.drops.counts["malformed /sim_state"] >= 2
                    and rig.recorder.drops.counts["malformed /reward"] >= 2, 10, rig.spin)
    assert wait_for(lambda: rig.client.malformed.get("reward", 0) >= 2, 5, rig.spin), rig.client.malformed
    assert rig.alive(), rig.policy.log()
    rig.normal_episode()
    assert rig.alive()


def test_long_and_non_ascii_frame_ids_on_observations_are_dropped(driven):
    rig = driven
    rig.matched("joint_states", 3)
    for frame_id in HOSTILE_FRAME_IDS:
        msg = messages.joint_state_msg(1, 0, np.zeros(14), np.zeros(14), np.zeros(14))
        msg.header.frame_id = frame_id
        rig.pubs["joint_states"].publish(msg)
    assert wait_for(lambda: "[malformed joint_states: 1 so far" in rig.policy.log(), 10, rig.spin), \
        rig.policy.log()
    assert wait_for(lambda: rig.recorder.drops.counts["malformed /joint_states"] >= len(HOSTILE_FRAME_IDS),
                    10, rig.spin)
    assert rig.alive(), rig.policy.log()
    rig.normal_episode()


def test_a_foreign_complete_observation_does_not_wedge_the_next_episode(driven):
    rig = driven
    for topic in ("joint_states", "reward", "sim_state"):
        rig.matched(topic, 3)
    last = max(k for k in rig.client.states if k[1] == 0)
    foreign = 999_999
    rig.pubs["sim_state"].publish(messages.sim_state_msg(foreign, 0, rig.client.states[last]))
    rig.pubs["reward"].publish(messages.reward_msg(foreign, 0, 0, 0, False))
    rig.pubs["joint_states"].publish(messages.joint_state_msg(foreign, 0, *([np.zeros(14)] * 3)))
    # The policy follows the sim's finished episode, so the foreign one is dropped, kept aside,
    # and (the sim being idle) followed after the quiet time; the sim rejects its answer.
    assert wait_for(lambda: f"following episode {foreign} step 0" in rig.policy.log(), 10, rig.spin), \
        rig.policy.log()
    assert "ignored foreign episode" in rig.policy.log()
    assert wait_for(lambda: "command rejected: not awaited" in rig.sim.log(), 5, rig.spin)
    # The next real episode is not wedged: its step 0 is kept aside too and followed.
    episode = rig.normal_episode()
    assert f"following episode {episode} step 0" in rig.policy.log()
    assert rig.alive()


def test_an_answer_to_the_final_observation_is_not_recorded(driven):
    """A controller that answers every observation, the last one too: the sim rejects that
    command as `finished`, and the recorder drops it (counted), so the bag holds commands
    0..T-1 only and the audit agrees with the sim."""
    rig = driven
    rig.matched("joint_command", 2)   # the sim and the recorder
    episode = rig.normal_episode()
    kind = "command after the last step"
    before = rig.recorder.drops.counts[kind]
    rig.pubs["joint_command"].publish(messages.command_msg(episode, STEPS, np.zeros(14)))
    assert wait_for(lambda: rig.recorder.drops.counts[kind] == before + 1, 10, rig.spin), rig.recorder.drops.counts
    assert STEPS not in rig.recorder.seen.get(episode, {}).get(rig.recorder.resolve_topic_name("joint_command"), set())
    assert wait_for(lambda: "command rejected: finished" in rig.sim.log(), 10, rig.spin), rig.sim.log()
    assert rig.alive()
    rig.normal_episode()


def _rss_kb(pid):
    for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def test_a_flood_of_far_future_keys_keeps_the_policy_memory_bounded(driven):
    rig = driven
    rig.matched("sim_state", 3)
    before = _rss_kb(rig.policy.proc.pid)
    state = np.zeros(10_000)                    # 80 kB per message
    n = 600                                     # the old code kept all: +48 MB
    for k in range(1, n + 1):
        rig.pubs["sim_state"].publish(messages.sim_state_msg(999_998, k, state))
        time.sleep(0.002)   # a pace the policy's 10-deep reader queue keeps up with
    assert wait_for(lambda: "[foreign episode: 100 so far" in rig.policy.log(), 20, rig.spin), rig.policy.log()
    rig.spin(1.0)
    grown_mb = (_rss_kb(rig.policy.proc.pid) - before) / 1024
    assert grown_mb < 20, f"policy RSS grew {grown_mb:.0f} MB"
    assert rig.recorder.drops.counts["step beyond the episode"] > 0
    assert rig.alive()
    rig.normal_episode()


# ------------------------------------------------------------------ in-process, no sim needed
def test_contract_parsers_are_total_and_bounded():
    from act_sim_node.contract import stamps

    for bad in ["episode_" + "9" * 5000, "episode_\u0663", "episode_\u00b2", "episode_-1", "episode_07",
                "episode_", "episode_2147483648", "map", "", None, 7, b"episode_1"]:
        assert stamps.episode_from_frame_id(bad) is None, bad
    assert stamps.episode_from_frame_id("episode_2147483647") == 2**31 - 1
    assert [stamps.step_from_stamp(*s) for s in [(0, 0), (1, 20_000_000), (-1, 0), (0, 10**9), (0, 1),
                                                 (2**31 - 1, 0), (10**30, 0), (0.0, 0), (None, 0)]] == \
        [0, 51, None, None, None, None, None, None, None]
    for k in (0, 1, 49, 50, 12345):
        assert stamps.step_from_stamp(*stamps.stamp_of_step(k)) == k
    assert [stamps.key_from_values(v) for v in [[], [1.0], [1.0, 2.0, 9], [1.5, 2], [float("nan"), 0],
                                                [1e300, 0], [-1, 0], [True, 0], 5, None]] == \
        [None, None, (1, 2)] + [None] * 7
    assert stamps.reward_from_values([3, 4, 2, 4, 1]) == dict(episode=3, step=4, reward=2, max_reward=4, done=1)
    assert [stamps.reward_from_values(v) for v in [[], [3, 4, 2, 4], [3, 4, 2, 4, 2], [3, 4, -2, 4, 0]]] == [None] * 4


class _Controller(LockstepController):
    """A real LockstepController whose policy records what it was asked (and can fail)."""

    def __init__(self):
        super().__init__("rule_controller", cameras=["top"])
        self.asked, self.resets, self.fail = [], 0, False

    def reset_episode(self):
        self.resets += 1

    def compute_command(self, episode, step, qpos, images, sim_state):
        if self.fail:
            raise IndexError("boom")
        self.asked.append((episode, step))
        return np.zeros(14)


def test_episode_rule_pending_window_and_resync(ros_context):
    node = _Controller()
    image, zeros = np.zeros((4, 6, 3), np.uint8), np.zeros(14)

    def observe(episode, step, done=False):
        node._on_image("top", messages.image_msg(episode, step, image))
        node._on_reward(messages.reward_msg(episode, step, 0, 0, done))
        node._on_joint_states(messages.joint_state_msg(episode, step, zeros, zeros, zeros))

    try:
        observe(5, 3)                       # joining a sim at episode 5 step 3: followed at once
        assert node.asked == [(5, 3)] and node.resets == 1
        observe(999_999, 0)                 # foreign: kept aside, not answered
        assert node.asked == [(5, 3)] and node.drops.counts["foreign episode"] == 3
        observe(5, 4)
        observe(5, 5 + PENDING_WINDOW_STEPS)  # beyond the window
        assert node.asked == [(5, 3), (5, 4)] and node.drops.counts["step beyond the window"] == 3
        observe(6, 0)                       # the next episode after a reset
        assert node.asked[-1] == (6, 0) and node.resets == 2 and not node._outside  # superseded
        for k in range(1, 2000):            # a flood of far-future keys
            node._on_image("top", messages.image_msg(999_999, k, image))
        assert len(node._pending) <= PENDING_WINDOW_STEPS + 1 and len(node._outside) <= MAX_OUTSIDE_KEYS
        assert node.drops.counts["foreign episode"] == 3 + 1999
        observe(0, 0)                       # a restarted sim: followed once episode 6 is quiet
        assert node.asked[-1] == (6, 0)
        node._progress_at -= 2 * RESYNC_AFTER_S
        node._outside[(0, 0)]["completed_at"] -= 2 * RESYNC_AFTER_S
        node._resync_if_quiet()
        assert node.asked[-1] == (0, 0) and node.resyncs == 1 and node.resets == 3
        node.fail = True                    # a failing policy: logged, counted, node goes on
        observe(0, 1)
        assert node.failures.counts["policy failed"] == 1 and node.asked[-1] == (0, 0)
        node.fail = False
        observe(0, 2)
        assert node.asked[-1] == (0, 2)
    finally:
        node.destroy_node()
