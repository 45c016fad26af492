"""Cross-package tests: real node processes, real MuJoCo, real DDS.

Every test session holds its own ROS_DOMAIN_ID (an flock'ed id in 1..100), so concurrent
test runs on one machine never see each other's topics.
"""
import fcntl
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(pathlib.Path(__file__).parent))
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config/fastdds_profile.xml"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

_LOCK_HANDLE = None


def _claim_domain_id() -> int:
    global _LOCK_HANDLE
    start = os.getpid() % 100
    for i in range(100):
        domain = 1 + (start + i) % 100
        handle = open(f"/tmp/act_harness_ros_domain_{domain}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _LOCK_HANDLE = handle
        return domain
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..100")


def pytest_configure(config):
    if "ACT_TEST_DOMAIN_ID" not in os.environ:
        os.environ["ACT_TEST_DOMAIN_ID"] = str(_claim_domain_id())
    os.environ["ROS_DOMAIN_ID"] = os.environ["ACT_TEST_DOMAIN_ID"]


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


@pytest.fixture
def start_node(tmp_path):
    started = []

    def _start(package, executable, params=None, name=None):
        node = NodeProcess(package, executable, params, tmp_path / f"{name or executable}.log")
        started.append(node)
        return node

    yield _start
    for node in started:
        node.stop()


@pytest.fixture(scope="session")
def ros_context():
    import rclpy

    rclpy.init()
    yield
    rclpy.shutdown()


def wait_for(predicate, timeout, spin, period=0.05):
    deadline = time.time() + timeout
    while time.time() < deadline:
        spin(period)
        if predicate():
            return True
    return False
