"""Hostile inputs: nothing loaded from a checkpoint, config or message executes code, and
malformed or oversized messages are refused without taking a node down."""
import json
import pickle
import re
import subprocess

import numpy as np
import pytest
from sensor_msgs.msg import Image

from act_sim_node.contract import messages as convert
from act_sim_node.client import SimClient
from act_policy_node.lockstep import LockstepController
from act_sim_node.core.constants import N_JOINTS
from act_sim_node.contract.qos import OBSERVATION_QOS
from nodeproc import ROOT, wait_for
from tiny_policy import train_tiny


class Payload:
    """Unpickling this would create the marker file."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_pickle_disguised_as_a_checkpoint_is_refused_without_running(tmp_path):
    marker = tmp_path / "pwned"
    stem = tmp_path / "evil"
    stem.with_suffix(".safetensors").write_bytes(pickle.dumps(Payload(str(marker))))
    stem.with_suffix(".json").write_text(json.dumps({"format": "act-checkpoint/1", "variant": "encoder"}))
    out = subprocess.run(["act-policy", "info", str(stem)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    node = subprocess.run(["ros2", "run", "act_policy_node", "policy", "--ros-args", "-p", f"checkpoint:={stem}"],
                          capture_output=True, text=True, timeout=120)
    assert node.returncode == 2 and "error" in node.stderr, node.stderr
    assert not marker.exists()


@pytest.mark.parametrize("value, cause", [
    ("0", r"num_threads must be an integer from 1 to 64, got 0"),
    ("100000", r"num_threads must be an integer from 1 to 64, got 100000"),   # not 100k torch threads
    ("two", r"num_threads"),                                                   # rclpy's type check
])
def test_a_bad_num_threads_stops_the_policy_node_with_one_line(tmp_path, value, cause):
    """`ros2 run act_policy_node policy -p num_threads:=0`: exit 2 and one line naming the
    parameter, before the checkpoint is loaded (an arm's num_threads is checked by the
    experiment config; this is the node's own guard, for a node started by hand)."""
    stem = tmp_path / "absent"   # never read: the parameter is refused first
    node = subprocess.run(["ros2", "run", "act_policy_node", "policy", "--ros-args", "-p", f"checkpoint:={stem}",
                           "-p", f"num_threads:={value}"], capture_output=True, text=True, timeout=120)
    lines = node.stderr.strip().splitlines()
    assert node.returncode == 2, node.stdout + node.stderr
    assert len(lines) == 1 and lines[0].startswith("policy: error: ") and re.search(cause, lines[0]), node.stderr


@pytest.mark.parametrize("value, cause", [
    ("max-autotune", r"^policy: error: parameter torch_compile must be one of \('eager', 'inductor_frozen'\), "
                     r"got 'max-autotune'$"),
    ("on", r"^policy: error: .*'torch_compile'.*BOOL"),      # YAML reads `on` as true: rclpy's type check
])
def test_a_bad_torch_compile_stops_the_policy_node_with_one_line(tmp_path, value, cause):
    """`-p torch_compile:=max-autotune`: exit 2 and one line naming the parameter (and the
    modes it takes), before the checkpoint is loaded."""
    node = subprocess.run(["ros2", "run", "act_policy_node", "policy", "--ros-args", "-p",
                           f"checkpoint:={tmp_path / 'absent'}", "-p", f"torch_compile:={value}"],
                          capture_output=True, text=True, timeout=120)
    lines = node.stderr.strip().splitlines()
    assert node.returncode == 2, node.stdout + node.stderr
    assert len(lines) == 1 and re.search(cause, lines[0]), node.stderr


@pytest.mark.parametrize("execution, value, cause", [
    # the tiny checkpoint's chunk is 5 steps: a chunked node queries at steps 0, 5, 10, ...
    ("chunked", "3", r"^policy: error: parameter image_period_steps=3: this policy queries every 5 step\(s\) "
                     r"\(chunked\), and would meet steps without images; use a divisor of 5$"),
    ("temporal_ensemble", "5", r"^policy: error: parameter image_period_steps=5: this policy queries every 1 step"),
    ("chunked", "0", r"^policy: error: parameter image_period_steps must be an integer >= 1, got 0$"),
])
def test_an_image_period_the_policy_cannot_serve_stops_the_node_with_one_line(tmp_path, execution, value, cause):
    """`-p image_period_steps:=3` on a policy that would query at a step without images: exit
    2 and one line, before the node subscribes or advertises anything."""
    stem = train_tiny(tmp_path)
    node = subprocess.run(["ros2", "run", "act_policy_node", "policy", "--ros-args", "-p", f"checkpoint:={stem}",
                           "-p", f"execution:={execution}", "-p", f"image_period_steps:={value}"],
                          capture_output=True, text=True, timeout=120)
    lines = node.stderr.strip().splitlines()
    assert node.returncode == 2, node.stdout + node.stderr
    assert len(lines) == 1 and re.search(cause, lines[0]), node.stderr


def test_yaml_tags_in_an_experiment_are_refused(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "exp.yaml"
    path.write_text(f"name: !!python/object/apply:os.system ['touch {marker}']\ntask: transfer_cube\n")
    out = subprocess.run(["act-eval", "run", str(path), "--bags", str(tmp_path / "bags")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and not marker.exists() and not (tmp_path / "bags").exists()


def test_oversized_and_malformed_messages_do_not_take_nodes_down(tmp_path, start_node, ros_context):
    stem = train_tiny(tmp_path)
    sim = start_node("act_sim_node", "sim", {"config": str(ROOT / "config/sim_cpu.yaml"),
                                            "image_height_px": 24, "image_width_px": 32, "episode_length_steps": 60})
    client = SimClient(name="hostile_client")
    try:
        first = client.wait_obs(0, 0, timeout=30)
        assert first is not None
        client.send(0, 0, np.zeros(1_000_000))               # oversized command: refused
        assert wait_for(lambda: "needs 14 values" in sim.log(), 10, client.spin), sim.log()
        assert client.wait_obs(0, 1, timeout=1) is None      # ... and not applied
        # A hostile image latched on the policy's camera topic before the policy starts: at
        # discovery the policy receives it together with the sim's latched step-0 image, and
        # it must not evict that one (reader queue deeper than 1, CONTROLLER_QOS).
        pub = client.node.create_publisher(Image, "camera/top/image_raw", OBSERVATION_QOS)
        bad = convert.image_msg(0, 50, np.zeros((24, 32, 3), np.uint8))   # a step still to come
        bad.height = 100_000                                   # data no longer matches the size
        pub.publish(bad)
        policy = start_node("act_policy_node", "policy", {"checkpoint": str(stem), "execution": "chunked"})
        # The policy still answers the sim's real observations: the episode completes.
        assert client.wait_obs(0, 60, timeout=60) is not None, policy.log()
        assert policy.proc.poll() is None
        # The hostile sample reaches the policy whenever its writer and the policy's reader
        # finish matching: usually at once, but a lost first exchange waits for Fast DDS's next
        # heartbeat (3 s), possibly after the 60-step episode is over. It is reported either way.
        assert wait_for(lambda: "ignored malformed top image" in policy.log(), 20, client.spin), policy.log()
        assert policy.proc.poll() is None
    finally:
        client.close()


def test_a_sim_rendering_less_often_than_the_policy_expects_is_named_in_the_policy_log(
        tmp_path, start_node, ros_context):
    """A sim with image_period_steps 5 and a policy node started by hand without it: the policy
    answers step 0, then waits at step 1 for an image that never comes, and says so in its log
    (once per step), naming both settings. With the same setting the episode runs through."""
    stem = train_tiny(tmp_path)   # chunk 5: queries at steps 0, 5, 10, ...
    sim = start_node("act_sim_node", "sim", {"config": str(ROOT / "config/sim_cpu.yaml"), "image_height_px": 24,
                                            "image_width_px": 32, "episode_length_steps": 20,
                                            "image_period_steps": 5})
    client = SimClient(name="period_client", cameras=("top",))
    try:
        assert client.wait_obs(0, 0, timeout=30) is not None, sim.log()
        policy = start_node("act_policy_node", "policy", {"checkpoint": str(stem), "execution": "chunked"},
                            name="policy_default_period")
        assert wait_for(lambda: "images not published" in policy.log(), 60, client.spin), policy.log()
        line = next(x for x in policy.log().splitlines() if "images not published" in x)
        assert "episode 0 step 1 has joint_states but no top image" in line and "every 1 step(s)" in line
        assert client.wait_obs(0, 2, timeout=1) is None and policy.proc.poll() is None   # waits, alive
        policy.stop()
        # a fresh chunked policy starts with a query, so it joins at a step with images: the
        # next episode's step 0 (joining at step 1 it could only report the missing camera)
        assert client.reset().success
        right = start_node("act_policy_node", "policy", {"checkpoint": str(stem), "execution": "chunked",
                                                          "image_period_steps": 5}, name="policy_period_5")
        assert client.wait_obs(1, 20, timeout=60) is not None, right.log()
        # the image of step 20 comes on its own topic, at times after that step's joint state
        assert wait_for(lambda: ("top", 1, 20) in client.images, 10, client.spin), sorted(client.images)
        assert sorted(k[2] for k in client.images if k[1] == 1) == [0, 5, 10, 15, 20]
        assert "images not published" not in right.log()
    finally:
        client.close()


class _RecordingController(LockstepController):
    """A real LockstepController whose policy only records which steps it was asked."""

    def __init__(self):
        super().__init__("recording_controller", cameras=["top"])
        self.asked = []

    def reset_episode(self):
        pass

    def compute_command(self, episode, step, qpos, images, sim_state):
        self.asked.append((episode, step, images["top"].shape))
        return np.zeros(N_JOINTS)


def test_a_malformed_observation_is_reported_whatever_its_step_and_fills_nothing(ros_context):
    node = _RecordingController()
    try:
        def observe(step, image=None):
            img = convert.image_msg(0, step, np.zeros((24, 32, 3), np.uint8)) if image is None else image
            node._on_image("top", img)
            node._on_reward(convert.reward_msg(0, step, 0, 4, False))
            node._on_joint_states(convert.joint_state_msg(0, step, *([np.zeros(N_JOINTS)] * 3)))

        observe(0)
        assert node.asked == [(0, 0, (24, 32, 3))]
        late = convert.image_msg(0, 0, np.zeros((24, 32, 3), np.uint8))
        late.height = 100_000                     # claims a step already answered
        node._on_image("top", late)
        assert node.refused_messages == 1
        torn = convert.image_msg(0, 1, np.zeros((24, 32, 3), np.uint8))
        torn.data = bytes(10)                     # right size fields, data cut short
        observe(1, image=torn)
        assert node.refused_messages == 2
        assert node.asked == [(0, 0, (24, 32, 3))]  # step 1 still waits for a good image
        node._on_image("top", convert.image_msg(0, 1, np.zeros((24, 32, 3), np.uint8)))
        assert node.asked == [(0, 0, (24, 32, 3)), (0, 1, (24, 32, 3))]
    finally:
        node.destroy_node()


def test_the_next_episode_seen_before_the_first_answer_is_not_lost(ros_context):
    """At a sim's start the latched step 0 of its unused episode 0 and step 0 of episode 1 (the
    runner's reset) can arrive interleaved. If (0, 0) completes first, the messages of (1, 0)
    that came before it must still count: the sim never sends them again (this stalled a
    worker of `bench_workers.py` for the 60 s hang timeout)."""
    node = _RecordingController()
    try:
        image = lambda episode: convert.image_msg(episode, 0, np.zeros((24, 32, 3), np.uint8))  # noqa: E731
        joints = lambda episode: convert.joint_state_msg(episode, 0, *([np.zeros(N_JOINTS)] * 3))  # noqa: E731
        node._on_image("top", image(0))
        node._on_image("top", image(1))
        node._on_reward(convert.reward_msg(0, 0, 0, 4, False))
        node._on_reward(convert.reward_msg(1, 0, 0, 4, False))
        node._on_joint_states(joints(0))          # (0, 0) complete: followed, answered
        assert node.asked == [(0, 0, (24, 32, 3))]
        node._on_joint_states(joints(1))          # completes (1, 0) with what came before
        assert node.asked == [(0, 0, (24, 32, 3)), (1, 0, (24, 32, 3))]

        # the other order: episode 4 completes first and is followed; episode 3's step 0,
        # completing later, is the past (kept aside, never answered while 4 goes on)
        node2 = _RecordingController()
        try:
            for episode in (3, 4):
                node2._on_image("top", image(episode))
                node2._on_reward(convert.reward_msg(episode, 0, 0, 4, False))
            node2._on_joint_states(joints(4))     # (4, 0) complete first: followed, answered
            node2._on_joint_states(joints(3))     # (3, 0) complete: episode 3 is foreign now
            assert node2.asked == [(4, 0, (24, 32, 3))]
        finally:
            node2.destroy_node()
    finally:
        node.destroy_node()
