"""Headless camera rendering of a MuJoCo scene on the CPU.

MuJoCo picks its GL backend from MUJOCO_GL at import time; env.sh sets `osmesa` (EGL fails on
some of these machines). Render cost is dominated by two settings exposed here: shadows
(shadow map 4096 by default) and offscreen multisampling (4x by default). With both off a
frame costs ~10 ms on CPU instead of ~60 ms.
"""
from __future__ import annotations

import os
from typing import Dict, Sequence

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402
import numpy as np  # noqa: E402


class CameraRenderer:
    """Renders named cameras of one model to (H, W, 3) uint8 RGB arrays.

    Args:
        model: the compiled model; its visual settings are adjusted in place before the GL
            context is made (offscreen buffer size, multisampling).
        cameras: camera names in the scene, e.g. ("top",).
        height_px, width_px: image size.
        shadows: render shadows (the stock look) or not (much faster on CPU).
        offscreen_samples: multisampling of the offscreen buffer (stock 4; 0 is fastest).
    """

    def __init__(self, model: mujoco.MjModel, cameras: Sequence[str], height_px: int,
                 width_px: int, shadows: bool = True, offscreen_samples: int = 4):
        for name in cameras:
            if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
                raise ValueError(f"camera {name!r} is not in the scene")
        self.cameras = tuple(cameras)
        self.height_px, self.width_px = int(height_px), int(width_px)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width_px)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height_px)
        model.vis.quality.offsamples = int(offscreen_samples)
        self._renderer = mujoco.Renderer(model, self.height_px, self.width_px)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = bool(shadows)
        self._shadows = bool(shadows)

    def render(self, data: mujoco.MjData) -> Dict[str, np.ndarray]:
        """Images of every camera for the current state: {name: (H, W, 3) uint8}."""
        images = {}
        for name in self.cameras:
            self._renderer.update_scene(data, camera=name)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
            images[name] = self._renderer.render()
        return images

    def close(self) -> None:
        self._renderer.close()
