"""How many seeds x poses an experiment needs to detect an effect (pure; formulas, no simulation).

Model of the per-seed paired difference (docs/statistics.md): seed s's difference over P poses
is dbar_s = Delta + e_s + (pose noise), with
    Var(dbar_s) = tau^2 + sigma_w^2 / P,
tau^2 the between-seed variance of the true difference (new checkpoints differ by a different
amount) and sigma_w^2 the variance of one pose pair's difference d_sp = yA - yB in {-1, 0, 1}
within a seed. The primary test (t over S seeds, two-sided, level alpha) then has power
    1 - F_nct(t_c; S - 1, lambda) + F_nct(-t_c; S - 1, lambda),
    t_c = t_{1 - alpha/2, S - 1},  lambda = Delta / sqrt(Var(dbar_s) / S)
(noncentral t). With tau^2 > 0 more poses stop helping once sigma_w^2 / P << tau^2; only
seeds shrink tau^2 / S. Rates and variances are fractions (not percent).
"""
from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np
from scipy import stats as scipy_stats

DEFAULT_POSES = (20, 50, 100, 200, 500)
MAX_SEEDS = 200


def variance_components(diffs: Mapping[int, Sequence[float]]) -> Dict[str, Any]:
    """Method-of-moments estimates from recorded pose-paired differences.

    Args:
        diffs: {seed: (P_s,) d_sp in {-1, 0, 1}} (see `paired.pose_differences`).
    Returns:
        n_seeds, poses_per_seed {seed: P_s}, mean (mean of seed means), seed_means {seed: m},
        within_var sigma_w^2 = sum_s sum_p (d_sp - dbar_s)^2 / sum_s (P_s - 1),
        seed_means_var (sample variance of the seed means, None with < 2 seeds),
        between_seed_var tau^2 = max(0, seed_means_var - mean_s(sigma_w^2 / P_s)) (None with
        < 2 seeds), note (why something is None, or that tau^2 was truncated at 0).
    Raises:
        ValueError: no seed with at least 2 pairs.
    """
    arrays = {int(s): np.asarray(d, dtype=np.float64).ravel() for s, d in diffs.items()}
    arrays = {s: a for s, a in sorted(arrays.items()) if a.size >= 2}
    if not arrays:
        raise ValueError("variance_components: no seed with at least 2 paired poses")
    means = {s: float(a.mean()) for s, a in arrays.items()}
    ss = sum(float(((a - a.mean()) ** 2).sum()) for a in arrays.values())
    within = ss / sum(a.size - 1 for a in arrays.values())
    out: Dict[str, Any] = {"n_seeds": len(arrays),
                           "poses_per_seed": {s: int(a.size) for s, a in arrays.items()},
                           "mean": float(np.mean(list(means.values()))), "seed_means": means,
                           "within_var": within, "seed_means_var": None,
                           "between_seed_var": None, "note": None}
    if len(arrays) < 2:
        out["note"] = "one seed: the between-seed variance cannot be estimated"
        return out
    var_means = float(np.var(list(means.values()), ddof=1))
    noise = float(np.mean([within / a.size for a in arrays.values()]))
    out["seed_means_var"] = var_means
    out["between_seed_var"] = max(0.0, var_means - noise)
    if var_means < noise:
        out["note"] = (f"seed means vary less than pose noise alone predicts "
                       f"({var_means:.2e} < {noise:.2e}): tau^2 set to 0")
    return out


def components_from_assumptions(baseline: float, seed_sd: float, effect: float,
                                seed_corr: float = 0.0, pose_corr: float = 0.0) -> Dict[str, Any]:
    """Variance components without bags.

    Args:
        baseline: arm B's success rate p_B; arm A's is p_A = p_B + effect (must stay in [0, 1]).
        seed_sd: SD across training seeds of one arm's true success rate.
        seed_corr: correlation of the two arms' rates across seeds (0: seeds share nothing,
            the conservative default; the zoo's arms moved together).
        pose_corr: correlation of the two arms' outcomes on one pose within a seed.
    Returns:
        {within_var, between_seed_var, p_a, p_b} with
        tau^2 = 2 seed_sd^2 (1 - seed_corr),
        sigma_w^2 = p_A(1-p_A) + p_B(1-p_B) - 2 pose_corr sqrt(p_A(1-p_A) p_B(1-p_B)).
    """
    p_b, p_a = float(baseline), float(baseline) + float(effect)
    if not (0.0 <= p_b <= 1.0 and 0.0 <= p_a <= 1.0):
        raise ValueError(f"baseline {baseline} + effect {effect} must stay within [0, 1]")
    if seed_sd < 0:
        raise ValueError(f"seed_sd must be >= 0, got {seed_sd}")
    for name, value in (("seed_corr", seed_corr), ("pose_corr", pose_corr)):
        if not -1.0 <= value <= 1.0:
            raise ValueError(f"{name} must be in [-1, 1], got {value}")
    va, vb = p_a * (1 - p_a), p_b * (1 - p_b)
    return {"within_var": max(0.0, va + vb - 2 * pose_corr * math.sqrt(va * vb)),
            "between_seed_var": 2 * seed_sd ** 2 * (1 - seed_corr), "p_a": p_a, "p_b": p_b}


def power_t_over_seeds(effect: float, between_seed_var: float, within_var: float,
                       n_seeds: int, n_poses: int, alpha: float = 0.05) -> float:
    """Power of the two-sided t test over n_seeds seed differences (module formula); 0.0 for
    fewer than 2 seeds; 1.0 (or alpha at effect 0) when the variance is 0."""
    if n_seeds < 2 or n_poses < 1:
        return 0.0
    var = between_seed_var + within_var / n_poses
    if var <= 0:
        return 1.0 if effect else alpha
    df = n_seeds - 1
    t_c = float(scipy_stats.t.ppf(1 - alpha / 2, df))
    ncp = effect / math.sqrt(var / n_seeds)
    return float(scipy_stats.nct.sf(t_c, df, ncp) + scipy_stats.nct.cdf(-t_c, df, ncp))


def seeds_needed(effect: float, between_seed_var: float, within_var: float, n_poses: int,
                 power: float = 0.8, alpha: float = 0.05,
                 max_seeds: int = MAX_SEEDS) -> Optional[int]:
    """Smallest S >= 2 with `power_t_over_seeds` >= power; None if above max_seeds."""
    for n_seeds in range(2, max_seeds + 1):
        if power_t_over_seeds(effect, between_seed_var, within_var, n_seeds, n_poses,
                              alpha) >= power:
            return n_seeds
    return None


def pairs_needed_seeds_fixed(effect: float, within_var: float, power: float = 0.8,
                             alpha: float = 0.05) -> Optional[int]:
    """Pose pairs N for the seeds-fixed comparison (GEE / pooled McNemar, normal approx.):
    N = (z_{1-alpha/2} + z_power)^2 sigma_w^2 / effect^2; None at effect 0."""
    if effect == 0:
        return None
    z = float(scipy_stats.norm.ppf(1 - alpha / 2) + scipy_stats.norm.ppf(power))
    return max(1, math.ceil(z * z * within_var / effect ** 2))


def plan_table(effect: float, between_seed_var: float, within_var: float,
               poses: Sequence[int] = DEFAULT_POSES, power: float = 0.8,
               alpha: float = 0.05) -> List[Dict[str, Any]]:
    """One row per pose count: {poses, seeds (None: more than MAX_SEEDS), episodes (seeds x
    poses x 2 arms), power_3_seeds (power with 3 seeds)}."""
    if effect == 0:
        raise ValueError("effect must be non-zero")
    if not 0.0 < power < 1.0 or not 0.0 < alpha < 1.0:
        raise ValueError(f"power and alpha must be in (0, 1), got {power}, {alpha}")
    rows = []
    for n_poses in poses:
        seeds = seeds_needed(effect, between_seed_var, within_var, n_poses, power, alpha)
        rows.append({"poses": int(n_poses), "seeds": seeds,
                     "episodes": None if seeds is None else 2 * seeds * int(n_poses),
                     "power_3_seeds": power_t_over_seeds(effect, between_seed_var, within_var,
                                                         3, n_poses, alpha)})
    return rows
