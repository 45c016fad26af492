"""Repository-wide pytest set-up.

Import torch/torchvision BEFORE anything imports MuJoCo: with MUJOCO_GL=osmesa, `import mujoco`
loads Mesa's OSMesa (which carries its own LLVM) and a later `import torchvision` (through
torch._dynamo -> triton) then segfaults. Importing torch first is safe, and rendering still
works. Any process that uses both must keep this order (docs/known_issues.md).
"""
import os

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

try:
    import torch  # noqa: F401
    import torchvision  # noqa: F401
except ImportError:  # the sim-only tests do not need them
    pass
