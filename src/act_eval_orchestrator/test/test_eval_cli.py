import os
import subprocess
import sys
import types

import yaml

from act_eval_orchestrator.cli import main
from act_eval_orchestrator.core.pose_suite import load_pose_suite
from orchestrator_test_utils import REPO_ROOT


def test_poses_writes_a_suite_once(tmp_path, capsys):
    out = tmp_path / "config/poses/cube_3.yaml"
    argv = ["poses", "--task", "transfer_cube", "--count", "3", "--seed", "5", "--out", str(out)]
    assert main(argv) == 0
    suite = load_pose_suite(out, expected_task="transfer_cube")
    assert (suite["count"], suite["seed"]) == (3, 5)
    assert suite["content_hash"][:16] in capsys.readouterr().out
    before = out.read_text()
    assert main(argv[:-1] + [str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already exists" in err
    assert out.read_text() == before


def test_run_calls_the_runner_lazily(monkeypatch):
    seen = {}
    fake = types.ModuleType("act_eval_orchestrator.runner")
    fake.run_main = lambda args: seen.update(args=args)
    monkeypatch.setitem(sys.modules, "act_eval_orchestrator.runner", fake)
    assert main(["run", "config/experiments/x.yaml", "--attach", "--bags", "/tmp/b",
                 "--set", "episode_length_steps=20", "--set", "record_images=none"]) == 0
    args = seen["args"]
    assert (args.config, args.attach, args.bags) == ("config/experiments/x.yaml", True, "/tmp/b")
    assert args.set == ["episode_length_steps=20", "record_images=none"]
    assert (args.arm, args.seed, args.quiet) == (None, None, False)
    assert main(["run", "x.yaml", "--attach", "--arm", "a", "--seed", "2", "--quiet"]) == 0
    assert (seen["args"].arm, seen["args"].seed, seen["args"].quiet) == (["a"], [2], True)


def test_run_errors_are_one_line(monkeypatch, capsys):
    fake = types.ModuleType("act_eval_orchestrator.runner")

    def refuse(args):
        raise ValueError("x.yaml: compare: unknown arm 'b'")
    fake.run_main = refuse
    monkeypatch.setitem(sys.modules, "act_eval_orchestrator.runner", fake)
    assert main(["run", "x.yaml"]) == 2
    assert capsys.readouterr().err == "act-eval run: error: x.yaml: compare: unknown arm 'b'\n"


def test_console_script_declared():
    setup = (REPO_ROOT / "src/act_eval_orchestrator/setup.py").read_text()
    assert '"act-eval = act_eval_orchestrator.cli:main"' in setup


def test_core_imports_no_ros():
    code = ("import sys\n"
            "import act_eval_orchestrator.core.pose_suite, act_eval_orchestrator.core.experiment\n"
            "import act_eval_orchestrator.core.scoring, act_eval_orchestrator.core.stats\n"
            "import act_eval_orchestrator.core.report, act_eval_orchestrator.cli\n"
            "import act_eval_orchestrator.core.episode_record, act_eval_orchestrator.core.policy_kinds\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'torch', 'mujoco')]\n"
            "assert not bad, bad\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO_ROOT / "src/act_sim_node"), str(REPO_ROOT / "src/act_policy_node"),
         str(REPO_ROOT / "src/act_eval_orchestrator")]))
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr[-400:]


def test_shipped_suites_are_plain_safe_yaml():
    for path in sorted((REPO_ROOT / "config/poses").glob("*.yaml")):
        assert "!!" not in path.read_text()
        assert yaml.safe_load(path.read_text())["format"] == "act-pose-suite/1"
