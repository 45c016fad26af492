"""LeRobotActPolicy: a LeRobot ACT checkpoint served like ActPolicy (reset / act / predict_chunk).

Inference reproduces LeRobot's `ACTPolicy.select_action` with its pre/post-processors:
qpos as float32, each camera's uint8 frame / 255 as float32 (3, H, W), both normalized with
the checkpoint's statistics, z = 0, the chunk unnormalized with the postprocessor's
statistics. Execution follows the checkpoint (`temporal_ensemble_coeff` set: LeRobot's
temporal ensembler, else chunks of `n_action_steps`) unless an ExecutionConfig is given.
Both executors are ours (execution.py); their weighting is LeRobot's (w_i = exp(-k i), i = 0
the oldest prediction, normalized) and, as LeRobot, they work on normalized actions and each
executed action is unnormalized. Frames must have the checkpoint's size: LeRobot does not
resize, and a silent resize would evaluate a different input than it was trained on.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
import torch

from .execution import ExecutionConfig
from .lerobot_checkpoint import IMAGE_PREFIX, LeRobotCheckpoint, load_lerobot_checkpoint
from .served_policy import ServedPolicy


def execution_of(ckpt: LeRobotCheckpoint) -> ExecutionConfig:
    """The execution LeRobot's select_action uses for this checkpoint's config."""
    if ckpt.temporal_ensemble_coeff is not None:
        return ExecutionConfig("temporal_ensemble", ensemble_k=ckpt.temporal_ensemble_coeff)
    return ExecutionConfig("chunked", n_action_steps=ckpt.n_action_steps)


class LeRobotActPolicy(ServedPolicy):
    """Serve one LeRobot ACT folder.

    Args:
        folder: a LeRobot `pretrained_model/` folder (see lerobot_checkpoint.py).
        execution: an ExecutionConfig, or None for the checkpoint's own (see execution_of).
        device: "cpu" or "cuda".
        cameras: cameras the caller can provide (a checkpoint needing others is refused).

    Attributes as ActPolicy (ServedPolicy's): `checkpoint`, `model`, `config` (our
    PolicyConfig), `execution_config`, `execution`, `camera_names`, `queries`, `sha256`;
    `reset()` as there.
    """

    def __init__(self, folder, execution: Optional[ExecutionConfig] = None, device: str = "cpu",
                 cameras=None):
        loaded = load_lerobot_checkpoint(folder, device=device, cameras=cameras)
        self._serve(loaded, execution if execution is not None else execution_of(loaded), device)
        self.model = loaded.model
        ck = self.checkpoint
        self._state = _on(ck.state_norm, device)
        self._images = {c: _on(n, device) for c, n in ck.image_norms.items()}
        self._action = ck.action_norm  # applied on the CPU to each executed action

    @torch.no_grad()
    def predict_normalized(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """One model query -> (chunk, 14) float32 actions in LeRobot's normalized space."""
        h, w = self.config.image_height_px, self.config.image_width_px
        self.check_cameras(images)
        q = np.asarray(qpos)
        if q.shape != (self.config.state_dim,):
            raise ValueError(f"qpos must be ({self.config.state_dim},), got {q.shape}")
        state = self._state.normalize(torch.as_tensor(q).to(torch.float32).to(self.device))
        frames = []
        for c in self.camera_names:
            img = np.asarray(images[c])
            if img.shape != (h, w, 3) or img.dtype != np.uint8:
                raise ValueError(f"camera {c}: frame {img.shape} {img.dtype}, the checkpoint "
                                 f"takes ({h}, {w}, 3) uint8 (set the sim's render size)")
            x = torch.from_numpy(np.ascontiguousarray(img)).to(self.device)
            x = x.permute(2, 0, 1).to(torch.float32) / 255.0
            frames.append(self._images[c].normalize(x))
        chunk = self.model_query(state[None], torch.stack(frames)[None])  # (1, K, A)
        self.queries += 1
        return chunk[0].float().cpu().numpy()

    def unnormalize(self, actions: np.ndarray) -> np.ndarray:
        """Normalized (..., 14) -> float64 actions in data units, as LeRobot's postprocessor
        (computed in float32, as LeRobot does)."""
        t = torch.as_tensor(np.asarray(actions, np.float32))
        return self._action.unnormalize(t).double().numpy()

    def predict_chunk(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """One model query. qpos (14,); images {camera: (H, W, 3) uint8} at the checkpoint's
        size. Returns (chunk, 14) float64 actions in data units."""
        return self.unnormalize(self.predict_normalized(qpos, images))

    def act(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """The (14,) float64 command for this step (queries the model when the mode needs it)."""
        if self.executor.needs_chunk():
            action = self.executor.step(self.predict_normalized(qpos, images))
        else:
            action = self.executor.step()
        return self.unnormalize(action)


def _on(norm, device):
    """The FeatureNorm with its statistics on `device`."""
    if norm.a is None or device == "cpu":
        return norm
    return type(norm)(norm.key, norm.mode, norm.a.to(device), norm.b.to(device), norm.eps)


__all__ = ["LeRobotActPolicy", "execution_of", "IMAGE_PREFIX"]
