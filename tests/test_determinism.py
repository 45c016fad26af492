"""A rollout through the ROS 2 nodes is bit-identical to the same rollout in one process (same
pose, checkpoint, execution mode, inference threads, torch_compile, image_period_steps), for 10
poses of each task."""
import dataclasses
import json

import numpy as np
import pytest
import torch

from act_eval_orchestrator.core.audit import audit_experiment
from act_eval_orchestrator.core.bagfile import read_bag_messages
from act_eval_orchestrator.core.inprocess import make_sim, rollout_in_process
from act_eval_orchestrator.runner import RunRequest, run_main
from act_policy_node.core.execution import ExecutionConfig
from act_policy_node.core.inference import ActPolicy
from act_policy_node.core.served_policy import has_cxx_compiler
from act_sim_node.core.config import load_sim_config
from nodeproc import ROOT
from tiny_policy import H, W, train_tiny

STEPS = 15
#: torch_compile compiles C++ (the node refuses without a compiler); the machines here have g++.
NEEDS_CXX = pytest.mark.skipif(not has_cxx_compiler(), reason="torch_compile needs a C++ compiler on PATH")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return train_tiny(tmp_path_factory.mktemp("det"))


@pytest.mark.parametrize("task, execution, threads, poses, compiled, period", [
    ("transfer_cube", "temporal_ensemble", 1, 10, "eager", 1), ("insertion", "chunked", 1, 10, "eager", 1),
    # an arm's num_threads and torch_compile reach the policy node and are reproduced in process
    # and by the audit
    ("transfer_cube", "temporal_ensemble", 2, 3, "eager", 1),
    pytest.param("transfer_cube", "temporal_ensemble", 1, 2, "inductor_frozen", 1, marks=NEEDS_CXX),
    # images rendered every 5th step only (the tiny chunk is 5): same rollout, frames kept
    ("transfer_cube", "chunked", 1, 3, "eager", 5)])
def test_poses_through_ros_equal_in_process(tmp_path, checkpoint, task, execution, threads, poses, compiled,
                                            period):
    (tmp_path / "sim.yaml").write_text(f"cameras: [top]\nimage_height_px: {H}\nimage_width_px: {W}\n")
    arm = {"name": "act", "policy": "act", "execution": execution, "checkpoints": {0: str(checkpoint)},
           **({"num_threads": threads} if threads != 1 else {}),
           **({"torch_compile": compiled} if compiled != "eager" else {})}
    exp = {"name": f"det_{task}", "task": task, "pose_suite": str(ROOT / f"config/poses/{task}_50.yaml"),
           "pose_indices": list(range(poses)), "episode_length_steps": STEPS,
           "sim_config": str(tmp_path / "sim.yaml"), "record_images": "none", "arms": [arm]}
    if period != 1:
        exp.update(image_period_steps=period, record_images="every_k", record_every_k=period)
    (tmp_path / "exp.yaml").write_text(json.dumps(exp))
    assert run_main(RunRequest(config=tmp_path / "exp.yaml", bags_root=tmp_path / "bags", progress=False,
                               report=False)) == 0
    torch.set_num_threads(threads)
    try:
        policy = ActPolicy(checkpoint, execution=ExecutionConfig(execution))
        policy.compile_model(compiled)
        sim_cfg = dataclasses.replace(load_sim_config(tmp_path / "sim.yaml"), image_period_steps=period)
        sim = make_sim(task, sim_cfg, STEPS)
        folders = sorted((tmp_path / "bags" / f"det_{task}" / "act" / "seed0").glob("pose*"))
        assert len(folders) == poses
        compare_with_in_process(folders, sim, policy)
        if period != 1:
            for folder in folders:
                meta = json.loads((folder / "episode.json").read_text())
                rendered = [k for k, h in enumerate(meta["frame_sha256"]["top"]) if h is not None]
                assert rendered == list(range(0, STEPS + 1, period))
                images = [t for t, _, _, _ in read_bag_messages(folder) if t == "/camera/top/image_raw"]
                assert len(images) == len(rendered)
            logs = "".join(p.read_text() for p in (tmp_path / "bags" / f"det_{task}" / "logs").glob("*.log"))
            assert f"every {period} steps" in logs and f"(every {period} step(s))" in logs
            report = audit_experiment(tmp_path / "bags" / f"det_{task}", repolicy=True)
            assert report.problems == [] and report.summary["repolicy_checked"] == poses
        if threads != 1 or compiled != "eager":
            record = json.loads((tmp_path / "bags" / f"det_{task}" / "experiment.json").read_text())
            assert record["arms"][0].get("num_threads", 1) == threads
            assert record["arms"][0].get("torch_compile", "eager") == compiled
            logs = "".join(p.read_text() for p in (tmp_path / "bags" / f"det_{task}" / "logs").glob("act_seed0*.log"))
            # the node ran with the arm's count and mode
            assert f"num_threads {threads}; torch_compile {compiled}" in logs
            report = audit_experiment(tmp_path / "bags" / f"det_{task}", repolicy=True)
            assert report.problems == [] and report.summary["repolicy_checked"] == poses
    finally:
        torch.set_num_threads(1)


def compare_with_in_process(folders, sim, policy):
    """Every recorded joint state, command, reward and the final sim state equal the same
    rollout in this process."""
    for folder in folders:
        meta = json.loads((folder / "episode.json").read_text())
        local = rollout_in_process(sim, policy, meta["initial_pose"], STEPS)
        by_topic = {"/joint_states": {}, "/joint_command": {}, "/sim_state": {}}
        for topic, _, _, m in read_bag_messages(folder, topics=list(by_topic)):
            if topic == "/sim_state":
                by_topic[topic][int(m.data[1])] = np.array(m.data[2:])
            else:
                step = (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) // 20_000_000
                by_topic[topic][step] = np.array(m.position)
        np.testing.assert_array_equal(np.stack([by_topic["/joint_states"][k] for k in range(STEPS + 1)]), local["qpos"])
        commands = np.stack([by_topic["/joint_command"][k] for k in range(STEPS)])
        np.testing.assert_array_equal(commands, local["commands"])
        assert meta["rewards"] == local["rewards"].tolist()
        # and the full simulator state at the end
        np.testing.assert_array_equal(by_topic["/sim_state"][STEPS], sim.full_state())
