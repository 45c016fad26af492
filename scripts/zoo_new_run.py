#!/usr/bin/env python3
"""Make room in zoo/<name>/ for a new training run of the same (task, variant, seed).

    python scripts/zoo_new_run.py zoo/cpu_encoder_s0 --why "re-trained on an AMD EPYC: new run"

A run is one (task, variant, seed) trained start to end on one kind of CPU, and its best and
final checkpoints come from that run. When a run is re-done on another kind, its checkpoints
differ, so the committed ones cannot be kept beside the new ones under the same names: every
checkpoint in the folder is removed together (they stay in git history) and its identity is
appended to zoo/<name>/replaced.json - the harness sha256 that recorded episodes carry, the
weights file's sha256, the step, validation L1, code revision and the CPU that trained it - so a
result that names an old sha256 can still be traced. scripts/zoo_readme.py lists them.
scripts/train_zoo.sh calls this with NEW_RUN=1 when a re-trained export differs.
"""
from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import sys

from act_policy_node.core.checkpoint import checkpoint_sha256  # the harness's identity hash
from zoo_readme import _file_sha256  # scripts/ (this script's folder) is on sys.path

SELECTIONS = ("best", "final")


def identity(stem: pathlib.Path) -> dict:
    """What identifies a committed checkpoint once its files are gone."""
    meta = json.loads(stem.with_suffix(".json").read_text(encoding="utf-8"))
    prov = meta.get("provenance", {})
    return {
        "selection": stem.name,
        "sha256": checkpoint_sha256(stem),
        "weights_sha256": _file_sha256(stem.with_suffix(".safetensors")),
        "step": prov.get("step"),
        "steps_trained": meta.get("config", {}).get("steps"),
        "val_l1": prov.get("losses", {}).get("val", {}).get("l1"),
        "code_revision": prov.get("code_revision"),
        "host_cpus": prov.get("host_cpus"),      # None: trained before the trainer recorded it
        "bf16_autocast": meta.get("config", {}).get("bf16_autocast"),
    }


def replace(folder: pathlib.Path, why: str) -> list[dict]:
    """Record and remove every checkpoint in `folder`; returns the records appended."""
    stems = [folder / s for s in SELECTIONS if (folder / f"{s}.json").is_file()]
    if not stems:
        raise ValueError(f"{folder}: no best.json or final.json to replace")
    when = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    records = [{**identity(stem), "replaced_at": when, "why": why} for stem in stems]
    log = folder / "replaced.json"
    previous = json.loads(log.read_text(encoding="utf-8")) if log.is_file() else []
    if not isinstance(previous, list):
        raise ValueError(f"{log}: not a JSON list")
    tmp = log.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(previous + records, indent=1) + "\n", encoding="utf-8")
    tmp.replace(log)
    for stem in stems:
        for suffix in (".safetensors", ".json"):
            stem.with_suffix(suffix).unlink()
    return records


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", help="zoo/<name>")
    ap.add_argument("--why", required=True, help="one line: why a new run replaces these")
    args = ap.parse_args(argv)
    try:
        records = replace(pathlib.Path(args.folder), args.why)
    except (ValueError, OSError) as err:
        print(f"zoo_new_run: error: {err}", file=sys.stderr)
        return 2
    for r in records:
        print(f"zoo_new_run: {args.folder}/{r['selection']} (sha256 {r['sha256'][:12]}, "
              f"weights {r['weights_sha256'][:12]}) recorded in {args.folder}/replaced.json and removed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
