import numpy as np
import pytest

from act_sim_node.core.config import ConfigError, SimConfig, load_sim_config, parse_overrides
from act_sim_node.core.poses import PoseError, sample_initial_poses, validate_initial_pose
from act_sim_node.core.tasks import get_task


@pytest.mark.parametrize("task", ["transfer_cube", "insertion"])
def test_sampled_poses_are_valid_seeded_and_in_range(task):
    poses = sample_initial_poses(task, 200, seed=3)
    assert poses.shape == (200, get_task(task).pose_length)
    for pose in poses:
        validate_initial_pose(task, pose)
    np.testing.assert_array_equal(poses, sample_initial_poses(task, 200, seed=3))
    assert not np.array_equal(poses, sample_initial_poses(task, 200, seed=4))
    # The draws cover the ranges (not a constant).
    assert poses[:, 0].max() - poses[:, 0].min() > 0.05


def test_insertion_layout_is_peg_then_socket():
    pose = sample_initial_poses("insertion", 1, seed=0)[0]
    assert 0.1 <= pose[0] <= 0.2 and -0.2 <= pose[7] <= -0.1


@pytest.mark.parametrize("pose, needle", [
    ([0.1, 0.5, 0.05, 1, 0, 0], "needs 7 values"),
    ([0.3, 0.5, 0.05, 1, 0, 0, 0], "x=0.3"),
    ([0.1, 0.7, 0.05, 1, 0, 0, 0], "y=0.7"),
    ([0.1, 0.5, 0.2, 1, 0, 0, 0], "z=0.2"),
    ([0.1, 0.5, 0.05, 0, 1, 0, 0], "identity quaternion"),
    ([0.1, float("nan"), 0.05, 1, 0, 0, 0], "non-finite"),
    ("abc", "not a list of numbers"),
])
def test_bad_transfer_poses_are_rejected_with_a_clear_message(pose, needle):
    with pytest.raises(PoseError, match=needle):
        validate_initial_pose("transfer_cube", pose)


def test_insertion_socket_range_checked():
    pose = list(sample_initial_poses("insertion", 1, seed=0)[0])
    pose[7] = 0.15  # socket x belongs in [-0.2, -0.1]
    with pytest.raises(PoseError, match="socket x"):
        validate_initial_pose("insertion", pose)


def test_config_loading_and_overrides(tmp_path):
    path = tmp_path / "sim.yaml"
    path.write_text("task: insertion\ncameras: [top, angle]\nimage_height_px: 60\n")
    cfg = load_sim_config(path, parse_overrides(["image_width_px=80", "human_length=true"]))
    assert (cfg.task, cfg.cameras, cfg.image_height_px, cfg.image_width_px) == ("insertion", ["top", "angle"], 60, 80)
    assert cfg.episode_steps == 500
    assert SimConfig(task="transfer_cube", human_length=True).episode_steps == 400
    assert SimConfig(episode_length_steps=7).episode_steps == 7


@pytest.mark.parametrize("text, needle", [
    ("task: [unclosed", "malformed YAML"),
    ("- a\n- b\n", "expected a mapping"),
    ("tsak: insertion\n", "unknown key\\(s\\) tsak for SimConfig"),
    ("image_width_px: 80.5\n", "image_width_px: expected an integer"),
    ("human_length: maybe\n", "human_length: expected true or false"),
    ("task: stacking\n", "task: unknown"),
    ("cameras: [wrist]\n", "unknown camera"),
    ("image_height_px: 4\n", "image_height_px"),
    ("task: !!python/object/apply:os.system [echo hi]\n", "malformed YAML"),
])
def test_bad_config_files_give_clear_errors(tmp_path, text, needle):
    path = tmp_path / "sim.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        load_sim_config(path)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_sim_config(tmp_path / "nope.yaml")
