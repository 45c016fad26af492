"""Cross-package tests: real node processes, real MuJoCo, real DDS.

The session's own ROS_DOMAIN_ID is claimed in the repository's root conftest.py.
"""
import os
import pathlib
import sys

import pytest

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from nodeproc import ROOT, NodeProcess  # noqa: E402
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(ROOT / "config/fastdds_profile.xml"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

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
