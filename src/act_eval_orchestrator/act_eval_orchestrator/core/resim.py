"""Re-simulation and closed-loop re-policy of one recorded episode, in one pass (no rclpy).

From the recorded initial pose the sim core (AlohaSim, the sim node's core) is reset; at each
control step k = 0..T the re-simulated state, joint states, reward and rendered frames are
compared bit for bit with the bag, and (with a re-policy, core/policy_kinds.py) the policy is
asked for command k on the re-simulated observation - qpos and the frames rendered from the
re-simulated state, exactly what the sim node would have published - and its answer compared
bit for bit with the recorded command k. The sim is then stepped with the recorded command.

While the re-simulation agrees, the re-simulated observations are the recorded ones, so this
is the closed loop the policy ran in: a bag produced by any other policy (or checkpoint, or
execution setting) fails whatever images it stored (record_images all / every_k / none).
"""
from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import numpy as np

from .bagcheck import sha256_hex


def replay_episode(sim, rec: Dict[str, Any], episode: Dict[str, Any],
                   repolicy=None) -> Tuple[Optional[str], Optional[str]]:
    """Re-simulate `rec` (see bagcheck.read_episode_bag) of the validated `episode` record.

    Args:
        sim: an AlohaSim built from the episode's SimConfig (and episode length).
        rec: the bag's per-step arrays (commands 0..T-1, sim_state / joint_states 0..T, ...).
        episode: the episode record (core/episode_record.py), checked against the experiment.
        repolicy: None, or a RePolicy (reset(full_state), act(step, qpos, images), cameras).
    Returns:
        (resim, repolicy): None where every step is bit-identical, else "step k: what differs"
        for the first differing step k (0 = the reset state). Re-policy is checked only up
        to the first step the re-simulation differs at (later observations are not the sim's).
    """
    steps = int(episode["episode_length_steps"])
    try:
        obs = sim.reset(episode["initial_pose"])
    except ValueError as exc:
        return f"step 0: the recorded initial pose cannot be used ({exc})", None
    policy_problem = None
    if repolicy is not None:
        lacking = [c for c in repolicy.cameras if c not in obs.images]
        if lacking:
            policy_problem = (f"cannot re-run the policy: it reads camera(s) {lacking}, the "
                              f"experiment's sim config renders {sorted(obs.images)}")
            repolicy = None
    for k in range(steps + 1):
        if k > 0:
            obs = sim.step(rec["commands"][k - 1])
        state = sim.full_state()
        what = _differences(rec, episode, k, obs, state, sim)
        if what:
            return f"step {k}: re-simulation differs in {', '.join(what)}", policy_problem
        if repolicy is None or policy_problem is not None or k == steps:
            continue
        if k == 0:
            repolicy.reset(state)
        try:
            command = np.asarray(repolicy.act(k, obs.qpos, obs.images), np.float64)
        except ValueError as exc:   # e.g. a query at a step the sim config does not render
            policy_problem = f"step {k}: the policy cannot answer: {' '.join(str(exc).split())[:200]}"
            continue
        recorded = rec["commands"][k]
        if command.shape != recorded.shape:
            policy_problem = f"step {k}: the policy's command has shape {command.shape}, recorded {recorded.shape}"
        elif command.tobytes() != recorded.tobytes():
            policy_problem = (f"step {k}: recorded command differs from the policy's (max |diff| "
                              f"{float(np.max(np.abs(command - recorded))):.3g})")
    return None, policy_problem


def _differences(rec, episode, k: int, obs, state: np.ndarray, sim) -> list:
    """What of step k differs between the bag / episode.json and the re-simulation."""
    what = []
    recorded = rec["sim_state"][k]
    if recorded.tobytes() != state.tobytes():
        if recorded.shape == state.shape:
            diff = np.abs(recorded - state)
            what.append(f"sim_state ({int(np.count_nonzero(diff))} values, max |diff| "
                        f"{float(np.nanmax(diff)):.3g})")
        else:
            what.append("sim_state (size)")
    joints = np.stack([obs.qpos, obs.qvel, sim.joint_efforts()])
    if rec["joint_states"][k].tobytes() != joints.tobytes():
        what.append("joint_states")
    if k > 0 and rec["rewards"][k][:2] != (obs.reward, obs.max_reward):
        what.append(f"reward (recorded {rec['rewards'][k][0]}, re-simulated {obs.reward})")
    for cam, image in obs.images.items():
        digest = sha256_hex(image.tobytes())
        if (episode["frame_sha256"].get(cam) or [None] * (k + 1))[k] != digest:
            what.append(f"{cam} frame hash of episode.json")
        stored = rec["frame_sha256"].get(cam, {}).get(k)
        if stored is not None and stored != digest:
            what.append(f"stored {cam} frame")
    return what
