import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from act_sim_node.core import constants as C
from act_sim_node.core.config import SimConfig
from act_sim_node.core.poses import PoseError, sample_initial_poses
from act_sim_node.core.sim import AlohaSim, CommandError

STEPS = 30


def command_sequence(steps=STEPS):
    """A deterministic, non-trivial command stream: start pose plus slow sinusoids."""
    start = np.array(C.START_ARM_POSE[:6] + (0.5,) + C.START_ARM_POSE[:6] + (0.5,))
    t = np.arange(steps)[:, None]
    return start + 0.2 * np.sin(0.1 * t + np.arange(14)[None, :])


def rollout_digest(task: str, pose, height=24, width=32) -> dict:
    sim = AlohaSim(SimConfig(task=task, cameras=["top"], image_height_px=height, image_width_px=width))
    obs = sim.reset(pose)
    h_state, h_img, h_qpos = hashlib.sha256(), hashlib.sha256(), hashlib.sha256()
    for command in command_sequence():
        obs = sim.step(command)
        h_state.update(sim.full_state().tobytes())
        h_img.update(obs.images["top"].tobytes())
        h_qpos.update(obs.qpos.tobytes())
    return {"state": h_state.hexdigest(), "images": h_img.hexdigest(), "qpos": h_qpos.hexdigest()}


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_same_pose_same_commands_bit_identical_in_process_and_across_processes(task):
    pose = sample_initial_poses(task, 1, seed=11)[0]
    first = rollout_digest(task, pose)
    assert first == rollout_digest(task, pose)
    code = (
        "import json, sys; sys.path[:0] = %r\n"
        "from test_sim import rollout_digest\n"
        "print(json.dumps(rollout_digest(%r, %r)))" % (sys.path, task, pose.tolist()))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(__file__), env=dict(os.environ))
    assert json.loads(out.stdout.strip().splitlines()[-1]) == first
    # A different pose must give a different rollout (the digest is not constant).
    other = sample_initial_poses(task, 2, seed=11)[1]
    assert rollout_digest(task, other)["state"] != first["state"]


def test_observation_shapes_units_and_reset_pose():
    sim = AlohaSim(SimConfig(cameras=["top", "angle"], image_height_px=30, image_width_px=40))
    obs = sim.reset([0.1, 0.5, 0.05, 1, 0, 0, 0])
    assert obs.step == 0 and obs.reward == 0 and obs.max_reward == 0
    assert obs.qpos.shape == (14,) and obs.qvel.shape == (14,)
    assert obs.images["top"].shape == (30, 40, 3) and obs.images["top"].dtype == np.uint8
    np.testing.assert_allclose(obs.qpos[:6], C.START_ARM_POSE[:6])
    assert obs.qpos[6] == pytest.approx(C.normalize_gripper_position(0.02239))
    np.testing.assert_allclose(sim.object_poses(), [0.1, 0.5, 0.05, 1, 0, 0, 0])
    obs = sim.step(obs.qpos)
    assert obs.step == 1 and obs.time_s == pytest.approx(0.02)
    assert sim.data.time == pytest.approx(0.02)  # 10 physics steps of 2 ms
    assert sim.joint_efforts().shape == (14,)


def test_position_control_tracks_a_joint_command():
    sim = AlohaSim(SimConfig(cameras=[]))
    obs = sim.reset([0.1, 0.5, 0.05, 1, 0, 0, 0])
    target = obs.qpos.copy()
    target[0] += 0.3       # left waist
    target[13] = 1.0       # right gripper fully open
    for _ in range(100):
        obs = sim.step(target)
    assert obs.qpos[0] == pytest.approx(target[0], abs=0.02)
    assert obs.qpos[13] == pytest.approx(1.0, abs=0.05)


def test_malformed_commands_and_bad_poses_change_nothing():
    sim = AlohaSim(SimConfig(cameras=[]))
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(np.zeros(14))
    sim.reset([0.1, 0.5, 0.05, 1, 0, 0, 0])
    before = sim.full_state()
    for bad in (np.zeros(13), np.full(14, np.nan), "x"):
        with pytest.raises(CommandError):
            sim.step(bad)
    with pytest.raises(PoseError):
        sim.reset([0.9, 0.5, 0.05, 1, 0, 0, 0])
    np.testing.assert_array_equal(sim.full_state(), before)
    assert sim.step_index == 0


def test_episode_length_and_done():
    sim = AlohaSim(SimConfig(cameras=[], episode_length_steps=3))
    obs = sim.reset([0.1, 0.5, 0.05, 1, 0, 0, 0])
    for _ in range(3):
        assert not sim.done
        obs = sim.step(obs.qpos)
    assert sim.done
