"""Helpers shared by the policy tests (its own module: test files must not import
`conftest`, a name several test folders share)."""
import json
import sys
from pathlib import Path

import h5py
import numpy as np
import torch

PKG_ROOT = Path(__file__).resolve().parents[1]
REPO_ROOT = PKG_ROOT.parents[1]
if str(PKG_ROOT) not in sys.path:
    sys.path.insert(0, str(PKG_ROOT))

# One intra-op thread: the tests share 2 cores with the node processes they start, where a
# second OpenMP thread waits for a core (a tiny training step took 4 s with 2, 0.9 s with 1
# under load); results do not depend on it (each comparison runs in one process).
torch.set_num_threads(1)

TINY = [  # a tiny override of the cpu preset: 24x32 images, width 32, chunk 8
    "image_height_px=24", "image_width_px=32", "hidden_dim=32", "n_heads=2", "ff_dim=64",
    "enc_layers=1", "dec_layers=1", "vae_enc_layers=1", "latent_dim=4", "chunk_size_steps=8",
    "batch_size=4", "num_workers=0", "val_every_steps=2", "val_starts_per_episode=2",
    "checkpoint_every_steps=0", "lr=1.0e-3", "lr_backbone=1.0e-3", "steps=4",
]


def write_dataset(root: Path, n_episodes=5, steps=20, height=30, width=40, planted=False,
                  manifest=True, seed=0):
    """Episodes in the original ACT layout. Actions follow a smooth path; with `planted`,
    episode i's second half moves by +-1 on every joint depending on a coin flip."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    entries = []
    for i in range(n_episodes):
        t = np.linspace(0, 1, steps)[:, None]
        base = np.sin(2 * np.pi * t + np.arange(14)[None] * 0.3) * 0.5
        choice = i % 2 if planted else None
        action = base + (0.0 if choice is None else np.where(t > 0.5, 2.0 * choice - 1.0, 0.0))
        qpos = np.vstack([action[:1], action[:-1]]) + 0.01 * rng.standard_normal((steps, 14))
        imgs = rng.integers(0, 255, (steps, height, width, 3), dtype=np.uint8)
        imgs[:, :, :, 0] = (255 * t[:, :, None] * np.ones((1, height, width))).astype(np.uint8)
        name = f"episode_{i}.hdf5"
        with h5py.File(root / name, "w") as f:
            f.attrs["sim"] = True
            if choice is not None:
                f.attrs["planted_choice"] = choice
            f["/observations/qpos"] = qpos
            f["/observations/qvel"] = np.zeros_like(qpos)
            f["/observations/images/top"] = imgs
            f["/action"] = action
        entries.append({"file": name} | ({"planted_choice": choice} if planted else {}))
    if manifest:
        (root / "manifest.json").write_text(json.dumps(
            {"content_hash": "ab" * 32, "task": "test", "episodes": entries}))
    return root
