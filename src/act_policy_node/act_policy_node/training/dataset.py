"""HDF5 demonstration episodes (original ACT layout) -> normalized training items.

A dataset is a directory of `episode_<i>.hdf5` files, each with `/observations/qpos` (T, 14),
`/observations/images/<camera>` (T, H, W, 3) uint8 and `/action` (T, 14), plus an optional
`manifest.json` ({"content_hash": ..., "episodes": [{"file": ..., "planted_choice": 0|1}]}).

An item is one start step t of one episode: the image(s) and qpos at t and the actions
t..t+K-1, padded at the end with zeros and an `is_pad` mask. Which (episode, t) pairs a
training step uses is a pure function of (seed, step), so runs and resumptions repeat exactly
whatever the number of DataLoader workers.

Every dataset's shape and dtype is checked from the file's metadata before it is read, within
the bounds of act_sim_node/core/safe_files.py (steps, values per step, image sides, bytes); the
manifest is a bounded JSON file.
"""
from __future__ import annotations

import hashlib
import re
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset, Sampler, default_collate

from act_sim_node.core import safe_files
from act_sim_node.core.hdf5_io import read_bounded

from ..core.config import PolicyConfig
from ..core.normalization import NormStats, preprocess_images

EPISODE_RE = re.compile(r"^episode_(\d+)\.hdf5$")


def list_episode_files(data_dir) -> list[Path]:
    """`episode_<i>.hdf5` files of a dataset directory, ordered by i."""
    d = Path(data_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"dataset directory not found: {d}")
    files = [(int(m.group(1)), p) for p in d.iterdir() if (m := EPISODE_RE.match(p.name))]
    if not files:
        raise FileNotFoundError(f"no episode_<i>.hdf5 files in {d}")
    return [p for _, p in sorted(files)]


def read_manifest(data_dir) -> dict | None:
    """The dataset's manifest.json (None without one); ValueError for one that is over the
    JSON bounds, not JSON or not an object."""
    p = Path(data_dir) / "manifest.json"
    if not p.is_file():
        return None
    manifest = safe_files.read_json(p)
    if not isinstance(manifest, dict):
        raise ValueError(f"{p}: expected a JSON object, got {type(manifest).__name__}")
    return manifest


def dataset_hash(data_dir) -> str:
    """The manifest's `content_hash`, else sha256 over (name, bytes) of every episode file."""
    manifest = read_manifest(data_dir)
    if manifest and isinstance(manifest.get("content_hash"), str):
        return manifest["content_hash"]
    h = hashlib.sha256()
    for p in list_episode_files(data_dir):
        h.update(p.name.encode() + b"\0")
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def split_episodes(n: int, mode: str, split_seed: int = 1, train_fraction: float = 0.8):
    """(train ids, val ids). `original`: first 80% of np.random.RandomState(split_seed)
    permutation of range(n) (the legacy global RNG the original seeds with 1); `all`: every
    episode trains, no validation."""
    if mode == "all":
        return list(range(n)), []
    perm = np.random.RandomState(split_seed).permutation(n)
    n_train = int(train_fraction * n)
    if n_train < 1 or n_train >= n:
        raise ValueError(f"split 'original' needs >= 2 episodes for train and val (have {n})")
    return [int(i) for i in perm[:n_train]], [int(i) for i in perm[n_train:]]


def _check_finite(path: Path, episode: int, field: str, values: np.ndarray) -> None:
    """Refuse NaN/inf in an episode's (T, dim) array in one line naming file, episode and field
    (they would train "successfully" into NaN normalization statistics and weights)."""
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        step, dim = (int(i) for i in bad[0][:2]) if values.ndim == 2 else (int(bad[0][0]), 0)
        raise ValueError(f"{path}: episode {episode} field {field} has {len(bad)} non-finite "
                         f"value(s), first {values[tuple(bad[0])]} at step {step} dimension {dim}")


class EpisodeStore:
    """Joint states and actions of every episode in memory; images read from disk per item."""

    def __init__(self, data_dir, camera_names):
        self.data_dir = Path(data_dir)
        self.files = list_episode_files(data_dir)
        self.camera_names = list(camera_names)
        manifest = read_manifest(data_dir) or {}
        choice_by_file = {e.get("file"): e.get("planted_choice")
                          for e in manifest.get("episodes", []) if isinstance(e, dict)}
        self.qpos, self.action, self.planted_choice = [], [], []
        for p in self.files:
            try:
                with h5py.File(p, "r") as f:
                    for cam in self.camera_names:
                        key = f"/observations/images/{cam}"
                        if key not in f:
                            raise ValueError(f"{p}: camera {cam!r} missing ({key})")
                        safe_files.check_hdf5_dataset(f[key], f"{p}: {key}", ndim=4, kinds="u")
                    q = np.asarray(read_bounded(f, "/observations/qpos", p, 2), np.float64)
                    a = np.asarray(read_bounded(f, "/action", p, 2), np.float64)
                    for cam in self.camera_names:
                        key = f"/observations/images/{cam}"
                        if f[key].shape[0] != len(q) or f[key].shape[-1] != 3:
                            raise ValueError(f"{p}: {key} has shape {f[key].shape}")
                    choice = choice_by_file.get(p.name, f.attrs.get("planted_choice", None))
            except (OSError, KeyError) as exc:
                raise ValueError(f"{p}: not a readable ACT episode ({exc})") from None
            if q.ndim != 2 or a.shape[0] != q.shape[0] or len(q) == 0:
                raise ValueError(f"{p}: qpos {q.shape} and action {a.shape} disagree")
            for field, values in (("/observations/qpos", q), ("/action", a)):
                _check_finite(p, len(self.qpos), field, values)
            self.qpos.append(q)
            self.action.append(a)
            self.planted_choice.append(-1 if choice is None else int(choice))

    def __len__(self):
        return len(self.files)

    @property
    def lengths(self) -> list[int]:
        return [len(q) for q in self.qpos]

    def norm_stats(self) -> NormStats:
        return NormStats.from_arrays(self.qpos, self.action)

    def read_images(self, ep: int, t: int) -> np.ndarray:
        """(C, H, W, 3) uint8 frames of episode `ep` at step t, cameras in config order."""
        with h5py.File(self.files[ep], "r") as f:
            return np.stack([f[f"/observations/images/{c}"][t] for c in self.camera_names])


class ChunkDataset(Dataset):
    """Indexed by (episode, start step) -> dict of normalized float32 tensors."""

    def __init__(self, store: EpisodeStore, norm: NormStats, cfg: PolicyConfig):
        for q, a in zip(store.qpos, store.action, strict=True):
            if q.shape[1] != cfg.state_dim or a.shape[1] != cfg.action_dim:
                raise ValueError(f"dataset dims qpos {q.shape[1]}/action {a.shape[1]} != config "
                                 f"state_dim {cfg.state_dim}/action_dim {cfg.action_dim}")
        self.store, self.norm, self.cfg = store, norm, cfg
        self.qpos_n = [norm.normalize_qpos(q).astype(np.float32) for q in store.qpos]
        self.action_n = [norm.normalize_action(a).astype(np.float32) for a in store.action]

    def __len__(self):
        return len(self.store)

    def __getitem__(self, key):
        ep, t = key
        K = self.cfg.chunk_size_steps
        act = self.action_n[ep][t:t + K]
        n = len(act)
        action = np.zeros((K, self.cfg.action_dim), np.float32)
        action[:n] = act
        is_pad = np.ones(K, bool)
        is_pad[:n] = False
        image = preprocess_images(self.store.read_images(ep, t), self.cfg.image_height_px,
                                  self.cfg.image_width_px)
        return {"qpos": torch.from_numpy(self.qpos_n[ep][t].copy()), "image": image,
                "action": torch.from_numpy(action), "is_pad": torch.from_numpy(is_pad),
                "episode": ep, "start": t, "planted_choice": self.store.planted_choice[ep]}


class BatchPlan:
    """Deterministic training items: epochs over the training episodes in an order drawn from
    default_rng([seed, epoch]); each item's start step uniform over the episode, drawn from
    default_rng([seed, epoch, position]). Step s takes items s*B .. s*B+B-1 of that stream."""

    def __init__(self, episode_ids, lengths, batch_size: int, seed: int):
        self.ids, self.lengths = list(episode_ids), list(lengths)
        self.batch_size, self.seed = batch_size, seed
        self._perms: dict = {}

    def _perm(self, epoch):
        if epoch not in self._perms:
            self._perms = {epoch: np.random.default_rng([self.seed, epoch]).permutation(
                len(self.ids))}
        return self._perms[epoch]

    def batch(self, step: int) -> list:
        items = []
        for g in range(step * self.batch_size, (step + 1) * self.batch_size):
            epoch, pos = divmod(g, len(self.ids))
            ep = self.ids[int(self._perm(epoch)[pos])]
            t = int(np.random.default_rng([self.seed, epoch, pos]).integers(self.lengths[ep]))
            items.append((ep, t))
        return items


class PlanSampler(Sampler):
    """Batch sampler yielding BatchPlan batches for steps [first, last)."""

    def __init__(self, plan: BatchPlan, first: int, last: int):
        self.plan, self.first, self.last = plan, first, last

    def __len__(self):
        return max(0, self.last - self.first)

    def __iter__(self):
        for step in range(self.first, self.last):
            yield self.plan.batch(step)


def fixed_items(episode_ids, lengths, per_episode: int, seed: int) -> list:
    """`per_episode` distinct start steps per episode (fewer if the episode is shorter),
    drawn once from default_rng([seed, episode]): the same items every time."""
    items = []
    for ep in episode_ids:
        rng = np.random.default_rng([seed, ep])
        n = min(per_episode, lengths[ep])
        items += [(ep, int(t)) for t in np.sort(rng.choice(lengths[ep], n, replace=False))]
    return items


def materialize(dataset: ChunkDataset, items: list, batch_size: int) -> list:
    """Collated batches (list of dicts) for a fixed item list, kept in memory."""
    return [default_collate([dataset[k] for k in items[i:i + batch_size]])
            for i in range(0, len(items), batch_size)]
