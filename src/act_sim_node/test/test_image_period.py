"""SimConfig.image_period_steps: images only at the steps divisible by it, the same frames and
the same physics as rendering every step."""
import dataclasses

import numpy as np
import pytest

from act_sim_node.core.config import ConfigError, SimConfig
from act_sim_node.core.demos import generate_demos
from act_sim_node.core.poses import sample_initial_poses
from act_sim_node.core.sim import AlohaSim
from test_sim import command_sequence

STEPS = 30


def _rollout(config: SimConfig, pose):
    sim = AlohaSim(config)
    try:
        observations = [sim.reset(pose)]
        for command in command_sequence(STEPS):
            observations.append(sim.step(command))
        return observations, sim.full_state()
    finally:
        sim.close()


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_images_only_at_period_steps_same_frames_and_state(task):
    pose = sample_initial_poses(task, 1, seed=3)[0]
    every = SimConfig(task=task, cameras=["top", "angle"], image_height_px=24, image_width_px=32)
    dense, dense_state = _rollout(every, pose)
    sparse, sparse_state = _rollout(dataclasses.replace(every, image_period_steps=7), pose)
    assert [sorted(o.images) for o in sparse] == [["angle", "top"] if k % 7 == 0 else [] for k in range(STEPS + 1)]
    for k, (d, s) in enumerate(zip(dense, sparse, strict=True)):
        assert d.qpos.tobytes() == s.qpos.tobytes() and (d.reward, d.max_reward) == (s.reward, s.max_reward)
        for cam, image in s.images.items():
            assert np.array_equal(image, d.images[cam]), (k, cam)
    assert dense_state.tobytes() == sparse_state.tobytes()


def test_image_period_steps_config():
    assert SimConfig().image_period_steps == 1 and "image_period_steps" not in SimConfig().to_dict()
    assert SimConfig(image_period_steps=20).to_dict()["image_period_steps"] == 20
    assert SimConfig(**SimConfig(image_period_steps=20).to_dict()).image_period_steps == 20
    assert SimConfig(image_period_steps=20).renders_at(40) and not SimConfig(image_period_steps=20).renders_at(41)
    assert not SimConfig(cameras=[]).renders_at(0)
    for bad in (0, -1, 100_001):
        with pytest.raises(ConfigError, match="image_period_steps: must be an integer in"):
            SimConfig(image_period_steps=bad)


def test_demonstrations_refuse_a_sparse_render(tmp_path):
    with pytest.raises(ValueError, match="demonstrations keep every frame"):
        generate_demos(SimConfig(image_period_steps=2, image_height_px=24, image_width_px=32), 1, 0,
                       tmp_path / "demos", progress=False)
    assert not (tmp_path / "demos").exists()
