"""Helpers for the cross-package tests (a module of its own: test files must not import
`conftest`, whose name several folders share)."""
import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


class NodeProcess:
    """A node started exactly as `ros2 run PKG EXE --ros-args ...` would start it."""

    def __init__(self, package, executable, params=None, log_path=None):
        ros2 = ROOT / "scripts/bin/ros2"
        args = [sys.executable, str(ros2), "run", package, executable, "--ros-args"]
        for key, value in (params or {}).items():
            args += ["-p", f"{key}:={value}"]
        self.log_path = log_path
        self._log = open(log_path, "w") if log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen(args, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=dict(os.environ), start_new_session=True)

    def log(self) -> str:
        return pathlib.Path(self.log_path).read_text() if self.log_path else ""

    def stop(self, timeout=10):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self._log is not subprocess.DEVNULL:
            self._log.close()


def runnable_per_core() -> float:
    """Runnable tasks per CPU core now (/proc/loadavg's instantaneous count; 1.0 where unknown)."""
    try:
        running = int(pathlib.Path("/proc/loadavg").read_text().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return 1.0
    return running / (os.cpu_count() or 1)


class LoadBudget:
    """A time budget that a busy machine stretches: each interval of wall time counts as
    interval / max(1, runnable tasks per core), measured as it passes, so a wait given `seconds`
    on a quiet machine gets the CPU time it needs when other work shares the cores, up to
    `most_stretch` times the wall time."""

    def __init__(self, seconds: float, most_stretch: float = 6.0):
        self.seconds, self.spent = float(seconds), 0.0
        self._last = self._start = time.monotonic()
        self._wall_cap = seconds * most_stretch

    def expired(self) -> bool:
        now = time.monotonic()
        self.spent += (now - self._last) / max(1.0, runnable_per_core())
        self._last = now
        return self.spent >= self.seconds or now - self._start >= self._wall_cap


def wait_for(predicate, timeout, spin, period=0.05):
    """Spin and poll `predicate` until it holds (True) or the load-stretched `timeout` (quiet
    machine seconds) is used up (False)."""
    budget = LoadBudget(timeout)
    while not budget.expired():
        spin(period)
        if predicate():
            return True
    return predicate()
