"""Headless camera rendering of a MuJoCo scene on the CPU.

MuJoCo picks its GL backend from MUJOCO_GL at import time; env.sh sets `osmesa` (EGL fails on
some of these machines). Render cost is dominated by two settings exposed here: shadows
(shadow map 4096 by default) and offscreen multisampling (4x by default). With both off a
frame costs ~10 ms on CPU instead of ~60 ms.

Why not `mujoco.Renderer`: its `close()` (also run from `__del__`) destroys its GL context
first and frees its `MjrContext` afterwards. `mjr_freeContext` deletes textures, renderbuffers
and framebuffers *by id* in whatever GL context is current at that moment; with OSMesa that is
usually another live renderer's context (the one that rendered last), whose offscreen buffer
and shadow map then vanish: every later frame of that renderer is striped noise. One renderer
closed or garbage-collected while another lives is enough (docs/lerobot.md, "Frames like
gym-aloha's"). dm_control frees in the safe order (its own context current, `MjrContext` first,
then the GL context), which is why gym-aloha never showed it. `CameraRenderer` makes the same
calls as `mujoco.Renderer` to draw (so frames are byte-identical to it) and frees the safe way.
"""
from __future__ import annotations

import os
from typing import Dict, Optional, Sequence

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

#: Scene capacity and font of `mujoco.Renderer`'s defaults (kept so frames stay identical).
MAX_SCENE_GEOMS = 10000
FONT_SCALE = mujoco.mjtFontScale.mjFONTSCALE_150


class CameraRenderer:
    """Renders named cameras of one model to (H, W, 3) uint8 RGB arrays.

    Owns one GL context (a window-less OSMesa/EGL/GLFW context from `mujoco.GLContext`) and
    the `MjrContext` made in it; any number may live in one process, created and closed in any
    order, in one thread at a time each.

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
        self._gl_context = None
        self._mjr_context: Optional[mujoco.MjrContext] = None
        camera_ids = []
        for name in cameras:
            camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if camera_id < 0:
                raise ValueError(f"camera {name!r} is not in the scene")
            camera_ids.append(camera_id)
        self.cameras = tuple(cameras)
        self.height_px, self.width_px = int(height_px), int(width_px)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width_px)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height_px)
        model.vis.quality.offsamples = int(offscreen_samples)
        self._model = model
        self._shadows = bool(shadows)
        self._scene = mujoco.MjvScene(model, maxgeom=MAX_SCENE_GEOMS)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
        self._option = mujoco.MjvOption()
        self._mj_cameras = {}
        for name, camera_id in zip(self.cameras, camera_ids, strict=True):
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = camera_id
            self._mj_cameras[name] = cam
        self._rect = mujoco.MjrRect(0, 0, self.width_px, self.height_px)
        if mujoco.GLContext is None:
            raise RuntimeError("MuJoCo rendering is disabled (MUJOCO_GL); set MUJOCO_GL=osmesa")
        self._gl_context = mujoco.GLContext(self.width_px, self.height_px)
        self._gl_context.make_current()
        self._mjr_context = mujoco.MjrContext(model, FONT_SCALE.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr_context)

    def render(self, data: mujoco.MjData) -> Dict[str, np.ndarray]:
        """Images of every camera for the current state: {name: (H, W, 3) uint8}."""
        if self._mjr_context is None:
            raise RuntimeError("render() after close()")
        self._gl_context.make_current()
        images = {}
        for name in self.cameras:
            mujoco.mjv_updateScene(self._model, data, self._option, None, self._mj_cameras[name],
                                   mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
            self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
            mujoco.mjr_render(self._rect, self._scene, self._mjr_context)
            pixels = np.empty((self.height_px, self.width_px, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(pixels, None, self._rect, self._mjr_context)
            images[name] = np.ascontiguousarray(pixels[::-1])  # GL rows run bottom-up
        return images

    def close(self) -> None:
        """Free the GL objects in this renderer's own context, then the context. Idempotent."""
        gl_context, mjr_context = self._gl_context, self._mjr_context
        self._gl_context = self._mjr_context = None
        if gl_context is None:
            return
        if mjr_context is not None:
            gl_context.make_current()     # the deletes below must land in OUR context
            mjr_context.free()
        gl_context.free()                 # also releases it if current

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown: GL libraries may be gone
            pass
