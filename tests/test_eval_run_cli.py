"""`act-eval run` as a user runs it: bad inputs stop it with one line and write nothing;
--attach drives nodes started separately (`ros2 run`), so a policy node can be swapped."""
import argparse
import json
import subprocess

import pytest

from act_eval_orchestrator.runner import run_main
from nodeproc import ROOT

SUITE = str(ROOT / "config/poses/transfer_cube_50.yaml")


def act_eval(*args, cwd):
    return subprocess.run(["act-eval", *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def base_config(tmp_path, **changes):
    exp = {"name": "bad", "task": "transfer_cube", "pose_suite": SUITE, "pose_indices": [0],
           "episode_length_steps": 5, "sim_config": str(ROOT / "config/sim_cpu.yaml"),
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]}]}
    exp.update(changes)
    return exp


@pytest.mark.parametrize("change, needle", [
    ({"compare": ["scripted", "nobody"]}, "nobody"),
    ({"arms": [{"name": "a", "policy": "act", "checkpoints": {0: "zoo/missing/best"}}]}, "missing checkpoint"),
    ({"pose_suite": str(ROOT / "config/poses/insertion_50.yaml")}, "insertion"),
    ({"colour": "red"}, "unknown key"),
])
def test_bad_experiments_fail_with_one_line_and_write_nothing(tmp_path, change, needle):
    path = tmp_path / "exp.yaml"
    path.write_text(json.dumps(base_config(tmp_path, **change)))
    out = act_eval("run", str(path), "--bags", str(tmp_path / "bags"), cwd=tmp_path)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], out.stderr
    assert not (tmp_path / "bags").exists()


def test_malformed_yaml_fails_cleanly(tmp_path):
    path = tmp_path / "exp.yaml"
    path.write_text("name: [unclosed\n")
    out = act_eval("run", str(path), "--bags", str(tmp_path / "bags"), cwd=tmp_path)
    assert out.returncode == 2 and "malformed YAML" in out.stderr and not (tmp_path / "bags").exists()


def test_attach_drives_nodes_started_separately(tmp_path, start_node):
    """The user starts the sim and a (scripted) policy node; the runner only resets, records
    and scores. Then that policy node is stopped and another started for a second seed."""
    steps = 30
    exp = base_config(tmp_path, name="attached", pose_indices=[0, 1], episode_length_steps=steps)
    exp["arms"] = [{"name": "scripted", "policy": "scripted", "seeds": [0, 1]}]
    path = tmp_path / "exp.yaml"
    path.write_text(json.dumps(exp))
    start_node("act_sim_node", "sim", {"config": str(ROOT / "config/sim_cpu.yaml"),
                                       "episode_length_steps": steps})
    for seed in (0, 1):
        policy = start_node("act_policy_node", "scripted_policy", {"episode_length_steps": steps},
                            name=f"policy{seed}")
        assert run_main(argparse.Namespace(config=str(path), bags=str(tmp_path / "bags"), set=[],
                                           attach=True, arm=["scripted"], seed=[seed], quiet=True,
                                           no_report=True)) == 0
        policy.stop()
    done = sorted((tmp_path / "bags" / "attached").glob("scripted/seed*/pose*/episode.json"))
    assert len(done) == 4
    for p in done:
        meta = json.loads(p.read_text())
        assert len(meta["rewards"]) == steps and meta["max_reward"] >= 0
