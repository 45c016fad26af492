#!/usr/bin/env python3
"""Training step time of ACT `encoder` vs `no_encoder`, both presets, side by side.

Random inputs (no dataset needed): each measured step is forward (with the preset's
autocast/channels_last), L1 (+ beta*KL), backward and AdamW step, exactly as the trainer.
Steps of the two variants are interleaved so that background load hits both alike; the
median step time is reported. Also prints parameter counts with and without the encoder.

    .venv/bin/python scripts/bench_policy_train.py                      # cpu + paper, batch 8
    .venv/bin/python scripts/bench_policy_train.py --presets cpu --steps 20 --threads 2
    .venv/bin/python scripts/bench_policy_train.py --device cuda --paper-steps 20
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src/act_policy_node"))

import torch  # noqa: E402

from act_policy_node.core.config import load_config  # noqa: E402
from act_policy_node.core.model import ACT, count_parameters, loss_terms  # noqa: E402
from act_policy_node.training.trainer import build_optimizer  # noqa: E402


def random_batch(cfg, batch: int, device, gen):
    K, C = cfg.chunk_size_steps, len(cfg.camera_names)
    qpos = torch.randn(batch, cfg.state_dim, generator=gen).to(device)
    image = torch.randn(batch, C, 3, cfg.image_height_px, cfg.image_width_px, generator=gen)
    action = torch.randn(batch, K, cfg.action_dim, generator=gen).to(device)
    is_pad = torch.zeros(batch, K, dtype=torch.bool)
    is_pad[: batch // 2, K // 2:] = True  # some chunks run past the episode end
    return qpos, image.to(device), action, is_pad.to(device)


def make_stepper(cfg, device):
    torch.manual_seed(0)
    model = ACT(cfg).to(device).train()
    opt = build_optimizer(model, cfg)

    def step(batch):
        qpos, image, action, is_pad = batch
        with torch.autocast(device_type=device.type, dtype=torch.bfloat16,
                            enabled=cfg.bf16_autocast):
            a_hat, mu, logvar = model(qpos, image, action, is_pad)
        loss = loss_terms(cfg, a_hat, action, is_pad, mu, logvar)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    return model, step


def bench_preset(name, overrides, batch, steps, warmup, device):
    base = load_config(ROOT / f"config/policy/{name}.yaml", overrides, batch_size=batch)
    gen = torch.Generator().manual_seed(0)
    data = random_batch(base, batch, device, gen)
    runs = {}
    for variant in ("encoder", "no_encoder"):
        cfg = base.replace(variant=variant)
        model, step = make_stepper(cfg, device)
        runs[variant] = {"step": step, "times": [], "params": count_parameters(model),
                         "encoder_params": (count_parameters(model.vae_encoder)
                                            if model.has_encoder else 0)}
    for _ in range(warmup):
        for r in runs.values():
            r["step"](data)
    for _ in range(steps):
        for r in runs.values():
            t0 = time.perf_counter()
            r["step"](data)
            r["times"].append(time.perf_counter() - t0)
    out = {"preset": name, "image": [base.image_height_px, base.image_width_px],
           "hidden_dim": base.hidden_dim, "batch": batch, "bf16_autocast": base.bf16_autocast,
           "channels_last": base.channels_last, "steps": steps, "warmup": warmup}
    for variant, r in runs.items():
        ms = 1000 * statistics.median(r["times"])
        out[variant] = {"ms_per_step": ms, "steps_per_s": 1000 / ms,
                        "ms_all": [round(1000 * t, 1) for t in r["times"]],
                        "parameters": r["params"], "encoder_parameters": r["encoder_params"]}
    out["speedup_no_encoder"] = out["encoder"]["ms_per_step"] / out["no_encoder"]["ms_per_step"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    presets = sorted(f.stem for f in (ROOT / "config/policy").glob("*.yaml"))   # cpu, paper
    p.add_argument("--presets", nargs="+", default=presets, choices=presets)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--steps", type=int, default=10, help="timed steps per variant, cpu preset")
    p.add_argument("--paper-steps", type=int, default=2, help="timed steps per variant, paper")
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override applied to every preset (e.g. bf16_autocast=false)")
    p.add_argument("--json", help="also write the results here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(f"torch {torch.__version__}, device {device}, threads {torch.get_num_threads()}, "
          f"batch {args.batch}", flush=True)
    results = []
    for name in args.presets:
        steps = args.steps if name == "cpu" else args.paper_steps
        warmup = args.warmup if name == "cpu" else min(args.warmup, 1)
        r = bench_preset(name, args.set, args.batch, steps, warmup, device)
        results.append(r)
        h, w = r["image"]
        print(f"\n[{name}] {h}x{w}, width {r['hidden_dim']}, bf16 {r['bf16_autocast']}, "
              f"channels_last {r['channels_last']}, {steps} timed steps (median)")
        for v in ("encoder", "no_encoder"):
            x = r[v]
            print(f"  {v:<11} {x['ms_per_step']:9.1f} ms/step  {x['steps_per_s']:7.3f} steps/s  "
                  f"params {x['parameters'] / 1e6:7.3f} M")
        print(f"  encoder params {r['encoder']['encoder_parameters'] / 1e6:.3f} M; "
              f"no_encoder is {r['speedup_no_encoder']:.2f}x faster per step", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
