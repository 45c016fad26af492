"""`act-eval plan`: seeds x poses needed to detect an effect (the formulas: core/planning.py).

    act-eval plan bags/NAME --effect 0.05 [--power 0.8] [--alpha 0.05] [--compare A B]
    act-eval plan --baseline 0.8 --seed-sd 0.1 --effect 0.05 [--seed-corr R] [--pose-corr R]
"""
from __future__ import annotations

import argparse


def add_plan_parser(sub) -> None:
    """Register the `plan` subcommand on the act-eval subparsers."""
    plan = sub.add_parser("plan", help="seeds x poses needed to detect an effect, from "
                                       "recorded bags or from assumed rates")
    plan.add_argument("dir", nargs="?", default=None,
                      help="experiment folder bags/<experiment> to estimate the variances from")
    plan.add_argument("--effect", type=float, required=True,
                      help="difference to detect, as a fraction (0.05 = 5 points)")
    plan.add_argument("--power", type=float, default=0.8)
    plan.add_argument("--alpha", type=float, default=0.05, help="two-sided test level")
    plan.add_argument("--compare", nargs=2, default=None, metavar=("ARM_A", "ARM_B"))
    plan.add_argument("--baseline", type=float, default=None,
                      help="without bags: arm B's success rate (fraction)")
    plan.add_argument("--seed-sd", type=float, default=None,
                      help="without bags: SD across seeds of one arm's success rate (fraction)")
    plan.add_argument("--seed-corr", type=float, default=0.0,
                      help="without bags: correlation of the arms' rates across seeds "
                           "(default 0, conservative)")
    plan.add_argument("--pose-corr", type=float, default=0.0,
                      help="without bags: correlation of the arms' outcomes on one pose "
                           "(default 0, conservative)")
    plan.add_argument("--poses", type=int, nargs="+", default=None,
                      help="pose counts to tabulate (default 20 50 100 200 500)")
    plan.set_defaults(handler=plan_main)


def _components_from_bags(folder, compare, warn):
    from .core import paired, planning
    from .core.report import ReportError, build_results, collect_episodes

    results = build_results([folder], compare=compare, warn=warn)
    (task, summary), = results["tasks"].items()
    if not summary["compare"]:
        raise ReportError(f"{folder}: no two arms to compare; pass --compare ARM_A ARM_B")
    a, b = summary["compare"]
    outcomes = {arm: {} for arm in (a, b)}
    for e in collect_episodes(folder):
        if e["arm"] in outcomes:
            outcomes[e["arm"]].setdefault(int(e["seed"]), {})[int(e["pose_index"])] = \
                bool(e["score"]["success"])
    comp = planning.variance_components(paired.pose_differences(outcomes[a], outcomes[b]))
    if comp["between_seed_var"] is None:
        raise ReportError(f"{folder}: {comp['note']}; use --baseline/--seed-sd instead")
    header = (f"{folder} ({task}), {a} minus {b}: {comp['n_seeds']} seeds, poses per seed "
              f"{sorted(set(comp['poses_per_seed'].values()))}, measured difference "
              f"{100 * comp['mean']:+.1f} points")
    return comp, header, summary["paired"]["notes"] if summary.get("paired") else []


def plan_main(args) -> int:
    """Print the variance components and the seeds needed per pose count."""
    import math
    import sys

    from .core import planning

    def warn(message: str) -> None:
        print(f"act-eval plan: warning: {message}", file=sys.stderr)

    assumed = args.baseline is not None or args.seed_sd is not None
    if args.dir and assumed:
        raise ValueError("give either an experiment folder or --baseline with --seed-sd")
    if args.dir:
        comp, header, notes = _components_from_bags(args.dir, args.compare, warn)
        for note in notes:
            warn(note)
    elif args.baseline is not None and args.seed_sd is not None:
        comp = planning.components_from_assumptions(args.baseline, args.seed_sd, args.effect,
                                                    args.seed_corr, args.pose_corr)
        header = (f"assumed: arm B {100 * comp['p_b']:.1f}%, arm A {100 * comp['p_a']:.1f}%, "
                  f"seed SD {100 * args.seed_sd:.1f} points, seed corr {args.seed_corr}, "
                  f"pose corr {args.pose_corr}")
    else:
        raise ValueError("plan needs an experiment folder, or --baseline and --seed-sd")
    tau2, within = comp["between_seed_var"], comp["within_var"]
    rows = planning.plan_table(args.effect, tau2, within, args.poses or planning.DEFAULT_POSES,
                               args.power, args.alpha)
    print(header)
    print(f"between-seed SD of the difference tau = {100 * math.sqrt(tau2):.1f} points; "
          f"one pose pair's SD sigma_w = {100 * math.sqrt(within):.1f} points"
          + (f" ({comp['note']})" if comp.get("note") else ""))
    print(f"seeds needed for the t test over seeds (primary), two-sided alpha {args.alpha}, "
          f"power {args.power}, effect {100 * args.effect:+.1f} points (noncentral t formula, "
          f"core/planning.py):")
    print("| poses | seeds | episodes (both arms) | power with 3 seeds |")
    print("|--:|--:|--:|--:|")
    for r in rows:
        seeds = r["seeds"] if r["seeds"] is not None else f"> {planning.MAX_SEEDS}"
        episodes = r["episodes"] if r["episodes"] is not None else "-"
        print(f"| {r['poses']} | {seeds} | {episodes} | {100 * r['power_3_seeds']:.0f}% |")
    pairs = planning.pairs_needed_seeds_fixed(args.effect, within, args.power, args.alpha)
    print(f"to tell the recorded checkpoints apart (seeds fixed, GEE / pooled McNemar, normal "
          f"approximation): {pairs} pose pairs in all")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """A stand-alone parser (tests, `python -m act_eval_orchestrator.plan`)."""
    parser = argparse.ArgumentParser(prog="act-eval")
    add_plan_parser(parser.add_subparsers(dest="command", required=True))
    return parser
