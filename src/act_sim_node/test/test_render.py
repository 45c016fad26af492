"""Rendering: renderers in one process leave each other alone, and our frames are gym-aloha's.

The comparison renders the same MuJoCo state through our AlohaSim (config/sim_gym_aloha.yaml)
and through gym-aloha's own environment (its dm_control physics.render); the measured result
is byte-identical frames (docs/lerobot.md, "Frames like gym-aloha's").
"""
import gc
import inspect
import pathlib

import mujoco
import numpy as np
import pytest

from act_sim_node.core import constants as C
from act_sim_node.core.config import SimConfig, load_sim_config
from act_sim_node.core.render import CameraRenderer
from act_sim_node.core.sim import AlohaSim

REPO_ROOT = pathlib.Path(__file__).resolve().parents[3]
GYM_ALOHA_CONFIG = REPO_ROOT / "config" / "sim_gym_aloha.yaml"
POSE = [0.1, 0.5, 0.05, 1, 0, 0, 0]


@pytest.fixture(scope="module")
def reset_scene():
    """(model, data) of Transfer Cube in its reset state; renderers share the model."""
    sim = AlohaSim(SimConfig(cameras=[]))
    sim.reset(POSE)
    return sim.model, sim.data


def test_closing_or_dropping_one_renderer_leaves_the_others_frames_intact(reset_scene):
    # mujoco.Renderer.close() freed its GL objects in whichever context was current: with the
    # other renderer current, that one's framebuffers went and it drew striped noise (with any
    # render settings; measured here for all four shadow/multisampling combinations).
    model, data = reset_scene
    first = CameraRenderer(model, ["top"], 48, 64, shadows=False, offscreen_samples=0)
    want = first.render(data)["top"]
    assert want.std() > 10  # a scene, not a blank buffer
    second = CameraRenderer(model, ["top"], 48, 64, shadows=False, offscreen_samples=0)
    np.testing.assert_array_equal(second.render(data)["top"], want)
    first.render(data)               # first's context is current now
    second.close()
    second.close()                   # idempotent
    with pytest.raises(RuntimeError, match="close"):
        second.render(data)
    np.testing.assert_array_equal(first.render(data)["top"], want)
    third = CameraRenderer(model, ["top"], 48, 64, shadows=False, offscreen_samples=0)
    third.render(data)
    first.render(data)
    del third                        # garbage-collected without close(), first current
    gc.collect()
    np.testing.assert_array_equal(first.render(data)["top"], want)
    first.close()


def sinusoid_commands(steps):
    start = np.array(C.START_ARM_POSE[:6] + (0.5,) + C.START_ARM_POSE[:6] + (0.5,))
    t = np.arange(steps)[:, None]
    return start + 0.3 * np.sin(0.08 * t + np.arange(14)[None, :])


def test_our_frames_are_gym_alohas_frames_of_the_same_state():
    from gym_aloha.env import AlohaEnv

    from act_sim_node.core.gym_aloha_frames import GymAlohaReference, frame_difference
    from act_sim_node.core.sim import FULL_STATE_SPEC

    cfg = load_sim_config(GYM_ALOHA_CONFIG)
    ours = AlohaSim(cfg)
    reference = GymAlohaReference("transfer_cube")
    fast = AlohaSim(load_sim_config(REPO_ROOT / "config" / "sim.yaml"))
    try:
        # 0. The config is gym-aloha's observation: its camera, size and visual settings.
        defaults = inspect.signature(AlohaEnv.__init__).parameters
        assert cfg.cameras == ["top"]  # AlohaEnv's observation: {"top": ...} ("pixels/top")
        assert (cfg.image_height_px, cfg.image_width_px) == (
            defaults["observation_height"].default, defaults["observation_width"].default)
        vis = reference.physics.model.vis
        assert cfg.render_shadows and cfg.render_offscreen_samples == vis.quality.offsamples == 4
        assert ours.model.vis.quality.shadowsize == vis.quality.shadowsize == 4096
        assert cfg.episode_steps == 400  # LeRobot's AlohaEnv.episode_length
        # 1. The reset state, reached by each side's own reset.
        obs = ours.reset(POSE)
        reference.reset(POSE)
        np.testing.assert_array_equal(reference.physics.data.qpos, ours.data.qpos)
        theirs = reference.render(["top"], 480, 640)["top"]
        diff = frame_difference(obs.images["top"], theirs)
        assert diff.identical_fraction == 1.0 and diff.max_abs == 0, f"reset: {diff}"
        # The fast settings of config/sim.yaml are NOT gym-aloha's frames; docs/lerobot.md
        # states by how much: 82.66% identical pixels, mean |diff| 1.409.
        diff = frame_difference(fast.reset(POSE).images["top"], theirs)
        assert diff.identical_fraction == pytest.approx(0.8266, abs=5e-4), str(diff)
        assert diff.mean_abs == pytest.approx(1.409, abs=5e-3), str(diff)
        # 2. A mid-episode state (arms moved, shadows over the table), stepped without cameras
        # and loaded into both.
        stepper = AlohaSim(SimConfig(cameras=[]))
        stepper.reset(POSE)
        for command in sinusoid_commands(40):
            stepper.step(command)
        state = stepper.full_state()
        mujoco.mj_setState(ours.model, ours.data, state, FULL_STATE_SPEC)
        mujoco.mj_forward(ours.model, ours.data)
        reference.set_state(state)
        mine, theirs = ours.render()["top"], reference.render(["top"], 480, 640)["top"]
        assert frame_difference(mine, obs.images["top"]).identical_fraction < 0.99  # it moved
        diff = frame_difference(mine, theirs)
        assert diff.identical_fraction == 1.0 and diff.max_abs == 0, f"mid-episode: {diff}"
    finally:
        ours.close()
        fast.close()
        reference.close()


#: sha256 of the top frames of config/sim_cpu.yaml, Transfer Cube pose POSE, reset + 8 steps of
#: sinusoid_commands: the frames the zoo was trained on and every recorded bag holds. Measured
#: before and after CameraRenderer replaced mujoco.Renderer (mujoco 3.8.1, Mesa llvmpipe).
SIM_CPU_FRAMES_SHA256 = "0c268bb0d2509b33fe417606b338ef13160979260443e63d261fbb086a642214"


def test_cpu_config_frames_are_the_recorded_ones():
    import hashlib

    sim = AlohaSim(load_sim_config(REPO_ROOT / "config" / "sim_cpu.yaml"))
    digest = hashlib.sha256(sim.reset(POSE).images["top"].tobytes())
    for command in sinusoid_commands(8):
        digest.update(sim.step(command).images["top"].tobytes())
    sim.close()
    assert digest.hexdigest() == SIM_CPU_FRAMES_SHA256, (
        "config/sim_cpu.yaml renders different frames than the zoo and recorded bags were made with")
