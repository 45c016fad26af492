"""The same episode as the ROS path, looped in one process: sim core + policy core.

Used by the benchmark (ROS overhead as a ratio) and by the determinism checks: a rollout
through the nodes must equal this one bit for bit (same pose, checkpoint, execution mode).
Import order matters here: torch before MuJoCo (docs/known_issues.md). The policy runs with
this process's float32 kernels: choose its numerics profile (act_policy_node.core.numerics.apply)
before torch is first imported, as the policy node does, for the two to agree bit for bit.
"""
from __future__ import annotations

import time
from typing import Dict

import numpy as np
import torch  # noqa: F401  (before MuJoCo/OSMesa)

from act_sim_node.core.config import SimConfig
from act_sim_node.core.sim import AlohaSim


def rollout_in_process(sim: AlohaSim, policy, initial_pose, steps: int) -> Dict[str, np.ndarray]:
    """Run one episode: `policy` is anything with reset() and act(qpos, images) -> (14,).

    Returns {"qpos": (steps+1, 14), "commands": (steps, 14), "rewards": (steps,),
    "wall_time_s": float}.
    """
    started = time.perf_counter()
    policy.reset()
    obs = sim.reset(initial_pose)
    qpos, commands, rewards = [obs.qpos], [], []
    for _ in range(steps):
        command = np.asarray(policy.act(obs.qpos, obs.images), dtype=np.float64)
        obs = sim.step(command)
        commands.append(command)
        qpos.append(obs.qpos)
        rewards.append(obs.reward)
    return {"qpos": np.stack(qpos), "commands": np.stack(commands), "rewards": np.array(rewards),
            "wall_time_s": time.perf_counter() - started}


def make_sim(task: str, sim_config: SimConfig, steps: int) -> AlohaSim:
    import dataclasses

    return AlohaSim(dataclasses.replace(sim_config, task=task, episode_length_steps=steps))
