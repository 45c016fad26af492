#!/usr/bin/env python3
"""Write zoo/README.md from the zoo's checkpoint sidecars (nothing typed by hand).

    python scripts/zoo_readme.py [--zoo zoo] [--results bags/encoder_ablation_cpu/results.json]

One row per checkpoint zoo/<name>/best (the best-validation one) and zoo/<name>/final (the
last step), for every task: variant, training seed, the step it came from out of the steps
trained, its validation L1 and KL (nats), parameter count, file size, the harness's sha256
(weights + sidecar, as every episode records it) and the code revision that trained it; the
full sha256 of each weights file (what a re-trained export must match bit for bit), the zoo's
size on disk, and the commands that reproduce each one (from the sidecar's export block).
With --results, the per-arm/per-seed success rates of an `act-eval run` on the zoo are added;
an "Evaluated" section already in zoo/README.md whose experiment no --results names is kept as
it is (the bags it came from are not in the repository, so it cannot be rewritten here).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import pathlib
import shlex
import sys

from act_eval_orchestrator.core.report import incomplete_note, per_seed_points, signed_points
from act_policy_node.core.checkpoint import checkpoint_sha256  # the harness's identity hash

ROOT = pathlib.Path(__file__).resolve().parent.parent


SELECTIONS = ("best", "final")   # the stems act-policy export writes into zoo/<name>/


def checkpoint_task(prov: dict, reproduce: list) -> str | None:
    """The task a checkpoint was trained for: its provenance (recorded since issue 15), else
    the --task of the demonstrations command that reproduces it."""
    if prov.get("task"):
        return prov["task"]
    for command in reproduce:
        words = shlex.split(command)
        if words[:2] == ["act-sim", "demos"] and "--task" in words[:-1]:
            return words[words.index("--task") + 1]
    return None


def _file_sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def rows(zoo: pathlib.Path) -> list[dict]:
    out = []
    for sidecar in sorted(p for which in SELECTIONS for p in zoo.glob(f"*/{which}.json")):
        meta = json.loads(sidecar.read_text())
        prov, cfg, export = meta["provenance"], meta["config"], meta.get("export", {})
        val = prov.get("losses", {}).get("val", {})
        stem = sidecar.with_suffix("")
        weights = stem.with_suffix(".safetensors")
        reproduce = export.get("reproduce", [])
        out.append({
            "name": sidecar.parent.name, "selection": stem.name, "variant": meta["variant"],
            "task": checkpoint_task(prov, reproduce), "seed": prov.get("seed"),
            "best_step": prov.get("step"), "steps": cfg.get("steps"),
            "val_l1": val.get("l1"), "val_kl": val.get("kl"),
            "parameters": meta.get("parameters"),
            # A final whose weights are best's (scripts/zoo_final_from_best.py) is a symlink:
            # no second copy in the repository.
            "same_weights_as": export.get("same_weights_as") if weights.is_symlink() else None,
            "bytes": (0 if weights.is_symlink() else weights.stat().st_size) + sidecar.stat().st_size,
            "mib": weights.stat().st_size / 2 ** 20,
            "dtype": export.get("weights_dtype", "float32"),
            "sha256": checkpoint_sha256(stem), "weights_sha256": _file_sha256(weights),
            "code_revision": prov.get("code_revision"),
            "cpu": cpu_kind(prov.get("host_cpus"), cfg.get("bf16_autocast")),
            "dataset_hash": prov.get("dataset_hash"),
            "reproduce": reproduce, "path": stem.relative_to(ROOT)
            if stem.is_relative_to(ROOT) else stem})
    out.sort(key=lambda r: (r["task"] or "", r["name"], SELECTIONS.index(r["selection"])))
    return out


def cpu_kind(host_cpus, bf16_autocast) -> str:
    """The CPU(s) a checkpoint's run trained on, from its sidecar, and its precision."""
    if not host_cpus:
        return "not recorded"
    models = list(dict.fromkeys(c.get("model", "?") for c in host_cpus if isinstance(c, dict)))
    native = all(c.get("native_bf16") for c in host_cpus if isinstance(c, dict))
    precision = "bf16 autocast" if bf16_autocast and native else (
        "bf16 autocast, emulated" if bf16_autocast else "float32")
    return f"{' + '.join(models)}; {precision}"


def replaced_rows(zoo: pathlib.Path) -> list[dict]:
    """The checkpoints that a new run replaced (zoo/<name>/replaced.json, scripts/zoo_new_run.py)."""
    out = []
    for log in sorted(zoo.glob("*/replaced.json")):
        for r in json.loads(log.read_text(encoding="utf-8")):
            out.append({**r, "name": log.parent.name})
    return out


def fmt(v, spec):
    return "-" if v is None else format(v, spec)


def split_evaluated(lines: list[str]) -> dict:
    """{"## Evaluated: ..." heading: its lines up to the next level-2 heading} of a README."""
    sections, current = {}, None
    for line in lines:
        if line.startswith("## "):
            current = line if line.startswith("## Evaluated: ") else None
            if current:
                sections[current] = []
        if current:
            sections[current].append(line)
    return sections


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
        print(f"zoo_readme: no */best.json or */final.json under {zoo}", file=sys.stderr)
        return 2
    lines = [
        "# Model zoo: ACT with and without its CVAE encoder (cpu preset)", "",
        "Written by `python scripts/zoo_readme.py` from the checkpoints' sidecars. Each run "
        "was trained by `scripts/train_zoo.sh` on 50 scripted demonstrations of its task "
        "(`act-sim demos --seed 0`, 120x160 top camera); `best` is its best-validation "
        "checkpoint (the original's policy_best.ckpt), `final` the weights of its last step. "
        "Each was exported with its parameters stored as bf16 (`act-policy export`; BatchNorm "
        "statistics exact; loaded back as float32). The harness records each checkpoint's "
        "sha256 (weights + sidecar) in every episode it evaluates.", "",
        "| checkpoint | task | variant | seed | step / trained | val L1 | val KL (nats) "
        "| parameters | MiB | sha256 | code revision | trained on |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in table:
        lines.append(
            f"| `{r['path']}` | {r['task'] or '-'} | {r['variant']} | {r['seed']} "
            f"| {r['best_step']} / {r['steps']} "
            f"| {fmt(r['val_l1'], '.4f')} | {fmt(r['val_kl'], '.4f')} "
            f"| {r['parameters'] / 1e6:.2f} M | {r['mib']:.1f} ({r['dtype']}"
            f"{'; = ' + r['same_weights_as'] + ', symlink' if r['same_weights_as'] else ''}) "
            f"| `{r['sha256'][:12]}` | `{str(r['code_revision'])[:12]}` | {r['cpu']} |")
    unrecorded = sorted({r["name"] for r in table if r["cpu"] == "not recorded"})
    if unrecorded:
        lines += ["", f"Trained before the trainer recorded its CPU: {', '.join(unrecorded)} "
                  "(2026-12-14/15; the zoo's notes of then name an Intel Xeon with AMX, bf16 autocast)."]
    replaced = replaced_rows(zoo)
    if replaced:
        lines += ["", "## Replaced by a new run", "",
                  "A run re-done on another kind of CPU is a new run (scripts/train_zoo.sh with NEW_RUN=1): "
                  "its best and final replace every checkpoint of that name, whose identities stay here "
                  "(zoo/<name>/replaced.json; the files are in git history) so that a result naming an "
                  "old sha256 can be traced.", "",
                  "| checkpoint | step / trained | val L1 | sha256 | weights sha256 | trained on | replaced |",
                  "|---|---|---|---|---|---|---|"]
        for r in replaced:
            lines.append(f"| `zoo/{r['name']}/{r['selection']}` | {r.get('step')} / {r.get('steps_trained')} "
                         f"| {fmt(r.get('val_l1'), '.4f')} | `{r['sha256'][:12]}` | `{r['weights_sha256'][:12]}` "
                         f"| {cpu_kind(r.get('host_cpus'), r.get('bf16_autocast'))} "
                         f"| {r.get('replaced_at', '-')[:10]}: {r.get('why', '-')} |")
    datasets = sorted({r["dataset_hash"] for r in table if r["dataset_hash"]})
    total = sum(r["bytes"] for r in table)
    lines += ["", f"Training data content hashes: {', '.join(f'`{d}`' for d in datasets)}.", "",
              f"Size: {len(table)} checkpoints, {total / 2 ** 20:.1f} MiB of weights and "
              "sidecars in the repository.", "",
              *([f"{sum(1 for r in table if r['same_weights_as'])} final checkpoint(s) marked `= best, "
                 "symlink` had their best validation at the last step: the trainer saved best and "
                 "final from the same weights, so their weights file is best's "
                 "(`scripts/zoo_final_from_best.py`; the sidecar's `export.why`).", ""]
                if any(r["same_weights_as"] for r in table) else []),
              "## Bit-for-bit check of a re-trained checkpoint", "",
              "Training is deterministic per seed on one kind of machine and stack (the pinned "
              "torch; on a CPU, one with the same bf16 support: the zoo's CPU had AMX, and "
              "emulated bf16 is 6x slower and need not round alike, see "
              "docs/results/policy_train_step_time.md). The sidecar records the code revision, "
              "so a re-trained checkpoint's harness sha256 differs, but its weights file must "
              "not. After the commands below, `sha256sum zoo/<name>/<best|final>.safetensors` "
              "must print:", "",
              "| weights file | sha256 |", "|---|---|"]
    lines += [f"| `{r['path']}.safetensors` | `{r['weights_sha256']}` |" for r in table]
    lines += ["", "## Reproduce", ""]
    for r in table:
        lines += [f"`{r['path']}`:", "```bash", *r["reproduce"], "```"]
    lines.append("")
    new_sections = {}
    for res in args.results:
        new_sections.update(split_evaluated(results_section(pathlib.Path(res))))
    readme = zoo / "README.md"
    old = split_evaluated(readme.read_text(encoding="utf-8").splitlines()) if readme.is_file() else {}
    for heading in [*old, *(h for h in new_sections if h not in old)]:
        lines += new_sections.get(heading, old.get(heading))
    text = "\n".join(lines)
    readme.write_text(text if text.endswith("\n") else text + "\n", encoding="utf-8")
    print(f"wrote {zoo / 'README.md'} ({len(table)} checkpoints)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
