"""Pure-Python core: imports no rclpy and no message types."""
import sys


def _avoid_osmesa_triton_crash() -> None:
    """Work around a native crash: once MuJoCo has loaded Mesa's OSMesa (MUJOCO_GL=osmesa),
    importing triton (which torchvision pulls in through torch._dynamo) segfaults, as both
    bundle LLVM. In that situation only, make `import triton` fail cleanly; torch then runs
    without triton, which eager-mode training and inference never use (torch.compile would)."""
    if "triton" in sys.modules or "mujoco" not in sys.modules:
        return
    try:
        with open("/proc/self/maps") as f:
            osmesa_loaded = "libOSMesa" in f.read()
    except OSError:
        return
    if osmesa_loaded:
        sys.modules["triton"] = None


_avoid_osmesa_triton_crash()
