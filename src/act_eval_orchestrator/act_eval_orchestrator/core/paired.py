"""Per-episode paired comparison of two arms (pure: outcomes in, numbers out).

Every pose of the suite is run by both arms under the same training seed, so each episode of
arm A on (seed s, pose p) has a partner of arm B on (s, p). With y in {0, 1} (success) the
pair's difference is d_sp = yA_sp - yB_sp in {-1, 0, +1}; per seed, over the P_s shared
poses, the 2x2 table is

                 B succeeds   B fails
    A succeeds      n11         n10        (n10, n01: the discordant pairs)
    A fails         n01         n00

and the seed's paired difference is (n10 - n01) / P_s (= rate_A - rate_B on those poses).
The estimand across seeds is the mean of the seeds' differences (equal seed weights, as
`stats.summarize_differences`).

Outcomes come as {seed: {pose_index: bool}} per arm; poses run by one arm only, and seeds
present in one arm only, are counted and named, never paired.
"""
from __future__ import annotations

import math
import warnings
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np
from scipy import stats as scipy_stats

BOOTSTRAP_RESAMPLES = 10_000   # two-way cluster bootstrap: resamples of (seeds, then poses)
BOOTSTRAP_SEED = 12            # numpy default_rng seed: the same episodes give the same interval

Outcomes = Mapping[int, bool]  # {pose_index: success}


def mcnemar_exact_p(a_only: int, b_only: int) -> Optional[float]:
    """Exact (conditional) McNemar test of "the arms succeed equally often on paired poses".

    Under H0 each discordant pair is A-only with probability 1/2, so with m = n10 + n01,
    p = two-sided binomial test of n10 successes in m trials at 1/2
      = min(1, 2 * sum_{i <= min(n10, n01)} C(m, i) / 2^m)    (scipy.stats.binomtest).
    Returns None when m = 0 (no discordant pair: the arms agree on every pose; no test).
    """
    for name, value in (("a_only", a_only), ("b_only", b_only)):
        if isinstance(value, bool) or int(value) != value or value < 0:
            raise ValueError(f"mcnemar_exact_p: {name} must be a count >= 0, got {value!r}")
    m = int(a_only) + int(b_only)
    if m == 0:
        return None
    return float(scipy_stats.binomtest(int(a_only), m, 0.5, alternative="two-sided").pvalue)


def paired_table(outcomes_a: Outcomes, outcomes_b: Outcomes) -> Dict[str, Any]:
    """The 2x2 table of one seed over the poses both arms ran.

    Args:
        outcomes_a, outcomes_b: {pose_index: success} of arm A and arm B for one seed.
    Returns:
        shared_poses (count), both (n11), a_only (n10), b_only (n01), neither (n00),
        difference ((n10 - n01) / shared, None without shared poses), mcnemar_p (see
        `mcnemar_exact_p`), unpaired_a / unpaired_b (sorted pose indices run by one arm only).
    """
    shared = sorted(set(outcomes_a) & set(outcomes_b))
    pairs = [(bool(outcomes_a[p]), bool(outcomes_b[p])) for p in shared]
    n11 = sum(1 for a, b in pairs if a and b)
    n10 = sum(1 for a, b in pairs if a and not b)
    n01 = sum(1 for a, b in pairs if b and not a)
    return {
        "shared_poses": len(shared), "both": n11, "a_only": n10, "b_only": n01,
        "neither": len(shared) - n11 - n10 - n01,
        "difference": (n10 - n01) / len(shared) if shared else None,
        "mcnemar_p": mcnemar_exact_p(n10, n01),
        "unpaired_a": sorted(set(outcomes_a) - set(outcomes_b)),
        "unpaired_b": sorted(set(outcomes_b) - set(outcomes_a)),
    }


def pose_differences(outcomes_a: Mapping[int, Outcomes],
                     outcomes_b: Mapping[int, Outcomes]) -> Dict[int, np.ndarray]:
    """{seed: (P_s,) float64 d_sp = yA - yB over the shared poses, in pose order} for every
    seed both arms have with at least one shared pose."""
    out = {}
    for seed in sorted(set(outcomes_a) & set(outcomes_b)):
        shared = sorted(set(outcomes_a[seed]) & set(outcomes_b[seed]))
        if shared:
            out[seed] = np.array([float(bool(outcomes_a[seed][p])) - float(bool(outcomes_b[seed][p]))
                                  for p in shared])
    return out


def cluster_bootstrap_ci(diffs: Sequence[np.ndarray], confidence: float = 0.95,
                         n_resamples: int = BOOTSTRAP_RESAMPLES,
                         rng_seed: int = BOOTSTRAP_SEED) -> Optional[List[float]]:
    """Two-way cluster bootstrap percentile interval of the mean of seed means.

    Each resample b draws S seeds with replacement from the S seeds, then, independently for
    every drawn seed j, P_j poses with replacement from that seed's P_j pairs, and computes
        theta_b = (1/S) sum_k mean(resampled d of the k-th drawn seed).
    The interval is the (a/2, 1 - a/2) quantiles of theta_1..theta_B (a = 1 - confidence).
    A seed's P_j draws are taken as multinomial counts over its distinct values (d has at most
    three: -1, 0, +1), the same distribution as drawing indices, in O(levels) per draw.

    Args:
        diffs: S arrays, (P_s,) paired differences d_sp of seed s (see `pose_differences`).
    Returns:
        [low, high], or None with fewer than 2 seeds (no between-seed variation to resample).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    arrays = [np.asarray(d, dtype=np.float64).ravel() for d in diffs]
    if len(arrays) < 2 or any(a.size == 0 for a in arrays):
        return None
    rng = np.random.default_rng(rng_seed)
    n_seeds = len(arrays)
    chosen = rng.integers(0, n_seeds, size=(n_resamples, n_seeds))   # (B, S) seed draws
    seed_means = np.empty((n_resamples, n_seeds))
    for j, values in enumerate(arrays):
        where = chosen == j
        count = int(where.sum())
        if count:   # P_j draws with replacement = multinomial counts over the distinct values
            levels, freq = np.unique(values, return_counts=True)
            counts = rng.multinomial(values.size, freq / values.size, size=count)
            seed_means[where] = counts @ levels / values.size
    theta = seed_means.mean(axis=1)                                    # (B,)
    alpha = 1.0 - confidence
    low, high = np.quantile(theta, [alpha / 2.0, 1.0 - alpha / 2.0])
    return [float(low), float(high)]


def gee_difference(outcomes_a: Mapping[int, Outcomes], outcomes_b: Mapping[int, Outcomes],
                   confidence: float = 0.95) -> Dict[str, Any]:
    """Pose-paired estimate with seeds as fixed effects: a GEE (statsmodels) linear
    probability model  y = b0 + b_arm * [arm A] + sum_s g_s [seed s]  over the paired
    episodes, one cluster per (seed, pose) pair, exchangeable working correlation, robust
    (sandwich) SE; interval b_arm +- z * SE. It answers "do these checkpoints differ on this
    pose distribution" (seeds fixed), not "does the recipe differ" (seeds random).

    Returns:
        {estimate, se, ci [low, high], n_pairs, n_seeds, note}; estimate/se/ci None (and a
        note saying why) when it cannot be computed: statsmodels missing, no pairs, or no
        discordant pair (no within-pair variation to estimate).
    """
    rows = []   # (y, armA, seed, cluster)
    for seed in sorted(set(outcomes_a) & set(outcomes_b)):
        for pose in sorted(set(outcomes_a[seed]) & set(outcomes_b[seed])):
            cluster = len(rows) // 2
            rows.append((float(bool(outcomes_a[seed][pose])), 1.0, seed, cluster))
            rows.append((float(bool(outcomes_b[seed][pose])), 0.0, seed, cluster))
    out: Dict[str, Any] = {"estimate": None, "se": None, "ci": None, "n_pairs": len(rows) // 2,
                           "n_seeds": len({r[2] for r in rows}), "note": None}
    if not rows:
        out["note"] = "no paired episodes"
        return out
    y = np.array([r[0] for r in rows])
    if not np.any(y[0::2] != y[1::2]):
        out["note"] = "no discordant pair: the arms agree on every paired pose"
        out["estimate"] = 0.0
        return out
    try:
        import statsmodels.api as sm
    except ImportError:
        out["note"] = "statsmodels is not installed"
        return out
    seeds = sorted({r[2] for r in rows})
    exog = np.column_stack([np.ones(len(rows)), [r[1] for r in rows]]
                           + [[1.0 if r[2] == s else 0.0 for r in rows] for s in seeds[1:]])
    groups = np.array([r[3] for r in rows])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fit = sm.GEE(y, exog, groups=groups, family=sm.families.Gaussian(),
                     cov_struct=sm.cov_struct.Exchangeable()).fit()
    estimate, se = float(fit.params[1]), float(fit.bse[1])
    if not (math.isfinite(estimate) and math.isfinite(se)):
        out["note"] = "GEE gave no finite estimate"
        return out
    z = float(scipy_stats.norm.ppf((1.0 + confidence) / 2.0))
    out.update(estimate=estimate, se=se, ci=[estimate - z * se, estimate + z * se])
    if caught:
        out["note"] = "statsmodels warned: " + "; ".join(
            sorted({" ".join(str(w.message).split())[:120] for w in caught}))
    return out


def compare_paired(outcomes_a: Mapping[int, Outcomes], outcomes_b: Mapping[int, Outcomes],
                   confidence: float = 0.95, n_resamples: int = BOOTSTRAP_RESAMPLES,
                   rng_seed: int = BOOTSTRAP_SEED) -> Dict[str, Any]:
    """Per-seed tables, pooled discordant counts and across-seed intervals, A minus B.

    Args:
        outcomes_a, outcomes_b: {seed: {pose_index: success}} of each arm.
    Returns:
        per_seed {seed: `paired_table`} for seeds in both arms; seeds_only_a / seeds_only_b;
        n_pairs, a_only, b_only (sums over seeds); pooled_mcnemar_p (exact McNemar on the
        summed discordant counts: seeds fixed); mean (mean over seeds with pairs of their
        difference, None without pairs); n_seeds (seeds with pairs); cluster_bootstrap
        {ci, n_resamples, rng_seed} (ci None with < 2 seeds); gee (see `gee_difference`);
        notes [str]: every thing that could not be computed and why.
    """
    common = sorted(set(outcomes_a) & set(outcomes_b))
    per_seed = {seed: paired_table(outcomes_a[seed], outcomes_b[seed]) for seed in common}
    notes: List[str] = []
    only_a = sorted(set(outcomes_a) - set(outcomes_b))
    only_b = sorted(set(outcomes_b) - set(outcomes_a))
    if only_a or only_b:
        notes.append("seeds in one arm only, not paired: "
                     + ", ".join([f"seed {s} (A only)" for s in only_a]
                                 + [f"seed {s} (B only)" for s in only_b]))
    for seed, table in per_seed.items():
        if table["unpaired_a"] or table["unpaired_b"]:
            notes.append(f"seed {seed}: poses run by one arm only, not paired: "
                         f"A {table['unpaired_a'] or '-'}, B {table['unpaired_b'] or '-'}")
        if table["shared_poses"] and table["mcnemar_p"] is None:
            notes.append(f"seed {seed}: no discordant pair; McNemar p not defined")
    diffs = pose_differences(outcomes_a, outcomes_b)
    a_sum = sum(t["a_only"] for t in per_seed.values())
    b_sum = sum(t["b_only"] for t in per_seed.values())
    seed_diffs = [t["difference"] for t in per_seed.values() if t["difference"] is not None]
    boot = cluster_bootstrap_ci(list(diffs.values()), confidence, n_resamples, rng_seed)
    if boot is None:
        notes.append(f"cluster bootstrap needs >= 2 seeds with pairs (have {len(diffs)})")
    gee = gee_difference(outcomes_a, outcomes_b, confidence)
    if gee["ci"] is None and gee["note"]:
        notes.append(f"GEE: {gee['note']}")
    return {
        "per_seed": per_seed, "seeds_only_a": only_a, "seeds_only_b": only_b,
        "n_pairs": sum(t["shared_poses"] for t in per_seed.values()),
        "a_only": a_sum, "b_only": b_sum, "pooled_mcnemar_p": mcnemar_exact_p(a_sum, b_sum),
        "mean": sum(seed_diffs) / len(seed_diffs) if seed_diffs else None,
        "n_seeds": len(seed_diffs), "confidence": confidence,
        "cluster_bootstrap": {"ci": boot, "n_resamples": n_resamples, "rng_seed": rng_seed},
        "gee": gee, "notes": notes,
    }
