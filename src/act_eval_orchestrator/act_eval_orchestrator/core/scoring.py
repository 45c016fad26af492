"""Scoring one episode from its per-step rewards (pure).

Every task rewards in stages 0..MAX_REWARD (= 4, REFERENCE section 1); an episode succeeds when
its maximum reward reaches MAX_REWARD (`is_success`), and reaches stage s when some step's
reward is at least s. MAX_REWARD and success are defined once, in the sim core's rewards.
"""
from __future__ import annotations

from typing import Any, Dict, Sequence

from act_sim_node.core.rewards import MAX_REWARD, is_success

#: Stages 1..MAX_REWARD (stage 0 is "nothing reached").
N_STAGES = MAX_REWARD


def score_episode(rewards: Sequence[int]) -> Dict[str, Any]:
    """Score an episode.

    Args:
        rewards: (T,) integer rewards in 0..4, entry t being the reward after command t.
    Returns:
        max_reward: int, the maximum over the episode.
        success: bool, is_success(max_reward): max_reward reaches MAX_REWARD (4).
        stages_reached: [bool] * 4, entry s-1 true when stage s (reward >= s) was reached.
        first_step_of_stage: [int | None] * 4, the first step t (0-based) whose reward >= s.
    Raises:
        ValueError: empty rewards, or a value that is not an integer in 0..4.
    """
    values = list(rewards)
    if not values:
        raise ValueError("rewards: an episode needs at least one step")
    for step, value in enumerate(values):
        if isinstance(value, bool) or int(value) != value or not 0 <= value <= MAX_REWARD:
            raise ValueError(f"rewards[{step}] = {value!r} is not an integer in 0..{MAX_REWARD}")
    values = [int(v) for v in values]
    first_step = [next((t for t, r in enumerate(values) if r >= stage), None)
                  for stage in range(1, N_STAGES + 1)]
    max_reward = max(values)
    return {
        "max_reward": max_reward,
        "success": is_success(max_reward),
        "stages_reached": [step is not None for step in first_step],
        "first_step_of_stage": first_step,
    }
