#!/usr/bin/env python3
"""Coverage of the report's 95% intervals over simulated experiments (issue 12).

    python scripts/bench_stats_calibration.py [--experiments 1000] [--seeds 3] [--poses 50]
    python scripts/bench_stats_calibration.py --bags bags/encoder_ablation_cpu [...]

Model of one experiment (logit scale; one pose suite shared by every cell, as in the harness):
    pose difficulty  u_p ~ N(0, SIGMA_POSE^2),         p = 1..P  (drawn once per experiment)
    seed effect      v_s ~ N(0, sigma_seed^2),         shared by both arms of seed s
    checkpoint       w_as ~ N(0, sigma_ckpt^2),        one per (arm, seed)
    episode          y_asp ~ Bernoulli(expit(mu + delta_a + v_s + w_as + u_p))
mu is set so that arm B's mean success rate is 0.8; sigma_seed^2 + sigma_ckpt^2 so that the
SD across seeds of one arm's success rate is about 0.10 (the zoo: 10-12 points).
The recipe-level truth is Delta = E[rate_A - rate_B] over new seeds and checkpoints (exactly 0
in A/A, where both arms come from one recipe); a checkpoint's rate r_as = E_u[expit(.)] (by
Gauss-Hermite quadrature) is the truth for its cell's Wilson / Clopper-Pearson interval, and
mean_s(r_As - r_Bs) is the conditional truth ("these checkpoints") of the seeds-fixed GEE.

The GEE interval is computed in closed form (balanced pairs: estimate = mean pair difference,
robust SE = sqrt(sum (d - dbar)^2) / N, equal to statsmodels' GEE to 1e-8, as
test_paired_stats.py checks); the first experiments are cross-checked against statsmodels.
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np
from scipy import optimize, special

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src/act_eval_orchestrator"))
from act_eval_orchestrator.core import paired, stats  # noqa: E402
from act_eval_orchestrator.core.episode_stats import format_points  # noqa: E402

SIGMA_POSE = 3.0        # logit SD of pose difficulty (outcomes mostly set by the pose)
BASELINE = 0.8          # arm B's mean success rate
SEED_RATE_SD = 0.10     # target SD across seeds of one arm's rate
GH_X, GH_W = np.polynomial.hermite_e.hermegauss(40)   # E over N(0,1): sum w f(x) / sqrt(2 pi)
GH_W = GH_W / GH_W.sum()


def cell_rate(eta):
    """E_u[expit(eta + u)], u ~ N(0, SIGMA_POSE^2): array in, array out."""
    eta = np.asarray(eta, dtype=np.float64)
    return (special.expit(eta[..., None] + SIGMA_POSE * GH_X) * GH_W).sum(-1)


def solve_mu(sd_logit: float) -> float:
    """mu such that E over seeds of cell_rate(mu + N(0, sd_logit^2)) = BASELINE."""
    def mean_rate(mu):
        return float((cell_rate(mu + sd_logit * GH_X) * GH_W).sum()) - BASELINE
    return optimize.brentq(mean_rate, -5, 12)


def solve_seed_sd() -> float:
    """sd_logit such that one arm's rate has SD SEED_RATE_SD across seeds (at mean BASELINE)."""
    def rate_sd(sd_logit):
        mu = solve_mu(sd_logit)
        r = cell_rate(mu + sd_logit * GH_X)
        return math.sqrt(float((GH_W * (r - BASELINE) ** 2).sum())) - SEED_RATE_SD
    return optimize.brentq(rate_sd, 1e-3, 10)


def recipe_delta(mu, delta, sd_logit) -> float:
    """Delta = E_v,w[cell_rate(mu + delta + x)] - E[cell_rate(mu + x)], x ~ N(0, sd_logit^2)."""
    x = sd_logit * GH_X
    return float(((cell_rate(mu + delta + x) - cell_rate(mu + x)) * GH_W).sum())


def simulate(rng, n_seeds, n_poses, mu, delta, sigma_seed, sigma_ckpt):
    """One experiment: outcomes (2, S, P) bools, cell truths (2, S)."""
    u = rng.normal(0, SIGMA_POSE, n_poses)
    v = rng.normal(0, sigma_seed, n_seeds)
    w = rng.normal(0, sigma_ckpt, (2, n_seeds))
    eta = mu + np.array([delta, 0.0])[:, None] + v[None, :] + w           # (2, S)
    y = rng.random((2, n_seeds, n_poses)) < special.expit(eta[..., None] + u)
    return y, cell_rate(eta)


def intervals(y, n_resamples):
    """{name: (low, high) or None} of the three difference intervals, from (2, S, P) bools."""
    d = y[0].astype(float) - y[1].astype(float)                              # (S, P)
    seed_d = d.mean(1)
    t = stats.t_interval(seed_d)
    boot = paired.cluster_bootstrap_ci(list(d), n_resamples=n_resamples)
    flat = d.ravel()
    se = math.sqrt(((flat - flat.mean()) ** 2).sum()) / flat.size
    z = 1.959963984540054
    gee = (flat.mean() - z * se, flat.mean() + z * se) if se > 0 else None
    return {"t_over_seeds": t, "cluster_bootstrap": boot, "gee_seeds_fixed": gee}


def scenario(name, rng, args, delta, sigma_seed, sigma_ckpt):
    sd_logit = math.hypot(sigma_seed, sigma_ckpt)
    mu = solve_mu(sd_logit)
    truth = recipe_delta(mu, delta, sd_logit)
    hits = {k: 0 for k in ("t_over_seeds", "cluster_bootstrap", "gee_seeds_fixed")}
    cond_hits = dict(hits)
    widths = {k: [] for k in hits}
    undefined = dict.fromkeys(hits, 0)
    cells = {"wilson": 0, "clopper_pearson": 0, "n": 0}
    mcnemar_reject = 0
    rates, discordant = [], []
    for i in range(args.experiments):
        y, r = simulate(rng, args.seeds, args.poses, mu, delta, sigma_seed, sigma_ckpt)
        rates.append(y[1].mean(1))
        cond = float((r[0] - r[1]).mean())
        for k, ci in intervals(y, args.resamples).items():
            if ci is None:                      # a degenerate case (all pairs agree): counted
                undefined[k] += 1
                ci = (0.0, 0.0)
            hits[k] += ci[0] <= truth <= ci[1]
            cond_hits[k] += ci[0] <= cond <= ci[1]
            widths[k].append(ci[1] - ci[0])
        for a in range(2):
            for s in range(args.seeds):
                k_succ = int(y[a, s].sum())
                for method in ("wilson", "clopper_pearson"):
                    lo, hi = getattr(stats, f"{method}_interval")(k_succ, args.poses)
                    cells[method] += lo <= r[a, s] <= hi
                cells["n"] += 1
        n10 = int((y[0] & ~y[1]).sum())
        n01 = int((y[1] & ~y[0]).sum())
        discordant.append((n10 + n01) / y[0].size)
        p = paired.mcnemar_exact_p(n10, n01)
        mcnemar_reject += p is not None and p < 0.05
        if i < args.check_gee:
            check_gee(y)
    n = args.experiments
    seed_sd = float(np.mean(np.std(np.array(rates), axis=1, ddof=1)))
    print(f"\n{name}: delta(logit) {delta:+.2f}, sigma_seed {sigma_seed:.3f}, sigma_ckpt "
          f"{sigma_ckpt:.2f},"
          f" sigma_pose {SIGMA_POSE}, mu {mu:.3f}; recipe Delta {100 * truth:+.2f} points;"
          f" arm B rate across seeds: mean SD {100 * seed_sd:.1f} points")
    print(f"  {'interval':<20} {'coverage of Delta':>18} {'of these ckpts':>15} "
          f"{'mean width (pts)':>17} {'undefined':>9}")
    for k in hits:
        print(f"  {k:<20} {100 * hits[k] / n:>17.1f}% {100 * cond_hits[k] / n:>14.1f}% "
              f"{100 * np.mean(widths[k]):>17.1f} {undefined[k]:>9}")
    print(f"  per-cell coverage of the checkpoint's rate ({cells['n']} cells): Wilson "
          f"{100 * cells['wilson'] / cells['n']:.1f}%, Clopper-Pearson "
          f"{100 * cells['clopper_pearson'] / cells['n']:.1f}%")
    print(f"  pooled exact McNemar p < 0.05 in {100 * mcnemar_reject / n:.1f}% of experiments; "
          f"discordant pairs {100 * np.mean(discordant):.1f}% of pairs on average")
    return hits, widths


def check_gee(y):
    """The closed-form GEE used above equals statsmodels' GEE (as paired.gee_difference)."""
    a = {s: {p: bool(y[0, s, p]) for p in range(y.shape[2])} for s in range(y.shape[1])}
    b = {s: {p: bool(y[1, s, p]) for p in range(y.shape[2])} for s in range(y.shape[1])}
    ref = paired.gee_difference(a, b)
    mine = intervals(y, 10)["gee_seeds_fixed"]
    if ref["ci"] is None or mine is None:
        return
    if not np.allclose(ref["ci"], mine, atol=1e-8):
        raise SystemExit(f"closed-form GEE {mine} differs from statsmodels {ref['ci']}")


def real_bags(dirs):
    """How much narrower the pose-paired intervals are than the t interval, per recorded task."""
    from act_eval_orchestrator.core.report import build_results
    for folder in dirs:
        results = build_results([folder], warn=lambda m: print(f"  warning: {m}"))
        for task, r in results["tasks"].items():
            if not r.get("paired"):
                print(f"{folder} ({task}): no paired comparison")
                continue
            rows = {row["method"]: row for row in r["paired"]["intervals"]}
            t_ci = rows["t_over_seeds"]["ci"]
            print(f"{folder} ({task}), {r['paired']['n_pairs']} pairs over "
                  f"{r['paired']['n_seeds']} seeds:")
            for k, row in rows.items():
                ci = row["ci"]
                if ci is None:
                    print(f"  {k:<20} -")
                    continue
                ratio = (ci[1] - ci[0]) / (t_ci[1] - t_ci[0]) if t_ci and t_ci[1] > t_ci[0] else None
                print(f"  {k:<20} {format_points(row['estimate'])} [{format_points(ci[0])}, "
                      f"{format_points(ci[1])}], width {100 * (ci[1] - ci[0]):.1f} points"
                      + (f" = {ratio:.2f} x t" if ratio is not None else ""))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--experiments", type=int, default=1000)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--poses", type=int, default=50)
    parser.add_argument("--resamples", type=int, default=paired.BOOTSTRAP_RESAMPLES)
    parser.add_argument("--rng", type=int, default=2026)
    parser.add_argument("--check-gee", type=int, default=20,
                        help="cross-check the closed-form GEE on the first N experiments")
    parser.add_argument("--bags", nargs="*", default=None,
                        help="recorded experiment folders: compare interval widths instead")
    args = parser.parse_args(argv)
    if args.bags is not None:
        real_bags(args.bags)
        return 0
    start = time.time()
    rng = np.random.default_rng(args.rng)
    print(f"{args.experiments} experiments per scenario, {args.seeds} seeds x {args.poses} "
          f"poses, bootstrap {args.resamples} resamples, numpy rng {args.rng}")
    # (name, delta on the logit scale, share of the seed-level logit SD that is checkpoint-
    # specific); sigma_seed^2 + sigma_ckpt^2 is solved so that one arm's rate has SD 0.10
    # across seeds in every scenario.
    total = solve_seed_sd()
    for name, delta, share in (("A/A: one recipe, checkpoints differ a little", 0.0, 0.25),
                               ("A/A: one recipe, checkpoints differ more", 0.0, 0.5),
                               ("effect, checkpoints differ a little", 1.0, 0.25),
                               ("effect, checkpoints differ more", 1.0, 0.5),
                               ("effect, no checkpoint-by-arm variation", 1.0, 0.0)):
        ckpt = share * total
        scenario(name, rng, args, delta, math.sqrt(total ** 2 - ckpt ** 2), ckpt)
    print(f"\n{time.time() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
