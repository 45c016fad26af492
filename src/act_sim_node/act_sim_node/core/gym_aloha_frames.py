"""gym-aloha's own frames of a state of ours, and how far our frames are from them.

LeRobot's hub ACT checkpoints for ALOHA were trained and are evaluated on frames that gym-aloha
renders with dm_control (`physics.render`, the scene's stock visual settings: shadows, 4x
multisampling, 480 x 640). `GymAlohaReference` builds gym-aloha's own environment for a task
and renders any MuJoCo integration state of our `AlohaSim` through it, so a test or a benchmark
can compare the two renderers on exactly the same state. gym-aloha (and with it gymnasium and
dm_control) is imported only when a reference is made.
"""
from __future__ import annotations

import dataclasses
from typing import Dict, Sequence

import mujoco
import numpy as np

from .sim import FULL_STATE_SPEC


@dataclasses.dataclass(frozen=True)
class FrameDifference:
    """Per-pixel comparison of two (H, W, 3) uint8 frames.

    Attributes:
        identical_fraction: fraction of pixels whose three channels are all equal (0-1).
        mean_abs: mean |a - b| over all pixels and channels, in 0-255 intensity units.
        max_abs: largest |a - b| of any channel (0-255).
    """

    identical_fraction: float
    mean_abs: float
    max_abs: int

    def __str__(self) -> str:
        return (f"{100 * self.identical_fraction:.2f}% identical pixels, mean |diff| "
                f"{self.mean_abs:.3f}, max |diff| {self.max_abs}")


def frame_difference(a: np.ndarray, b: np.ndarray) -> FrameDifference:
    """Compare two (H, W, 3) uint8 frames of one size; ValueError if the shapes differ."""
    if a.shape != b.shape:
        raise ValueError(f"frames differ in shape: {a.shape} vs {b.shape}")
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
    return FrameDifference(identical_fraction=float(np.mean(diff.max(axis=-1) == 0)),
                           mean_abs=float(diff.mean()), max_abs=int(diff.max()))


class GymAlohaReference:
    """gym-aloha's environment for `task`, rendering states of our simulation.

    Args:
        task: "transfer_cube" or "insertion" (gym-aloha's joint-space tasks, the scenes our
            AlohaSim loads).
    """

    def __init__(self, task: str):
        from gym_aloha.env import AlohaEnv  # lazy: gymnasium + dm_control, needed only here

        self.task = task
        # The dm_control control.Environment that gym-aloha steps and renders with.
        self.env = AlohaEnv(task)._env
        self.physics = self.env.physics

    def reset(self, initial_pose) -> None:
        """Put the objects at `initial_pose` the way gym-aloha's own reset does (its task's
        initialize_episode with the module-level BOX_POSE), without rendering its three
        480 x 640 observation cameras as `AlohaEnv.reset()` would."""
        from gym_aloha.tasks import sim as gym_aloha_sim

        gym_aloha_sim.BOX_POSE[0] = np.asarray(initial_pose, dtype=np.float64)
        self.env.task.initialize_episode(self.physics)

    def set_state(self, full_state: np.ndarray) -> None:
        """Load an (n,) mjSTATE_INTEGRATION state of our AlohaSim (`sim.full_state()`)."""
        expected = mujoco.mj_stateSize(self.physics.model.ptr, FULL_STATE_SPEC)
        if full_state.size != expected:
            raise ValueError(f"state has {full_state.size} values; gym-aloha's {self.task} "
                             f"scene needs {expected}")
        self.physics.set_state(np.asarray(full_state, np.float64), sig=FULL_STATE_SPEC)
        self.physics.forward()

    def full_state(self) -> np.ndarray:
        """(n,) mjSTATE_INTEGRATION state of gym-aloha's physics."""
        return self.physics.get_state(sig=FULL_STATE_SPEC)

    def render(self, cameras: Sequence[str], height_px: int, width_px: int) -> Dict[str, np.ndarray]:
        """{camera: (H, W, 3) uint8} as gym-aloha renders them (dm_control physics.render)."""
        return {name: self.physics.render(height=height_px, width=width_px, camera_id=name)
                for name in cameras}

    def close(self) -> None:
        """Free dm_control's GL contexts now (not at interpreter exit, where dm_control's
        render thread may already be gone)."""
        self.physics.free()
