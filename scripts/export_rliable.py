#!/usr/bin/env python3
"""rliable's IQM, probability of improvement and performance profile of a recorded experiment.

    python scripts/export_rliable.py bags/NAME [bags/OTHER ...] [--out rliable.json]

Reads the episodes as `act-eval report` does (one folder per task), feeds each arm's per-seed
success rates to rliable (core/rliable_export.py), prints the figures and writes them as JSON
(default: rliable.json in the first folder).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src/act_eval_orchestrator"))
from act_eval_orchestrator.core.report import build_results  # noqa: E402
from act_eval_orchestrator.core.rliable_export import rliable_summary, score_matrix  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("dirs", nargs="+")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    results = build_results(args.dirs, warn=lambda m: print(f"warning: {m}", file=sys.stderr))
    tasks = results["tasks"]
    compare = next((r["compare"] for r in tasks.values() if r["compare"]), None)
    arms = sorted(set.intersection(*(set(r["arms"]) for r in tasks.values())))
    if not compare or len(arms) < 2:
        print("export_rliable: need two compared arms present in every task", file=sys.stderr)
        return 2
    matrices = {arm: score_matrix({t: {int(s): c["success_rate"]
                                       for s, c in r["arms"][arm]["per_seed"].items()}
                                   for t, r in tasks.items()}) for arm in arms}
    summary = rliable_summary(matrices, compare)
    summary["tasks"] = list(tasks)
    for arm, m in summary["arms"].items():
        print(f"{arm}: IQM {100 * m['iqm']:.1f} [{100 * m['iqm_ci'][0]:.1f}, "
              f"{100 * m['iqm_ci'][1]:.1f}], mean {100 * m['mean']:.1f} "
              f"[{100 * m['mean_ci'][0]:.1f}, {100 * m['mean_ci'][1]:.1f}] "
              f"({matrices[arm].shape[0]} seeds x {matrices[arm].shape[1]} tasks)")
    poi = summary["probability_of_improvement"]
    print(f"P({poi['compare'][0]} > {poi['compare'][1]}) = {poi['estimate']:.3f} "
          f"[{poi['ci'][0]:.3f}, {poi['ci'][1]:.3f}] (stratified bootstrap, {summary['reps']} "
          f"reps, rliable {summary['rliable_version']})")
    out = pathlib.Path(args.out) if args.out else pathlib.Path(args.dirs[0]) / "rliable.json"
    out.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
