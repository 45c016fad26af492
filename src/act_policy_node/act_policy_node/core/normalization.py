"""Input/output normalization shared by training and the policy node.

qpos and actions are z-scored per dimension with statistics over all episodes (std clipped
at 1e-2, as the original); images are resized and normalized with ImageNet mean/std.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

STD_CLIP = 1e-2
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass
class NormStats:
    """Per-dimension statistics, each (dim,) float64 in the data's units (rad, gripper 0..1)."""

    qpos_mean: np.ndarray
    qpos_std: np.ndarray
    action_mean: np.ndarray
    action_std: np.ndarray

    @classmethod
    def from_arrays(cls, qpos: list, action: list) -> "NormStats":
        """From lists of per-episode (T_i, dim) arrays: statistics over all steps of all."""
        q = np.concatenate([np.asarray(a, np.float64) for a in qpos], 0)
        a = np.concatenate([np.asarray(x, np.float64) for x in action], 0)
        return cls(q.mean(0), np.clip(q.std(0), STD_CLIP, None),
                   a.mean(0), np.clip(a.std(0), STD_CLIP, None))

    def to_dict(self) -> dict:
        return {k: [float(x) for x in getattr(self, k)] for k in
                ("qpos_mean", "qpos_std", "action_mean", "action_std")}

    @classmethod
    def from_dict(cls, d: dict) -> "NormStats":
        try:
            return cls(*(np.asarray(d[k], np.float64) for k in
                         ("qpos_mean", "qpos_std", "action_mean", "action_std")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"normalization stats incomplete: {exc}") from None

    def check_dims(self, state_dim: int, action_dim: int) -> None:
        """Raise ValueError (one line, naming the statistic) unless every statistic has its
        config's shape, is finite, and every std is > 0: a NaN or a zero std would turn
        every command into NaN (or inf) instead of being refused here."""
        for name, want in (("qpos_mean", state_dim), ("qpos_std", state_dim),
                           ("action_mean", action_dim), ("action_std", action_dim)):
            value = getattr(self, name)
            if value.shape != (want,):
                raise ValueError(f"normalization {name} has shape {value.shape}, "
                                 f"config expects ({want},)")
            bad = np.flatnonzero(~np.isfinite(value))
            if bad.size:
                raise ValueError(f"normalization {name} has {bad.size} non-finite value(s), "
                                 f"first {value[bad[0]]} at dimension {bad[0]}")
            if name.endswith("_std") and np.any(value <= 0):
                i = int(np.flatnonzero(value <= 0)[0])
                raise ValueError(f"normalization {name} must be > 0, got {value[i]} at dimension {i}")

    def normalize_qpos(self, qpos):
        return (qpos - self.qpos_mean) / self.qpos_std

    def normalize_action(self, action):
        return (action - self.action_mean) / self.action_std

    def unnormalize_action(self, action):
        """(…, action_dim) normalized -> data units. Works on numpy arrays and tensors."""
        if isinstance(action, torch.Tensor):
            std = torch.as_tensor(self.action_std, dtype=action.dtype, device=action.device)
            mean = torch.as_tensor(self.action_mean, dtype=action.dtype, device=action.device)
            return action * std + mean
        return action * self.action_std + self.action_mean


def preprocess_images(images_uint8, height: int, width: int) -> torch.Tensor:
    """(..., H, W, 3) uint8 RGB -> (..., 3, height, width) float32, ImageNet-normalized.

    Resizing is bilinear with antialiasing (skipped when the size already matches).
    """
    x = torch.as_tensor(np.ascontiguousarray(images_uint8))
    lead = x.shape[:-3]
    x = x.reshape(-1, *x.shape[-3:]).permute(0, 3, 1, 2).float().div_(255.0)  # (N, 3, H, W)
    if x.shape[-2:] != (height, width):
        x = F.interpolate(x, size=(height, width), mode="bilinear", antialias=True,
                          align_corners=False)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    x = (x - mean) / std
    return x.reshape(*lead, 3, height, width)
