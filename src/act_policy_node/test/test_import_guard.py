"""The policy core imports after MuJoCo has loaded OSMesa (one process, as the tests and the
audit do) without the native triton/OSMesa crash."""
import os
import subprocess
import sys

import pytest
from policy_test_utils import PKG_ROOT

CODE = """
import mujoco
import act_policy_node.core.model as model
from act_policy_node.core.config import PolicyConfig
import torch
net = model.ACT(PolicyConfig(image_height_px=24, image_width_px=32, hidden_dim=32, n_heads=2,
                             ff_dim=64, chunk_size_steps=8)).eval()
print(tuple(net.predict_chunk(torch.zeros(1, 14), torch.zeros(1, 1, 3, 24, 32)).shape))
"""


def test_core_imports_after_mujoco_osmesa():
    pytest.importorskip("mujoco")
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa",
               PYTHONPATH=str(PKG_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", CODE], env=env, capture_output=True, text=True,
                         timeout=120)
    if out.returncode != 0 and "OSMesa" in out.stderr and "mujoco" in out.stderr.lower():
        pytest.skip("OSMesa not available on this machine")
    assert out.returncode == 0, out.stderr[-500:]
    assert "(1, 8, 14)" in out.stdout
