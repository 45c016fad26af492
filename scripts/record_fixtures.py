#!/usr/bin/env python3
"""Record this kind of CPU's cross-machine fixtures: small bags that `make test` audits on
every machine it runs on (tests/test_cross_machine.py), so each new machine checks the
evidence of every kind recorded before it.

    source env.sh
    python scripts/record_fixtures.py            # -> tests/fixtures/cross_machine/<kind>/

<kind> names the CPU by model and vector flags (act_sim_node.core.provenance.cpu_identity).
It holds, recorded through the ROS 2 nodes (`act-eval run`, 40 control steps of Transfer Cube
pose 0, no images stored):
  portable/  numerics portable: the scripted policy, zoo/cpu_encoder_s0/best chunked and the
             same checkpoint with temporal ensembling (audited: identical on every machine);
  native/    numerics native: the two ACT arms (audited: within the rounding tolerance);
  kind.json  the CPU, both profiles' kernels here, the first demo's content hash of each task
             (act-sim demos --episodes 1 --seed 0 --config config/sim_cpu.yaml) and the
             code revision.
A kind already recorded is refused (its fixtures are evidence; delete the folder on purpose).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests/fixtures/cross_machine"
CHECKPOINT = "zoo/cpu_encoder_s0/best"
STEPS = 40


def kind_name(identity: dict) -> str:
    """A folder name for a kind of CPU: its model and vector flags, lowercase, [a-z0-9_-]."""
    model = re.sub(r"[^a-z0-9]+", "-", (identity.get("model") or "unknown-cpu").lower()).strip("-")[:48]
    return f"{model}__{'-'.join(identity.get('vector_flags') or ['no-flags'])}"


def experiment(name: str, profile: str, scripted: bool) -> dict:
    arms = ([{"name": "scripted", "policy": "scripted"}] if scripted else []) + [
        {"name": "act_chunked", "policy": "act", "execution": "chunked", "checkpoints": {0: CHECKPOINT}},
        {"name": "act_ensemble", "policy": "act", "execution": "temporal_ensemble", "checkpoints": {0: CHECKPOINT}},
    ]
    return {"name": name, "task": "transfer_cube", "pose_suite": "config/poses/transfer_cube_50.yaml",
            "pose_indices": [0], "episode_length_steps": STEPS, "sim_config": "config/sim_cpu.yaml",
            "record_images": "none", "numerics": profile, "arms": arms, "compare": ["act_chunked", "act_ensemble"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(FIXTURES), help="fixtures folder (default tests/fixtures/cross_machine)")
    args = ap.parse_args()
    from act_policy_node.core import numerics
    from act_sim_node.core.config import load_sim_config
    from act_sim_node.core.demos import generate_demos
    from act_sim_node.core.provenance import code_revision, cpu_identity

    identity = cpu_identity()
    dest = pathlib.Path(args.out) / kind_name(identity)
    if dest.exists():
        print(f"record_fixtures: {dest} exists: this kind is recorded (delete it on purpose to re-record)",
              file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        staging = tmp / dest.name
        for profile, scripted in (("portable", True), ("native", False)):
            config = tmp / f"{profile}.yaml"
            config.write_text(json.dumps(experiment(profile, profile, scripted)))
            subprocess.run(["act-eval", "run", str(config), "--bags", str(staging), "--quiet", "--no-report"],
                           check=True, cwd=ROOT)
            shutil.rmtree(staging / profile / "logs", ignore_errors=True)
        demos = {}
        for task in ("transfer_cube", "insertion"):
            manifest = generate_demos(load_sim_config(ROOT / "config/sim_cpu.yaml", {"task": task}), episodes=1,
                                      seed=0, out_dir=tmp / f"demos_{task}", workers=1, progress=False)
            demos[task] = manifest["episodes"][0]["content_hash"]
        kind = {"cpu": identity, "kernels": {p: numerics.probe(p) for p in numerics.PROFILES},
                "first_demo_content_hash": demos, "code_revision": code_revision()}
        (staging / "kind.json").write_text(json.dumps(kind, indent=1, sort_keys=True) + "\n")
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copytree(staging, dest)
    size = sum(p.stat().st_size for p in dest.rglob("*") if p.is_file())
    print(f"record_fixtures: {dest.relative_to(ROOT) if dest.is_relative_to(ROOT) else dest}: "
          f"{sum(1 for _ in dest.glob('*/*/seed*/pose*'))} bags, {size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
