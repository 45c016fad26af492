import pytest

from act_eval_orchestrator.core.experiment import (ExperimentError, episode_grid,
                                                   episode_relpath, experiment_hash,
                                                   load_experiment, load_experiment_suite,
                                                   parse_overrides, seeds_with_checkpoints)
from act_eval_orchestrator.core.pose_suite import generate_pose_suite, write_pose_suite
from orchestrator_test_utils import experiment_values, write_yaml


@pytest.fixture
def root(tmp_path):
    write_pose_suite(generate_pose_suite("transfer_cube", 4, 0),
                     tmp_path / "config/poses/cube.yaml")
    write_pose_suite(generate_pose_suite("insertion", 4, 0), tmp_path / "config/poses/ins.yaml")
    return tmp_path


def _write(root, values, name="exp.yaml"):
    return write_yaml(root / "config/experiments" / name, values)


def _error(root, values, **kwargs):
    path = _write(root, values)
    with pytest.raises(ExperimentError) as err:
        load_experiment(path, root=root, **kwargs)
    message = str(err.value)
    assert "\n" not in message and message.startswith(str(path))
    return message


def test_valid_config_defaults_hash_and_grid(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    cfg = load_experiment(_write(root, values), root=root)
    assert cfg.episode_length_steps == 400 and cfg.sim_config == "config/sim_cpu.yaml"
    assert cfg.arm("with_encoder").seeds == [0, 1]
    assert cfg.arm("with_encoder").execution_config.ensemble_k == 0.01 and cfg.arm("with_encoder").device == "cpu"
    suite = load_experiment_suite(cfg, root)
    grid = episode_grid(cfg, suite)
    assert len(grid) == 2 * 2 * 4 and len(set(grid)) == len(grid)
    # Seed-major, then arms in config order, then poses.
    assert grid[:5] == [("with_encoder", 0, 0), ("with_encoder", 0, 1), ("with_encoder", 0, 2),
                        ("with_encoder", 0, 3), ("without_encoder", 0, 0)]
    assert grid[-1] == ("without_encoder", 1, 3) and grid[0].pose_index == 0
    assert str(episode_relpath(cfg.name, *grid[0])) == "ablation/with_encoder/seed0/pose0"
    # The hash is stable, and changes with any setting.
    again = load_experiment(_write(root, values, "same.yaml"), root=root)
    assert experiment_hash(again) == experiment_hash(cfg)
    values["episode_length_steps"] = 300
    changed = load_experiment(_write(root, values, "other.yaml"), root=root)
    assert experiment_hash(changed) != experiment_hash(cfg)


def test_pose_indices_and_scripted_arm(root):
    values = {"name": "scripted_check", "task": "insertion", "pose_suite": "config/poses/ins.yaml",
              "pose_indices": [3, 1], "arms": [{"name": "scripted", "policy": "scripted"}]}
    experiment_values(root, "unused")  # writes config/sim_cpu.yaml
    cfg = load_experiment(_write(root, values), root=root)
    assert cfg.arms[0].seeds == [0] and cfg.compare is None
    assert episode_grid(cfg, load_experiment_suite(cfg, root)) == [("scripted", 0, 3),
                                                                    ("scripted", 0, 1)]
    values["pose_indices"] = [9]
    assert "pose_indices: [9] out of range" in _error(root, values)


def test_overrides(root):
    path = _write(root, experiment_values(root, "config/poses/cube.yaml"))
    overrides = parse_overrides(["episode_length_steps=50", "record_images=none"])
    cfg = load_experiment(path, overrides, root=root)
    assert (cfg.episode_length_steps, cfg.record_images) == (50, "none")
    with pytest.raises(ExperimentError, match="'arms' is not an overridable setting"):
        parse_overrides(["arms=[]"])
    with pytest.raises(ExperimentError, match="expected key=value"):
        parse_overrides(["episode_length_steps"])
    with pytest.raises(ExperimentError, match="record_images='some'"):
        load_experiment(path, {"record_images": "some"}, root=root)


def test_unknown_compare_arm(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    values["compare"] = ["with_encoder", "wihtout_encoder"]
    assert "compare: unknown arm 'wihtout_encoder'" in _error(root, values)


def test_missing_checkpoint(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    (root / "runs/without_encoder_s1/best.json").unlink()
    message = _error(root, values)
    assert "arms.without_encoder.checkpoints[1]: missing checkpoint file" in message
    assert "runs/without_encoder_s1/best.json" in message


def test_selected_seeds_need_only_their_checkpoints(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    (root / "runs/without_encoder_s1/best.json").unlink()   # seed 1 not trained yet
    cfg = load_experiment(_write(root, values), root=root, seeds=[0])
    assert cfg.arm("without_encoder").seeds == [0, 1]      # the experiment itself is unchanged
    assert seeds_with_checkpoints(cfg, root) == [0]
    assert "checkpoints[1]: missing checkpoint file" in _error(root, values, seeds=[1])
    assert "checkpoints[1]: missing" in _error(root, values, arms=["without_encoder"])
    load_experiment(_write(root, values), root=root, arms=["with_encoder"])
    assert "seed 7 is not in the experiment (seeds: [0, 1])" in _error(root, values, seeds=[7])
    assert "arm 'nope' is not in the experiment" in _error(root, values, arms=["nope"])


def test_pose_suite_for_wrong_task(root):
    values = experiment_values(root, "config/poses/ins.yaml")
    message = _error(root, values)
    assert "pose_suite:" in message and "for task 'insertion', expected 'transfer_cube'" in message


def test_missing_pose_suite(root):
    values = experiment_values(root, "config/poses/nope.yaml")
    assert "no such pose suite file" in _error(root, values)


def test_malformed_yaml(root):
    path = root / "config/experiments/bad.yaml"
    path.parent.mkdir(parents=True)
    path.write_text("name: x\narms: [\n  - name: a\n")
    with pytest.raises(ExperimentError, match=r"bad\.yaml: malformed YAML at line \d+"):
        load_experiment(path, root=root)


def test_unknown_keys(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    values["episode_lenght"] = 10
    assert "unknown key(s) episode_lenght" in _error(root, values)
    values = experiment_values(root, "config/poses/cube.yaml")
    values["arms"][1]["chekpoints"] = {}
    assert "arms[1]: unknown key(s) chekpoints" in _error(root, values)


@pytest.mark.parametrize("edit, needle", [
    (lambda v: v["arms"].append(dict(v["arms"][0])), "duplicate arm name(s) with_encoder"),
    (lambda v: v["arms"][0].update(name="../escape"), "is not a safe folder name"),
    (lambda v: v["arms"][0].update(name="a.partial"), "is not a safe folder name"),
    (lambda v: v.update(name="my exp"), "name='my exp' is not a safe folder name"),
    (lambda v: v.pop("compare"), "compare: with 2 arms, name the two"),
    (lambda v: v["arms"][0].update(policy="diffusion"), "policy='diffusion'"),
    (lambda v: v["arms"][0].update(n_action_steps=10), "n_action_steps applies to"),
    (lambda v: v["arms"][0].update(checkpoints={}), "act arm needs checkpoints"),
    (lambda v: v.update(task="stacking"), "unknown task 'stacking'"),
    (lambda v: v.pop("task"), "missing required key(s) task"),
    (lambda v: v.update(episode_length_steps=0), "episode_length_steps must be a positive"),
])
def test_field_errors(root, edit, needle):
    values = experiment_values(root, "config/poses/cube.yaml")
    edit(values)
    assert needle in _error(root, values)


def test_an_arm_holds_one_execution_config_built_from_its_yaml_keys(root):
    from act_policy_node.core.execution import ExecutionConfig

    values = experiment_values(root, "config/poses/cube.yaml")
    values["arms"][0].update(execution="chunked", n_action_steps=25)
    values["arms"][1].pop("execution", None)
    values["arms"][1].pop("ensemble_k", None)
    cfg = load_experiment(_write(root, values), root=root)
    assert cfg.arms[0].execution_config == ExecutionConfig("chunked", 25, 0.01)
    assert cfg.arms[1].execution_config == ExecutionConfig()          # its one default
    assert not hasattr(cfg.arms[0], "n_action_steps")   # one home: arm.execution_config
    record = cfg.to_dict()["arms"][0]
    assert {k: record[k] for k in ("execution", "n_action_steps", "ensemble_k")} == {
        "execution": "chunked", "n_action_steps": 25, "ensemble_k": 0.01}
    values["arms"][0]["ensemble_k"] = float("nan")
    assert "arm with_encoder: ensemble_k must be a finite number" in _error(root, values)
    values["arms"][0].update(ensemble_k=0.01, execution="open_loop")
    assert "arm with_encoder: execution must be one of" in _error(root, values)


def test_num_threads_is_checked_recorded_only_off_its_default_and_part_of_the_hash(root):
    from act_eval_orchestrator.runner import oversubscription

    values = experiment_values(root, "config/poses/cube.yaml")
    default = load_experiment(_write(root, values), root=root)
    assert all(arm.num_threads == 1 for arm in default.arms)
    assert all("num_threads" not in arm for arm in default.to_dict()["arms"])  # earlier hashes hold
    values["arms"][0]["num_threads"] = 1
    assert experiment_hash(load_experiment(_write(root, values, "one.yaml"), root=root)) == experiment_hash(default)
    values["arms"][0]["num_threads"] = 2
    two = load_experiment(_write(root, values, "two.yaml"), root=root)
    assert two.arms[0].num_threads == 2 and two.to_dict()["arms"][0]["num_threads"] == 2
    assert experiment_hash(two) != experiment_hash(default)
    assert oversubscription(default, workers=2, cpus=2) is None
    assert oversubscription(two, workers=1, cpus=2) is None
    assert "2 worker(s) x num_threads 2 = 4 inference threads on 2 CPUs" in oversubscription(two, workers=2, cpus=2)
    for bad in (0, 65, "2", 1.5, True):
        values["arms"][0]["num_threads"] = bad
        assert "num_threads" in _error(root, values)
    scripted = {"name": "s", "task": "insertion", "pose_suite": "config/poses/ins.yaml",
                "arms": [{"name": "scripted", "policy": "scripted", "num_threads": 2}]}
    assert "num_threads is for policies with a checkpoint, not scripted" in _error(root, scripted)


def test_torch_compile_is_checked_recorded_only_off_its_default_and_part_of_the_hash(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    default = load_experiment(_write(root, values), root=root)
    assert all(arm.torch_compile == "eager" for arm in default.arms)
    assert all("torch_compile" not in arm for arm in default.to_dict()["arms"])  # earlier hashes hold
    values["arms"][0]["torch_compile"] = "eager"
    assert experiment_hash(load_experiment(_write(root, values, "off.yaml"), root=root)) == experiment_hash(default)
    values["arms"][0]["torch_compile"] = "inductor_frozen"
    frozen = load_experiment(_write(root, values, "frozen.yaml"), root=root)
    assert frozen.arms[0].torch_compile == "inductor_frozen"
    assert frozen.to_dict()["arms"][0]["torch_compile"] == "inductor_frozen"
    assert experiment_hash(frozen) != experiment_hash(default)
    for bad in ("max-autotune", "", True, 1):
        values["arms"][0]["torch_compile"] = bad
        assert "torch_compile" in _error(root, values)
    values["arms"][0].update(torch_compile="inductor_frozen", device="cuda")
    assert "torch_compile inductor_frozen is for device cpu, not cuda" in _error(root, values)
    scripted = {"name": "s", "task": "insertion", "pose_suite": "config/poses/ins.yaml",
                "arms": [{"name": "scripted", "policy": "scripted", "torch_compile": "inductor_frozen"}]}
    assert "torch_compile is for policies with a checkpoint, not scripted" in _error(root, scripted)


def test_image_period_steps_is_checked_against_recording_and_every_arm_and_reaches_the_sim_config(root):
    values = experiment_values(root, "config/poses/cube.yaml")
    for arm in values["arms"]:
        arm["execution"] = "chunked"
    default = load_experiment(_write(root, values), root=root)
    assert default.image_period_steps == 1 and "image_period_steps" not in default.to_dict()  # hashes hold
    assert default.sim_overrides() == {"task": "transfer_cube", "image_period_steps": 1}
    sparse = load_experiment(_write(root, dict(values, image_period_steps=20), "sparse.yaml"), root=root)
    assert sparse.to_dict()["image_period_steps"] == 20 and experiment_hash(sparse) != experiment_hash(default)
    assert sparse.sim_overrides()["image_period_steps"] == 20
    # the CLI's --set reaches it too
    assert load_experiment(_write(root, values, "set.yaml"), {"image_period_steps": 10},
                           root=root).image_period_steps == 10
    for edit, needle in [
            ({"image_period_steps": 0}, "image_period_steps must be an integer in [1, 100000]"),
            ({"image_period_steps": True}, "image_period_steps"),
            ({"image_period_steps": 20, "record_images": "all"}, "record_images=all keeps every frame"),
            ({"image_period_steps": 8}, "must divide record_every_k=20"),
            ({"image_period_steps": 20, "record_images": "none", "arms": [
                dict(values["arms"][0], execution="temporal_ensemble")]}, "temporal_ensemble queries every step"),
            ({"image_period_steps": 20, "arms": [dict(values["arms"][0], n_action_steps=50)]},
             "n_action_steps=50 steps, which image_period_steps=20 does not divide")]:
        assert needle in _error(root, dict(values, compare=None, **edit) if "arms" in edit else dict(values, **edit))
    # a policy that reads no images takes any period
    scripted = {"name": "s", "task": "insertion", "pose_suite": "config/poses/ins.yaml", "image_period_steps": 7,
                "record_images": "none", "arms": [{"name": "scripted", "policy": "scripted"}]}
    assert load_experiment(_write(root, scripted), root=root).image_period_steps == 7


def test_local_workers_take_contiguous_blocks_of_equal_size():
    from act_eval_orchestrator.workers import contiguous_blocks

    cells = list(range(11))
    blocks = contiguous_blocks(cells, 3)
    assert blocks == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10]] and sum(blocks, []) == cells
    assert contiguous_blocks(list(range(120)), 2) == [list(range(60)), list(range(60, 120))]
    assert contiguous_blocks([5], 2) == [[5], []] and contiguous_blocks([], 2) == [[], []]
