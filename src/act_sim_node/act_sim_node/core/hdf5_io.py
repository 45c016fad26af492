"""Episodes as HDF5 files in the original ACT layout, and their content hashes.

Layout (one file per episode, T control steps):
    /observations/qpos            (T, 14) float64   joint positions (rad; grippers 0..1)
    /observations/qvel            (T, 14) float64   joint velocities
    /observations/images/<camera> (T, H, W, 3) uint8 RGB
    /action                       (T, 14) float64   joint command applied at each step
    root attribute sim=True, plus our own attributes (task, initial_pose, ...), which the
    original tooling ignores.
Reading checks each dataset's shape and dtype from its metadata first (`safe_files.
check_hdf5_dataset`: steps, image sides, bytes), so a small file declaring a huge dataset is
refused before anything is allocated.
"""
from __future__ import annotations

import hashlib
import json
import pathlib
from typing import Any, Dict

import h5py
import numpy as np

from . import safe_files


def content_hash(arrays: Dict[str, np.ndarray], attrs: Dict[str, Any]) -> str:
    """sha256 over dataset names, dtypes, shapes and bytes (sorted by name) and the attrs."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        arr = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
        digest.update(arr.tobytes())
    digest.update(json.dumps(attrs, sort_keys=True, default=_jsonable).encode())
    return digest.hexdigest()


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def write_episode(path, qpos: np.ndarray, qvel: np.ndarray, images: Dict[str, np.ndarray],
                  action: np.ndarray, attrs: Dict[str, Any], compression_level: int = 1) -> str:
    """Write one episode; returns its content hash (also stored as attribute content_hash).

    Images are chunked one frame per chunk and gzip-compressed (`compression_level` 0 = none),
    which h5py and the original ACT loader read transparently.
    """
    arrays = {"/observations/qpos": np.asarray(qpos, np.float64),
              "/observations/qvel": np.asarray(qvel, np.float64),
              "/action": np.asarray(action, np.float64)}
    for camera, frames in images.items():
        arrays[f"/observations/images/{camera}"] = np.asarray(frames, np.uint8)
    digest = content_hash(arrays, attrs)
    with h5py.File(path, "w") as f:
        f.attrs["sim"] = True
        for key, value in attrs.items():
            f.attrs[key] = json.dumps(value, default=_jsonable) if isinstance(value, (dict, list)) else value
        f.attrs["content_hash"] = digest
        for name, arr in arrays.items():
            if "/images/" in name:
                kwargs = dict(chunks=(1,) + arr.shape[1:])
                if compression_level > 0:
                    kwargs.update(compression="gzip", compression_opts=int(compression_level))
                f.create_dataset(name, data=arr, **kwargs)
            else:
                f.create_dataset(name, data=arr)
    return digest


def read_bounded(f: h5py.File, name: str, where, ndim: int, kinds: str = "fiu") -> np.ndarray:
    """Dataset `name` of open file `f`, read after `safe_files.check_hdf5_dataset` passed
    (FileBoundError "where: name: ..." otherwise, nothing read)."""
    dataset = f[name]
    if not isinstance(dataset, h5py.Dataset):
        raise safe_files.FileBoundError(f"{where}: {name} is not a dataset")
    safe_files.check_hdf5_dataset(dataset, f"{where}: {name}", ndim=ndim, kinds=kinds)
    return dataset[()]


def read_episode(path) -> Dict[str, Any]:
    """Read an episode back: {"qpos", "qvel", "action", "images": {cam: array}, "attrs"};
    FileBoundError for a dataset over the bounds (checked before it is read)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such episode file")
    with h5py.File(path, "r") as f:
        images = {}
        if "observations/images" in f:
            images = {cam: read_bounded(f, f"observations/images/{cam}", path, 4, "u")
                      for cam in f["observations/images"]}
        return {"qpos": read_bounded(f, "observations/qpos", path, 2),
                "qvel": read_bounded(f, "observations/qvel", path, 2),
                "action": read_bounded(f, "action", path, 2), "images": images, "attrs": dict(f.attrs)}
