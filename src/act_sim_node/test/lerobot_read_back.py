"""Reads a LeRobotDataset back with LeRobot itself: runs INSIDE LeRobot's Python.

Usage: python lerobot_read_back.py DATASET_ROOT OUT_DIR
Loads the dataset with `LeRobotDataset(repo_id, root=...)` (LeRobot's reader, offline), takes
every item in index order and writes, with np.save(allow_pickle=False):
    state.npy (N, 14) float32, action.npy (N, 14) float32, episode_index.npy, frame_index.npy
    (N,) int64, timestamp.npy (N,) float32, image_<camera>.npy (N, H, W, 3) uint8 (from
    LeRobot's float [0, 1] CHW tensor, * 255 rounded), and meta.json {fps, tasks, cameras,
    features, total_episodes, total_frames, lerobot_version}.
Imports only the standard library, numpy, torch and lerobot (never the harness).
"""
import json
import sys
from pathlib import Path

import numpy as np


def main(root, out):
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((Path(root) / "meta" / "info.json").read_text())
    dataset = LeRobotDataset("act-harness/read-back", root=root)
    cams = [k for k in dataset.meta.camera_keys]
    cols = {k: [] for k in ("state", "action", "episode_index", "frame_index", "timestamp", "task")}
    images = {c: [] for c in cams}
    for i in range(len(dataset)):
        item = dataset[i]
        cols["state"].append(item["observation.state"].numpy())
        cols["action"].append(item["action"].numpy())
        for k in ("episode_index", "frame_index", "timestamp"):
            cols[k].append(item[k].numpy())
        cols["task"].append(item["task"])
        for c in cams:
            chw = item[c].numpy()
            images[c].append(np.round(np.transpose(chw, (1, 2, 0)) * 255.0).astype(np.uint8))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for k in ("state", "action", "episode_index", "frame_index", "timestamp"):
        np.save(out / f"{k}.npy", np.stack(cols[k]), allow_pickle=False)
    for c in cams:
        np.save(out / f"image_{c.removeprefix('observation.images.')}.npy", np.stack(images[c]),
                allow_pickle=False)
    (out / "meta.json").write_text(json.dumps({
        "fps": dataset.fps, "tasks": sorted(set(cols["task"])), "lerobot_version": lerobot.__version__,
        "cameras": [c.removeprefix("observation.images.") for c in cams],
        "features": info["features"], "total_episodes": dataset.meta.total_episodes,
        "total_frames": dataset.meta.total_frames}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
