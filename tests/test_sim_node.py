"""The sim node in its own process, driven by this test process over real DDS."""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from act_sim_node.contract import messages as convert
from act_sim_node.core.config import SimConfig
from act_sim_node.core.constants import JOINT_NAMES
from act_sim_node.core.sim import AlohaSim
from nodeproc import ROOT, wait_for
from act_sim_node.client import SimClient

H, W, STEPS = 24, 32, 25
PARAMS = {"image_height_px": H, "image_width_px": W, "episode_length_steps": STEPS,
          "cameras": "[top]", "pose_seed": 4}


def commands(n):
    t = np.arange(n)[:, None]
    base = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.5] * 2)
    return base + 0.15 * np.sin(0.2 * t + np.arange(14)[None, :])


@pytest.fixture
def sim(start_node, ros_context):
    proc = start_node("act_sim_node", "sim", PARAMS)
    client = SimClient()
    assert client.wait_obs(0, 0, timeout=30) is not None, proc.log()
    yield client, proc
    client.close()


def test_reset_to_pose_then_lockstep_matches_in_process_core(sim):
    client, proc = sim
    pose = [0.12, 0.45, 0.05, 1, 0, 0, 0]
    assert client.set_pose(pose).successful
    reply = client.reset()
    assert reply.success, reply.message
    info = json.loads(reply.message)
    assert info["episode"] == 1 and info["initial_pose"] == pose and info["episode_steps"] == STEPS

    core = AlohaSim(SimConfig(cameras=["top"], image_height_px=H, image_width_px=W,
                              episode_length_steps=STEPS))
    expected = core.reset(pose)
    for k, command in enumerate(commands(20)):
        msg = client.wait_obs(1, k)
        assert msg is not None, f"no observation for step {k}\n{proc.log()}"
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(k * 20_000_000, 10**9)
        assert list(msg.name) == list(JOINT_NAMES)
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 14
        np.testing.assert_array_equal(np.array(msg.position), expected.qpos)
        np.testing.assert_array_equal(np.array(msg.velocity), expected.qvel)
        assert wait_for(lambda k=k: ("top", 1, k) in client.images, 5, client.spin)
        image = convert.image_to_array(client.images[("top", 1, k)])
        assert image.shape == (H, W, 3)
        np.testing.assert_array_equal(image, expected.images["top"])
        assert wait_for(lambda k=k: (1, k) in client.states, 5, client.spin)
        np.testing.assert_array_equal(client.states[(1, k)], core.full_state())
        client.send(1, k, command)
        expected = core.step(command)
    assert client.wait_obs(1, 20) is not None
    assert wait_for(lambda: (1, 20) in client.rewards, 5, client.spin)
    assert client.rewards[(1, 20)]["step"] == 20


def test_malformed_commands_and_bad_poses_are_refused_and_change_nothing(sim):
    client, proc = sim
    first = client.wait_obs(0, 0)
    good = np.array(first.position)
    bad_commands = [
        dict(episode=0, step=0, command=good[:13]),                  # wrong length
        dict(episode=0, step=0, command=np.full(14, np.nan)),         # NaN
        dict(episode=0, step=3, command=good),                        # wrong (future) stamp
        dict(episode=7, step=0, command=good),                        # wrong episode
        dict(episode=0, step=0, command=good, frame_id="map"),        # no episode id
    ]
    for bad in bad_commands:
        client.send(**bad)
    assert not wait_for(lambda: (0, 1) in client.joint_states, 1.5, client.spin)
    # Each kind is logged once (then at 10, 100, ...), with its count.
    kinds = ("positions: joint command needs 14 values", "not awaited", "unparsable key")
    assert wait_for(lambda: all(f"command rejected: {k}" in proc.log() for k in kinds), 5, client.spin), proc.log()
    assert proc.log().count("command rejected") == len(kinds), proc.log()

    # A bad pose is refused at the parameter, and the next reset uses the old setting.
    result = client.set_pose([0.5, 0.5, 0.05, 1, 0, 0, 0])
    assert not result.successful and "outside the sampling range" in result.reason
    result = client.set_pose([0.1, 0.5])
    assert not result.successful and "needs 7 values" in result.reason

    # The sim still waits at step 0 and accepts the right command.
    client.send(0, 0, good)
    second = client.wait_obs(0, 1)
    assert second is not None
    core = AlohaSim(SimConfig(cameras=[], episode_length_steps=STEPS))
    from act_sim_node.core.poses import sample_initial_pose
    core.reset(sample_initial_pose("transfer_cube", np.random.default_rng(4)))
    np.testing.assert_array_equal(np.array(second.position), core.step(good).qpos)


def test_late_subscriber_gets_the_current_observation_and_episode_end_is_enforced(sim, ros_context):
    client, proc = sim
    obs = client.wait_obs(0, 0)
    for k in range(STEPS):
        client.send(0, k, np.array(obs.position))
        obs = client.wait_obs(0, k + 1)
        assert obs is not None
    assert wait_for(lambda: (0, STEPS) in client.rewards, 5, client.spin)
    assert client.rewards[(0, STEPS)]["done"] == 1
    client.send(0, STEPS, np.array(obs.position))
    assert wait_for(lambda: "already finished" in proc.log(), 5, client.spin), proc.log()

    late = SimClient(name="late_joiner")
    try:
        assert late.wait_obs(0, STEPS, timeout=10) is not None   # latched, no new step needed
        assert wait_for(lambda: ("top", 0, STEPS) in late.images, 5, late.spin)
    finally:
        late.close()


@pytest.mark.parametrize("param, value, cause", [
    ("pose_seed", "abc", r"pose_seed"),            # a string where an integer belongs (rclpy refuses)
    ("image_height_px", "-5", r"image_height_px"),  # the right type, out of range (our config refuses)
])
def test_a_bad_node_parameter_stops_the_node_with_one_line(param, value, cause):
    """`ros2 run act_sim_node sim -p pose_seed:=abc`: exit 2 and one line naming the parameter,
    as for any other configuration error, not a traceback."""
    out = subprocess.run([sys.executable, str(ROOT / "scripts/bin/ros2"), "run", "act_sim_node", "sim",
                          "--ros-args", "-p", f"{param}:={value}"],
                         capture_output=True, text=True, timeout=120)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2, out.stdout + out.stderr
    assert len(lines) == 1 and re.search(cause, lines[0]), out.stderr
    assert "Traceback" not in out.stdout + out.stderr
