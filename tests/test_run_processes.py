"""Processes and locks of `act-eval run` (issue 10), with real processes: nodes die with a
killed runner and hold its ROS domain until they are gone; lock files never follow a
symlink; a dirty checkout is recorded as dirty; a changed config is refused before anything,
also when every cell is finished."""
import json
import os
import signal
import subprocess
import time

import psutil
import yaml
import pytest

from act_eval_orchestrator.launch import (DOMAIN_IDS, NodeProcess, claim_ros_domain, domain_lock_path,
                                          lock_dir, try_lock)
from nodeproc import ROOT, LoadBudget


def write_experiment(tmp_path, name="procs", steps=300, poses=(0, 1, 2)):
    exp = {"name": name, "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
           "pose_indices": list(poses), "episode_length_steps": steps,
           "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "none",
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]}]}
    path = tmp_path / f"{name}.yaml"
    path.write_text(json.dumps(exp))
    return path


def alive(proc: psutil.Process) -> bool:
    try:
        return proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def node_children(run, timeout=120):
    """The sim and policy processes of `run`, once both exist."""
    budget = LoadBudget(timeout)
    while not budget.expired():
        assert run.poll() is None, run.stdout.read()
        nodes = [p for p in psutil.Process(run.pid).children(recursive=True)
                 if any(n in " ".join(p.cmdline()) for n in ("act_sim_node/sim", "scripted_policy"))]
        if len(nodes) == 2:
            return nodes
        time.sleep(0.1)
    raise AssertionError("the run's nodes did not start")


def test_kill_9_of_the_runner_takes_its_nodes_and_frees_the_domain_only_then(tmp_path):
    bags = tmp_path / "bags"
    run = subprocess.Popen(["act-eval", "run", str(write_experiment(tmp_path)), "--bags", str(bags), "--quiet"],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    nodes = []
    try:
        nodes = node_children(run)
        budget = LoadBudget(120)
        while not list(bags.glob("procs/scripted/seed0/pose*/episode.json")):   # nodes at work
            assert run.poll() is None and not budget.expired(), "no episode finished"
            time.sleep(0.05)
        domain = int(nodes[0].environ()["ROS_DOMAIN_ID"])
        assert try_lock(domain) is None                     # claimed while the run lives
        run.send_signal(signal.SIGKILL)
        run.wait()
        teardown = LoadBudget(10)
        while True:
            lock = try_lock(domain)
            if lock is not None:   # free only once every node holding it has exited
                assert not [p.pid for p in nodes if alive(p)], "domain free while a node still runs"
                lock.release()
                break
            left = [p.pid for p in nodes if alive(p)]
            assert not teardown.expired(), f"nodes still running 10 s (load-stretched) after kill -9: {left}"
            time.sleep(0.05)
        assert not [p for p in nodes if alive(p)]
    finally:
        if run.poll() is None:
            run.kill()
        for p in nodes:   # only if the test failed: the nodes this run started
            if alive(p):
                p.kill()


def test_a_node_holds_the_domain_lock_until_it_exits(tmp_path):
    lock = claim_ros_domain(base=tmp_path)
    node = NodeProcess("act_policy_node", "scripted_policy", {"task": "transfer_cube"},
                       tmp_path / "policy.log", hold=[lock.fileno()])
    try:
        lock.release()                                      # the runner's copy is closed ...
        time.sleep(0.5)
        assert node.alive(), node.log_tail()
        assert try_lock(lock.domain, base=tmp_path) is None  # ... the node's copy still holds it
    finally:
        node.stop()
    again = try_lock(lock.domain, base=tmp_path)
    assert again is not None
    again.release()


def test_lock_files_never_follow_a_planted_symlink(tmp_path):
    folder = lock_dir(tmp_path)
    assert folder.stat().st_mode & 0o777 == 0o700
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    os.symlink(target, domain_lock_path(DOMAIN_IDS[0], tmp_path))
    with pytest.raises(OSError, match="symlink"):
        try_lock(DOMAIN_IDS[0], tmp_path)
    assert target.read_text() == "keep me"
    # An existing lock file is locked, not truncated.
    domain_lock_path(DOMAIN_IDS[1], tmp_path).write_text("old contents")
    lock = try_lock(DOMAIN_IDS[1], tmp_path)
    assert lock is not None and domain_lock_path(DOMAIN_IDS[1], tmp_path).read_text() == "old contents"
    lock.release()


def test_a_lock_folder_that_is_a_symlink_or_shared_is_refused(tmp_path):
    name = f"act_harness-{os.getuid()}"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    (tmp_path / "a").mkdir()
    os.symlink(elsewhere, tmp_path / "a" / name)
    with pytest.raises(RuntimeError, match="not a private directory"):
        lock_dir(tmp_path / "a")
    (tmp_path / "b" / name).mkdir(parents=True)
    os.chmod(tmp_path / "b" / name, 0o777)
    with pytest.raises(RuntimeError, match="not a private directory"):
        claim_ros_domain(base=tmp_path / "b")


def test_dirty_checkout_is_recorded_dirty_and_a_changed_config_is_refused_first(tmp_path):
    """A run from a checkout with modified tracked files records `<sha>-dirty`. Then the same
    experiment name with another config, every cell finished, stops with one line before
    anything is written (the report stays as it was)."""
    repo = tmp_path / "checkout"
    repo.mkdir()
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@example.com"]
    (repo / "file.txt").write_text("a\n")
    subprocess.run(git + ["init", "-q"], check=True)
    subprocess.run(git + ["add", "file.txt"], check=True)
    subprocess.run(git + ["commit", "-q", "-m", "x"], check=True)
    sha = subprocess.run(git + ["rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()
    (repo / "file.txt").write_text("b\n")                    # modified: dirty
    env = dict(os.environ, ACT_HARNESS_ROOT=str(repo))
    path = write_experiment(tmp_path, "dirty", steps=20, poses=(0,))
    bags = tmp_path / "bags"
    out = subprocess.run(["act-eval", "run", str(path), "--bags", str(bags), "--quiet"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    meta = json.loads((bags / "dirty/scripted/seed0/pose0/episode.json").read_text())
    assert meta["code_revision"] == f"{sha}-dirty"
    report = (bags / "dirty/results.md").stat().st_mtime_ns
    out = subprocess.run(["act-eval", "run", str(path), "--bags", str(bags), "--quiet",
                          "--set", "record_images=all"], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "recorded" not in out.stdout, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "different config named 'dirty'" in lines[0], out.stderr
    assert (bags / "dirty/results.md").stat().st_mtime_ns == report


@pytest.mark.parametrize("value", ["off", "it's: 1"])
def test_string_parameters_reach_a_node_as_the_same_string(tmp_path, value):
    """NodeProcess passes `-p name:=literal`, which rcl reads as YAML: a string YAML would read
    as a bool, a number, null or a mapping is quoted, so the node sees the string itself (here
    the policy node's torch_compile check echoes what it got)."""
    from act_eval_orchestrator.launch import format_param

    for text in ("off", "on", "123", "null", "a: b", "it's", "[x]", "#", "plain", "zoo/x/best"):
        assert yaml.safe_load(format_param(text)) == text
        assert yaml.safe_load(format_param(["a,b", text])) == ["a,b", text]
    assert format_param("zoo/x/best") == "zoo/x/best"   # what needs no quotes gets none
    node = NodeProcess("act_policy_node", "policy", {"checkpoint": str(tmp_path / "absent"), "torch_compile": value},
                       tmp_path / "policy.log")
    try:
        node.proc.wait(timeout=60)
    finally:
        node.stop()
    assert node.proc.returncode == 2
    assert f"parameter torch_compile must be one of ('eager', 'inductor_frozen'), got {value!r}" in node.log_tail()
