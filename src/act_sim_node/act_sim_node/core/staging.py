"""Partial output folders: written beside the destination, locked by their writer, renamed in.

A writer of `<parent>/<name>` works in `<parent>/.<name>.partial-<pid>-<random>` and holds an
exclusive `flock` on that folder while it writes. The kernel drops the lock with the writer's
last file descriptor, also when the writer is killed with SIGKILL, so a later writer of the
same destination can tell a stale partial folder (lock free and its pid gone) from one still
being written, and `remove_stale_partials` deletes only the stale ones. A finished folder is
never touched: it carries the destination's own name, which the partial pattern cannot match.
Partial folders named by older versions (`.<name>.partial-<random>`, never locked) count as
stale when their lock is free.
"""
from __future__ import annotations

import errno
import fcntl
import os
import pathlib
import re
import shutil
import tempfile
from typing import List, Optional

#: tempfile.mkdtemp's random suffix: 8 characters of [a-z0-9_].
_RANDOM = r"[a-z0-9_]{8}"


def process_umask() -> int:
    """The process umask, read from /proc (Linux) without changing it; elsewhere by setting
    and restoring it (a moment in which another thread's new file would get 0022)."""
    try:
        for line in pathlib.Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _partial_pattern(name: str) -> "re.Pattern[str]":
    return re.compile(rf"\.{re.escape(name)}\.partial-(?:(?P<pid>\d+)-)?{_RANDOM}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:   # exists, owned by someone else
        return True
    except (OverflowError, OSError):
        return False
    return True


def _try_lock(path: pathlib.Path) -> Optional[int]:
    """An fd of `path` holding its exclusive lock, or None if the folder is locked or gone."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def remove_stale_partials(out_dir) -> List[pathlib.Path]:
    """Delete the partial folders of `out_dir` whose writer is gone; returns what was deleted.

    Only entries of out_dir's parent named like a partial folder of exactly this destination
    are considered; one whose pid is alive or whose lock is held is left alone.
    """
    out_dir = pathlib.Path(out_dir)
    pattern = _partial_pattern(out_dir.name)
    removed = []
    try:
        entries = list(out_dir.parent.iterdir())
    except OSError:
        return removed
    for entry in sorted(entries):
        match = pattern.fullmatch(entry.name)
        if match is None or entry.is_symlink() or not entry.is_dir():
            continue
        if match["pid"] is not None and _pid_alive(int(match["pid"])):
            continue
        fd = _try_lock(entry)
        if fd is None:
            continue
        try:
            shutil.rmtree(entry)
            removed.append(entry)
        except OSError:
            pass
        finally:
            os.close(fd)
    return removed


class StagingFolder:
    """A locked partial folder for `out_dir`; `commit()` renames it into place.

    Use as a context manager: on exit an uncommitted folder is deleted (on any exception,
    KeyboardInterrupt included); only a SIGKILL leaves it, for `remove_stale_partials`.
    Raises FileExistsError from `commit` when out_dir exists and is not an empty folder.
    """

    def __init__(self, out_dir):
        self.out_dir = pathlib.Path(out_dir)
        self.path: Optional[pathlib.Path] = None
        self._fd: Optional[int] = None

    def __enter__(self) -> "StagingFolder":
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self.path = pathlib.Path(tempfile.mkdtemp(
            prefix=f".{self.out_dir.name}.partial-{os.getpid()}-", dir=self.out_dir.parent))
        self._fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return self

    def commit(self) -> pathlib.Path:
        """Rename the folder to out_dir (an empty out_dir is replaced); returns out_dir. It gets
        the mode a new folder gets under the process umask (0755 under 0022), not mkdtemp's
        0700, so a dataset in a shared folder is readable by its other users."""
        if self.out_dir.exists():
            try:
                self.out_dir.rmdir()
            except OSError as exc:
                if exc.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
                    raise FileExistsError(f"{self.out_dir}: exists and is not empty") from None
                raise
        os.chmod(self.path, 0o777 & ~process_umask())
        os.replace(self.path, self.out_dir)
        self.path = None
        return self.out_dir

    def __exit__(self, *exc) -> None:
        try:
            if self.path is not None and self.path.exists():
                shutil.rmtree(self.path, ignore_errors=True)
        finally:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
