"""`act-sim export-lerobot` through real processes and LeRobot itself (ACT_LEROBOT_PYTHON):
two short episodes of our HDF5 format (two cameras, small images) are exported with LeRobot's
writer, read back with LeRobot's LeRobotDataset, and every frame, state, action, index,
timestamp (50 fps) and the task compared; a non-empty output folder and a missing LeRobot
are refused with one line, exit 2, nothing written."""
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from act_sim_node.core.constants import JOINT_NAMES  # noqa: E402
from act_sim_node.core.hdf5_io import write_episode  # noqa: E402

LEROBOT_PYTHON = os.environ.get("ACT_LEROBOT_PYTHON", "")
HAVE_LEROBOT = bool(LEROBOT_PYTHON and Path(LEROBOT_PYTHON).is_file())
needs_lerobot = pytest.mark.skipif(
    not HAVE_LEROBOT and os.environ.get("ACT_REQUIRE_LEROBOT") != "1",
    reason="ACT_LEROBOT_PYTHON does not name LeRobot's Python (scripts/setup_lerobot_env.sh)")
LENGTHS, H, W, CAMERAS = (6, 9), 12, 16, ("top", "angle")  # cameras our scenes have


#: what make_demos' manifest says about where its frames came from (meta/act_harness.json must
#: carry it over)
DEMOS_HOST = {"model": "Test CPU", "native_bf16": False, "vector_flags": ["avx2"]}


def make_demos(folder: Path) -> list:
    """Two episodes in our HDF5 layout (+ manifest, with the content hash act-sim demos
    computes and DEMOS_HOST): random qpos/action, random frames."""
    folder.mkdir()
    rng = np.random.default_rng(3)
    episodes, entries = [], []
    for i, steps in enumerate(LENGTHS):
        ep = {"qpos": rng.uniform(-1.5, 1.5, (steps, 14)), "action": rng.uniform(-1.5, 1.5, (steps, 14)),
              "images": {c: rng.integers(0, 256, (steps, H, W, 3), dtype=np.uint8) for c in CAMERAS}}
        digest = write_episode(folder / f"episode_{i}.hdf5", ep["qpos"], np.zeros_like(ep["qpos"]),
                               ep["images"], ep["action"], {"task": "transfer_cube", "episode_index": i})
        entries.append({"file": f"episode_{i}.hdf5", "content_hash": digest})
        episodes.append(ep)
    content = hashlib.sha256("".join(e["content_hash"] for e in entries).encode()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps({"format": "act-hdf5/1", "task": "transfer_cube",
                                                      "seed": 7, "host": DEMOS_HOST, "episodes": entries,
                                                      "content_hash": content}))
    return episodes


def act_sim(*args, env=None):
    return subprocess.run([sys.executable, "-m", "act_sim_node.cli", *args], capture_output=True,
                          text=True, timeout=900, env=env or dict(os.environ))


@needs_lerobot
def test_round_trip_through_lerobot_reader_matches_every_frame(lerobot_export_run, tmp_path):
    # the export itself is the session's (root conftest.py): the trainer test trains on it
    episodes, out = lerobot_export_run["episodes"], lerobot_export_run["proc"]
    assert out.returncode == 0, out.stderr[-2000:]
    assert "exported 2 episodes, 15 frames at 50 fps" in out.stdout
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
    env.update(HF_HUB_OFFLINE="1", HF_HOME=str(tmp_path / "hf"))
    back = subprocess.run([LEROBOT_PYTHON, str(HERE / "lerobot_read_back.py"),
                           str(lerobot_export_run["dataset"]),
                           str(tmp_path / "back")], capture_output=True, text=True, timeout=900, env=env)
    assert back.returncode == 0, back.stderr[-2000:]
    got = {p.stem: np.load(p, allow_pickle=False) for p in (tmp_path / "back").glob("*.npy")}
    meta = json.loads((tmp_path / "back/meta.json").read_text())
    assert meta["fps"] == 50 and meta["tasks"] == ["transfer_cube"]
    assert meta["total_episodes"] == 2 and meta["total_frames"] == sum(LENGTHS)
    assert sorted(meta["cameras"]) == sorted(CAMERAS)
    assert meta["features"]["observation.state"]["names"] == list(JOINT_NAMES)
    want_episode = np.concatenate([np.full(n, i) for i, n in enumerate(LENGTHS)])
    want_frame = np.concatenate([np.arange(n) for n in LENGTHS])
    np.testing.assert_array_equal(got["episode_index"], want_episode)
    np.testing.assert_array_equal(got["frame_index"], want_frame)
    np.testing.assert_allclose(got["timestamp"], want_frame / 50.0, atol=1e-6)
    # observation.state is the recorded qpos (the original's convention), as float32
    np.testing.assert_array_equal(got["state"], np.concatenate([e["qpos"] for e in episodes]).astype(np.float32))
    np.testing.assert_array_equal(got["action"], np.concatenate([e["action"] for e in episodes]).astype(np.float32))
    for cam in CAMERAS:
        np.testing.assert_array_equal(got[f"image_{cam}"], np.concatenate([e["images"][cam] for e in episodes]))
    # which demonstrations these are, for the trainer's same-data check (LeRobot ignores the file)
    prov = json.loads((lerobot_export_run["dataset"] / "meta/act_harness.json").read_text())
    source = json.loads((lerobot_export_run["dataset"].parent / "demos/manifest.json").read_text())
    assert prov["format"] == "act-lerobot-export/1" and prov["task"] == "transfer_cube"
    assert prov["source_content_hash"] == source["content_hash"] and prov["seed"] == 7
    assert prov["demos_host"] == DEMOS_HOST and prov["source"].endswith("demos")


def test_refusals_are_one_line_exit_2_and_write_nothing(tmp_path):
    make_demos(tmp_path / "demos")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    out = act_sim("export-lerobot", str(tmp_path / "demos"), "--out", str(busy), "--quiet")
    assert out.returncode == 2 and out.stderr.strip().count("\n") == 0, out.stderr
    assert "exists and is not an empty folder" in out.stderr
    assert sorted(p.name for p in busy.iterdir()) == ["keep.txt"]
    env = dict(os.environ, ACT_LEROBOT_PYTHON=str(tmp_path / "no-python"))
    out = act_sim("export-lerobot", str(tmp_path / "demos"), "--out", str(tmp_path / "new"), env=env)
    assert out.returncode == 2 and "needs LeRobot's Python" in out.stderr, out.stderr
    out = act_sim("export-lerobot", str(tmp_path / "busy"), "--out", str(tmp_path / "new2"))
    assert out.returncode == 2 and "no manifest.json" in out.stderr, out.stderr
    assert not (tmp_path / "new").exists() and not (tmp_path / "new2").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy", "demos"]  # no partial folder left
