"""Scripted demonstrations: the waypoint trajectory in the end-effector scene, joint trajectory
replayed in the joint-space scene, only successful replays kept (as the original ACT does).

Layering: `DemoRecorder.record` (one attempt) -> `generate_demos` (attempts until N kept,
worker processes, HDF5 files + manifest). Attempt k of a run with seed S draws its pose (and
the planted coin flip) from `np.random.default_rng([S, k])`, so which episodes are kept does
not depend on the number of workers. The dataset is written in a locked partial folder
(staging.py) and renamed into place when complete.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import multiprocessing
import os
import pathlib
import signal
import sys
import time
from typing import Any, Dict, Optional

import numpy as np

from .config import SimConfig
from .constants import N_JOINTS
from .hdf5_io import write_episode
from .poses import sample_initial_pose
from .provenance import code_revision, cpu_identity
from .rewards import MAX_REWARD, is_success
from .scenes import STIFF_WELD_SOLIMP
from .trajectory import WaypointTrajectory
from .sim import AlohaEESim, AlohaSim
from .staging import StagingFolder, remove_stale_partials
from .tasks import get_task, planted_choice_tasks

_LOG = logging.getLogger(__name__)

MANIFEST_NAME = "manifest.json"
DATASET_FORMAT = "act-hdf5/1"


@dataclasses.dataclass
class DemoEpisode:
    """One attempt's result. Arrays have T = episode length rows.

    qpos, qvel, action: (T, 14) float64; images: {camera: (T, H, W, 3) uint8};
    rewards: (T,) int reward after each replayed step; max_reward over those;
    ee_max_reward: the same in the end-effector rollout (informational).
    """

    attempt: int
    initial_pose: np.ndarray
    planted_choice: Optional[int]
    qpos: np.ndarray
    qvel: np.ndarray
    images: Dict[str, np.ndarray]
    action: np.ndarray
    rewards: np.ndarray
    max_reward: int
    ee_max_reward: int

    @property
    def success(self) -> bool:
        return is_success(self.max_reward)


def plan_attempt(task: str, seed: int, attempt: int, planted: bool):
    """(initial_pose, planted_choice or None) of attempt `attempt` of a run seeded `seed`:
    the pose, then the coin flip, drawn from np.random.default_rng([seed, attempt])."""
    rng = np.random.default_rng([int(seed), int(attempt)])
    pose = sample_initial_pose(task, rng)
    choice = int(rng.integers(len(get_task(task).planted_choice_z_m))) if planted else None
    return pose, choice


def scripted_joint_targets(ee_sim: AlohaEESim, task: str, initial_pose, steps: int,
                           planted_choice: Optional[int] = None):
    """Roll the task's WaypointTrajectory out in the end-effector scene; return the joint
    trajectory to replay: (steps, 14) targets (command at step t = the rollout's joint
    positions at t, with the commanded gripper openings) and the rollout's max reward."""
    trajectory = WaypointTrajectory(task, initial_pose, planted_choice=planted_choice)
    obs = ee_sim.reset(initial_pose)
    joint_targets = np.empty((steps, N_JOINTS))
    for t in range(steps):
        target = obs.qpos.copy()
        target[[6, 13]] = ee_sim.gripper_commands()  # commanded, not measured, grippers
        joint_targets[t] = target
        obs = ee_sim.step(trajectory(t))
    return joint_targets, obs.max_reward


class DemoRecorder:
    """Holds the two scenes of one task and records attempts (one per worker process)."""

    def __init__(self, config: SimConfig):
        self.config = config
        self.ee_sim = AlohaEESim(dataclasses.replace(config, cameras=[]))
        self.joint_sim = AlohaSim(config)

    def record(self, attempt: int, initial_pose, planted_choice: Optional[int] = None) -> DemoEpisode:
        steps = self.config.episode_steps
        joint_targets, ee_max_reward = scripted_joint_targets(
            self.ee_sim, self.config.task, initial_pose, steps, planted_choice)

        obs = self.joint_sim.reset(initial_pose)
        qpos, qvel = np.empty((steps, N_JOINTS)), np.empty((steps, N_JOINTS))
        frames = {cam: [] for cam in self.config.cameras}
        rewards = np.empty(steps, dtype=np.int64)
        for t in range(steps):
            qpos[t], qvel[t] = obs.qpos, obs.qvel
            for cam, image in obs.images.items():
                frames[cam].append(image)
            obs = self.joint_sim.step(joint_targets[t])
            rewards[t] = obs.reward
        images = {cam: np.stack(f) for cam, f in frames.items()}
        return DemoEpisode(attempt, np.asarray(initial_pose), planted_choice, qpos, qvel, images,
                           joint_targets, rewards, int(rewards.max()), int(ee_max_reward))


_WORKER: Dict[str, Any] = {}


def _die_with_parent(parent_pid: int) -> None:
    """Linux: have the kernel SIGKILL this worker when its parent dies (kill -9 included)."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:   # the parent died before the request took effect
        os._exit(1)


def _worker_init(config_dict: Dict[str, Any], task_seed_planted, parent_pid: int) -> None:
    _die_with_parent(parent_pid)
    _WORKER["recorder"] = DemoRecorder(SimConfig(**config_dict))
    _WORKER["plan"] = task_seed_planted


def _worker_attempt(attempt: int) -> DemoEpisode:
    task, seed, planted = _WORKER["plan"]
    pose, choice = plan_attempt(task, seed, attempt, planted)
    return _WORKER["recorder"].record(attempt, pose, choice)


def generate_demos(config: SimConfig, episodes: int, seed: int, out_dir, planted_choice: bool = False,
                   workers: int = 2, max_attempts: Optional[int] = None, compression_level: int = 1,
                   progress: bool = True) -> Dict[str, Any]:
    """Record attempts until `episodes` successful replays are kept; write them and a manifest.

    The dataset is assembled in a locked partial folder beside `out_dir` and renamed into place
    only when complete; an existing non-empty `out_dir` is refused (nothing is overwritten).
    Partial folders of the same `out_dir` left by a killed earlier run are deleted first (only
    those whose writer is gone; see staging.py).

    Returns:
        the manifest dict (also written to out_dir/manifest.json).
    Raises:
        FileExistsError: out_dir exists and is not empty.
        RuntimeError: fewer than `episodes` kept within `max_attempts` (default 2N + 10).
    """
    from tqdm import tqdm

    out_dir = pathlib.Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FileExistsError(f"{out_dir}: exists and is not empty; choose a new --out")
    task = get_task(config.task)
    if planted_choice and not task.planted_choice_z_m:
        raise ValueError(f"--planted-choice exists only for {', '.join(planted_choice_tasks())}")
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if config.image_period_steps != 1:
        raise ValueError(f"image_period_steps={config.image_period_steps}: demonstrations keep every "
                         f"frame, so their sim config must render every step (1)")
    max_attempts = max_attempts or 2 * episodes + 10
    for stale in remove_stale_partials(out_dir):
        _LOG.warning("removed %s: partial folder of a run that was killed", stale)
    started = time.time()
    kept, rejected = [], []
    ctx = multiprocessing.get_context("spawn")
    with StagingFolder(out_dir) as staging:
        with ctx.Pool(max(1, workers), initializer=_worker_init,
                      initargs=(config.to_dict(), (config.task, seed, planted_choice), os.getpid())) as pool, \
                tqdm(total=episodes, desc=f"demos {config.task}", unit="ep", disable=not progress) as bar:
            for ep in pool.imap(_worker_attempt, range(max_attempts)):
                if len(kept) >= episodes:
                    break
                if not ep.success:
                    rejected.append({"attempt": ep.attempt, "initial_pose": ep.initial_pose.tolist(),
                                     "planted_choice": ep.planted_choice, "max_reward": ep.max_reward,
                                     "ee_max_reward": ep.ee_max_reward})
                    bar.set_postfix(rejected=len(rejected))
                    continue
                kept.append(_write_kept(staging.path, ep, len(kept), task.name, seed,
                                        task.planted_choice_z_m, compression_level))
                bar.update(1)
            pool.terminate()
        attempts = len(kept) + len(rejected)
        if len(kept) < episodes:
            raise RuntimeError(f"only {len(kept)} of {episodes} episodes succeeded in {attempts} attempts")
        import mujoco

        manifest = {
            "format": DATASET_FORMAT, "task": config.task, "seed": seed,
            "planted_choice": bool(planted_choice), "episodes_requested": episodes,
            "attempts": attempts, "kept": len(kept), "keep_rate": len(kept) / attempts,
            "episode_length_steps": config.episode_steps, "sim_config": config.to_dict(),
            "scene_patch": {"end_effector_weld": STIFF_WELD_SOLIMP},
            "mujoco_version": mujoco.__version__, "code_revision": code_revision(),
            "host": cpu_identity(),
            "wall_time_s": round(time.time() - started, 1), "workers": workers,
            "episodes": kept, "rejected": rejected,
        }
        manifest["content_hash"] = hashlib.sha256(
            "".join(e["content_hash"] for e in kept).encode()).hexdigest()
        (staging.path / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n")
        staging.commit()
        return manifest


def _write_kept(folder: pathlib.Path, ep: DemoEpisode, index: int, task: str, seed: int,
                planted_z_m, compression_level: int) -> Dict[str, Any]:
    """Write kept episode number `index` as episode_<index>.hdf5; returns its manifest entry."""
    attrs = {"task": task, "initial_pose": ep.initial_pose.tolist(), "attempt": ep.attempt,
             "seed": seed, "max_reward": ep.max_reward, "episode_index": index}
    if ep.planted_choice is not None:
        attrs["planted_choice"] = ep.planted_choice
        attrs["handover_z_m"] = planted_z_m[ep.planted_choice]
    name = f"episode_{index}.hdf5"
    digest = write_episode(folder / name, ep.qpos, ep.qvel, ep.images, ep.action, attrs,
                           compression_level=compression_level)
    entry = {"file": name, "attempt": ep.attempt, "initial_pose": ep.initial_pose.tolist(),
             "max_reward": ep.max_reward, "ee_max_reward": ep.ee_max_reward,
             "first_step_reward_4": int(np.argmax(ep.rewards >= MAX_REWARD)) + 1,
             "content_hash": digest}
    if ep.planted_choice is not None:
        entry["planted_choice"] = ep.planted_choice
    return entry
