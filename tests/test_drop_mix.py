"""A mix of rejected commands of both severities cannot end the sim (the issue: a stale command
(logged as a warning) and then a command after the episode finished (an error) ended the sim
with `Logger severity cannot be changed between calls.`).

rclpy's RcutilsLogger keeps per-call-site state, keyed by the first frame outside rclpy, and
raises ValueError when one call site logs at a second severity. The sim's two DropLogs (errors
for rejections, warnings for stale commands) share the node's logger, so they must not log
from one line (contract/drops.py).

The real sim runs in its own process. A publisher in this process (a ROS context and DDS
participant of its own) floods it, interleaved, with hundreds each of stale, not-awaited,
after-finished and malformed commands (wrong length, NaN, wrong names, keys that do not parse),
a stale one first. The same publisher answers every step between its bursts, so the sim steps
through several episodes; since one writer's messages arrive in order, each observation tells
that the burst before it was handled, and a burst never overflows the sim's 100-deep reader
queue, so every message is counted. Each observation must equal an in-process core driven by
the good commands only. Then a well-behaved controller (SimClient) runs one more episode to its
end, and at shutdown the sim's summary counts every kind with nothing `internal`.
"""
import json
import re

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState

from act_sim_node.client import SimClient
from act_sim_node.contract import messages
from act_sim_node.contract.qos import COMMAND_QOS
from act_sim_node.core.config import SimConfig
from act_sim_node.core.constants import JOINT_NAMES
from act_sim_node.core.poses import sample_initial_pose
from act_sim_node.core.sim import AlohaSim
from nodeproc import NodeProcess, wait_for

H, W, STEPS, POSE_SEED = 24, 32, 4, 3
#: Episode ids below this one are stale from the sim's first observation on.
FIRST_EPISODE = 5
SIM_PARAMS = {"image_height_px": H, "image_width_px": W, "episode_length_steps": STEPS,
              "cameras": "[top]", "pose_seed": POSE_SEED, "first_episode_id": FIRST_EPISODE}
#: Episodes driven through bursts by the test's publisher, then one by the SimClient.
FLOODED_EPISODES = 10
#: Per step of a running episode: stale and not-awaited commands (each), malformed ones. With
#: the finished-episode burst that may still be queued: 42 + 31 < the sim's 100-deep queue.
PER_STEP, MALFORMED_PER_STEP = 9, 12
#: Per finished episode (awaiting step STEPS): commands for that step, and of each other kind.
PER_FINISHED, OTHERS_WHEN_FINISHED = 30, 4
BUDGET_S = 30   # per awaited observation; generous for a busy machine, a pass takes well under 1 s


def good_command(step):
    base = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.5] * 2)
    return base + 0.15 * np.sin(0.2 * step + np.arange(14))


def command(episode, step, position, frame_id=None, names=None):
    """A joint command keyed (episode, step) unless `frame_id` replaces its frame id."""
    msg = messages.command_msg(episode, step, position)
    if frame_id is not None:
        msg.header.frame_id = frame_id
    if names is not None:
        msg.name = names
    return msg


class Flood:
    """The hostile commands, each with the kind the sim must count it as; `sent` counts them."""

    def __init__(self, seed=0):
        self.rng = np.random.default_rng(seed)
        self.sent = {}

    def _valid(self):
        """A valid 14-vector that would visibly move the arms if the sim applied it."""
        return good_command(0) + self.rng.uniform(0.2, 0.4, 14)

    def stale(self, episode, step):
        """An earlier step of this episode or any step of an earlier one."""
        if step > 0 and self.rng.random() < 0.5:
            return command(episode, int(self.rng.integers(0, step)), self._valid())
        return command(int(self.rng.integers(0, episode)), int(self.rng.integers(0, STEPS + 1)), self._valid())

    def not_awaited(self, episode, step, finished):
        """A later step, a step beyond the episode, or a later episode (when the episode is
        finished only episodes >= episode + 2: the reset that follows makes episode + 1
        awaited and the earlier keys stale)."""
        choice = 0 if finished else int(self.rng.integers(0, 3))
        if choice == 0:
            return command(episode + int(self.rng.integers(2, 60)), int(self.rng.integers(0, STEPS + 1)),
                           self._valid())
        if choice == 1:
            return command(episode, step + int(self.rng.integers(1, 4)), self._valid())
        return command(episode, 10**6, self._valid())

    def unparsable(self, episode, step):
        """A frame id that is no episode, or the awaited frame id with a stamp that is no step."""
        frame_id = str(self.rng.choice(["episode_07", "episode_-1", "episode_", "EPISODE_1", "map", "",
                                        "episode_" + "9" * 40, "episode_\u0663", "stamp"]))
        if frame_id != "stamp":
            return command(episode, step, self._valid(), frame_id=frame_id)
        msg = command(episode, step, self._valid())
        msg.header.stamp = Time(sec=0, nanosec=20_000_000 * step + int(self.rng.integers(1, 20_000_000)))
        return msg

    def bad_command(self, episode, step, variant):
        """For the awaited key: (message, kind while the episode runs)."""
        if variant == 0:   # wrong length
            return command(episode, step, list(good_command(step))[:int(self.rng.choice([0, 13]))]
                           + [0.0] * int(self.rng.choice([0, 2]))), "positions"
        if variant == 1:   # not finite
            bad = good_command(step)
            bad[int(self.rng.integers(0, 14))] = self.rng.choice([np.nan, np.inf, -np.inf])
            return command(episode, step, bad), "positions"
        names = list(reversed(JOINT_NAMES)) if self.rng.random() < 0.5 else ["left_waist"]
        return command(episode, step, self._valid(), names=names), "names"

    def _shuffled(self, burst):
        return [burst[i] for i in self.rng.permutation(len(burst))]

    def running_burst(self, episode, step):
        """For a sim awaiting (episode, step) of a running episode."""
        burst = []
        for _ in range(PER_STEP):
            burst += [(self.stale(episode, step), "stale"),
                      (self.not_awaited(episode, step, finished=False), "not awaited")]
        for i in range(MALFORMED_PER_STEP):
            burst.append(self.bad_command(episode, step, i % 4) if i % 4 < 3
                         else (self.unparsable(episode, step), "unparsable key"))
        return self._shuffled(burst)

    def finished_burst(self, episode):
        """For a sim whose episode has finished (awaiting step STEPS, which it will not apply):
        commands for that step, valid or not (the finished check comes first), and others."""
        burst = []
        for i in range(PER_FINISHED):
            msg = self.bad_command(episode, STEPS, i % 3)[0] if i % 2 else command(episode, STEPS, self._valid())
            burst.append((msg, "finished"))
        for _ in range(OTHERS_WHEN_FINISHED):
            burst += [(self.stale(episode, STEPS), "stale"),
                      (self.not_awaited(episode, STEPS, finished=True), "not awaited"),
                      (self.unparsable(episode, STEPS), "unparsable key")]
        return self._shuffled(burst)

    def publish(self, pub, burst):
        for msg, kind in burst:
            pub.publish(msg)
            self.sent[kind] = self.sent.get(kind, 0) + 1


@pytest.fixture
def rig(tmp_path, ros_context):
    sim = NodeProcess("act_sim_node", "sim", SIM_PARAMS, tmp_path / "sim.log")
    client = SimClient(name="drop_mix_client", cameras=("top",))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("drop_mix_flood", context=context)
    pub = node.create_publisher(JointState, "joint_command", COMMAND_QOS)
    try:
        yield sim, client, pub
    finally:
        sim.stop()
        client.close()
        node.destroy_node()
        context.shutdown()


def _log_tail(sim, n=4000):
    return f"sim exit code {sim.proc.poll()}; its log ends:\n{sim.log()[-n:]}"


def test_sim_survives_a_mix_of_rejected_commands_of_both_severities(rig):
    sim, client, pub = rig

    def alive():
        return sim.proc.poll() is None

    def await_state(episode, step):
        """The sim_state of (episode, step) once it, its joint states and reward arrived."""
        key = (episode, step)
        arrived = wait_for(lambda: (key in client.states and key in client.joint_states and key in client.rewards)
                           or not alive(), BUDGET_S, client.spin)
        assert arrived and alive(), f"no observation {key} from the sim\n{_log_tail(sim)}"
        return client.states[key]

    def reset(episode):
        # The burst for the finished episode all arrived first, so that the sim handles it
        # before the reset (the summary check below tolerates the other order).
        assert pub.wait_for_all_acked(Duration(seconds=BUDGET_S)), _log_tail(sim)
        reply = client.reset()
        assert reply.success and json.loads(reply.message)["episode"] == episode, reply.message

    assert wait_for(lambda: pub.get_subscription_count() >= 1 or not alive(), 60, client.spin), _log_tail(sim)
    pose = sample_initial_pose("transfer_cube", np.random.default_rng(POSE_SEED))
    core = AlohaSim(SimConfig(cameras=[], episode_length_steps=STEPS))
    flood = Flood()
    for n in range(FLOODED_EPISODES + 1):
        episode, well_behaved = FIRST_EPISODE + n, n == FLOODED_EPISODES
        if n:
            reset(episode)
        core.reset(pose)
        for step in range(STEPS):
            np.testing.assert_array_equal(await_state(episode, step), core.full_state(),
                                          err_msg=f"episode {episode} step {step}: a rejected command was applied")
            assert client.rewards[(episode, step)]["done"] == 0
            if well_behaved:   # the controller alone, through its own publisher
                client.send(episode, step, good_command(step))
            else:
                burst = flood.running_burst(episode, step)
                if n == 0 and step == 0:   # the order: a warning first, then errors
                    burst.insert(0, (flood.stale(episode, step), "stale"))
                # The good answer last: when the next observation arrives, the burst was handled.
                flood.publish(pub, burst + [(command(episode, step, good_command(step)), "applied")])
            core.step(good_command(step))
        np.testing.assert_array_equal(await_state(episode, STEPS), core.full_state())
        assert client.rewards[(episode, STEPS)]["done"] == 1
        assert wait_for(lambda e=episode: all(("top", e, k) in client.images for k in range(STEPS + 1)),
                        BUDGET_S, client.spin), _log_tail(sim)
        if not well_behaved:
            flood.publish(pub, flood.finished_burst(episode))
    assert alive(), _log_tail(sim)
    sent = {kind: n for kind, n in flood.sent.items() if kind != "applied"}
    assert flood.sent["applied"] == FLOODED_EPISODES * STEPS
    assert len(sent) == 6 and min(sent.values()) >= 100, sent

    sim.stop()
    log = sim.log()
    assert sim.proc.returncode == 0, _log_tail(sim)
    assert "internal" not in log and "Exception" not in log and "Traceback" not in log, _log_tail(sim)
    # Both severities were logged, each kind at 1, 10, 100, ... with its count.
    assert re.search(r"\[WARN\].*command ignored: stale.*\[stale: 1 so far", log), _log_tail(sim)
    assert re.search(r"\[WARN\].*\[stale: 100 so far", log), _log_tail(sim)
    for kind in ("finished", "not awaited", "positions", "names", "unparsable key"):
        assert re.search(rf"\[ERROR\].*command rejected: {kind}.*\[{kind}: 1 so far", log), (kind, _log_tail(sim))
        assert re.search(rf"\[ERROR\].*\[{kind}: 100 so far", log), (kind, _log_tail(sim))
    # The shutdown summary counts every command sent (none lost, none applied). A command for
    # a finished episode that the sim handles only after the next reset is stale instead.
    summary = re.search(r"commands not applied: (.*); stale: (.*)", log)
    assert summary, _log_tail(sim)
    counts = {}
    for part in summary.group(1).split(", ") + summary.group(2).split(", "):
        kind, value = part.rsplit("=", 1)
        counts[kind] = int(value)
    assert set(counts) == set(sent), (counts, sent)
    for kind in ("not awaited", "positions", "names", "unparsable key"):
        assert counts[kind] == sent[kind], (kind, counts, sent)
    assert counts["stale"] + counts["finished"] == sent["stale"] + sent["finished"], (counts, sent)
