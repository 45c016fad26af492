"""`act-eval run --ray` on a real multi-node Ray cluster on this machine.

ray.cluster_utils.Cluster starts a head node without CPUs (so no actor lands beside the
driver) and worker nodes of one CPU each: separate raylets and object stores, as separate
hosts would have. The driver is the `act-eval run` CLI in a process of its own; each actor
claims a ROS domain of its own and starts its own sim/policy pair. Checked against one local
worker: the same episodes, rewards, /sim_state and frame hashes (compare_experiments
which zeroes each sim's own episode counter), and `act-eval audit` passes.

Every cluster here listens on 127.0.0.1 only and has a Ray temp folder of its own
(ray_cluster.LoopbackCluster); drivers get its environment (`cluster.env()`), so `--ray auto`
finds that cluster and no other.
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from act_eval_orchestrator.core.bagfile import read_bag_messages
from act_eval_orchestrator.launch import mapped_shm_files
from act_eval_orchestrator.ray_cluster import OBJECT_STORE_MB, descendants, listening_sockets, start_cluster
from act_eval_orchestrator.ray_config import is_loopback
from nodeproc import ROOT

# Four poses for two actors: when the first bag is in, three episodes are left and both actors
# hold one (running, or queued to it), so a fault on either interrupts an episode (see
# test_fault_mid_run). With three poses that depended on timing and failed both ways.
STEPS = 200
POSES = [3, 4, 5, 6]


def write_experiment(folder: pathlib.Path, name: str) -> pathlib.Path:
    exp = {"name": name, "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
           "pose_indices": POSES, "episode_length_steps": STEPS,
           "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "none",
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]}]}
    path = folder / f"{name}.yaml"
    path.write_text(json.dumps(exp))
    return path


def act_eval(*args, timeout=600, env=None):
    return subprocess.run(["act-eval", *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env)



def contents(folder):
    """{(seed, pose): (rewards, sim_state without its (episode, step) prefix, frame hashes)}."""
    out = {}
    for meta_path in sorted(folder.glob("scripted/seed*/pose*/episode.json")):
        meta = json.loads(meta_path.read_text())
        states = [m.data for t, _, _, m in read_bag_messages(meta_path.parent, topics=["/sim_state"])]
        out[(meta["seed"], meta["pose_index"])] = (meta["rewards"], np.stack([s[2:] for s in states]),
                                                   meta["frame_sha256"])
    return out


def assert_same_as_local(local, folder):
    """Same cells, rewards, states and frame hashes as the local run; compare_experiments and
    the audit agree; nothing partial or doubled is left."""
    a, b = contents(local), contents(folder)
    assert sorted(a) == sorted(b) == [(0, p) for p in POSES]
    for key in a:
        assert a[key][0] == b[key][0]
        np.testing.assert_array_equal(a[key][1], b[key][1])
        assert a[key][2] == b[key][2]
    out = subprocess.run([sys.executable, str(ROOT / "scripts/compare_experiments.py"),
                          str(local), str(folder)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and f"IDENTICAL ({len(POSES)} episodes" in out.stdout, out.stdout + out.stderr
    audit = act_eval("audit", folder)
    assert audit.returncode == 0 and "PASS" in audit.stdout, audit.stdout + audit.stderr
    assert not list(folder.rglob(".staging-*"))
    assert len(list(folder.glob("*/seed*/pose*"))) == len(POSES)


@pytest.fixture(scope="module")
def started(tmp_path_factory):
    """(the reference: one local worker's bags, the cluster); shut down in all cases."""
    tmp = tmp_path_factory.mktemp("ray_local")
    out = act_eval("run", write_experiment(tmp, "tiny_ray"), "--bags", tmp / "bags", "--quiet", "--no-report")
    assert out.returncode == 0, out.stdout + out.stderr
    c = start_cluster()
    try:
        yield tmp / "bags" / "tiny_ray", c
    finally:
        c.shutdown()


def test_two_actors_equal_one_local_worker(tmp_path, started):
    """`--ray auto` attaches to the project's cluster and says so; actors on two nodes, the
    driver committing what they return (no shared file system assumed), give the bags of one
    local worker. A third node, whose raylet cannot import the project, is left out with one
    warning. Every TCP socket (Ray's traffic is gRPC over TCP) that a process of the run
    (GCS, raylets, agents, workers, the driver) listens on, sampled throughout, is on
    127.0.0.1. (UDP sockets are Fast DDS's: the recorder's in each actor, and the nodes'.)"""
    local_run, cluster = started
    bad = cluster.add_node(num_cpus=1, object_store_memory=OBJECT_STORE_MB * 2 ** 20, env_vars={"PYTHONPATH": ""})
    ours = set()   # Fast DDS files the run's processes mapped (others' runs on this host share /dev/shm)
    try:
        driver = subprocess.Popen(["act-eval", "run", str(write_experiment(tmp_path, "tiny_ray")), "--bags",
                                   str(tmp_path / "bags"), "--quiet", "--no-report", "--ray", "auto", "--actors", "2",
                                   "--ray-set", "commit=driver"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True, env=cluster.env())
        sockets = set()
        while driver.poll() is None:
            pids = [*cluster.processes(), driver.pid]
            sockets |= {(proto, ip, port) for _, proto, ip, port in listening_sockets(pids) if proto.startswith("tcp")}
            ours |= set().union(*(mapped_shm_files(p) for p in pids))
            time.sleep(0.5)
        stdout, stderr = driver.communicate()
    finally:
        cluster.remove_node(bad)
    assert driver.returncode == 0, stdout + stderr
    assert f"Ray cluster {cluster.address}: 4 node(s)" in stdout and "this project's" in stdout, stdout
    assert f"recorded {len(POSES)} episode(s)" in stdout
    warnings = [ln for ln in stderr.splitlines() if "left out" in ln]
    assert len(warnings) == 1 and bad.node_id[:8] in warnings[0] and "ModuleNotFoundError" in warnings[0], stderr
    assert {port for _, _, port in sockets} >= {int(cluster.address.rsplit(":", 1)[1])}, sockets   # the GCS
    exposed = sorted(s for s in sockets if not is_loopback(s[1]))
    assert not exposed, exposed
    assert_same_as_local(local_run, tmp_path / "bags" / "tiny_ray")
    # the actors stopped their nodes at the end, and the nodes obeyed SIGINT (they inherited
    # the Ray worker's ignored SIGINT before and were killed): no segment of theirs is left
    assert any("fastrtps_port" not in p for p in ours), ours
    in_use = set().union(*(mapped_shm_files(int(p)) for p in os.listdir("/proc") if p.isdigit()))
    left = [p for p in ours if os.path.exists(p) and "fastrtps_port" not in p and p not in in_use]
    assert not left, left


def _actor_raylets():
    """{actor worker pid: its raylet's pid} for the EpisodeActor processes on this machine."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmd = pathlib.Path(f"/proc/{entry}/cmdline").read_bytes()
            stat = pathlib.Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        if cmd.startswith(b"ray::EpisodeActor"):
            found[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    return found


def _signal_all(pids, sig) -> None:
    """Send `sig` to each of `pids` that still exists."""
    for pid in pids:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


#: The suite runs the node-removal fault; ACT_RAY_ALL_FAULTS=1 adds kill -9 of an actor and a
#: frozen (SIGSTOP) actor, ~1 min each (docs/scaling.md has their output).
ALL_FAULTS = os.environ.get("ACT_RAY_ALL_FAULTS") == "1"
OPTIONAL = pytest.mark.skipif(not ALL_FAULTS, reason="set ACT_RAY_ALL_FAULTS=1 for this fault")


@pytest.mark.parametrize("fault", ["remove_node", pytest.param("kill9", marks=OPTIONAL),
                                   pytest.param("hang", marks=OPTIONAL)])
def test_fault_mid_run(tmp_path, started, fault):
    """When the first bag is in, both actors are frozen (SIGSTOP on their process trees), so
    neither can finish what it holds. Then one actor's node is removed (remove_node), the actor
    is killed with SIGKILL (kill9) or stays frozen (hang: the driver finds it silent and kills
    it), and the other goes on: the lost episode is rescheduled, Ray restarts the actor (on the
    node without an actor when its own is gone), and the run ends with exactly the local run's
    bags. The Fast DDS files that the victim's node processes mapped are gone at the end
    (removed on its host by the actors: the one Ray restarts, and each at close)."""
    local_run, cluster = started
    spare = cluster.add_node(num_cpus=1, object_store_memory=OBJECT_STORE_MB * 2 ** 20)
    folder = tmp_path / "bags" / "tiny_ray"
    log = open(tmp_path / "driver.log", "w")
    driver = subprocess.Popen(["act-eval", "run", str(write_experiment(tmp_path, "tiny_ray")), "--bags",
                               str(tmp_path / "bags"), "--quiet", "--no-report", "--ray", cluster.address,
                               "--actors", "2"], stdout=log, stderr=subprocess.STDOUT, text=True)
    frozen = []
    try:
        deadline = time.monotonic() + 400
        # Four poses, two actors: once one bag is written, three episodes remain. The actor that
        # wrote it is given the third pose (or has it queued: a frozen actor still holds a call
        # sent to it); the other runs the second, unless it has just finished it, and then it is
        # given the fourth. Either way both hold an unrecorded episode while they are frozen,
        # whatever the machine's speed (timing-based choices of the moment failed on fast CPUs).
        while not list(folder.glob("scripted/seed0/pose*/episode.json")):
            assert driver.poll() is None and time.monotonic() < deadline, (tmp_path / "driver.log").read_text()
            time.sleep(0.05)
        actors = _actor_raylets()
        assert len(actors) == 2, actors
        trees = {a: [a, *descendants(a)] for a in actors}
        for pids in trees.values():
            _signal_all(pids, signal.SIGSTOP)
            frozen += pids
        recorded = len(list(folder.glob("scripted/seed0/pose*/episode.json")))
        assert recorded <= 2, recorded
        victim, other = sorted(actors)
        victim_shm = set().union(*(mapped_shm_files(p) for p in trees[victim]))
        assert victim_shm, trees[victim]
        if fault == "remove_node":
            raylets = {node.all_processes["raylet"][0].process.pid: node for node in cluster.worker_nodes}
            # Ray may have placed an actor on the node added above: the node left without an
            # actor, whichever it is, is where the restarted actor goes.
            assert len(set(raylets) - set(actors.values())) == 1, (raylets, actors)
            cluster.remove_node(raylets[actors[victim]], allow_graceful=False)
        elif fault == "kill9":
            os.kill(victim, signal.SIGKILL)
        # the victim's node processes (they stop when their actor is gone) and the other actor
        # go on; a hung victim stays frozen until the driver kills it
        _signal_all([p for p in frozen if p != victim], signal.SIGCONT)
        driver.wait(timeout=400)
    finally:
        _signal_all(frozen, signal.SIGCONT)
        if driver.poll() is None:
            driver.send_signal(signal.SIGINT)
            driver.wait(timeout=60)
        log.close()
        if fault != "remove_node":   # back to two worker nodes for the next test
            cluster.remove_node(spare)
    text = (tmp_path / "driver.log").read_text()
    assert driver.returncode == 0, text
    assert "rescheduled" in text, text
    if fault == "hang":
        assert "hung" in text, text
    assert_same_as_local(local_run, folder)
    in_use = set().union(*(mapped_shm_files(int(p)) for p in os.listdir("/proc") if p.isdigit()))
    left = sorted(f for f in victim_shm if os.path.exists(f) and f not in in_use)
    assert not left, left


def _freeze_actors() -> tuple:
    """SIGSTOP every EpisodeActor process on this machine and its node processes: (actor pids,
    all frozen pids)."""
    actors = _actor_raylets()
    frozen = [p for a in actors for p in [a, *descendants(a)]]
    _signal_all(frozen, signal.SIGSTOP)
    return list(actors), frozen


def test_head_lost_mid_run(tmp_path, started):
    """The head of a cluster of its own dies (all its processes SIGKILLed) while both actors
    hold an episode (frozen, so neither can finish it first): the driver stops after
    HEAD_LOSS_S with one line on stderr that says how to resume, exit 2, no traceback; no
    probe or staging file is left in the bags folder, and no process of that cluster or of the
    driver is left once the cluster is shut down. The rerun (on the module's cluster) records
    the rest, and the bags equal the local run's."""
    from act_eval_orchestrator.ray_join import HEAD_LOSS_S

    local_run, _ = started
    cluster = start_cluster()
    address = cluster.address
    folder = tmp_path / "bags" / "tiny_ray"
    frozen, actors, driver = [], [], None
    try:
        driver = subprocess.Popen(["act-eval", "run", str(write_experiment(tmp_path, "tiny_ray")), "--bags",
                                   str(tmp_path / "bags"), "--quiet", "--no-report", "--ray", cluster.address,
                                   "--actors", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  env=cluster.env())
        deadline = time.monotonic() + 400
        while not list(folder.glob("scripted/seed0/pose*/episode.json")):
            assert driver.poll() is None and time.monotonic() < deadline, driver.communicate()
            time.sleep(0.05)
        actors, frozen = _freeze_actors()
        assert len(actors) == 2, actors
        driver_children = descendants(driver.pid)
        assert list(folder.glob(".staging-ray-probe-*")), list(folder.iterdir())   # commit auto: actors write
        cluster.head_node.kill_all_processes(check_alive=False, allow_graceful=False)
        lost_at = time.monotonic()
        stdout, stderr = driver.communicate(timeout=HEAD_LOSS_S + 60)
        took = time.monotonic() - lost_at
        driver_left = [p for p in driver_children if os.path.exists(f"/proc/{p}")]
    finally:
        _signal_all(actors, signal.SIGKILL)   # as their raylets would, 60 s after losing the head
        _signal_all(frozen, signal.SIGCONT)
        if driver is not None and driver.poll() is None:
            driver.kill()
            driver.wait()
        cluster.shutdown()
    assert driver.returncode == 2, stdout + stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert f"lost the Ray cluster's head {address}" in lines[0] and "rerun the same command" in lines[0], lines
    assert took < HEAD_LOSS_S + 30, took
    assert not driver_left, driver_left
    assert not list(folder.glob(".staging-*")), list(folder.iterdir())
    left = cluster.processes()
    assert not left, [(p, pathlib.Path(f"/proc/{p}/cmdline").read_bytes()[:80]) for p in left]
    recorded = len(list(folder.glob("scripted/seed0/pose*/episode.json")))
    assert 1 <= recorded <= 2, recorded
    _, module_cluster = started
    out = act_eval("run", write_experiment(tmp_path, "tiny_ray"), "--bags", tmp_path / "bags", "--quiet",
                   "--no-report", "--ray", module_cluster.address, "--actors", 2, env=module_cluster.env())
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"skipped {recorded} already finished" in out.stdout, out.stdout
    assert_same_as_local(local_run, folder)


def test_auto_refuses_a_foreign_cluster(tmp_path):
    """`--ray auto` finding a cluster whose head lacks the project's label: one line naming
    its address and how to name it, exit 2, nothing written. Named (`--ray ADDRESS`), the
    same cluster is used: here the run then stops at its 0 CPUs."""
    cluster = start_cluster(worker_nodes=0, project=False)
    address = cluster.address
    try:
        exp = write_experiment(tmp_path, "tiny_ray")
        out = act_eval("run", exp, "--bags", tmp_path / "bags", "--quiet", "--ray", "auto", timeout=180,
                       env=cluster.env())
        named = act_eval("run", exp, "--bags", tmp_path / "bags", "--quiet", "--ray", address, timeout=180,
                         env=cluster.env())
    finally:
        cluster.shutdown()
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"found the Ray cluster at {address}" in lines[0], out.stderr
    assert f"--ray {address}" in lines[0] and "act-harness=1" in lines[0], lines
    assert not (tmp_path / "bags").exists()
    assert named.returncode == 2 and "0 CPU(s)" in named.stderr, named.stdout + named.stderr


def test_unreachable_address(tmp_path):
    """Nothing listens there: one line naming the host and the cause, exit 2, nothing written."""
    out = act_eval("run", write_experiment(tmp_path, "tiny_ray"), "--bags", tmp_path / "bags", "--quiet",
                   "--ray", "127.0.0.1:1", timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "127.0.0.1" in lines[0] and "unreachable" in lines[0], out.stderr
    assert not (tmp_path / "bags").exists()
