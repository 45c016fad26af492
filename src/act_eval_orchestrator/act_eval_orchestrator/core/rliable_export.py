"""rliable's aggregate metrics on the per-seed success rates (pure; rliable imported lazily).

rliable (Agarwal et al. 2021) treats each training seed's score as one run: score matrices
are (n_runs, n_tasks) = (seeds, tasks). We hand it the per-seed success rates of each arm so
that its users get the numbers they would compute themselves: IQM and mean with stratified
bootstrap percentile CIs, the probability of improvement P(X_A > X_B) + P(X_A = X_B) / 2 over
all pairs of runs (unpaired, Mann-Whitney), and the performance profile (fraction of runs
with score > tau). rliable is slow to import (arch, pandas, seaborn): the report does not
call it; scripts/export_rliable.py does.
"""
from __future__ import annotations

from typing import Any, Dict, Mapping, Sequence

import numpy as np

RELIABLE_REPS = 2000       # bootstrap resamples (rliable's default is 50,000)
RELIABLE_SEED = 12         # numpy RandomState seed handed to rliable
THRESHOLDS = tuple(np.round(np.linspace(0.0, 1.0, 21), 2))


def score_matrix(per_task_rates: Mapping[str, Mapping[int, float]]) -> np.ndarray:
    """{task: {seed: rate}} -> (n_seeds, n_tasks) float64 over the seeds every task has."""
    tasks = list(per_task_rates)
    seeds = sorted(set.intersection(*(set(per_task_rates[t]) for t in tasks)))
    if not seeds:
        raise ValueError("score_matrix: no seed common to every task")
    return np.array([[float(per_task_rates[t][s]) for t in tasks] for s in seeds])


def rliable_summary(arms: Mapping[str, np.ndarray], compare: Sequence[str],
                    reps: int = RELIABLE_REPS, seed: int = RELIABLE_SEED,
                    thresholds: Sequence[float] = THRESHOLDS) -> Dict[str, Any]:
    """{arm: (n_seeds, n_tasks)} -> {arms {arm: {iqm, iqm_ci, mean, mean_ci, profile}},
    probability_of_improvement {compare: [a, b], estimate, ci}, thresholds, reps, seed,
    rliable_version}. Raises ImportError when rliable is not installed."""
    import rliable
    from rliable import library as rly
    from rliable import metrics

    scores = {arm: np.asarray(m, dtype=np.float64) for arm, m in arms.items()}
    saved = np.random.get_state()   # rliable 1.2 / arch 7.2 draw part of their bootstrap from
    np.random.seed(seed)            # numpy's global state (measured): seed it, then restore
    try:
        return _summary(scores, compare, reps, seed, thresholds, rliable, rly, metrics)
    finally:
        np.random.set_state(saved)


def _summary(scores, compare, reps, seed, thresholds, rliable, rly, metrics) -> Dict[str, Any]:
    def aggregate(x):
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    point, ci = rly.get_interval_estimates(scores, aggregate, reps=reps,
                                           random_state=np.random.RandomState(seed))
    profiles, _ = rly.create_performance_profile(scores, np.asarray(thresholds, float), reps=1)
    out: Dict[str, Any] = {"arms": {}, "thresholds": [float(t) for t in thresholds],
                           "reps": reps, "seed": seed,
                           "rliable_version": getattr(rliable, "__version__", None) or _dist_version("rliable")}
    for arm in scores:
        out["arms"][arm] = {"iqm": float(point[arm][0]), "iqm_ci": [float(v) for v in ci[arm][:, 0]],
                            "mean": float(point[arm][1]),
                            "mean_ci": [float(v) for v in ci[arm][:, 1]],
                            "profile": [float(v) for v in profiles[arm]]}
    a, b = compare
    key = f"{a},{b}"
    p, p_ci = rly.get_interval_estimates({key: (scores[a], scores[b])},
                                         metrics.probability_of_improvement, reps=reps,
                                         random_state=np.random.RandomState(seed))
    out["probability_of_improvement"] = {"compare": [a, b], "estimate": float(p[key]),
                                         "ci": [float(v) for v in np.ravel(p_ci[key])]}
    return out


def _dist_version(name: str):
    """The installed distribution's version (rliable has no __version__); None if unknown."""
    from importlib import metadata

    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None
