#!/usr/bin/env python3
"""The sequential test of `act-eval run --stop-when-decided`, by simulation (issue 12.6).

    python scripts/bench_sequential.py [--runs 2000] [--seeds 3] [--round-poses 10] [--alpha 0.05]
    python scripts/bench_sequential.py --bags bags/encoder_ablation_cpu [...]   # replay on real bags

Model (the calibration's, scripts/bench_stats_calibration.py, with the poses drawn in suite
order): logit of success of arm a, seed s, pose p
    mu + delta_a + v_s + w_as + u_p + z_ap,
v_s ~ N(0, sigma_seed^2) shared by both arms of seed s (mu and sigma_seed set so that arm B's
rate is 0.8 with SD 0.10 across seeds: the zoo's spread), w_as a checkpoint effect, u_p ~
N(0, 3^2) the pose's difficulty, z_ap ~ N(0, sigma_int^2) an arm-specific pose difficulty
(pose-by-arm interaction: more discordant pairs, same mean).

1. Type-I error under repeated looks: A/A runs where the test's null holds (delta = 0, w = 0:
   the two arms' checkpoints of a seed succeed equally often; seeds differ), looked at after
   every round up to the whole suite; rejection rate must be <= alpha. Beside it the naive
   design that runs the fixed test (t test over poses on D_p) after every round, and the
   fixed test looked at once. Also the recipe A/A where the checkpoints of one recipe differ
   (w != 0): the test's null is false there (it conditions on the checkpoints), so its
   rejection rate is not a type-I error; printed to show what the test does and does not claim.
2. Episodes saved at equal power (default 80%): for effects delta, the fixed design (t test
   over poses on D_p, the same null, one look) needs N_fixed poses (smallest N from which on
   its simulated power stays >= 80%); the sequential design gets the smallest suite length
   (cap, whole rounds) at which its power reaches 80%, and uses E[poses] of it on average;
   saving = 1 - E[poses_seq] / N_fixed, on the same simulated runs. Also both designs' power
   on a 50-pose suite (the zoo's), and on the 512-pose suite the sequential design's power
   and mean poses used (against running all 512).
"""
from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np
from scipy import special, stats as scipy_stats

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src/act_eval_orchestrator"))
sys.path.insert(0, str(ROOT / "scripts"))
import bench_stats_calibration as cal  # noqa: E402
from act_eval_orchestrator.core import sequential as sq  # noqa: E402


def simulate(rng, runs, seeds, poses, mu, delta, sigma_seed, sigma_ckpt, sigma_int):
    """D (runs, poses): pose-level paired differences (A minus B, mean over seeds)."""
    u = rng.normal(0, cal.SIGMA_POSE, (runs, 1, poses))
    v = rng.normal(0, sigma_seed, (runs, seeds, 1))
    out = np.zeros((runs, poses))
    for arm, shift in ((0, delta), (1, 0.0)):
        w = rng.normal(0, sigma_ckpt, (runs, seeds, 1)) if sigma_ckpt else 0.0
        z = rng.normal(0, sigma_int, (runs, 1, poses)) if sigma_int else 0.0
        y = rng.random((runs, seeds, poses)) < special.expit(mu + shift + v + w + u + z)
        out += (1 if arm == 0 else -1) * y.mean(axis=1)
    return out


BET = {"cap": sq.BET_CAP, "prior_second_moment": sq.PRIOR_SECOND_MOMENT}   # --bet-cap, --q0


def sequential_decisions(d, round_poses, alpha):
    """Vectorised `sequential.decide_in_rounds` over runs: (rejected (R,) bool, poses used
    (R,) int, direction +1/-1/0)."""
    runs, n = d.shape
    proc = sq.betting_e_process(d, **BET)
    e, thr = proc["e_value"], 1.0 / alpha
    ends = [min(r * round_poses, n) for r in range(1, math.ceil(n / round_poses) + 1)]
    stopped = np.zeros(runs, bool)
    rejected = np.zeros(runs, bool)
    used = np.full(runs, n)
    direction = np.zeros(runs, int)
    running_max = np.maximum.accumulate(e, axis=1)
    for end in ends:
        live = ~stopped
        cross = live & (running_max[:, end - 1] >= thr)
        if cross.any():
            first = np.argmax(e >= thr, axis=1)
            sign = np.where(proc["e_plus"][np.arange(runs), first]
                            >= proc["e_minus"][np.arange(runs), first], 1, -1)
            direction[cross] = sign[cross]
        futile = live & ~cross & (e[:, end - 1] * (1 + BET["cap"]) ** (n - end) < thr)
        rejected |= cross
        used[cross | futile] = end
        stopped |= cross | futile
    return rejected, used, direction


def fixed_t_reject(d, alpha):
    """(R, n) bool: the two-sided one-sample t test of mean D = 0 on the first N poses, for
    every N (N = 1 gives False)."""
    n = np.arange(1, d.shape[1] + 1)
    s1, s2 = np.cumsum(d, axis=1), np.cumsum(d * d, axis=1)
    mean = s1 / n
    var = np.where(n > 1, (s2 - n * mean ** 2) / np.maximum(n - 1, 1), np.nan)
    se = np.sqrt(np.maximum(var, 0) / n)
    crit = scipy_stats.t.ppf(1 - alpha / 2, np.maximum(n - 1, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(se > 0, np.abs(mean) / se, 0.0)
    return (t > crit) & (n > 1)


def replay_bags(dirs, round_poses, alpha):
    """What --stop-when-decided would have decided on recorded experiments (read only): the
    test in suite order on the bags, rounds of `round_poses`, the default bet settings."""
    from act_eval_orchestrator.core.experiment import load_experiment_suite, selected_pose_indices
    from act_eval_orchestrator.core.experiment_record import load_experiment_record
    from act_eval_orchestrator.core.report import build_results, collect_episodes

    for folder in dirs:
        _, cfg = load_experiment_record(folder)
        (task, summary), = build_results([folder], warn=lambda m: None)["tasks"].items()
        a, b = summary["compare"]
        seeds = sorted(set.intersection(*(set(map(int, summary["arms"][x]["per_seed"])) for x in (a, b))))
        record = sq.make_record([a, b], seeds, selected_pose_indices(cfg, load_experiment_suite(cfg)),
                                round_poses, alpha)
        t = sq.test_from_episodes(collect_episodes(folder), record)
        print(f"\n{folder} ({task}), {a} minus {b}, seeds {seeds}, rounds of {round_poses}, "
              f"alpha {alpha}:\n  {t['reason']}")
        print("  rounds (poses: e-value, max, mean D points): " + "; ".join(
            f"{r['poses']}: {r['e_value']:.3g}, {r['e_max']:.3g}, {100 * r['mean_difference']:+.1f}"
            for r in t["rounds"]))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2000, help="simulated runs per scenario")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--round-poses", type=int, default=sq.DEFAULT_ROUND_POSES)
    parser.add_argument("--alpha", type=float, default=sq.DEFAULT_ALPHA)
    parser.add_argument("--rng", type=int, default=2026)
    parser.add_argument("--power", type=float, default=0.8, help="power at which designs are compared")
    parser.add_argument("--bet-cap", type=float, default=sq.BET_CAP, help="c (default: the run's)")
    parser.add_argument("--q0", type=float, default=sq.PRIOR_SECOND_MOMENT,
                        help="prior second moment q0 (default: the run's)")
    parser.add_argument("--bags", nargs="+", default=None,
                        help="replay the test on recorded experiment folders instead (read only)")
    args = parser.parse_args()
    if args.bags:
        replay_bags(args.bags, args.round_poses, args.alpha)
        return
    rng = np.random.default_rng(args.rng)
    BET.update(cap=args.bet_cap, prior_second_moment=args.q0)
    started = time.time()
    sd_logit = cal.solve_seed_sd()
    mu = cal.solve_mu(sd_logit)
    print(f"{args.runs} runs per scenario, {args.seeds} seeds, rounds of {args.round_poses} "
          f"poses, alpha {args.alpha}, bet cap {BET['cap']}, q0 {BET['prior_second_moment']}; "
          f"seed logit SD {sd_logit:.3f} (arm B 80% +- 10 points across seeds), pose SD "
          f"{cal.SIGMA_POSE}, mu {mu:.3f}, rng {args.rng}")

    # cross-check the vectorised decisions against core/sequential.decide_in_rounds
    d = simulate(rng, 60, args.seeds, 50, mu, 1.5, sd_logit, 0.0, 0.0)
    rej, used, _ = sequential_decisions(d, args.round_poses, args.alpha)
    for i in range(d.shape[0]):
        ref = sq.decide_in_rounds(d[i], 50, args.round_poses, args.alpha, BET["cap"],
                                  BET["prior_second_moment"])
        assert (ref["status"] == "decided") == rej[i] and ref["poses_used"] == used[i], i

    print("\n1. Rejection rate of H0 under repeated looks (after every round), % of runs")
    print("| scenario | suite poses | discordant pairs | sequential (e-value) | t test after "
          "every round (naive) | t test once at the end |")
    print("|:--|--:|--:|--:|--:|--:|")
    nulls = [("A/A, seeds differ, checkpoints of a seed equal", 0.0, 0.0),
             ("A/A, + pose-by-arm interaction (SD 1.5)", 0.0, 1.5),
             ("recipe A/A, checkpoints differ (SD 50% of seed SD): H0 false", 0.5, 0.0)]
    for name, ckpt_frac, sigma_int in nulls:
        sigma_ckpt = ckpt_frac * sd_logit
        sigma_seed = math.sqrt(max(sd_logit ** 2 - sigma_ckpt ** 2, 0.0))
        for n in (50, 500):
            d = simulate(rng, args.runs, args.seeds, n, mu, 0.0, sigma_seed, sigma_ckpt, sigma_int)
            rej, _, _ = sequential_decisions(d, args.round_poses, args.alpha)
            fixed = fixed_t_reject(d, args.alpha)
            looks = [min(r * args.round_poses, n) - 1 for r in range(1, math.ceil(n / args.round_poses) + 1)]
            naive = fixed[:, looks].any(axis=1)
            disc = float(np.mean(d != 0))
            print(f"| {name} | {n} | {100 * disc:.0f}% of poses | {100 * rej.mean():.2f} | "
                  f"{100 * naive.mean():.2f} | {100 * fixed[:, -1].mean():.2f} |")

    print(f"\n2. Episodes at equal power {100 * args.power:.0f}%: fixed design (t test over poses on "
          f"D_p, one look) against the sequential design (cap = the smallest suite length, in "
          f"rounds, at which its power reaches {100 * args.power:.0f}%); and both on a 50-pose suite")
    print("| effect (logit / points) | fixed: poses | sequential: suite cap | mean poses used | "
          "median | wrong direction | episodes saved | 50 poses: fixed power | sequential power | "
          "512 poses: sequential power | mean poses used (of 512) |")
    print("|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|")
    for delta in (1.0, 1.5, 2.5):
        points = 100 * cal.recipe_delta(mu, delta, sd_logit)
        n_max = 1000
        d = simulate(rng, args.runs, args.seeds, n_max, mu, delta, sd_logit, 0.0, 0.0)
        fixed_power = fixed_t_reject(d, args.alpha).mean(axis=0)              # (n_max,)
        steady = np.minimum.accumulate(fixed_power[::-1])[::-1]
        reach = np.nonzero(steady >= args.power)[0]
        n_fixed = int(reach[0]) + 1 if reach.size else None
        cap, found = None, None
        for cap_try in range(args.round_poses, n_max + 1, args.round_poses):
            rej, used, direction = sequential_decisions(d[:, :cap_try], args.round_poses, args.alpha)
            if rej.mean() >= args.power:
                cap, found = cap_try, (rej, used, direction)
                break
        rej50, _, _ = sequential_decisions(d[:, :50], args.round_poses, args.alpha)
        rej512, used512, _ = sequential_decisions(d[:, :512], args.round_poses, args.alpha)
        cells = [f"{delta:+.1f} / {points:+.1f}", str(n_fixed or f"> {n_max}")]
        if found:
            rej, used, direction = found
            cells += [str(cap), f"{used.mean():.1f}", f"{np.median(used):.0f}",
                      f"{100 * float((direction < 0).mean()):.2f}%",
                      f"{100 * (1 - used.mean() / n_fixed):+.0f}%" if n_fixed else "-"]
        else:
            cells += [f"> {n_max}", "-", "-", "-", "-"]
        cells += [f"{100 * fixed_power[49]:.1f}%", f"{100 * rej50.mean():.1f}%",
                  f"{100 * rej512.mean():.1f}%", f"{used512.mean():.0f}"]
        print("| " + " | ".join(cells) + " |")
    print(f"\n({time.time() - started:.0f} s; episodes = poses x {args.seeds} seeds x 2 arms)")


if __name__ == "__main__":
    main()
