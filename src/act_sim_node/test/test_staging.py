"""Partial dataset folders: a killed `act-sim demos` leaves one, a rerun removes it (only it)."""
import fcntl
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from act_sim_node.core.staging import StagingFolder, process_umask, remove_stale_partials


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_only_partials_of_this_destination_whose_writer_is_gone_are_removed(tmp_path):
    out = tmp_path / "ds"
    dead = _dead_pid()
    stale = tmp_path / f".ds.partial-{dead}-abcd_123"
    legacy = tmp_path / ".ds.partial-k2j4h5g6"          # named by the version before locks
    other = tmp_path / f".ds2.partial-{dead}-abcd_123"   # another destination's
    lookalike = tmp_path / f".ds.partial-x.partial-{dead}-abcd_123"
    finished = tmp_path / "ds.partial-done"             # a finished dataset with an odd name
    locked = tmp_path / f".ds.partial-{dead}-locked00"  # pid looks gone, but a writer holds it
    for folder in (stale, legacy, other, lookalike, finished, locked):
        folder.mkdir()
        (folder / "episode_0.hdf5").write_bytes(b"x")
    out.mkdir()
    (out / "manifest.json").write_text("{}")
    fd = os.open(locked, os.O_RDONLY | os.O_DIRECTORY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        with StagingFolder(tmp_path / "ds") as live:     # a live writer (this process)
            assert live.path.name.startswith(f".ds.partial-{os.getpid()}-")
            removed = remove_stale_partials(out)
            assert live.path.is_dir()
    finally:
        os.close(fd)
    assert sorted(removed) == sorted([stale, legacy])
    for kept in (other, lookalike, finished, locked, out):
        assert kept.is_dir()
    assert not live.path.exists()   # deleted on exit: it was never committed


def test_commit_renames_into_place_and_refuses_a_non_empty_destination(tmp_path):
    with StagingFolder(tmp_path / "new" / "ds") as staging:
        (staging.path / "a").write_text("1")
        staging.commit()
    assert (tmp_path / "new" / "ds" / "a").read_text() == "1"
    assert not list((tmp_path / "new").glob(".ds.partial-*"))
    # mkdtemp makes 0700 folders; the committed one has the umask's mode (0755 under 0022)
    assert (tmp_path / "new" / "ds").stat().st_mode & 0o777 == 0o777 & ~process_umask()
    old = os.umask(0o027)
    try:
        with StagingFolder(tmp_path / "new" / "ds027") as staging:
            staging.commit()
    finally:
        os.umask(old)
    assert (tmp_path / "new" / "ds027").stat().st_mode & 0o777 == 0o750
    with pytest.raises(FileExistsError), StagingFolder(tmp_path / "new" / "ds") as staging:
        staging.commit()
    assert not list((tmp_path / "new").glob(".ds.partial-*"))


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_rerun_after_kill_9_of_act_sim_demos_removes_its_partial_folder(tmp_path):
    config = tmp_path / "sim.yaml"
    config.write_text("cameras: []\n")
    out = tmp_path / "ds"
    argv = [sys.executable, "-m", "act_sim_node.cli", "demos", "--task", "transfer_cube",
            "--episodes", "1", "--seed", "0", "--out", str(out), "--config", str(config),
            "--workers", "1", "--quiet"]
    proc = subprocess.Popen(argv, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        partials = []
        while not partials and time.monotonic() < deadline and proc.poll() is None:
            partials = list(tmp_path.glob(".ds.partial-*"))
            time.sleep(0.01)
        assert partials, f"no partial folder appeared: {proc.communicate()}"
        assert partials[0].name.startswith(f".ds.partial-{proc.pid}-")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        # Its pool worker dies with it (parent-death signal), so nothing of the run is left.
        deadline = time.monotonic() + 20
        while _group_alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _group_alive(proc.pid), "a worker of the killed run is still alive"
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert [p.name for p in tmp_path.glob(".ds.partial-*")] == [partials[0].name]   # left behind
    assert not out.exists()

    rerun = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"removed {partials[0]}" in rerun.stderr
    assert not list(tmp_path.glob(".ds.partial-*"))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["kept"] == 1 and (out / "episode_0.hdf5").is_file()
