import math

import pytest

from act_eval_orchestrator.core import stats
from act_eval_orchestrator.core.scoring import score_episode

T_975_DF2 = 4.302652729911275  # t quantile 0.975 with 2 degrees of freedom (tables: 4.3027)


def test_score_success_and_stages():
    score = score_episode([0, 0, 1, 1, 2, 3, 2, 4, 4, 3])
    assert score == {"max_reward": 4, "success": True, "stages_reached": [True] * 4,
                     "first_step_of_stage": [2, 4, 5, 7]}


def test_score_partial_and_skipped_stage():
    # Jumping from 0 to 2 reaches stages 1 and 2 at the same step.
    score = score_episode([0, 2, 2, 0])
    assert score == {"max_reward": 2, "success": False,
                     "stages_reached": [True, True, False, False],
                     "first_step_of_stage": [1, 1, None, None]}
    assert score_episode([0, 0])["stages_reached"] == [False] * 4


@pytest.mark.parametrize("rewards", [[], [0, 5], [0, -1], [0, 1.5], [True]])
def test_score_rejects_bad_rewards(rewards):
    with pytest.raises(ValueError):
        score_episode(rewards)


def test_success_rate_and_mean_sd():
    assert stats.success_rate([True, False, True, True]) == 0.75
    mean, sd = stats.mean_sd([0.9, 0.7, 0.8])
    assert mean == pytest.approx(0.8) and sd == pytest.approx(0.1)
    assert stats.mean_sd([0.5]) == (0.5, None)
    with pytest.raises(ValueError):
        stats.success_rate([])


def test_t_interval_hand_computed():
    low, high = stats.t_interval([0.1, 0.3, 0.2])
    half = T_975_DF2 * 0.1 / math.sqrt(3)  # = 0.24841
    assert (low, high) == (pytest.approx(0.2 - half), pytest.approx(0.2 + half))
    assert half == pytest.approx(0.248414, abs=1e-6)
    # Two values [0, 1]: mean 0.5, SD sqrt(0.5), t(0.975, 1) = 12.7062.
    low, high = stats.t_interval([0.0, 1.0])
    assert high - 0.5 == pytest.approx(12.7062047 * math.sqrt(0.5) / math.sqrt(2), rel=1e-6)
    assert stats.t_interval([0.4]) is None
    assert stats.t_interval([0.2, 0.2, 0.2]) == (pytest.approx(0.2), pytest.approx(0.2))


def test_paired_differences_use_common_seeds_only():
    diffs = stats.paired_differences({0: 0.9, 1: 0.8, 2: 0.7}, {1: 0.5, 2: 0.5, 3: 0.1})
    assert diffs == {1: pytest.approx(0.3), 2: pytest.approx(0.2)}
    with pytest.raises(ValueError, match="no common seed"):
        stats.paired_differences({0: 1.0}, {1: 1.0})


def test_compare_arms_hand_computed():
    result = stats.compare_arms({0: 0.9, 1: 1.0, 2: 0.8}, {0: 0.8, 1: 0.7, 2: 0.6})
    assert list(result["per_seed"]) == [0, 1, 2]
    assert [result["per_seed"][s] for s in range(3)] == pytest.approx([0.1, 0.3, 0.2])
    assert result["mean"] == pytest.approx(0.2) and result["sd"] == pytest.approx(0.1)
    half = T_975_DF2 * 0.1 / math.sqrt(3)
    assert result["ci"] == [pytest.approx(0.2 - half), pytest.approx(0.2 + half)]
    assert result["n_seeds"] == 3
    single = stats.compare_arms({0: 0.9}, {0: 0.5})
    assert single["mean"] == pytest.approx(0.4) and single["sd"] is None and single["ci"] is None


def test_aggregate_tasks_equal_weights():
    per_task = {
        # cube: A 0.9, 0.7 (mean 0.8); B 0.5, 0.5; differences +0.4, +0.2
        "transfer_cube": {"arms": {"A": {0: 0.9, 1: 0.7}, "B": {0: 0.5, 1: 0.5}},
                          "difference": {0: 0.4, 1: 0.2}},
        # insertion: A 0.3, 0.1 (mean 0.2); B 0.2, 0.2; differences +0.1, -0.1
        "insertion": {"arms": {"A": {0: 0.3, 1: 0.1}, "B": {0: 0.2, 1: 0.2}},
                      "difference": {0: 0.1, 1: -0.1}},
    }
    agg = stats.aggregate_tasks(per_task)
    assert agg["tasks"] == ["transfer_cube", "insertion"]
    assert agg["arms"]["A"]["mean"] == pytest.approx(0.5)    # (0.8 + 0.2) / 2
    assert agg["arms"]["A"]["per_seed"] == {0: pytest.approx(0.6), 1: pytest.approx(0.4)}
    assert agg["arms"]["A"]["sd"] == pytest.approx(math.sqrt(0.02))
    assert agg["arms"]["B"]["mean"] == pytest.approx(0.35) and agg["arms"]["B"]["sd"] == 0
    diff = agg["difference"]
    assert diff["per_seed"] == {0: pytest.approx(0.25), 1: pytest.approx(0.05)}
    assert diff["mean"] == pytest.approx(0.15)
    assert diff["sd"] == pytest.approx(math.sqrt(0.02))
    half = 12.706204736 * math.sqrt(0.02) / math.sqrt(2)
    assert diff["ci"] == [pytest.approx(0.15 - half), pytest.approx(0.15 + half)]


def test_aggregate_weights_tasks_not_episodes():
    # One task with 3 seeds, one with 1: arm mean is still the mean of the two task means.
    per_task = {"transfer_cube": {"arms": {"A": {0: 1.0, 1: 0.8, 2: 0.6}}, "difference": None},
                "insertion": {"arms": {"A": {0: 0.0}}, "difference": None}}
    agg = stats.aggregate_tasks(per_task)
    assert agg["arms"]["A"]["mean"] == pytest.approx(0.4)
    assert agg["arms"]["A"]["per_seed"] == {0: pytest.approx(0.5)}
    assert agg["difference"] is None
