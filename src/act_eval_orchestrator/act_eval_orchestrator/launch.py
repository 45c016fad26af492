"""Starting nodes exactly as `ros2 run PKG EXE` would, each run in its own ROS domain.

Processes and locks:
- A node dies with the process that started it (Linux parent-death signal, SIGTERM: rclpy
  shuts the node down as on Ctrl-C), so `kill -9` of `act-eval run` leaves no node behind.
- A run's ROS domain is an flock on `<tmp>/act_harness-<uid>/ros_domain_<N>.lock` (a private
  0700 directory; lock files opened without following symlinks and never truncated). The
  nodes inherit the lock's file descriptor, so the domain stays claimed until the runner
  and every node of it are gone.
"""
from __future__ import annotations

import ctypes
import fcntl
import functools
import os
import pathlib
import re
import signal
import stat
import subprocess
import tempfile
import time
from typing import Dict, Optional, Sequence

import yaml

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
    """A Python value as a `-p name:=value` literal (floats stay floats in arrays).

    rcl reads the literal as YAML, so a string that YAML would read as something else (`off`
    and `on` are booleans, `123` an integer, `null` nothing, `a: b` a mapping) is written
    single-quoted, the YAML form that keeps it a string."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(repr(float(v)) if isinstance(v, (int, float)) and not isinstance(v, bool)
                               else _single_quoted(str(v)) for v in value) + "]"
    if isinstance(value, str):
        return _yaml_string(value)
    return str(value)


def _yaml_string(text: str) -> str:
    """`text` as it is when YAML reads it back as the same string, else single-quoted."""
    try:
        if yaml.safe_load(text) == text and "'" not in text and '"' not in text:
            return text
    except yaml.YAMLError:
        pass
    return _single_quoted(text)


def _single_quoted(text: str) -> str:
    """YAML's single-quoted scalar: no escapes but '' for a quote (inside a flow sequence too)."""
    return "'" + text.replace("'", "''") + "'"


PR_SET_PDEATHSIG = 1   # <linux/prctl.h>
try:   # resolved once here: a forked child (preexec_fn) must not look symbols up
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):   # not Linux: nodes then outlive a killed runner
    _PRCTL = None


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> None:
    """Have the kernel send `sig` to this process when the thread that started it exits
    (Linux PR_SET_PDEATHSIG; kept across exec). If the parent `parent_pid` is already gone
    (it died before this call), send `sig` at once."""
    if _PRCTL is None:
        return
    _PRCTL(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), sig)


def _prepare_node_child(parent_pid: int) -> None:
    """preexec_fn of a node process: SIGINT and SIGTERM at their defaults and unblocked (a
    parent that ignores or blocks them - a Ray worker does - passes that on across exec, and
    the node then ignores the runner's SIGINT and is killed after the stop timeout, leaving its
    shared-memory segments behind), then die_with_parent."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT, signal.SIGTERM})
    die_with_parent(parent_pid)


class NodeProcess:
    """One node process; stdout/stderr go to `log_path`.

    The node runs in a session of its own (signals to the runner's terminal do not reach it
    directly), gets SIGTERM when the runner dies, and inherits the file descriptors `hold`
    (e.g. the ROS-domain lock, `DomainLock.fileno()`), which it keeps open until it exits.
    """

    def __init__(self, package: str, executable: str, params: Dict[str, object], log_path,
                 env: Optional[Dict[str, str]] = None, hold: Sequence[int] = ()):
        args = [executable_path(package, executable), "--ros-args"]
        for key, value in params.items():
            args += ["-p", f"{key}:={format_param(value)}"]
        self.name = f"{package}/{executable}"
        self.log_path = pathlib.Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        # never through a symlink planted at the log's path (OSError, one line)
        try:
            fd = os.open(self.log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise OSError(f"{self.log_path}: cannot open the node log ({exc.strerror}; a symlink there is "
                          f"refused)") from None
        self._log = os.fdopen(fd, "w")
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=env or dict(os.environ), start_new_session=True,
                                     pass_fds=tuple(hold),
                                     preexec_fn=functools.partial(_prepare_node_child, os.getpid()))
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


#: Fast DDS files: `fastrtps_<16 hex>` (a segment) and `fastrtps_port<N>` (a port), each with
#: a lock file `_el` or `_sl` that a live owner holds an flock on while it has the file open; a
#: port also has `sem.fastrtps_port<N>_mutex`.
_SHM_BASE = re.compile(r"^fastrtps_(port\d{1,5}|[0-9a-z]{16})$")
_SHM_LOCK = re.compile(r"^fastrtps_(port\d{1,5}|[0-9a-z]{16})_(el|sl)$")


def _lock_is_held(path: str) -> bool:
    """Whether some process holds an flock on `path` (tried with a non-blocking exclusive
    flock of our own, released at once); a file we cannot open counts as held."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def _mapped_below(folder: str) -> set:
    """Paths of files in `folder` that some live process maps (from every /proc/<pid>/maps
    this user can read)."""
    prefix = folder.rstrip("/") + "/"
    mapped = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/maps") as f:
                    mapped |= {line.split()[-1] for line in f if prefix in line}
            except OSError:
                continue
    return mapped


#: Files modified (created, resized, written) this recently are never taken for a dead owner's:
#: a participant creates its segment before it takes the segment's lock, and on a busy machine
#: that window is long enough for a sweep to remove a live process's segment (its peers hang).
SHM_MIN_AGE_S = 10.0


def _young(path: str, min_age_s: float) -> bool:
    try:
        info = os.stat(path)
    except OSError:
        return True   # gone, or not ours to judge
    return time.time() - info.st_mtime < min_age_s   # creation and ftruncate set it


def remove_dead_owner_shm(shm_dir: str = SHM_DIR, min_age_s: float = SHM_MIN_AGE_S) -> list:
    """Remove the Fast DDS segments and ports in `shm_dir` whose owners died without cleaning
    up (kill -9, a lost Ray actor's nodes): those whose lock file no process holds (the test
    `fastdds shm clean` makes), and those without a lock file that no live process maps (a
    port whose listener closed while a dead sender still counted as its user). Each goes with
    its lock file and, for a port, its mutex. Files of other users (not ours to unlink) stay,
    and so do files touched in the last `min_age_s` seconds (SHM_MIN_AGE_S). Returns the
    removed paths."""
    try:
        names = set(os.listdir(shm_dir))
    except OSError:
        return []
    dead = []
    for name in sorted(names):
        match = _SHM_LOCK.match(name)
        if match and not _lock_is_held(os.path.join(shm_dir, name)):
            dead.append((name[:-3], name))
    lockless = [name for name in sorted(names) if _SHM_BASE.match(name)
                and f"{name}_el" not in names and f"{name}_sl" not in names]
    if lockless:
        mapped = _mapped_below(shm_dir)
        dead += [(name, None) for name in lockless if os.path.join(shm_dir, name) not in mapped]
    dead = [(base, lock) for base, lock in dead
            if not any(_young(os.path.join(shm_dir, n), min_age_s) for n in (base, lock) if n and n in names)]
    removed = []
    for base, lock in dead:
        victims = [base, lock] + ([f"sem.{base}_mutex"] if base.startswith("fastrtps_port") else [])
        for victim in filter(None, victims):
            try:
                os.unlink(os.path.join(shm_dir, victim))
                removed.append(os.path.join(shm_dir, victim))
            except OSError:   # gone already, or another user's
                pass
    return removed


DOMAIN_IDS = range(1, 101)   # ROS_DOMAIN_ID values the harness uses (docs: 0-101 are safe)


def lock_dir(base=None) -> pathlib.Path:
    """`<base or the system temp folder>/act_harness-<uid>`, created 0700; RuntimeError (one
    line) unless it is a real directory (not a symlink) owned by us with no group/other access."""
    path = pathlib.Path(base if base is not None else tempfile.gettempdir()) / f"act_harness-{os.getuid()}"
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    info = os.lstat(path)
    if not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o077:
        raise RuntimeError(f"{path}: not a private directory of this user (a symlink, another "
                           f"owner or group/other access); remove it")
    return path


def domain_lock_path(domain: int, base=None) -> pathlib.Path:
    """The lock file of ROS_DOMAIN_ID `domain`."""
    return lock_dir(base) / f"ros_domain_{int(domain)}.lock"


def open_lock_file(path) -> int:
    """An fd of lock file `path`, created 0600 if missing, never truncated; a symlink or any
    non-regular file there is refused (OSError, one line) instead of followed or opened."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        raise OSError(f"{path}: cannot open the lock file ({exc.strerror}; a symlink there is "
                      f"refused)") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OSError(f"{path}: not a regular file; refusing it as a lock file")
    return fd


class DomainLock:
    """A claimed ROS_DOMAIN_ID: an flock held while this fd, or a copy of it inherited by a
    node process (`NodeProcess(hold=[lock.fileno()])`), is open."""

    def __init__(self, domain: int, fd: int):
        self.domain, self._fd = int(domain), fd

    def fileno(self) -> int:
        return self._fd

    def release(self) -> None:
        """Close our fd (the lock lasts while a node still holds its copy)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def try_lock(domain: int, base=None) -> Optional[DomainLock]:
    """The lock of `domain` if no other process holds it, else None."""
    fd = open_lock_file(domain_lock_path(domain, base))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return DomainLock(domain, fd)


def claim_ros_domain(base=None) -> DomainLock:
    """A ROS_DOMAIN_ID in 1..100 no other harness process of this user holds (flock),
    trying them from a start that differs between processes."""
    start = (os.getpid() * 7 + int(time.time())) % len(DOMAIN_IDS)
    for i in range(len(DOMAIN_IDS)):
        lock = try_lock(DOMAIN_IDS[(start + i) % len(DOMAIN_IDS)], base)
        if lock is not None:
            return lock
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}")


_DOMAIN_LOCK: Optional[DomainLock] = None


def claim_ros_domain_id() -> int:
    """A ROS_DOMAIN_ID held for the rest of this process (e.g. a test session's own domain)."""
    global _DOMAIN_LOCK
    _DOMAIN_LOCK = claim_ros_domain()
    return _DOMAIN_LOCK.domain
