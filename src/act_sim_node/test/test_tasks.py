"""The task registry is the one source of per-task facts, and a new task is one Task entry."""
import ast
import dataclasses
import pathlib

import numpy as np
import pytest

import act_sim_node
from act_sim_node import cli
from act_sim_node.core import constants as C
from act_sim_node.core.config import ConfigError, SimConfig
from act_sim_node.core.demos import DemoRecorder, generate_demos, plan_attempt
from act_sim_node.core.poses import PoseError, sample_initial_pose, validate_initial_pose
from act_sim_node.core.rewards import MAX_REWARD, is_success
from act_sim_node.core.scenes import load_model, scene_xml
from act_sim_node.core.trajectory import WaypointTrajectory
from act_sim_node.core.sim import AlohaEESim, AlohaSim
from act_sim_node.core.tasks import (TASKS, Task, TaskObject, get_task, object_pose_from_state,
                                     task_names)

PACKAGE = pathlib.Path(act_sim_node.__file__).parent


def _subcommand_choices(name: str):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[name]
    return tuple(next(a for a in sub._actions if a.dest == "task").choices)


def test_registry_lists_the_two_tasks_and_names_them_on_a_miss():
    assert task_names() == ("transfer_cube", "insertion") == tuple(TASKS)
    assert all(name == task.name for name, task in TASKS.items())
    with pytest.raises(ValueError, match="unknown task 'stacking'; expected one of transfer_cube, insertion"):
        get_task("stacking")
    with pytest.raises(ValueError, match="unknown task"):
        get_task(["transfer_cube"])
    with pytest.raises(ConfigError, match="task: unknown 'stacking'; expected one of transfer_cube, insertion"):
        SimConfig(task="stacking")
    with pytest.raises(dataclasses.FrozenInstanceError):
        get_task("insertion").episode_length_steps = 1


def test_cli_choices_episode_lengths_and_pose_ranges_come_from_the_registry():
    assert _subcommand_choices("demos") == _subcommand_choices("sample-poses") == task_names()
    assert SimConfig().task == task_names()[0]
    rng = np.random.default_rng(0)
    for name, task in TASKS.items():
        assert SimConfig(task=name).episode_steps == task.episode_length_steps
        assert SimConfig(task=name, human_length=True).episode_steps == task.human_episode_length_steps
        poses = np.stack([sample_initial_pose(name, rng) for _ in range(50)])
        assert poses.shape == (50, task.pose_length)
        for i, obj in enumerate(task.objects):
            xyz = poses[:, 7 * i: 7 * i + 3]
            lo, hi = np.array(obj.ranges_m).T
            assert np.all(xyz >= lo) and np.all(xyz <= hi)
    # The values the original ACT uses, stated here once more as the check of the table.
    assert get_task("insertion").object_names == ("peg", "socket")
    assert [t.human_episode_length_steps for t in TASKS.values()] == [400, 500]
    assert MAX_REWARD == 4 and is_success(4) and not is_success(3)


@pytest.mark.parametrize("name", task_names())
def test_scenes_rewards_and_qpos_layout_follow_the_task(name):
    task = get_task(name)
    for end_effector in (False, True):
        model = load_model(name, end_effector=end_effector)
        assert model.nq == task.model_nq == C.ROBOT_QPOS_SIZE + task.pose_length
    sim = AlohaSim(SimConfig(task=name, cameras=[]))
    assert sim.spec is task and sim._reward_fn is task.reward_fn
    pose = sample_initial_pose(name, np.random.default_rng(1))
    sim.reset(pose)
    sim.step(sim.joint_positions())
    state = sim.full_state()
    # the slice it replaces: time, then qpos; the objects follow the robot's 16 values
    np.testing.assert_array_equal(object_pose_from_state(name, state), state[1:1 + sim.model.nq][16:])
    np.testing.assert_array_equal(object_pose_from_state(task, state), sim.object_poses())


@pytest.mark.parametrize("bad", [np.zeros(0), np.zeros(10), np.zeros((2, 40)), "abc", [[1, 2], [3]]])
def test_object_pose_from_state_refuses_what_cannot_hold_a_state(bad):
    with pytest.raises(ValueError, match="sim state"):
        object_pose_from_state("transfer_cube", bad)


def _third_task() -> Task:
    """A task that is not registered: Transfer Cube's scenes and plan, a narrower cube range,
    short episodes and no planted variant."""
    return dataclasses.replace(
        get_task("transfer_cube"), name="narrow_cube", title="Narrow Cube",
        objects=(TaskObject("cube", ((0.05, 0.1), (0.45, 0.5), (0.05, 0.05))),),
        episode_length_steps=6, human_episode_length_steps=8, planted_choice_z_m=())


def test_a_third_task_object_is_accepted_by_every_task_function():
    third = _third_task()
    with pytest.raises(ValueError):
        get_task(third.name)   # not registered: the shipped registry is untouched
    pose = sample_initial_pose(third, np.random.default_rng(2))
    assert 0.05 <= pose[0] <= 0.1 and 0.45 <= pose[1] <= 0.5
    np.testing.assert_array_equal(validate_initial_pose(third, pose), pose)
    with pytest.raises(PoseError, match="narrow_cube cube x=0.15"):
        validate_initial_pose(third, [0.15, 0.5, 0.05, 1, 0, 0, 0])   # inside transfer_cube's range
    assert scene_xml(third, True) == scene_xml("transfer_cube", True)
    assert load_model(third).nq == third.model_nq
    original = WaypointTrajectory("transfer_cube", pose)
    np.testing.assert_array_equal(WaypointTrajectory(third, pose)(150), original(150))
    with pytest.raises(ValueError, match="planted_choice exists only for transfer_cube"):
        WaypointTrajectory(third, pose, planted_choice=0)
    state = np.concatenate([[0.0], np.zeros(16), pose, np.zeros(30)])
    np.testing.assert_array_equal(object_pose_from_state(third, state), pose)
    with pytest.raises(ValueError, match="Task.objects"):
        dataclasses.replace(third, objects=())
    with pytest.raises(ValueError, match="Task.episode_length_steps"):
        dataclasses.replace(third, episode_length_steps=0)


def test_a_registered_third_task_runs_through_config_cli_sims_and_demos(monkeypatch, tmp_path):
    """Registering the entry (here only for this test) is all the name-keyed code needs."""
    third = _third_task()
    monkeypatch.setitem(TASKS, third.name, third)
    assert third.name in _subcommand_choices("demos")
    config = SimConfig(task=third.name, cameras=[])
    assert config.episode_steps == 6 and SimConfig(task=third.name, human_length=True).episode_steps == 8
    pose, choice = plan_attempt(third.name, 0, 0, planted=False)
    sim = AlohaSim(config)
    sim.reset(pose)
    while not sim.done:
        obs = sim.step(sim.joint_positions())
    assert obs.step == 6 and 0 <= obs.max_reward <= MAX_REWARD
    assert AlohaEESim(config).spec is third
    episode = DemoRecorder(config).record(0, pose, choice)
    assert episode.action.shape == (6, C.N_JOINTS) and episode.rewards.shape == (6,)
    with pytest.raises(ValueError, match="--planted-choice exists only for transfer_cube"):
        generate_demos(config, 1, 0, tmp_path / "ds", planted_choice=True, progress=False)


def _string_constants(path: pathlib.Path):
    tree = ast.parse(path.read_text())
    docstrings = {id(node.body[0].value) for node in ast.walk(tree)
                  if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)) and node.body
                  and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings]


def test_no_module_but_the_registry_spells_a_task_name():
    """Task names as code (string literals, f-string parts) appear only in core/tasks.py."""
    offenders = []
    for path in sorted([*PACKAGE.glob("core/*.py"), PACKAGE / "cli.py"]):
        if path.name == "tasks.py":
            continue
        for lineno, value in _string_constants(path):
            if any(name in value for name in task_names()):
                offenders.append(f"{path.name}:{lineno}: {value!r}")
    assert offenders == []
