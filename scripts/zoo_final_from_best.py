#!/usr/bin/env python3
"""Give a zoo run whose best validation is at its last step a `final` checkpoint without
re-training it.

    python scripts/zoo_final_from_best.py cpu_no_encoder_s0 cpu_no_encoder_s1 [--zoo zoo]

The trainer validates once more after its last step and saves `best` (when that validation is
the lowest) and then `final` from the same weights (act_policy_node.training.trainer.run), so
for such a run the exported final weights file is byte for byte the exported best one. Here
`final.safetensors` becomes a relative symlink to `best.safetensors` (no second copy in the
repository) and `final.json` is the sidecar `act-policy export runs/zoo/<name>/final ...`
writes: best's, with the export block naming the final source and its command, plus
`same_weights_as: best` and why. A run whose best is from an earlier step is refused in one
line (exit 2): its final weights differ and only re-training gives them
(`EXPORT="best final" scripts/train_zoo.sh`).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shlex
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent


def final_from_best(run: pathlib.Path) -> pathlib.Path:
    """Write `run`/final.{safetensors (symlink), json} from `run`/best; returns the sidecar.
    Raises ValueError (one line) when best is not from the last step or final exists."""
    best_weights, best_sidecar = run / "best.safetensors", run / "best.json"
    final_weights, final_sidecar = run / "final.safetensors", run / "final.json"
    for p in (final_weights, final_sidecar):
        if p.exists() or p.is_symlink():
            raise ValueError(f"{p} already exists")
    if not best_weights.is_file() or best_weights.is_symlink():
        raise ValueError(f"{best_weights}: not a checkpoint weights file")
    try:
        meta = json.loads(best_sidecar.read_text())
        step, steps = int(meta["provenance"]["step"]), int(meta["config"]["steps"])
        export = dict(meta["export"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{best_sidecar}: not an exported checkpoint sidecar ({exc})") from None
    if step != steps:
        raise ValueError(f"{run}: best is from step {step} of {steps}, so its final weights differ; "
                         f"re-train it (EXPORT=\"best final\" scripts/train_zoo.sh)")
    def as_final(word: str) -> str:   # runs/zoo/<name>/best or zoo/<name>/best -> .../final
        path = pathlib.PurePosixPath(word)
        return str(path.with_name("final")) if path.name == "best" and path.parent.name == run.name else word

    source_final = as_final(export["source"])
    reproduce = []
    for command in export.get("reproduce", []):
        words = shlex.split(command)
        if words[:2] == ["act-policy", "export"]:
            words = [as_final(w) for w in words]
        reproduce.append(shlex.join(words))
    meta["export"] = {**export, "source": source_final, "reproduce": reproduce, "same_weights_as": "best",
                      "why": f"best validation at the last step ({step} of {steps}): the trainer saved best "
                             f"and final from the same weights, so this weights file is best's (a symlink)"}
    final_weights.symlink_to("best.safetensors")
    try:
        final_sidecar.write_text(json.dumps(meta, indent=2, sort_keys=True))
    except OSError:
        final_weights.unlink()
        raise
    return final_sidecar


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("names", nargs="+", help="zoo run names, e.g. cpu_no_encoder_s0")
    ap.add_argument("--zoo", type=pathlib.Path, default=ROOT / "zoo")
    args = ap.parse_args(argv)
    for name in args.names:
        try:
            sidecar = final_from_best(args.zoo / name)
        except ValueError as exc:
            print(f"zoo_final_from_best: error: {exc}", file=sys.stderr)
            return 2
        print(f"{sidecar.with_suffix('')}: final = best's weights (symlink) and sidecar")
    return 0


if __name__ == "__main__":
    sys.exit(main())
