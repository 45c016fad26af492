#!/usr/bin/env python3
"""Benchmark: switching (arm, seed) by a lifecycle swap of the running policy node vs a new
policy process per (arm, seed), side by side in interleaved rounds.

    source env.sh && python scripts/bench_swaps.py [--rounds 2] [--steps 20] [--experiment config/experiments/X.yaml]

Runs the experiment's arms and seeds on one pose with short episodes, so that the switches
dominate (the zoo's encoder ablation by default: 2 arms x 3 seeds = 6 policy nodes served, 5
switches), once with ACT_POLICY_SWAP=restart and once with lifecycle swaps per round, each into
a fresh bags folder; prints each run's wall time, the median saving per switch, and whether
the two recordings are identical (scripts/compare_experiments.py).
"""
import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
MODES = ("restart", "lifecycle")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=20, help="control steps per episode")
    parser.add_argument("--experiment", default=str(ROOT / "config/experiments/encoder_ablation_cpu.yaml"))
    args = parser.parse_args()
    exp = yaml.safe_load(pathlib.Path(args.experiment).read_text())
    for key in ("pose_suite", "sim_config"):   # absolute: the config is rewritten elsewhere
        if key in exp and not os.path.isabs(exp[key]):
            exp[key] = str(ROOT / exp[key])
    for arm in exp["arms"]:
        arm["checkpoints"] = {s: p if os.path.isabs(p) else str(ROOT / p)
                              for s, p in arm.get("checkpoints", {}).items()}
    served = sum(len(a.get("checkpoints") or a.get("seeds") or []) for a in exp["arms"])
    exp.update(name="swaps", pose_indices=[0], episode_length_steps=args.steps)
    exp.pop("sequential", None)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_swaps_"))
    config = tmp / "swaps.yaml"
    config.write_text(json.dumps(exp))
    print(f"{args.experiment}: {served} (arm, seed) policy nodes served, {served - 1} switches, "
          f"1 pose, {args.steps} steps each; {args.rounds} round(s) of {' / '.join(MODES)}")
    walls = {m: [] for m in MODES}
    for r in range(args.rounds):
        for mode in (MODES if r % 2 == 0 else MODES[::-1]):
            bags = tmp / f"{mode}{r}"
            started = time.perf_counter()
            subprocess.run(["act-eval", "run", str(config), "--bags", str(bags), "--quiet", "--no-report"],
                           check=True, capture_output=True, env={**os.environ, "ACT_POLICY_SWAP": mode})
            walls[mode].append(time.perf_counter() - started)
            print(f"  round {r}: {mode:9s} {walls[mode][-1]:6.1f} s", flush=True)
    saving = [(a - b) / (served - 1) for a, b in zip(walls["restart"], walls["lifecycle"], strict=True)]
    print(f"  median wall: restart {statistics.median(walls['restart']):.1f} s, lifecycle "
          f"{statistics.median(walls['lifecycle']):.1f} s; saved per switch: median {statistics.median(saving):.1f} s "
          f"(rounds: {', '.join(f'{s:.1f}' for s in saving)})")
    compare = subprocess.run([sys.executable, str(ROOT / "scripts/compare_experiments.py"),
                              str(tmp / "restart0" / "swaps"), str(tmp / "lifecycle0" / "swaps")],
                             capture_output=True, text=True)
    print(f"  recordings: {compare.stdout.strip().splitlines()[-1] if compare.stdout.strip() else compare.stderr}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
