#!/usr/bin/env python3
"""Benchmark: one ACT model query under each numerics profile (portable, native), side by side.

A profile is fixed when torch loads (act_policy_node/core/numerics.py), so every (profile,
round) is a fresh process; rounds interleave the profiles so that load drifts hit them alike.
Each process loads the model, warms up, times `--queries` queries of one real observation
(pose 0's reset frame and joints, 1 intra-op thread: what the policy node runs) and saves its
chunk. Prints the machine, then per model and profile the median and IQR of the query time
over all rounds, the ratio to native, the kernels the process reported, and the largest
|difference| of the chunk from native's (normalized units).

    source env.sh
    python scripts/bench_numerics.py [--rounds 3] [--queries 20] [--models zoo paper] [--pins]

--pins adds two rows that are not profiles, to show which pin costs what: torch's and
oneDNN's AVX2 pins alone ("torch+onednn"), and MKL's COMPATIBLE branch alone ("mkl").

Models: `zoo` = zoo/cpu_encoder_s0/best (the cpu preset, 120x160); `paper` = an untrained
model of config/policy/paper.yaml (ResNet18 on 480x640, hidden 512; its weights from seed 0).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: --pins: subsets of the portable profile's variables, each run on top of native.
PINS = {"torch+onednn": ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA"), "mkl": ("MKL_CBWR",)}


def query_process(model: str, profile: str, queries: int, out: Path) -> None:
    """In a fresh process: apply `profile`, time `queries` queries of `model`, save the chunk."""
    from act_policy_node.core import numerics

    numerics.apply("native" if profile in PINS else profile)
    for name in PINS.get(profile, ()):          # one subset of the portable pins
        os.environ[name] = numerics.PORTABLE_ENVIRONMENT[name]
    import time

    import torch

    from act_policy_node.core.config import load_config
    from act_policy_node.core.inference import ActPolicy
    from act_policy_node.core.model import ACT
    from act_policy_node.core.normalization import preprocess_images
    from act_sim_node.core.config import load_sim_config   # MuJoCo after torchvision (docs/known_issues.md)
    from act_sim_node.core.sim import AlohaSim

    torch.set_num_threads(1)
    torch.manual_seed(0)
    if model == "zoo":
        policy = ActPolicy(str(ROOT / "zoo/cpu_encoder_s0/best"))
        net, cfg = policy.model, policy.config
    else:
        cfg = load_config(ROOT / "config/policy/paper.yaml")
        net = ACT(cfg).eval()
    sim_cfg = load_sim_config(ROOT / "config/sim_cpu.yaml", {
        "task": "transfer_cube", "image_height_px": cfg.image_height_px, "image_width_px": cfg.image_width_px})
    import yaml

    pose = yaml.safe_load((ROOT / "config/poses/transfer_cube_50.yaml").read_text())["poses"][0]
    sim = AlohaSim(sim_cfg)
    obs = sim.reset(np.asarray(pose))
    sim.close()
    qpos = torch.as_tensor(obs.qpos, dtype=torch.float32)[None]
    frames = np.stack([obs.images[c] for c in cfg.camera_names])
    images = preprocess_images(frames, cfg.image_height_px, cfg.image_width_px)[None]
    times = []
    with torch.no_grad():
        for i in range(queries + 2):           # two warm-up queries (oneDNN primitive creation)
            started = time.perf_counter_ns()
            chunk = net.predict_chunk(qpos, images)
            if i >= 2:
                times.append(time.perf_counter_ns() - started)
    np.save(out, chunk.float().numpy())
    print(json.dumps({"times_ns": times,
                      "kernels": numerics.kernels() if profile in PINS else numerics.check(profile)}))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--queries", type=int, default=20)
    ap.add_argument("--models", nargs="+", default=["zoo", "paper"], choices=["zoo", "paper"])
    ap.add_argument("--pins", action="store_true", help="also time each subset of the portable pins")
    ap.add_argument("--_query", nargs=3, metavar=("MODEL", "PROFILE", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args._query:
        query_process(args._query[0], args._query[1], args.queries, Path(args._query[2]))
        return 0
    from act_policy_node.core.numerics import PROFILES

    variants = PROFILES + (tuple(PINS) if args.pins else ())
    from act_sim_node.core.provenance import cpu_identity

    print(f"machine: {json.dumps(cpu_identity())}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'model':6s} {'profile':12s} {'median ms':>10s} {'IQR ms':>13s} {'vs native':>10s} "
          f"{'max |diff| vs native':>21s}  kernels")
    with tempfile.TemporaryDirectory() as tmp:
        for model in args.models:
            times = {p: [] for p in variants}
            chunks, kernels = {}, {}
            for r in range(args.rounds):
                for profile in variants:
                    out = Path(tmp) / f"{model}_{profile}_{r}.npy"
                    done = subprocess.run([sys.executable, __file__, "--queries", str(args.queries),
                                           "--_query", model, profile, str(out)],
                                          capture_output=True, text=True)
                    if done.returncode != 0:
                        print(f"bench_numerics: {model} {profile}: {(done.stderr.strip().splitlines() or ['?'])[-1]}",
                              file=sys.stderr)
                        return 2
                    result = json.loads(done.stdout.strip().splitlines()[-1])
                    times[profile] += result["times_ns"]
                    kernels[profile] = result["kernels"]
                    chunk = np.load(out)
                    if profile in chunks and not np.array_equal(chunks[profile], chunk):
                        print(f"bench_numerics: {model} {profile}: round {r} gave another chunk", file=sys.stderr)
                    chunks.setdefault(profile, chunk)
            base = statistics.median(times["native"])
            for profile in variants:
                q1, med, q3 = np.percentile(np.asarray(times[profile]) / 1e6, [25, 50, 75])
                k = kernels[profile]
                print(f"{model:6s} {profile:12s} {med:10.2f} {q1:6.2f}-{q3:6.2f} {med * 1e6 / base:10.3f} "
                      f"{float(np.abs(chunks[profile] - chunks['native']).max()):21.3g}  "
                      f"torch {k['torch_cpu_capability']}, oneDNN {k['onednn_isa']}, MKL CNR {k['mkl_cnr']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
