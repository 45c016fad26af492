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


def wait_for(predicate, timeout, spin, period=0.05):
    deadline = time.time() + timeout
    while time.time() < deadline:
        spin(period)
        if predicate():
            return True
    return False
