#!/usr/bin/env python3
"""The whole ablation table in one command: run each experiment on the training seeds whose
checkpoints are trained, audit every bag it recorded, then join the experiments in one
`act-eval conditions` table (task x implementation x execution x selection, tasks aggregated
with equal weights; docs/statistics.md).

    source env.sh && python scripts/ablation_table.py --out docs/results/ablation_table
    python scripts/ablation_table.py --plan          # the commands and seeds only, nothing run

Default experiments: the encoder ablation on both scripted tasks, chunked and ensembled,
best-validation and final checkpoints (the eight configs named in DEFAULT_EXPERIMENTS; issue
15). Each step is the CLI a user would type (`act-eval run`, `act-eval audit`,
`act-eval conditions`), run as a child process with its own progress bar; a rerun skips the
episodes already recorded, so an interrupted table continues where it stopped. An experiment
with no trained seed is left out with a note; one whose audit fails stops the script before
the table is written (exit 1). The table folder also gets `runs.json`: per experiment the
seeds run, the commands, their exit codes and durations, and the code revision.
"""
import argparse
import json
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFAULT_EXPERIMENTS = tuple(f"config/experiments/{name}.yaml" for name in (
    "encoder_ablation_cpu", "encoder_ablation_cpu_final",
    "encoder_ablation_cpu_ensemble", "encoder_ablation_cpu_ensemble_final",
    "insertion_ablation_cpu", "insertion_ablation_cpu_final",
    "insertion_ablation_cpu_ensemble", "insertion_ablation_cpu_ensemble_final"))


def shown(path: pathlib.Path) -> pathlib.Path:
    """`path` relative to the working directory when inside it (shorter commands to read)."""
    try:
        return path.resolve().relative_to(pathlib.Path.cwd())
    except ValueError:
        return path


def plan_experiment(config: pathlib.Path) -> dict:
    """Name, all training seeds and the trained ones (checkpoints on disk for every arm)."""
    from act_eval_orchestrator.core.experiment import load_experiment, seeds_with_checkpoints

    cfg = load_experiment(config, check_files=False)
    seeds = sorted({s for arm in cfg.arms for s in arm.seeds})
    return {"config": str(shown(config)), "name": cfg.name, "seeds": seeds, "trained": seeds_with_checkpoints(cfg)}


def commands(entry: dict, bags: pathlib.Path, workers: int, repolicy: bool) -> list[list[str]]:
    """`act-eval run` and `act-eval audit` for one experiment's trained seeds (--seed only when
    some seeds are left out, so a complete zoo is run and audited as the whole grid)."""
    seed_args = [] if entry["trained"] == entry["seeds"] else \
        [arg for s in entry["trained"] for arg in ("--seed", str(s))]
    run = ["act-eval", "run", entry["config"], "--workers", str(workers), "--bags", str(bags), *seed_args]
    audit = ["act-eval", "audit", str(bags / entry["name"]), *seed_args, *(["--repolicy"] if repolicy else [])]
    return [run, audit]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--experiments", nargs="+", type=pathlib.Path, default=[ROOT / e for e in DEFAULT_EXPERIMENTS],
                        help="experiment configs (default: the eight of the two-task ablation)")
    parser.add_argument("--out", type=pathlib.Path, help="folder for the conditions table and runs.json")
    parser.add_argument("--bags", type=pathlib.Path, default=ROOT / "bags", help="bags root (default bags/)")
    parser.add_argument("--workers", type=int, default=2, help="sim/policy pairs per experiment (default 2)")
    parser.add_argument("--repolicy", action="store_true",
                        help="audit also re-runs each bag's policy on its recorded observations")
    parser.add_argument("--force", action="store_true", help="overwrite a table of other folders in --out")
    parser.add_argument("--plan", action="store_true", help="print the seeds and commands; run nothing")
    args = parser.parse_args(argv)
    if not args.plan and args.out is None:
        parser.error("--out is required (or --plan)")
    args.bags = shown(args.bags)
    args.out = shown(args.out) if args.out is not None else pathlib.Path("OUT")
    try:
        entries = [plan_experiment(c) for c in args.experiments]
    except (ValueError, OSError) as exc:
        print(f"ablation_table: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    ready = []
    for entry in entries:
        missing = [s for s in entry["seeds"] if s not in entry["trained"]]
        if not entry["trained"]:
            print(f"note: {entry['name']}: no training seed has all its checkpoints yet; left out")
            continue
        if missing:
            print(f"note: {entry['name']}: seeds {missing} not trained yet; running seeds {entry['trained']}")
        entry["commands"] = commands(entry, args.bags, args.workers, args.repolicy)
        ready.append(entry)
    if not ready:
        print("ablation_table: error: no experiment has a trained seed (scripts/train_zoo.sh)", file=sys.stderr)
        return 2
    conditions = ["act-eval", "conditions", *(str(args.bags / e["name"]) for e in ready),
                  "--out", str(args.out), *(["--force"] if args.force else [])]
    if args.plan:
        for entry in ready:
            for cmd in entry["commands"]:
                print(" ".join(cmd))
        print(" ".join(conditions))
        return 0

    from act_sim_node.core.provenance import code_revision

    record = {"format": "act-ablation-table/1", "code_revision": code_revision(), "experiments": []}
    for entry in ready:
        steps = []
        for cmd in entry["commands"]:
            print(f"== {' '.join(cmd)}", flush=True)
            started = time.time()
            rc = subprocess.run(cmd).returncode
            steps.append({"command": cmd, "returncode": rc, "seconds": round(time.time() - started, 1)})
            if rc != 0:
                what = "audit failed" if cmd[1] == "audit" else "run failed"
                print(f"ablation_table: {entry['name']}: {what} (exit {rc}); the table is not written",
                      file=sys.stderr)
                return 1
        record["experiments"].append({k: entry[k] for k in ("config", "name", "seeds", "trained")}
                                     | {"steps": steps})
    print(f"== {' '.join(conditions)}", flush=True)
    rc = subprocess.run(conditions).returncode
    if rc != 0:
        return rc
    record["conditions"] = conditions
    (args.out / "runs.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"runs: {args.out / 'runs.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
