"""Fault injection: kill -9 of each node mid-episode, a hung policy, an interrupted
orchestrator. Each run must end with the same episodes and results as an unfaulted run,
with no leftover partial bags."""
import json
import os
import signal
import subprocess
import time

import psutil
import pytest

from nodeproc import ROOT, LoadBudget

STEPS = 300


def write_experiment(tmp_path):
    exp = {"name": "faults", "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
           "pose_indices": [0, 1, 2], "episode_length_steps": STEPS,
           "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "none",
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]}]}
    path = tmp_path / "exp.yaml"
    path.write_text(json.dumps(exp))
    return path


def _default_sigint():
    # A test session started in the background by a non-interactive shell (`cmd &`, nohup)
    # inherits SIGINT ignored, and so would the run: give it Ctrl-C back, as in a terminal.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start_run(path, bags):
    return subprocess.Popen(["act-eval", "run", str(path), "--bags", str(bags), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_default_sigint)


def finished(bags):
    return sorted((bags / "faults").glob("scripted/seed0/pose*/episode.json"))


def child(run, needle, timeout=60):
    budget = LoadBudget(timeout)
    while not budget.expired():
        for proc in psutil.Process(run.pid).children(recursive=True):
            try:
                if needle in " ".join(proc.cmdline()):
                    return proc
            except psutil.NoSuchProcess:
                continue
        time.sleep(0.1)
    raise AssertionError(f"no child process matching {needle!r}")


def wait_for_episodes(bags, n, run, timeout=120):
    budget = LoadBudget(timeout)
    while len(finished(bags)) < n:
        assert run.poll() is None, run.stdout.read()
        assert not budget.expired(), "episodes did not finish"
        time.sleep(0.05)


def outcome(bags):
    return {p.parent.name: json.loads(p.read_text())["rewards"] for p in finished(bags)}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ref")
    run = start_run(write_experiment(tmp), tmp / "bags")
    out, _ = run.communicate(timeout=300)
    assert run.returncode == 0, out
    return outcome(tmp / "bags"), json.loads((tmp / "bags/faults/results.json").read_text())



@pytest.mark.parametrize("fault", ["kill_policy", "kill_sim", "hang_policy"])
def test_node_faults_are_detected_and_the_episode_rerun(tmp_path, reference, fault):
    bags = tmp_path / "bags"
    run = start_run(write_experiment(tmp_path), bags)
    wait_for_episodes(bags, 1, run)
    time.sleep(0.5)   # well inside the second episode (~2-3 s long)
    victim = child(run, "act_sim_node/sim" if fault == "kill_sim" else "scripted_policy")
    from act_eval_orchestrator.launch import mapped_shm_files
    victim_shm = {p for p in mapped_shm_files(victim.pid) if "fastrtps_port" not in p}
    if fault == "hang_policy":
        victim.send_signal(signal.SIGSTOP)
    else:
        victim.send_signal(signal.SIGKILL)
    out, _ = run.communicate(timeout=300)
    assert run.returncode == 0, out
    assert "restarting the nodes" in out, out
    ref_episodes, ref_results = reference
    assert outcome(bags) == ref_episodes                 # same episodes, same rewards
    # The replacement sim numbers its episodes above the killed one's (2 above the last id it
    # announced), so no late message of the killed attempt can carry a rerun episode's id.
    ids = [json.loads(p.read_text())["sim_episode_id"] for p in finished(bags)]
    assert ids[1] >= ids[0] + 3 and ids[2] == ids[1] + 1, ids
    assert not list((bags / "faults").rglob(".staging-*"))
    # The dead node's own Fast DDS segments were removed (kill -9 leaves them behind).
    assert victim_shm and not [p for p in victim_shm if os.path.exists(p)]
    # All node processes of the run are gone.
    assert not psutil.pid_exists(victim.pid) or victim.status() == psutil.STATUS_ZOMBIE


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_orchestrator_leaves_complete_bags_and_a_rerun_finishes(tmp_path, reference, sig):
    bags = tmp_path / "bags"
    path = write_experiment(tmp_path)
    run = start_run(path, bags)
    wait_for_episodes(bags, 1, run)
    time.sleep(0.5)
    kids = psutil.Process(run.pid).children(recursive=True)
    run.send_signal(sig)
    out, _ = run.communicate(timeout=60)
    assert run.returncode != 0
    psutil.wait_procs(kids, timeout=15)
    assert all(not k.is_running() or k.status() == psutil.STATUS_ZOMBIE for k in kids), "nodes left running"
    partial = outcome(bags)
    assert 1 <= len(partial) < 3
    for p in (bags / "faults").glob("scripted/seed0/pose*"):
        assert (p / "episode.json").is_file() and (p / "metadata.yaml").is_file()   # only complete bags
    rerun = start_run(path, bags)
    out, _ = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, out
    ref_episodes, ref_results = reference
    assert outcome(bags) == ref_episodes
    results = json.loads((bags / "faults/results.json").read_text())
    drop = ("generated", "provenance", "created", "wall_time_s")

    def kept(r):   # the code revision moves when commits land while the test runs
        for task in r.get("tasks", {}).values():
            task.get("provenance", {}).pop("code_revisions", None)
        return {k: v for k, v in r.items() if k not in drop}
    assert kept(results) == kept(ref_results)


def test_an_episode_that_keeps_failing_stops_the_run_with_a_clear_error(tmp_path):
    """A checkpoint that the policy node cannot load: each attempt's node dies; after 3
    attempts the run stops (exit 2, one line naming the episode) instead of looping."""
    from tiny_policy import train_tiny

    stem = train_tiny(tmp_path)
    weights = stem.with_name(stem.name + ".safetensors")
    weights.write_bytes(weights.read_bytes()[:100])           # truncated weights
    exp = json.loads(write_experiment(tmp_path).read_text())
    exp["arms"] = [{"name": "broken", "policy": "act", "execution": "chunked", "checkpoints": {0: str(stem)}}]
    path = tmp_path / "broken.yaml"
    path.write_text(json.dumps(exp))
    out = subprocess.run(["act-eval", "run", str(path), "--bags", str(tmp_path / "bags"), "--quiet"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stdout + out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert "broken seed 0 pose 0: failed 3 time(s)" in last, out.stderr
    assert not list((tmp_path / "bags" / "faults").glob("broken/seed0/pose*"))
