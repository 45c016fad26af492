#!/usr/bin/env python3
"""Write zoo/README.md from the zoo's checkpoint sidecars (nothing typed by hand).

    python scripts/zoo_readme.py [--zoo zoo] [--results bags/encoder_ablation_cpu/results.json]

One row per checkpoint zoo/<name>/best: variant, training seed, the step the best-validation
checkpoint came from out of the steps trained, its validation L1 and KL (nats), parameter
count, file size, sha256 (weights + sidecar, as the harness records it) and the code revision
that trained it; then the commands that reproduce each one (from the sidecar's export block).
With --results, the per-arm/per-seed success rates of an `act-eval run` on the zoo are added.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

from act_eval_orchestrator.core.report import incomplete_note, per_seed_points, signed_points
from act_policy_node.core.checkpoint import checkpoint_sha256  # the harness's identity hash

ROOT = pathlib.Path(__file__).resolve().parent.parent


def rows(zoo: pathlib.Path) -> list[dict]:
    out = []
    for sidecar in sorted(zoo.glob("*/best.json")):
        meta = json.loads(sidecar.read_text())
        prov, cfg, export = meta["provenance"], meta["config"], meta.get("export", {})
        val = prov.get("losses", {}).get("val", {})
        stem = sidecar.with_suffix("")
        out.append({
            "name": sidecar.parent.name, "variant": meta["variant"], "seed": prov.get("seed"),
            "best_step": prov.get("step"), "steps": cfg.get("steps"),
            "val_l1": val.get("l1"), "val_kl": val.get("kl"),
            "parameters": meta.get("parameters"),
            "mib": stem.with_suffix(".safetensors").stat().st_size / 2 ** 20,
            "dtype": export.get("weights_dtype", "float32"),
            "sha256": checkpoint_sha256(stem), "code_revision": prov.get("code_revision"),
            "dataset_hash": prov.get("dataset_hash"),
            "reproduce": export.get("reproduce", []), "path": stem.relative_to(ROOT)
            if stem.is_relative_to(ROOT) else stem})
    return out


def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def results_section(path: pathlib.Path) -> list[str]:
    res = json.loads(path.read_text())
    lines = []
    for task, block in res["tasks"].items():
        prov = block["provenance"]
        lines += [f"## Evaluated: `{block['experiment']}` ({task})", "",
                  f"From `{path}`: success = max reward 4 within the episode; pose suite "
                  f"`{prov['pose_suite']}`; code {', '.join(prov['code_revisions'])}.", "",
                  "| arm | seed | success | stage reach rates | episodes | checkpoint sha256 |",
                  "|---|---|---|---|---|---|"]
        for arm, a in block["arms"].items():
            for seed, s in a["per_seed"].items():
                sha = prov["checkpoint_sha256"].get(arm, {}).get(seed)
                stages = " / ".join(f"{x:.0%}" for x in s["stage_reach_rates"])
                lines.append(f"| {arm} | {seed} | {s['success_rate']:.0%} | {stages} "
                             f"| {s['n_episodes']} | `{(sha or '-')[:12]}` |")
        lines.append("")
        lines += _difference_lines(block)
    return lines


def _difference_lines(block) -> list:
    """The paired difference (percentage points) and, when short, the grid's coverage."""
    lines = []
    diff, chosen = block.get("difference"), block.get("compare")
    if diff and chosen:
        interval = (f"{signed_points(diff['ci'][0])} to {signed_points(diff['ci'][1])}"
                    if diff.get("ci") else "none with one seed")
        lines += [f"Paired by training seed, {chosen[0]} minus {chosen[1]}: "
                  f"{signed_points(diff['mean'])} points over {diff['n_seeds']} seed(s) "
                  f"({per_seed_points(diff)}); "
                  f"t {diff['confidence']:.0%} interval: {interval}.", ""]
    note = incomplete_note(block.get("provenance", {}).get("grid"))
    if note:
        lines += [f"{note}.", ""]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--zoo", default=str(ROOT / "zoo"))
    ap.add_argument("--results", action="append", default=[],
                    help="results.json of an act-eval run on the zoo (repeatable)")
    args = ap.parse_args(argv)
    zoo = pathlib.Path(args.zoo)
    table = rows(zoo)
    if not table:
        print(f"zoo_readme: no */best.json under {zoo}", file=sys.stderr)
        return 2
    lines = [
        "# Model zoo: ACT with and without its CVAE encoder (cpu preset)", "",
        "Written by `python scripts/zoo_readme.py` from the checkpoints' sidecars. Each "
        "checkpoint is the best-validation one of its run (the original's policy_best.ckpt), "
        "trained by `scripts/train_zoo.sh` on 50 scripted Transfer Cube demonstrations "
        "(`act-sim demos --seed 0`, 120x160 top camera) and exported with its parameters "
        "stored as bf16 (`act-policy export`; BatchNorm statistics exact; loaded back as "
        "float32). The harness records each file's sha256 in every episode it evaluates.", "",
        "| checkpoint | variant | seed | best step / trained | val L1 | val KL (nats) "
        "| parameters | MiB | sha256 | code revision |",
        "|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        lines.append(
            f"| `{r['path']}` | {r['variant']} | {r['seed']} | {r['best_step']} / {r['steps']} "
            f"| {fmt(r['val_l1'], '.4f')} | {fmt(r['val_kl'], '.4f')} "
            f"| {r['parameters'] / 1e6:.2f} M | {r['mib']:.1f} ({r['dtype']}) "
            f"| `{r['sha256'][:12]}` | `{str(r['code_revision'])[:12]}` |")
    datasets = sorted({r["dataset_hash"] for r in table if r["dataset_hash"]})
    lines += ["", f"Training data content hash: {', '.join(f'`{d}`' for d in datasets)}.", "",
              "## Reproduce", ""]
    for r in table:
        lines += [f"`{r['path']}`:", "```bash", *r["reproduce"], "```"]
    lines.append("")
    for res in args.results:
        lines += results_section(pathlib.Path(res))
    (zoo / "README.md").write_text("\n".join(lines), encoding="utf-8")
    print(f"wrote {zoo / 'README.md'} ({len(table)} checkpoints)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
