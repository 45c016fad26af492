"""ActPolicy: a checkpoint plus an execution mode -> one joint command per control step.

Pure PyTorch/numpy (no rclpy): the policy node wraps it, and the orchestrator's in-process
checks use it directly, so a rollout through ROS and one in a single process run the very
same code. Inference is fp32 with z = 0 for every variant.
"""
from __future__ import annotations

from typing import Dict

import numpy as np
import torch

from .checkpoint import load_checkpoint
from .execution import ExecutionConfig
from .normalization import preprocess_images
from .served_policy import ServedPolicy

#: The default execution: ExecutionConfig() (chunked, the whole chunk per query).
DEFAULT_EXECUTION = ExecutionConfig()


class ActPolicy(ServedPolicy):
    """Serve one checkpoint of ours.

    Args:
        checkpoint: path of `<stem>` (with `<stem>.safetensors` and `<stem>.json` beside).
        execution: an ExecutionConfig (default: ExecutionConfig(), chunked over the whole
            chunk); refused when its n_action_steps exceeds the checkpoint's chunk size.
        device: "cpu" or "cuda".

    Attributes (ServedPolicy's): `checkpoint`, `model`, `config`, `norm`, `execution_config`,
    `execution` (its mode string), `camera_names`, `queries`, `sha256`; `reset()` as there.
    """

    def __init__(self, checkpoint, execution: ExecutionConfig = DEFAULT_EXECUTION, device: str = "cpu"):
        loaded = load_checkpoint(checkpoint, device=device)
        self._serve(loaded, execution, device)
        self.model, self.norm = loaded.model, loaded.norm

    @torch.no_grad()
    def predict_chunk(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """One model query. qpos (14,) as observed; images {camera: (H, W, 3) uint8}.

        Returns (chunk, 14) float64 actions in data units (rad; grippers normalized).
        """
        self.check_cameras(images)
        q = torch.as_tensor(self.norm.normalize_qpos(np.asarray(qpos, np.float64)), dtype=torch.float32)
        frames = np.stack([images[c] for c in self.camera_names])             # (C, H, W, 3)
        x = preprocess_images(frames, self.config.image_height_px, self.config.image_width_px)
        chunk = self.model_query(q[None].to(self.device), x[None].to(self.device))  # (1, K, A)
        self.queries += 1
        return self.norm.unnormalize_action(chunk[0].double().cpu().numpy())

    def act(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """The (14,) float64 command for this step (queries the model when the mode needs it)."""
        if self.executor.needs_chunk():
            return self.executor.step(self.predict_chunk(qpos, images))
        return self.executor.step()
