"""Fast DDS shared-memory files whose owner died are removed (launch.remove_dead_owner_shm),
those of live processes stay: the lock-file test that `fastdds shm clean` makes, on real
node processes and on a folder of files locked by a real process."""
import os
import signal
import subprocess
import sys
import time

from act_eval_orchestrator.launch import NodeProcess, remove_dead_owner_shm


def _owned_shm(pid: int) -> set:
    """The Fast DDS files that process `pid` owns: the lock files under /dev/shm it holds an
    flock on (from /proc/locks, the kernel's list), and the segment or port each locks."""
    inodes = set()
    for line in open("/proc/locks"):
        fields = line.split()
        if fields[1] == "FLOCK" and fields[4] == str(pid):
            inodes.add(int(fields[5].rsplit(":", 1)[1]))
    owned = set()
    for name in os.listdir("/dev/shm"):
        path = os.path.join("/dev/shm", name)
        try:
            if name.startswith("fastrtps_") and os.stat(path).st_ino in inodes:
                owned |= {path, path[:-3]}
        except FileNotFoundError:
            continue
    return owned


def _wait_for_segments(node, timeout=60.0) -> set:
    """The files `node` owns once it has opened its segment (and a moment for its ports)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any("fastrtps_port" not in f for f in _owned_shm(node.proc.pid)):
            time.sleep(1.0)
            return _owned_shm(node.proc.pid)
        assert node.alive(), node.log_tail()
        time.sleep(0.1)
    raise AssertionError(f"no Fast DDS segment owned: {node.log_tail()}")


def test_files_of_a_killed_node_are_removed_those_of_a_live_one_stay(tmp_path):
    """Two real nodes in one domain (each maps the other's segment too); one is killed with
    SIGKILL: what it owned goes, what the live one owns stays, and the live one still runs."""
    live = NodeProcess("act_policy_node", "scripted_policy", {}, tmp_path / "live.log")
    dead = NodeProcess("act_policy_node", "scripted_policy", {}, tmp_path / "dead.log")
    try:
        live_owned, dead_owned = _wait_for_segments(live), _wait_for_segments(dead)
        assert live_owned and dead_owned and not live_owned & dead_owned
        dead.proc.send_signal(signal.SIGKILL)
        dead.proc.wait()
        assert all(os.path.exists(f) for f in dead_owned)   # kill -9 leaves them behind
        assert not set(remove_dead_owner_shm()) & dead_owned   # just made: too young to judge
        removed = set(remove_dead_owner_shm(min_age_s=0))
        assert dead_owned <= removed, (dead_owned, removed)
        assert not [f for f in dead_owned if os.path.exists(f)]
        assert not removed & live_owned and all(os.path.exists(f) for f in live_owned)
        assert live.alive() and _owned_shm(live.proc.pid) == live_owned
    finally:
        dead.kill()
        live.stop()


def test_lock_files_decide(tmp_path):
    """In a folder: a segment and a port whose lock a live process holds stay, and so does a
    port without a lock file that a live process maps; an unlocked segment goes with its lock,
    an unlocked port with its lock and its mutex, an unmapped port without a lock file with
    its mutex; other names stay."""
    names = ["fastrtps_00000000000000aa", "fastrtps_00000000000000aa_el",   # held
             "fastrtps_00000000000000bb", "fastrtps_00000000000000bb_el",   # dead owner
             "fastrtps_port7411", "fastrtps_port7411_el", "sem.fastrtps_port7411_mutex",   # held (shared)
             "fastrtps_port7413", "fastrtps_port7413_sl", "sem.fastrtps_port7413_mutex",   # dead owner
             "fastrtps_port7415", "sem.fastrtps_port7415_mutex",   # no lock file, mapped
             "fastrtps_port7417", "sem.fastrtps_port7417_mutex",   # no lock file, not mapped
             "other_el"]
    for name in names:
        (tmp_path / name).write_bytes(b"\0" * 16)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, mmap, sys, time\n"
        f"a = open({str(tmp_path / 'fastrtps_00000000000000aa_el')!r}, 'rb'); fcntl.flock(a, fcntl.LOCK_EX)\n"
        f"b = open({str(tmp_path / 'fastrtps_port7411_el')!r}, 'rb'); fcntl.flock(b, fcntl.LOCK_SH)\n"
        f"c = open({str(tmp_path / 'fastrtps_port7415')!r}, 'r+b'); m = mmap.mmap(c.fileno(), 16)\n"
        "print('held', flush=True); time.sleep(60)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert remove_dead_owner_shm(str(tmp_path)) == []   # all just written: too young to judge
        old = time.time() - 60
        for name in names:
            os.utime(tmp_path / name, (old, old))
        removed = sorted(os.path.basename(p) for p in remove_dead_owner_shm(str(tmp_path)))
    finally:
        holder.kill()
        holder.wait()
    assert removed == sorted(["fastrtps_00000000000000bb", "fastrtps_00000000000000bb_el", "fastrtps_port7413",
                              "fastrtps_port7413_sl", "sem.fastrtps_port7413_mutex", "fastrtps_port7417",
                              "sem.fastrtps_port7417_mutex"]), removed
    assert sorted(os.listdir(tmp_path)) == sorted(set(names) - set(removed))
