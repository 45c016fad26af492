"""Statistics for comparing policy arms across training seeds (pure: numbers in, numbers out).

The unit of replication is the training seed (REFERENCE section 6): each seed of each arm gets
one success rate over the shared pose suite; arms are compared by the per-seed difference
d_s = rate_a(s) - rate_b(s) (paired by seed); we report mean(d), its sample SD and the
t-based interval mean(d) +- t_{(1+c)/2, n-1} * SD / sqrt(n). Several tasks are combined with
equal weights, never by pooling episodes.

Rates are fractions in [0, 1]; seeds are ints.
"""
from __future__ import annotations

import math
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

from scipy import stats as scipy_stats


def success_rate(successes: Sequence[bool]) -> float:
    """Fraction of true entries: (n,) bools -> float in [0, 1]. Raises ValueError when empty."""
    values = list(successes)
    if not values:
        raise ValueError("success_rate: no episodes")
    return sum(1 for s in values if s) / len(values)


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return float(scipy_stats.norm.ppf((1.0 + confidence) / 2.0))


def _check_counts(successes: int, n: int) -> None:
    if isinstance(successes, bool) or isinstance(n, bool) or int(successes) != successes \
            or int(n) != n or n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need integer counts 0 <= successes <= n, n >= 1; got {successes}/{n}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> Tuple[float, float]:
    """Wilson score interval for a binomial proportion (k successes of n episodes).

    With p = k/n and z = Phi^-1((1+c)/2):
        centre = (k + z^2/2) / (n + z^2),
        half   = z * sqrt(n) / (n + z^2) * sqrt(p (1 - p) + z^2 / (4 n)).
    Stays inside [0, 1] and is not degenerate at k = 0 or k = n (unlike the Wald interval).
    Returns (low, high) as fractions. Raises ValueError for counts outside 0 <= k <= n, n >= 1.
    """
    _check_counts(successes, n)
    z = _z(confidence)
    p = successes / n
    centre = (successes + z * z / 2.0) / (n + z * z)
    half = z * math.sqrt(n) / (n + z * z) * math.sqrt(p * (1.0 - p) + z * z / (4.0 * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def clopper_pearson_interval(successes: int, n: int,
                             confidence: float = 0.95) -> Tuple[float, float]:
    """Exact (Clopper-Pearson) interval: with a = 1 - c,
        low  = Beta^-1(a/2; k, n - k + 1)      (0 when k = 0),
        high = Beta^-1(1 - a/2; k + 1, n - k)  (1 when k = n).
    Coverage is at least c for every true proportion (conservative). Returns (low, high).
    """
    _check_counts(successes, n)
    _z(confidence)
    alpha = 1.0 - confidence
    k = int(successes)
    low = 0.0 if k == 0 else float(scipy_stats.beta.ppf(alpha / 2.0, k, n - k + 1))
    high = 1.0 if k == n else float(scipy_stats.beta.ppf(1.0 - alpha / 2.0, k + 1, n - k))
    return low, high


def proportion_summary(outcomes: Sequence[bool], confidence: float = 0.95) -> Dict[str, Any]:
    """One cell's rate with both intervals: (n,) bools -> {successes, n, rate,
    wilson [low, high], clopper_pearson [low, high]} (fractions). Raises ValueError if empty."""
    values = [bool(v) for v in outcomes]
    if not values:
        raise ValueError("proportion_summary: no episodes")
    k, n = sum(values), len(values)
    return {"successes": k, "n": n, "rate": k / n,
            "wilson": list(wilson_interval(k, n, confidence)),
            "clopper_pearson": list(clopper_pearson_interval(k, n, confidence))}


def mean_sd(values: Sequence[float]) -> Tuple[float, Optional[float]]:
    """(mean, sample SD with ddof=1); SD is None for a single value. Raises ValueError if empty."""
    data = [float(v) for v in values]
    if not data:
        raise ValueError("mean_sd: no values")
    mean = sum(data) / len(data)
    if len(data) < 2:
        return mean, None
    variance = sum((v - mean) ** 2 for v in data) / (len(data) - 1)
    return mean, math.sqrt(variance)


def t_interval(values: Sequence[float],
               confidence: float = 0.95) -> Optional[Tuple[float, float]]:
    """t-based interval for the mean: mean +- t_{(1+c)/2, n-1} * SD / sqrt(n).

    Returns:
        (low, high), or None when n < 2 (no SD, no interval).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    data = [float(v) for v in values]
    if len(data) < 2:
        return None
    mean, sd = mean_sd(data)
    t_crit = float(scipy_stats.t.ppf((1.0 + confidence) / 2.0, df=len(data) - 1))
    half_width = t_crit * sd / math.sqrt(len(data))
    return mean - half_width, mean + half_width


def paired_differences(rates_a: Mapping[int, float],
                       rates_b: Mapping[int, float]) -> Dict[int, float]:
    """{seed: rate_a - rate_b} over the seeds present in both, sorted by seed.

    Raises:
        ValueError: the two arms share no seed.
    """
    common = sorted(set(rates_a) & set(rates_b))
    if not common:
        raise ValueError(f"paired_differences: no common seed (a has {sorted(rates_a)}, "
                         f"b has {sorted(rates_b)})")
    return {seed: float(rates_a[seed]) - float(rates_b[seed]) for seed in common}


def summarize_differences(per_seed: Mapping[int, float],
                          confidence: float = 0.95) -> Dict[str, Any]:
    """Mean, SD and t interval of per-seed differences.

    Returns:
        per_seed {seed: d}, seeds [int], n_seeds, mean, sd (None if n < 2), confidence,
        ci [low, high] (None if n < 2).
    """
    seeds = sorted(per_seed)
    values = [float(per_seed[s]) for s in seeds]
    mean, sd = mean_sd(values)
    interval = t_interval(values, confidence)
    return {
        "per_seed": {s: float(per_seed[s]) for s in seeds},
        "seeds": seeds,
        "n_seeds": len(seeds),
        "mean": mean,
        "sd": sd,
        "confidence": confidence,
        "ci": list(interval) if interval is not None else None,
    }


def compare_arms(rates_a: Mapping[int, float], rates_b: Mapping[int, float],
                 confidence: float = 0.95) -> Dict[str, Any]:
    """Paired comparison a minus b: `summarize_differences` of `paired_differences(a, b)`."""
    return summarize_differences(paired_differences(rates_a, rates_b), confidence)


def summarize_arm(per_seed_rates: Mapping[int, float]) -> Dict[str, Any]:
    """One arm across seeds: per_seed {seed: rate}, n_seeds, mean, sd (None if n < 2)."""
    seeds = sorted(per_seed_rates)
    mean, sd = mean_sd([per_seed_rates[s] for s in seeds])
    return {"per_seed": {s: float(per_seed_rates[s]) for s in seeds}, "n_seeds": len(seeds),
            "mean": mean, "sd": sd}


def aggregate_tasks(per_task_results: Mapping[str, Mapping[str, Any]],
                    confidence: float = 0.95) -> Dict[str, Any]:
    """Combine tasks with equal weights.

    Args:
        per_task_results: {task: {"arms": {arm: {seed: rate}},
                                  "difference": {seed: d} or None}}.
    Returns:
        tasks [names]; arms {arm: {mean, sd, n_seeds, per_seed}} for arms present in every
        task, where mean = mean over tasks of the arm's per-task mean, per_seed = mean over
        tasks of that seed's rate (seeds present in every task) and sd is their sample SD;
        difference: `summarize_differences` of the per-seed mean over tasks of that seed's
        difference (seeds present in every task), or None when any task has no difference.
    Raises:
        ValueError: no tasks.
    """
    tasks = list(per_task_results)
    if not tasks:
        raise ValueError("aggregate_tasks: no tasks")
    arm_sets = [set(per_task_results[t]["arms"]) for t in tasks]
    shared_arms = [a for a in per_task_results[tasks[0]]["arms"]
                   if all(a in arms for arms in arm_sets)]
    arms_out: Dict[str, Any] = {}
    for arm in shared_arms:
        per_task = [per_task_results[t]["arms"][arm] for t in tasks]
        task_means = [mean_sd(list(rates.values()))[0] for rates in per_task]
        seeds = sorted(set.intersection(*(set(rates) for rates in per_task)))
        per_seed = {s: sum(rates[s] for rates in per_task) / len(tasks) for s in seeds}
        sd = mean_sd(list(per_seed.values()))[1] if per_seed else None
        arms_out[arm] = {"mean": sum(task_means) / len(tasks), "sd": sd,
                         "n_seeds": len(seeds), "per_seed": per_seed}
    differences = [per_task_results[t].get("difference") for t in tasks]
    difference = None
    if all(d for d in differences):
        seeds = sorted(set.intersection(*(set(d) for d in differences)))
        if seeds:
            difference = summarize_differences(
                {s: sum(d[s] for d in differences) / len(tasks) for s in seeds}, confidence)
    return {"tasks": tasks, "arms": arms_out, "difference": difference}
