import numpy as np
import pytest
import yaml

from act_eval_orchestrator.core.pose_suite import (SuiteError, generate_pose_suite,
                                                   load_pose_suite, suite_content_hash,
                                                   write_pose_suite)
from act_sim_node.core.poses import sample_initial_poses
from orchestrator_test_utils import REPO_ROOT


@pytest.mark.parametrize("task, width", [("transfer_cube", 7), ("insertion", 14)])
def test_round_trip_is_exact(tmp_path, task, width):
    suite = generate_pose_suite(task, 20, seed=7)
    path = write_pose_suite(suite, tmp_path / "poses" / "s.yaml")
    loaded = load_pose_suite(path, expected_task=task)
    assert loaded == suite
    assert np.array(loaded["poses"]).shape == (20, width)
    # Floats come back bit for bit equal to the sampler's float64 values.
    np.testing.assert_array_equal(np.array(loaded["poses"]), sample_initial_poses(task, 20, 7))
    assert loaded["content_hash"] == suite_content_hash(task, loaded["poses"])
    assert generate_pose_suite(task, 20, seed=7)["content_hash"] == suite["content_hash"]
    assert generate_pose_suite(task, 20, seed=8)["content_hash"] != suite["content_hash"]


def test_overwrite_refused(tmp_path):
    path = write_pose_suite(generate_pose_suite("transfer_cube", 3, 0), tmp_path / "s.yaml")
    before = path.read_text()
    with pytest.raises(SuiteError, match="already exists"):
        write_pose_suite(generate_pose_suite("transfer_cube", 3, 1), path)
    assert path.read_text() == before


def _edit(path, edit):
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data))


def test_tampered_pose_refused(tmp_path):
    path = write_pose_suite(generate_pose_suite("transfer_cube", 5, 0), tmp_path / "s.yaml")
    _edit(path, lambda d: d["poses"][2].__setitem__(0, d["poses"][2][0] * 0.5))
    with pytest.raises(SuiteError, match=r"s\.yaml: content hash .* does not match"):
        load_pose_suite(path)


def test_tampered_hash_refused(tmp_path):
    path = write_pose_suite(generate_pose_suite("insertion", 5, 0), tmp_path / "s.yaml")
    _edit(path, lambda d: d.__setitem__("content_hash", "0" * 64))
    with pytest.raises(SuiteError, match="does not match"):
        load_pose_suite(path)


def test_out_of_range_pose_refused(tmp_path):
    suite = generate_pose_suite("transfer_cube", 3, 0)
    suite["poses"][1][1] = 0.9  # y outside [0.4, 0.6]
    suite["content_hash"] = suite_content_hash("transfer_cube", suite["poses"])
    path = write_pose_suite(suite, tmp_path / "s.yaml")
    with pytest.raises(SuiteError, match="pose 1: .*y=0.9"):
        load_pose_suite(path)


def test_yaml_tag_refused(tmp_path):
    path = tmp_path / "evil.yaml"
    path.write_text("format: !!python/object/apply:os.system ['echo hi']\ntask: transfer_cube\n")
    with pytest.raises(SuiteError, match="evil.yaml: refused, YAML tags are not allowed") as err:
        load_pose_suite(path)
    assert "\n" not in str(err.value)


def test_wrong_task_refused(tmp_path):
    path = write_pose_suite(generate_pose_suite("insertion", 2, 0), tmp_path / "s.yaml")
    with pytest.raises(SuiteError, match="for task 'insertion', expected 'transfer_cube'"):
        load_pose_suite(path, expected_task="transfer_cube")


@pytest.mark.parametrize("text, needle", [
    ("poses: [1, 2", "malformed YAML"),
    ("- a\n- b\n", "expected a pose suite mapping"),
    ("format: other/1\n", "format is 'other/1'"),
])
def test_malformed_files_refused(tmp_path, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SuiteError, match=needle):
        load_pose_suite(path)


def test_bad_arguments():
    with pytest.raises(SuiteError, match="unknown task"):
        generate_pose_suite("stacking", 3, 0)
    with pytest.raises(SuiteError, match="count"):
        generate_pose_suite("insertion", 0, 0)


@pytest.mark.parametrize("name, task, count, seed", [
    ("transfer_cube_50", "transfer_cube", 50, 1000),
    ("transfer_cube_512", "transfer_cube", 512, 1001),
    ("insertion_50", "insertion", 50, 2000), ("insertion_512", "insertion", 512, 2001),
])
def test_shipped_suites_load_and_regenerate(name, task, count, seed):
    loaded = load_pose_suite(REPO_ROOT / f"config/poses/{name}.yaml", expected_task=task)
    assert (loaded["count"], loaded["seed"]) == (count, seed)
    assert loaded == generate_pose_suite(task, count, seed)
