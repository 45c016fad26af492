"""ActPolicy: a checkpoint plus an execution mode -> one joint command per control step.

Pure PyTorch/numpy (no rclpy): the policy node wraps it, and the orchestrator's in-process
checks use it directly, so a rollout through ROS and one in a single process run the very
same code. Inference is fp32 with z = 0 for every variant.
"""
from __future__ import annotations

from typing import Dict, Union

import numpy as np
import torch

from .checkpoint import load_checkpoint
from .execution import ExecutionConfig, make_executor
from .normalization import preprocess_images

_UNSET = object()
#: The default execution: ExecutionConfig() (chunked, the whole chunk per query).
DEFAULT_EXECUTION = ExecutionConfig()


class ActPolicy:
    """Serve one checkpoint.

    Args:
        checkpoint: path of `<stem>` (with `<stem>.safetensors` and `<stem>.json` beside).
        execution: an ExecutionConfig (default: ExecutionConfig(), chunked over the whole
            chunk). The old keyword form - execution="chunked" | "temporal_ensemble" plus
            n_action_steps= (0 or None = the chunk size) and ensemble_k= - still works while
            callers move; with a bare mode string and no ensemble_k, k is 0.01 as before.
        device: "cpu" or "cuda".

    Attributes: `execution_config` (the ExecutionConfig), `execution` (its mode string).
    """

    def __init__(self, checkpoint, execution: Union[ExecutionConfig, str] = DEFAULT_EXECUTION,
                 n_action_steps=_UNSET, ensemble_k=_UNSET, device: str = "cpu"):
        self.execution_config = _execution_config(execution, n_action_steps, ensemble_k)
        self.checkpoint = load_checkpoint(checkpoint, device=device)
        self.model, self.config, self.norm = self.checkpoint.model, self.checkpoint.config, self.checkpoint.norm
        self.device = device
        self.execution = self.execution_config.mode
        self.executor = make_executor(self.execution_config, self.config.chunk_size_steps)
        self.camera_names = list(self.config.camera_names)
        self.queries = 0

    @property
    def sha256(self) -> str:
        return self.checkpoint.sha256

    def reset(self) -> None:
        """Start a new episode: clear the chunk queue or the ensemble."""
        self.executor.reset()
        self.queries = 0

    @torch.no_grad()
    def predict_chunk(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """One model query. qpos (14,) as observed; images {camera: (H, W, 3) uint8}.

        Returns (chunk, 14) float64 actions in data units (rad; grippers normalized).
        """
        missing = [c for c in self.camera_names if c not in images]
        if missing:
            raise ValueError(f"observation lacks camera(s) {missing} the checkpoint needs")
        q = torch.as_tensor(self.norm.normalize_qpos(np.asarray(qpos, np.float64)), dtype=torch.float32)
        frames = np.stack([images[c] for c in self.camera_names])             # (C, H, W, 3)
        x = preprocess_images(frames, self.config.image_height_px, self.config.image_width_px)
        chunk = self.model.predict_chunk(q[None].to(self.device), x[None].to(self.device))  # (1, K, A)
        self.queries += 1
        return self.norm.unnormalize_action(chunk[0].double().cpu().numpy())

    def act(self, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """The (14,) float64 command for this step (queries the model when the mode needs it)."""
        if self.executor.needs_chunk():
            return self.executor.step(self.predict_chunk(qpos, images))
        return self.executor.step()


def _execution_config(execution, n_action_steps, ensemble_k) -> ExecutionConfig:
    """The ExecutionConfig of ActPolicy's arguments (new form, or the old keyword form)."""
    if isinstance(execution, ExecutionConfig):
        if n_action_steps is not _UNSET or ensemble_k is not _UNSET:
            raise ValueError("pass n_action_steps and ensemble_k inside the ExecutionConfig")
        return execution
    n = None if n_action_steps is _UNSET else (n_action_steps or None)
    k = ExecutionConfig.ensemble_k if ensemble_k is _UNSET else ensemble_k
    return ExecutionConfig(mode=execution, n_action_steps=n, ensemble_k=k)
