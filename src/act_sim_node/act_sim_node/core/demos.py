"""Scripted demonstrations: waypoint policy in the end-effector scene, joint trajectory
replayed in the joint-space scene, only successful replays kept (as the original ACT does).

Layering: `record_episode` (one attempt) -> `generate_demos` (attempts until N kept, worker
processes, HDF5 files + manifest). Attempt k of a run with seed S draws its pose (and the
planted coin flip) from `np.random.default_rng([S, k])`, so which episodes are kept does not
depend on the number of workers.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import pathlib
import shutil
import tempfile
import time
from typing import Any, Dict, Optional

import numpy as np

from .config import SimConfig
from .provenance import code_revision
from .hdf5_io import write_episode
from .poses import sample_initial_pose
from .rewards import is_success
from .scenes import STIFF_WELD_SOLIMP
from .scripted import PLANTED_HANDOVER_Z_M, ScriptedPolicy
from .sim import AlohaEESim, AlohaSim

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


def attempt_rng(seed: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), int(attempt)])


def plan_attempt(task: str, seed: int, attempt: int, planted: bool):
    """(initial_pose, planted_choice or None) of attempt `attempt` of a run seeded `seed`."""
    rng = attempt_rng(seed, attempt)
    pose = sample_initial_pose(task, rng)
    choice = int(rng.integers(2)) if planted else None
    return pose, choice


def scripted_joint_targets(ee_sim: AlohaEESim, task: str, initial_pose, steps: int,
                           planted_choice: Optional[int] = None):
    """Roll the scripted waypoint policy out in the end-effector scene; return the joint
    trajectory to replay: (steps, 14) targets (command at step t = the rollout's joint
    positions at t, with the commanded gripper openings) and the rollout's max reward."""
    policy = ScriptedPolicy(task, initial_pose, planted_choice=planted_choice)
    obs = ee_sim.reset(initial_pose)
    joint_targets = np.empty((steps, 14))
    for t in range(steps):
        target = obs.qpos.copy()
        target[[6, 13]] = ee_sim.gripper_commands()  # commanded, not measured, grippers
        joint_targets[t] = target
        obs = ee_sim.step(policy(t))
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
        qpos, qvel = np.empty((steps, 14)), np.empty((steps, 14))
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


def _worker_init(config_dict: Dict[str, Any], task_seed_planted) -> None:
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

    The dataset is assembled in a temporary folder beside `out_dir` and renamed into place
    only when complete; an existing non-empty `out_dir` is refused (nothing is overwritten).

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
    if planted_choice and config.task != "transfer_cube":
        raise ValueError("--planted-choice exists only for transfer_cube")
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    max_attempts = max_attempts or 2 * episodes + 10
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = pathlib.Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    started = time.time()
    kept, rejected = [], []
    ctx = multiprocessing.get_context("spawn")
    try:
        with ctx.Pool(max(1, workers), initializer=_worker_init,
                      initargs=(config.to_dict(), (config.task, seed, planted_choice))) as pool, \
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
                index = len(kept)
                attrs = {"task": config.task, "initial_pose": ep.initial_pose.tolist(), "attempt": ep.attempt,
                         "seed": seed, "max_reward": ep.max_reward, "episode_index": index}
                if ep.planted_choice is not None:
                    attrs["planted_choice"] = ep.planted_choice
                    attrs["handover_z_m"] = PLANTED_HANDOVER_Z_M[ep.planted_choice]
                name = f"episode_{index}.hdf5"
                digest = write_episode(staging / name, ep.qpos, ep.qvel, ep.images, ep.action, attrs,
                                       compression_level=compression_level)
                entry = {"file": name, "attempt": ep.attempt, "initial_pose": ep.initial_pose.tolist(),
                         "max_reward": ep.max_reward, "ee_max_reward": ep.ee_max_reward,
                         "first_step_reward_4": int(np.argmax(ep.rewards >= 4)) + 1,
                         "content_hash": digest}
                if ep.planted_choice is not None:
                    entry["planted_choice"] = ep.planted_choice
                kept.append(entry)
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
            "wall_time_s": round(time.time() - started, 1), "workers": workers,
            "episodes": kept, "rejected": rejected,
        }
        manifest["content_hash"] = hashlib.sha256(
            "".join(e["content_hash"] for e in kept).encode()).hexdigest()
        (staging / MANIFEST_NAME).write_text(json.dumps(manifest, indent=2) + "\n")
        if out_dir.exists():
            out_dir.rmdir()  # empty (checked above)
        os.replace(staging, out_dir)
        return manifest
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
