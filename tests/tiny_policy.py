"""A tiny ACT (trains in seconds) and a tiny dataset for the cross-package tests."""
import pathlib

import h5py
import numpy as np

H, W = 24, 32
TINY = ["image_height_px=24", "image_width_px=32", "hidden_dim=32", "n_heads=2", "ff_dim=64",
        "enc_layers=1", "dec_layers=1", "vae_enc_layers=1", "latent_dim=4", "chunk_size_steps=5",
        "batch_size=2", "num_workers=0", "val_every_steps=0", "checkpoint_every_steps=0",
        "steps=2", "split=all", "bf16_autocast=false", "channels_last=false"]


def tiny_dataset(folder: pathlib.Path) -> pathlib.Path:
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True)
    base = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.5] * 2)
    for i in range(3):
        action = base + 0.05 * rng.standard_normal((20, 14))
        with h5py.File(folder / f"episode_{i}.hdf5", "w") as f:
            f.attrs["sim"] = True
            f["/observations/qpos"] = action + 0.01
            f["/observations/qvel"] = np.zeros_like(action)
            f["/observations/images/top"] = rng.integers(0, 255, (20, H, W, 3), dtype=np.uint8)
            f["/action"] = action
    return folder


def train_tiny(folder: pathlib.Path, variant: str = "encoder", seed: int = 0) -> pathlib.Path:
    """Train a tiny checkpoint for 2 steps on a tiny dataset; returns its stem."""
    from act_policy_node.core.config import load_config
    from act_policy_node.training.trainer import train
    from nodeproc import ROOT

    data = folder / "data"
    if not data.exists():
        tiny_dataset(data)
    cfg = load_config(ROOT / "config/policy/cpu.yaml", TINY, variant=variant, seed=seed)
    train(cfg, data, folder / f"{variant}_s{seed}", progress=False)
    return folder / f"{variant}_s{seed}" / "final"
