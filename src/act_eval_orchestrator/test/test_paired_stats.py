"""Known-answer tests of the per-cell intervals and the pose-paired statistics (issue 12)."""
import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from act_eval_orchestrator.core import paired, stats

# Newcombe (1998), Stat. Med. 17:857, Table I, 95% intervals (methods 3 = Wilson score,
# 5 = exact Clopper-Pearson), to 4 decimals.
NEWCOMBE_WILSON = {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
                   (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718)}
NEWCOMBE_EXACT = {(81, 263): (0.2527, 0.3676), (15, 148): (0.0578, 0.1617),
                  (0, 20): (0.0, 0.1684), (1, 29): (0.0009, 0.1776)}


@pytest.mark.parametrize("counts", sorted(NEWCOMBE_WILSON))
def test_wilson_and_clopper_pearson_match_newcombe(counts):
    assert stats.wilson_interval(*counts) == pytest.approx(NEWCOMBE_WILSON[counts], abs=5e-5)
    assert stats.clopper_pearson_interval(*counts) == pytest.approx(NEWCOMBE_EXACT[counts],
                                                                    abs=5e-5)


@pytest.mark.parametrize("k,n", [(0, 1), (1, 1), (3, 7), (47, 50), (50, 50), (0, 50)])
def test_intervals_agree_with_scipy(k, n):
    ci = scipy_stats.binomtest(k, n).proportion_ci(confidence_level=0.9, method="wilson")
    assert stats.wilson_interval(k, n, 0.9) == pytest.approx((ci.low, ci.high), abs=1e-12)
    ci = scipy_stats.binomtest(k, n).proportion_ci(confidence_level=0.9, method="exact")
    assert stats.clopper_pearson_interval(k, n, 0.9) == pytest.approx((ci.low, ci.high),
                                                                      abs=1e-9)


def test_all_success_cell_and_closed_forms():
    # k = n: Clopper-Pearson low = (a/2)^(1/n); k = 0: high = 1 - (a/2)^(1/n).
    assert stats.clopper_pearson_interval(50, 50) == pytest.approx((0.025 ** (1 / 50), 1.0))
    assert stats.clopper_pearson_interval(0, 50) == pytest.approx((0.0, 1 - 0.025 ** (1 / 50)))
    low, high = stats.wilson_interval(50, 50)
    z2 = 1.959963984540054 ** 2
    assert high == 1.0 and low == pytest.approx(50 / (50 + z2))   # Wilson at p = 1: n/(n+z^2)
    cell = stats.proportion_summary([True] * 4 + [False])
    assert cell["successes"] == 4 and cell["n"] == 5 and cell["rate"] == 0.8
    assert cell["wilson"] == pytest.approx(list(stats.wilson_interval(4, 5)))


@pytest.mark.parametrize("bad", [(-1, 5), (6, 5), (1, 0), (1.5, 5), (True, 5)])
def test_interval_rejects_bad_counts(bad):
    with pytest.raises(ValueError):
        stats.wilson_interval(*bad)
    with pytest.raises(ValueError):
        stats.clopper_pearson_interval(*bad)


def test_mcnemar_hand_computed_and_scipy():
    # 1 A-only and 7 B-only pairs: p = 2 (C(8,0) + C(8,1)) / 2^8 = 18/256.
    assert paired.mcnemar_exact_p(1, 7) == pytest.approx(18 / 256)
    assert paired.mcnemar_exact_p(7, 1) == pytest.approx(18 / 256)
    assert paired.mcnemar_exact_p(9, 2) == pytest.approx(scipy_stats.binomtest(9, 11).pvalue)
    assert paired.mcnemar_exact_p(3, 3) == 1.0
    assert paired.mcnemar_exact_p(0, 0) is None
    with pytest.raises(ValueError):
        paired.mcnemar_exact_p(-1, 2)


def test_paired_table_counts_and_unpaired_poses():
    a = {0: True, 1: True, 2: False, 3: False, 4: True, 7: True}
    b = {0: True, 1: False, 2: True, 3: False, 4: False, 9: False}
    t = paired.paired_table(a, b)
    assert (t["shared_poses"], t["both"], t["a_only"], t["b_only"], t["neither"]) == (5, 1, 2, 1, 1)
    assert t["difference"] == pytest.approx(1 / 5)
    assert t["mcnemar_p"] == pytest.approx(scipy_stats.binomtest(2, 3).pvalue)  # = 1.0
    assert t["unpaired_a"] == [7] and t["unpaired_b"] == [9]
    empty = paired.paired_table({1: True}, {2: True})
    assert empty["shared_poses"] == 0 and empty["difference"] is None


def test_cluster_bootstrap_known_cases():
    # Constant differences within seeds: only the seed draw matters. Seeds 0, 0, 1: theta =
    # k/3 with k ~ Binomial(3, 1/3); P(k <= 2) = 26/27 < 0.975, so the interval is [0, 1].
    diffs = [np.zeros(10), np.zeros(10), np.ones(10)]
    assert paired.cluster_bootstrap_ci(diffs) == [0.0, 1.0]
    assert paired.cluster_bootstrap_ci([np.zeros(5), np.zeros(7)]) == [0.0, 0.0]
    assert paired.cluster_bootstrap_ci([np.ones(5)]) is None
    # Many seeds with constant differences: the bootstrap of a mean of S values has SD
    # sigma_pop / sqrt(S); the 95% interval is mean +- 1.96 of it (to bootstrap noise).
    values = np.linspace(-0.3, 0.5, 40)
    low, high = paired.cluster_bootstrap_ci([np.full(3, v) for v in values])
    expected = 1.959964 * values.std(ddof=0) / math.sqrt(values.size)
    assert (high - low) / 2 == pytest.approx(expected, rel=0.05)
    assert (low + high) / 2 == pytest.approx(values.mean(), abs=0.01)
    # Same input, same interval (fixed RNG seed); another rng seed may differ slightly.
    mixed = [np.array([1, 0, 0, -1, 1.0]), np.array([0, 1, 1, 0, 0.0]), np.array([1, 1, 0.0])]
    assert paired.cluster_bootstrap_ci(mixed) == paired.cluster_bootstrap_ci(mixed)


def _balanced(rng, n_seeds=3, n_poses=40):
    a = {s: {p: bool(rng.random() < 0.8) for p in range(n_poses)} for s in range(n_seeds)}
    b = {s: {p: (a[s][p] if rng.random() < 0.7 else bool(rng.random() < 0.7))
             for p in range(n_poses)} for s in range(n_seeds)}
    return a, b


def test_gee_equals_paired_mean_and_sandwich_closed_form():
    # Balanced pairs: the arm coefficient is the mean pair difference and its robust SE is
    # sqrt(sum_i (d_i - dbar)^2) / N over the N pairs.
    a, b = _balanced(np.random.default_rng(1))
    d = np.concatenate(list(paired.pose_differences(a, b).values()))
    gee = paired.gee_difference(a, b)
    assert gee["estimate"] == pytest.approx(d.mean(), abs=1e-12)
    assert gee["se"] == pytest.approx(math.sqrt(((d - d.mean()) ** 2).sum()) / d.size, rel=1e-8)
    assert gee["ci"] == pytest.approx([d.mean() - 1.959964 * gee["se"],
                                       d.mean() + 1.959964 * gee["se"]], rel=1e-6)
    assert gee["n_pairs"] == 120 and gee["n_seeds"] == 3
    same = paired.gee_difference(a, a)
    assert same["estimate"] == 0.0 and same["ci"] is None and "no discordant" in same["note"]


def test_compare_paired_bad_input_is_stated_not_dropped():
    a = {0: {0: True, 1: True, 2: True}, 1: {0: True, 1: True}, 2: {0: False}}
    b = {0: {0: True, 1: True, 2: True}, 1: {0: True, 1: False, 5: True}, 3: {0: True}}
    r = paired.compare_paired(a, b)
    assert sorted(r["per_seed"]) == [0, 1] and r["seeds_only_a"] == [2] and r["seeds_only_b"] == [3]
    assert r["per_seed"][0]["mcnemar_p"] is None           # all-success, no discordant pair
    assert r["per_seed"][1]["unpaired_b"] == [5] and r["n_pairs"] == 5
    assert r["mean"] == pytest.approx((0 + 0.5) / 2)
    text = " | ".join(r["notes"])
    for expected in ("seed 2 (A only)", "seed 3 (B only)", "seed 1: poses run by one arm only",
                     "seed 0: no discordant pair"):
        assert expected in text
    assert r["cluster_bootstrap"]["ci"] is not None
    one = paired.compare_paired({0: {0: True}}, {0: {0: True}})
    assert one["cluster_bootstrap"]["ci"] is None and one["pooled_mcnemar_p"] is None
    assert any("needs >= 2 seeds" in n for n in one["notes"])
    none = paired.compare_paired({0: {0: True}}, {1: {0: True}})
    assert none["mean"] is None and none["n_pairs"] == 0 and none["gee"]["note"]
