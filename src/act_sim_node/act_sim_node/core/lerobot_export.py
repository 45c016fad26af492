"""Our HDF5 demonstrations as a LeRobotDataset, written by LeRobot's own writer.

`export_lerobot(data_dir, out_dir)` reads the episodes of an `act-sim demos` folder (checked
first: manifest, every file, shapes, dtypes, finite values, one camera set and image size; the
manifest and every dataset's declared shape within the bounds of `safe_files`, before reading),
then runs `lerobot_writer.py` in LeRobot's Python (ACT_LEROBOT_PYTHON; the harness's own
environment has no LeRobot, see docs/lerobot.md) and feeds it one episode at a time as .npy
files (no pickle) over a line protocol on its stdin/stdout. The writer calls
`LeRobotDataset.create(..., use_videos=False)`, `add_frame` per step, `save_episode` per
episode and `finalize`. What the dataset holds, per frame t of episode e:

    observation.state           (14,) float32  qpos[t] as recorded (the original ACT's
                                               convention: rad, grippers normalized 0..1)
    observation.images.<camera> (H, W, 3) uint8 image (PNG in the parquet files, lossless)
    action                      (14,) float32  action[t]
    task                        the task's name, e.g. "transfer_cube"

at 50 fps (the control period, 0.02 s), and `meta/act_harness.json` (PROVENANCE_NAME) says
which demonstrations they are: the source folder, its manifest's content hash, task, seed,
sim config, code revision and CPU (scripts/train_lerobot.py compares that hash with the one
our zoo trained on). The output folder is written as a locked partial
folder beside `out_dir` and renamed into place when LeRobot has finalized it; an existing,
non-empty `out_dir` is refused before anything is read.
"""
from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import tempfile
from typing import Dict, List, Optional

import h5py
import numpy as np

from . import safe_files
from .constants import CONTROL_PERIOD_S, JOINT_NAMES, N_JOINTS
from .hdf5_io import read_bounded
from .provenance import code_revision
from .staging import StagingFolder, remove_stale_partials

FPS = int(round(1.0 / CONTROL_PERIOD_S))
WRITER = pathlib.Path(__file__).with_name("lerobot_writer.py")
LEROBOT_PYTHON_ENV = "ACT_LEROBOT_PYTHON"
_INNER = "lerobot"  # LeRobot creates its root itself: inside the partial folder, moved up after
PROVENANCE_NAME = "meta/act_harness.json"
PROVENANCE_FORMAT = "act-lerobot-export/1"


class ExportError(ValueError):
    """A dataset that cannot be exported, or a LeRobot writer that failed (one line)."""


def lerobot_python(explicit: Optional[str] = None) -> str:
    """The LeRobot interpreter: `explicit`, else $ACT_LEROBOT_PYTHON; refuses a missing one."""
    exe = explicit or os.environ.get(LEROBOT_PYTHON_ENV, "")
    if not exe or not pathlib.Path(exe).is_file():
        raise ExportError(f"needs LeRobot's Python: {LEROBOT_PYTHON_ENV}={exe!r} is not a file "
                          "(run scripts/setup_env.sh, then `source env.sh`)")
    return exe


def _check_out(out_dir: pathlib.Path) -> None:
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise FileExistsError(f"{out_dir}: exists and is not an empty folder")


def _episode_files(data_dir: pathlib.Path) -> tuple:
    """(manifest, [episode paths]) of an act-sim dataset folder."""
    manifest_path = data_dir / "manifest.json"
    if not manifest_path.is_file():
        raise ExportError(f"{data_dir}: no manifest.json (not a dataset made by act-sim demos)")
    manifest = safe_files.read_json(manifest_path, ExportError)
    try:
        files = [data_dir / str(e["file"]) for e in manifest["episodes"]]
        task = str(manifest["task"])
    except (KeyError, TypeError) as exc:
        raise ExportError(f"{manifest_path}: unreadable manifest ({exc})") from None
    if not files:
        raise ExportError(f"{manifest_path}: lists no episodes")
    for f in files:
        if f.parent != data_dir or not f.is_file():
            raise ExportError(f"{manifest_path}: episode file {f.name} is missing or outside the folder")
    return {**manifest, "task": task}, files


def export_provenance(data_dir: pathlib.Path, manifest: dict) -> dict:
    """What `meta/act_harness.json` holds: where the frames came from, as the source manifest
    states it (a claim of that file, copied only where it has the expected type; None else)."""
    def claimed(key, kind):
        value = manifest.get(key)
        return value if isinstance(value, kind) and not isinstance(value, bool) else None

    return {"format": PROVENANCE_FORMAT, "source": str(data_dir.resolve()),
            "source_content_hash": claimed("content_hash", str), "task": manifest["task"],
            "seed": claimed("seed", int), "sim_config": claimed("sim_config", dict),
            "mujoco_version": claimed("mujoco_version", str),
            "demos_code_revision": claimed("code_revision", str), "demos_host": claimed("host", dict),
            "export_code_revision": code_revision()}


def read_demo_episode(path: pathlib.Path) -> Dict[str, np.ndarray]:
    """{"qpos", "action": (T, 14) float64, "images/<cam>": (T, H, W, 3) uint8}, checked."""
    try:
        with h5py.File(path, "r") as f:
            # read_bounded: each dataset's declared shape and dtype checked before it is read
            out = {"qpos": read_bounded(f, "observations/qpos", path.name, 2, "f"),
                   "action": read_bounded(f, "action", path.name, 2, "f")}
            cams = f["observations/images"] if "observations/images" in f else {}
            for cam in cams:
                out[f"images/{cam}"] = read_bounded(f, f"observations/images/{cam}", path.name, 4, "u")
    except safe_files.FileBoundError as exc:
        raise ExportError(str(exc)) from None
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise ExportError(f"{path.name}: not a readable demo episode ({exc})") from None
    steps = len(out["qpos"])
    for key, value in out.items():
        if key.startswith("images/"):
            if value.dtype != np.uint8 or value.ndim != 4 or value.shape[0] != steps or value.shape[3] != 3:
                raise ExportError(f"{path.name}: {key} is {value.shape} {value.dtype}, expected "
                                  f"({steps}, H, W, 3) uint8")
        elif value.shape != (steps, N_JOINTS) or not np.issubdtype(value.dtype, np.floating) \
                or not np.isfinite(value).all():
            raise ExportError(f"{path.name}: {key} must be finite ({steps}, {N_JOINTS}) floats, "
                              f"got {value.shape} {value.dtype}")
    if steps < 1:
        raise ExportError(f"{path.name}: no steps")
    return out


def lerobot_features(cameras: List[str], height: int, width: int) -> dict:
    """The LeRobotDataset feature spec of the export (LeRobot's `features` argument)."""
    names = list(JOINT_NAMES)
    features = {"observation.state": {"dtype": "float32", "shape": [N_JOINTS], "names": names},
                "action": {"dtype": "float32", "shape": [N_JOINTS], "names": names}}
    for cam in cameras:
        features[f"observation.images.{cam}"] = {"dtype": "image", "shape": [height, width, 3],
                                                 "names": ["height", "width", "channels"]}
    return features


class _Writer:
    """The LeRobot-side writer process and its line protocol."""

    def __init__(self, python: str, spec: dict, scratch: pathlib.Path):
        self.spec_path = scratch / "spec.json"
        self.spec_path.write_text(json.dumps(spec))
        self.log = open(scratch / "writer.log", "w+")
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
        env.update(HF_HUB_OFFLINE="1", HF_HOME=str(scratch / "hf"))
        self.proc = subprocess.Popen([python, str(WRITER), str(self.spec_path)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.log, text=True, env=env)

    def ask(self, request: dict) -> dict:
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
            line = self.proc.stdout.readline()
        except (BrokenPipeError, OSError):
            line = ""
        if not line:
            raise ExportError(f"the LeRobot writer failed: {self.last_error()}")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise ExportError(f"the LeRobot writer refused: {reply.get('error')}")
        return reply

    def last_error(self) -> str:
        self.proc.wait(timeout=60)
        self.log.seek(0)
        lines = [ln.strip() for ln in self.log.read().splitlines() if ln.strip()]
        return lines[-1] if lines else f"exit status {self.proc.returncode}"

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


def export_lerobot(data_dir, out_dir, python: Optional[str] = None, repo_id: Optional[str] = None,
                   progress: bool = True) -> dict:
    """Write the demos of `data_dir` as a LeRobotDataset in `out_dir` (must not exist or be
    empty). Returns {"episodes", "frames", "fps", "cameras", "image_hw", "lerobot_version", ...}."""
    from tqdm import tqdm

    data_dir, out_dir = pathlib.Path(data_dir), pathlib.Path(out_dir)
    _check_out(out_dir)
    manifest, files = _episode_files(data_dir)   # the input's problems first, then the interpreter
    exe = lerobot_python(python)
    first = read_demo_episode(files[0])
    cameras = sorted(k[len("images/"):] for k in first if k.startswith("images/"))
    if not cameras:
        raise ExportError(f"{files[0].name}: no camera images")
    height, width = first[f"images/{cameras[0]}"].shape[1:3]
    spec = {"repo_id": repo_id or f"act-harness/{manifest['task']}", "fps": FPS,
            "robot_type": "aloha", "features": lerobot_features(cameras, int(height), int(width)),
            "task": manifest["task"]}
    remove_stale_partials(out_dir)
    frames = 0
    with StagingFolder(out_dir) as staging, tempfile.TemporaryDirectory(prefix="act-export-") as tmp:
        scratch = pathlib.Path(tmp)
        spec["root"] = str(staging.path / _INNER)
        writer = _Writer(exe, spec, scratch)
        try:
            writer.ask({"op": "hello"})
            for index, path in enumerate(tqdm(files, desc="export-lerobot", unit="ep", disable=not progress)):
                episode = first if index == 0 else read_demo_episode(path)
                got = sorted(k[len("images/"):] for k in episode if k.startswith("images/"))
                shapes = {episode[f"images/{c}"].shape[1:3] for c in got}
                if got != cameras or shapes != {(height, width)}:
                    raise ExportError(f"{path.name}: cameras {got} at {sorted(shapes)}, the first "
                                      f"episode has {cameras} at {(height, width)}")
                folder = scratch / f"episode_{index}"
                folder.mkdir()
                np.save(folder / "state.npy", episode["qpos"].astype(np.float32), allow_pickle=False)
                np.save(folder / "action.npy", episode["action"].astype(np.float32), allow_pickle=False)
                for cam in cameras:
                    np.save(folder / f"image_{cam}.npy", episode[f"images/{cam}"], allow_pickle=False)
                writer.ask({"op": "episode", "dir": str(folder), "cameras": cameras})
                shutil.rmtree(folder)
                frames += len(episode["qpos"])
            summary = writer.ask({"op": "finalize"})
            writer.proc.stdin.close()
            if writer.proc.wait(timeout=300) != 0:
                raise ExportError(f"the LeRobot writer failed: {writer.last_error()}")
        finally:
            writer.close()
        inner = staging.path / _INNER
        for entry in inner.iterdir():
            os.replace(entry, staging.path / entry.name)
        inner.rmdir()
        (staging.path / PROVENANCE_NAME).write_text(
            json.dumps(export_provenance(data_dir, manifest), indent=2) + "\n")
        staging.commit()
    return {"episodes": len(files), "frames": frames, "fps": FPS, "cameras": cameras,
            "image_hw": [int(height), int(width)], "task": manifest["task"],
            "lerobot_version": summary.get("lerobot_version"), "out": str(out_dir)}
