"""Shared fixtures: tiny HDF5 datasets and a tiny config (helpers in policy_test_utils.py)."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from policy_test_utils import REPO_ROOT, TINY, write_dataset  # noqa: E402


@pytest.fixture
def tiny_data(tmp_path):
    return write_dataset(tmp_path / "data")


@pytest.fixture
def tiny_cfg():
    from act_policy_node.core.config import load_config
    return load_config(REPO_ROOT / "config/policy/cpu.yaml", TINY)
