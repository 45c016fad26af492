"""Re-simulation and closed-loop re-policy of one recorded episode, in one pass (no rclpy).

From the recorded initial pose the sim core (AlohaSim, the sim node's core) is reset; at each
control step k = 0..T the re-simulated state, joint states, reward and rendered frames are
compared bit for bit with the bag, and (with a re-policy, core/policy_kinds.py) the policy is
asked for command k on the re-simulated observation - qpos and the frames rendered from the
re-simulated state, exactly what the sim node would have published - and its answer compared
with the recorded command k. The sim is then stepped with the recorded command.

While the re-simulation agrees, the re-simulated observations are the recorded ones, so this
is the closed loop the policy ran in: a bag produced by any other policy (or checkpoint, or
execution setting) fails whatever images it stored (record_images all / every_k / none).

Physics is compared bit for bit. Commands are compared at every step (teacher-forced by the
recorded ones, so a difference cannot grow through the sim) and the largest |difference| is
kept: a re-run on other float32 kernels than the recording's (another kind of CPU under native
numerics) differs in the last bits, 1e-7 to 2e-6 rad measured, while another checkpoint, execution mode or an
edited command differs by orders of magnitude more (margins measured in docs/evaluation.md,
Determinism). `tolerance` is where rounding ends: 0 demands bit-identical commands.
"""
from __future__ import annotations

from typing import Any, Dict, NamedTuple, Optional

import numpy as np

from .bagcheck import sha256_hex


class Replay(NamedTuple):
    """What one re-run found.

    resim: None where every re-simulated step is bit-identical, else "step k: what differs"
        for the first differing step k (0 = the reset state).
    repolicy: None where every re-computed command is within the tolerance (or no re-policy
        ran), else "step k: ..." for the first command beyond it.
    largest_command_difference: max |re-computed - recorded| over the steps compared (rad and
        normalized gripper units; 0.0 = bit-identical; inf for a NaN or shape mismatch); None
        where no command was re-computed.
    """

    resim: Optional[str]
    repolicy: Optional[str]
    largest_command_difference: Optional[float]


def command_difference(command: np.ndarray, recorded: np.ndarray) -> float:
    """max |command - recorded|; 0.0 exactly when the bytes agree, inf for another shape or a
    NaN on one side only."""
    if command.shape != recorded.shape:
        return float("inf")
    if command.tobytes() == recorded.tobytes():
        return 0.0
    with np.errstate(invalid="ignore"):
        diff = np.abs(command - recorded)
    return float("inf") if np.isnan(diff).any() else max(float(diff.max()), 5e-324)


def replay_episode(sim, rec: Dict[str, Any], episode: Dict[str, Any],
                   repolicy=None, tolerance: float = 0.0) -> Replay:
    """Re-simulate `rec` (see bagcheck.read_episode_bag) of the validated `episode` record.

    Args:
        sim: an AlohaSim built from the episode's SimConfig (and episode length).
        rec: the bag's per-step arrays (commands 0..T-1, sim_state / joint_states 0..T, ...).
        episode: the episode record (core/episode_record.py), checked against the experiment.
        repolicy: None, or a RePolicy (reset(full_state), act(step, qpos, images), cameras).
        tolerance: the largest |command difference| that counts as rounding (>= 0).
    Returns:
        a Replay. Re-policy is checked only up to the first step the re-simulation differs at
        (later observations are not the sim's).
    """
    steps = int(episode["episode_length_steps"])
    try:
        obs = sim.reset(episode["initial_pose"])
    except ValueError as exc:
        return Replay(f"step 0: the recorded initial pose cannot be used ({exc})", None, None)
    policy_problem = None
    largest, largest_step, first_beyond = None, None, None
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
            return Replay(f"step {k}: re-simulation differs in {', '.join(what)}",
                          _policy_finding(policy_problem, first_beyond, largest, largest_step, tolerance),
                          largest)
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
            largest = float("inf")
            continue
        diff = command_difference(command, recorded)
        if largest is None or diff > largest:
            largest, largest_step = diff, k
        if first_beyond is None and diff > tolerance:
            first_beyond = (k, diff)
    return Replay(None, _policy_finding(policy_problem, first_beyond, largest, largest_step, tolerance), largest)


def _policy_finding(problem: Optional[str], first_beyond, largest: Optional[float],
                    largest_step: Optional[int], tolerance: float) -> Optional[str]:
    """The re-policy's finding: an earlier problem as it is, else the first command beyond the
    tolerance with the episode's largest difference; None if every command was within it."""
    if problem is not None or first_beyond is None:
        return problem
    k, diff = first_beyond
    where = "" if largest_step == k else f"; largest {largest:.3g} at step {largest_step}"
    return (f"step {k}: recorded command differs from the policy's (max |diff| {diff:.3g}{where}; "
            f"tolerance {tolerance:.3g})")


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
