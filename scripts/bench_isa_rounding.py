#!/usr/bin/env python3
"""How far one policy query moves between torch CPU capabilities on this machine.

Float32 kernels dispatch on the instruction set, so a checkpoint's actions on the same
observation differ in the last bits between kinds of CPU (docs/evaluation.md, Determinism). On
one machine the same effect shows by lowering torch's dispatch with ATEN_CPU_CAPABILITY. Each
capability runs in a fresh process (torch reads the variable once, at import): the observation
is the reset state of pose 0 of the task's 50-pose suite, rendered by the cpu sim config, and
the robot's start qpos. Prints the machine, each capability's first action and the largest
|difference| of the (chunk, 14) action chunks against the machine's own default.

    source env.sh
    python scripts/bench_isa_rounding.py zoo/cpu_insertion_encoder_s0/final --task insertion
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def query(checkpoint: str, task: str, out: Path) -> None:
    """One chunk of `checkpoint` on the reset observation of pose 0, saved to `out` (.npy)."""
    import torch

    from act_eval_orchestrator.core.pose_suite import load_pose_suite
    from act_policy_node.core.inference import ActPolicy
    from act_sim_node.core.config import load_sim_config
    from act_sim_node.core.sim import AlohaSim

    torch.set_num_threads(1)
    pose = load_pose_suite(ROOT / f"config/poses/{task}_50.yaml", expected_task=task)["poses"][0]
    sim = AlohaSim(load_sim_config(ROOT / "config/sim_cpu.yaml", {"task": task}))
    obs = sim.reset(pose)
    chunk = ActPolicy(checkpoint).predict_chunk(obs.qpos, obs.images)
    np.save(out, chunk)
    print(json.dumps({"capability": torch.backends.cpu.get_cpu_capability()}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--task", default="transfer_cube")
    ap.add_argument("--capabilities", nargs="+", default=["", "default"],
                    help="ATEN_CPU_CAPABILITY values ('' = torch's own choice here)")
    ap.add_argument("--_query", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._query:
        query(args.checkpoint, args.task, Path(args._query))
        return 0
    from act_policy_node.core.host import host_cpu

    print(f"machine: {json.dumps(host_cpu())}")
    chunks = {}
    with tempfile.TemporaryDirectory() as tmp:
        for cap in args.capabilities:
            env = dict(os.environ)
            env.pop("ATEN_CPU_CAPABILITY", None)
            if cap:
                env["ATEN_CPU_CAPABILITY"] = cap
            out = Path(tmp) / f"chunk_{cap or 'own'}.npy"
            done = subprocess.run([sys.executable, __file__, args.checkpoint, "--task", args.task,
                                   "--_query", str(out)], env=env, capture_output=True, text=True)
            if done.returncode != 0:
                print(f"bench_isa_rounding: capability {cap or 'own'!r}: {done.stderr.strip().splitlines()[-1]}",
                      file=sys.stderr)
                return 2
            used = json.loads(done.stdout.strip().splitlines()[-1])["capability"]
            chunks[used] = np.load(out)
    reference_name, reference = next(iter(chunks.items()))
    for name, chunk in chunks.items():
        print(f"{name:>8}: first action {np.array2string(chunk[0, :4], precision=8)} ...  "
              f"max |diff| vs {reference_name}: {np.abs(chunk - reference).max():.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
