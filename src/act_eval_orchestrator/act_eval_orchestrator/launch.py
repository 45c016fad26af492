"""Starting nodes exactly as `ros2 run PKG EXE` would, each run in its own ROS domain."""
from __future__ import annotations

import fcntl
import os
import pathlib
import signal
import subprocess
import time
from typing import Dict, Optional

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def executable_path(package: str, executable: str) -> str:
    """PREFIX/lib/PKG/EXE from the ament index (what `ros2 run` executes)."""
    try:
        path = os.path.join(get_package_prefix(package), "lib", package, executable)
    except PackageNotFoundError:
        raise FileNotFoundError(f"package {package!r} is not in the ament index (source env.sh?)") from None
    if not os.access(path, os.X_OK):
        raise FileNotFoundError(f"package {package!r} has no executable {executable!r}")
    return path


def format_param(value) -> str:
    """A Python value as a `-p name:=value` literal (floats stay floats in arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool)
                               else repr(str(v)) for v in value) + "]"
    return str(value)


class NodeProcess:
    """One node process; stdout/stderr go to `log_path`."""

    def __init__(self, package: str, executable: str, params: Dict[str, object], log_path,
                 env: Optional[Dict[str, str]] = None):
        args = [executable_path(package, executable), "--ros-args"]
        for key, value in params.items():
            args += ["-p", f"{key}:={format_param(value)}"]
        self.name = f"{package}/{executable}"
        self.log_path = pathlib.Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=env or dict(os.environ), start_new_session=True)
        self.shm_files: set = set()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def remember_shm(self) -> None:
        """Note the Fast DDS shared-memory files this process maps (while it is alive), so
        they can be removed if it dies without cleaning up (kill -9 leaves them behind)."""
        self.shm_files |= mapped_shm_files(self.proc.pid)

    def kill(self) -> None:
        """SIGKILL at once (also works on a stopped / hung process), then drop its orphaned
        shared-memory files."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait()
        self._log.close()
        remove_orphaned_shm(self.shm_files)

    def log_tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log_path.read_text().splitlines()[-lines:])
        except OSError:
            return ""

    def stop(self, timeout: float = 10.0) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            except ProcessLookupError:
                pass
        self._log.close()
        remove_orphaned_shm(self.shm_files)


SHM_DIR = "/dev/shm"


def mapped_shm_files(pid: int) -> set:
    """Fast DDS files under /dev/shm that process `pid` has mapped (empty if it is gone)."""
    try:
        with open(f"/proc/{pid}/maps") as f:
            return {line.split()[-1] for line in f
                    if f"{SHM_DIR}/fastrtps_" in line and line.split()[-1].startswith(SHM_DIR)}
    except OSError:
        return set()


def remove_orphaned_shm(paths) -> list:
    """Remove those of `paths` (and their `_el` / `sem.*_mutex` companions) that no live
    process maps any more. Returns the removed paths."""
    paths = set(paths)
    if not paths:
        return []
    in_use = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            in_use |= mapped_shm_files(int(entry))
    removed = []
    for path in sorted(paths - in_use):
        name = os.path.basename(path)
        for victim in (path, path + "_el", os.path.join(SHM_DIR, f"sem.{name}_mutex")):
            try:
                os.unlink(victim)
                removed.append(victim)
            except FileNotFoundError:
                pass
    return removed


_DOMAIN_LOCK = None


def claim_ros_domain_id() -> int:
    """A ROS_DOMAIN_ID in 1..100 no other harness process on this host holds (flock)."""
    global _DOMAIN_LOCK
    start = (os.getpid() * 7 + int(time.time())) % 100
    for i in range(100):
        domain = 1 + (start + i) % 100
        handle = open(f"/tmp/act_harness_ros_domain_{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _DOMAIN_LOCK = handle
        return domain
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..100")
