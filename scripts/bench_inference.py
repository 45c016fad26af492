#!/usr/bin/env python3
"""Benchmark: one ACT model query (predict_chunk) under torch's inference options, side by side,
with how far each option's chunk is from the baseline's (0 = bit-identical).

    source env.sh && python scripts/bench_inference.py [--checkpoint zoo/cpu_encoder_s0/best] \
        [--queries 30] [--rounds 3] [--compile [MODE ...]] [--freeze]

Options (each alone, on top of the baseline: torch.no_grad, fp32, 1 intra-op thread, NCHW -
what the policy node runs): torch.inference_mode; channels_last (model and input); bf16
autocast (oneDNN; native only on a CPU with AMX / avx512_bf16); 2 intra-op threads;
torch.compile (--compile: its default mode; --compile default max-autotune: one row per mode;
--freeze: with inductor's freezing, which folds the weights into the graph as constants, on in
the process; --freeze compile-only: freezing passed to torch.compile's options only;
compiling takes 1-2 minutes a mode here). Rounds interleave the options so
that load drifts hit them alike; the figure is the median over all queries. "repeatable" says
whether every timed query of an option gave exactly its first query's chunk (an option the
audit could reproduce needs that). Inputs are a real observation (the sim's first frame and
joint positions of pose 0) so the numerics are those of an episode.
"""
import argparse
import contextlib
import pathlib
import statistics
import sys
import time

import numpy as np
import torch  # before MuJoCo (docs/known_issues.md)

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=str(ROOT / "zoo/cpu_encoder_s0/best"))
    parser.add_argument("--queries", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--compile", nargs="*", default=None, metavar="MODE",
                        help="torch.compile modes to time (none given: default)")
    parser.add_argument("--freeze", nargs="?", const="process", choices=["process", "compile-only"], default=None,
                        help="inductor freezing for --compile: on in the process (what torch_compile does), or "
                             "passed to torch.compile's options only (compile-only: the run-time read it misses)")
    args = parser.parse_args()
    import yaml

    from act_eval_orchestrator.core.inprocess import make_sim
    from act_policy_node.core.execution import ExecutionConfig
    from act_policy_node.core.inference import ActPolicy
    from act_policy_node.core.normalization import preprocess_images
    from act_sim_node.core.config import load_sim_config

    torch.set_num_threads(1)
    policy = ActPolicy(args.checkpoint, execution=ExecutionConfig(mode="temporal_ensemble"), device="cpu")
    cfg = policy.config
    sim = make_sim("transfer_cube", load_sim_config(ROOT / "config/sim_cpu.yaml"), 10)
    pose = yaml.safe_load((ROOT / "config/poses/transfer_cube_50.yaml").read_text())["poses"][0]
    obs = sim.reset(np.asarray(pose))
    q = torch.as_tensor(policy.norm.normalize_qpos(obs.qpos), dtype=torch.float32)[None]
    frames = np.stack([obs.images[c] for c in policy.camera_names])
    x = preprocess_images(frames, cfg.image_height_px, cfg.image_width_px)[None]
    model = policy.model

    def run(q_, x_, m=model, ctx=torch.no_grad, autocast=False, threads=1):
        torch.set_num_threads(threads)
        with ctx():
            with torch.autocast("cpu", dtype=torch.bfloat16) if autocast else contextlib.nullcontext():
                out = m.predict_chunk(q_, x_)
        torch.set_num_threads(1)
        return out.float()

    import copy

    model_cl = copy.deepcopy(model).to(memory_format=torch.channels_last)
    x_cl = x.contiguous(memory_format=torch.channels_last) if x.dim() == 4 else x
    options = {
        "baseline (no_grad, fp32, 1 thread)": lambda: run(q, x),
        "inference_mode": lambda: run(q, x, ctx=torch.inference_mode),
        "channels_last": lambda: run(q, x_cl, m=model_cl),
        "bf16 autocast": lambda: run(q, x, autocast=True),
        "2 intra-op threads": lambda: run(q, x, threads=2),
    }
    if args.compile is not None:
        if args.freeze == "process":
            import torch._inductor.config as inductor_config

            inductor_config.freezing = True
        options_ = {"freezing": True} if args.freeze == "compile-only" else None
        for mode in args.compile or ["default"]:
            compiled = copy.deepcopy(model)
            compiled.predict_chunk = (torch.compile(compiled.predict_chunk, options=options_) if options_
                                      else torch.compile(compiled.predict_chunk, mode=mode))
            started = time.perf_counter()
            run(q, x, m=compiled)
            suffix = {None: "", "process": " frozen", "compile-only": " frozen (compile only)"}[args.freeze]
            label = f"torch.compile {mode}{suffix}"
            print(f"{label}: first call (compiling) {time.perf_counter() - started:.1f} s", flush=True)
            options[label] = lambda m=compiled: run(q, x, m=m)
    reference = run(q, x)
    times = {name: [] for name in options}
    diffs, first, repeatable = {}, {}, dict.fromkeys(options, True)
    for name, fn in options.items():   # warm-up (oneDNN primitive creation) and numerics
        fn()
        first[name] = fn()
        diffs[name] = float((first[name] - reference).abs().max())
    for _ in range(args.rounds):
        for name, fn in options.items():
            for _ in range(args.queries // args.rounds or 1):
                started = time.perf_counter_ns()
                out = fn()
                times[name].append(time.perf_counter_ns() - started)
                repeatable[name] &= torch.equal(out, first[name])
    base = statistics.median(times["baseline (no_grad, fp32, 1 thread)"])
    import os

    print(f"model query of {args.checkpoint} ({cfg.variant}, {cfg.image_height_px}x{cfg.image_width_px}, "
          f"chunk {cfg.chunk_size_steps}); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'option':38s} {'median ms':>10s} {'vs baseline':>12s} {'max |diff| (normalized)':>24s} "
          f"{'repeatable':>11s}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:38s} {med / 1e6:10.2f} {med / base:12.3f} {diffs[name]:24.3g} "
              f"{'yes' if repeatable[name] else 'NO':>11s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
