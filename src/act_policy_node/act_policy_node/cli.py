"""`act-policy`: train ACT variants, probe their latents, describe checkpoints.

    act-policy train --config config/policy/cpu.yaml --variant encoder --data DIR --seed 0 \
        --steps 8000 --out runs/cpu_enc_s0 [--beta 0] [--free-bits 0.5] [--set key=value ...]
    act-policy probe runs/cpu_enc_s0/best --data DIR [--json probes.json]
    act-policy info runs/cpu_enc_s0/best
    act-policy export runs/cpu_enc_s0/best zoo/cpu_enc_s0/best [--dtype bfloat16] \
        [--reproduce "COMMAND" ...]

Bad input (missing file, malformed YAML, a checkpoint that does not match its config) gives a
one-line error on stderr and exit status 2, before anything is written.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import yaml

from .core.config import VARIANTS, load_config


def _device(name: str) -> str:
    import torch
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def cmd_train(args) -> int:
    from .training.trainer import Trainer

    cfg = load_config(args.config, args.set or [], variant=args.variant, seed=args.seed,
                      steps=args.steps, beta=args.beta, free_bits_nats=args.free_bits)
    trainer = Trainer(cfg, args.data, args.out, device=_device(args.device),
                      progress=not args.no_progress)
    if trainer.resuming:
        print(f"resuming {args.out} from step {trainer.step}", file=sys.stderr)
    try:
        summary = trainer.run()
    except KeyboardInterrupt:
        print(f"interrupted at step {trainer.step}; rerun the same command to resume",
              file=sys.stderr)
        return 130
    print(json.dumps(summary, indent=2))
    return 0


def _probe_batches(loaded, data_dir, which: str, per_episode: int, batch_size: int, seed: int,
                   device: str):
    from .training.dataset import ChunkDataset, EpisodeStore, fixed_items, materialize

    store = EpisodeStore(data_dir, loaded.config.camera_names)
    dataset = ChunkDataset(store, loaded.norm, loaded.config)
    ids = list(range(len(store)))
    if which != "all":
        split = loaded.meta.get("provenance", {}).get("split", {})
        ids = [i for i in split.get(f"{which}_episodes", []) if i < len(store)]
        if not ids:
            raise ValueError(f"checkpoint records no {which} episodes for --episodes {which}")
    batches = materialize(dataset, fixed_items(ids, store.lengths, per_episode, seed), batch_size)
    return [{k: (v.to(device) if hasattr(v, "to") else v) for k, v in b.items()}
            for b in batches], ids


def format_probe_table(res: dict) -> str:
    def fmt(v, spec="{:.4f}"):
        return "n/a" if v is None else spec.format(v)

    rows = [("variant", res["variant"]), ("inputs", str(res["n_inputs"])),
            ("z source", res["z_source"]),
            ("active units", "n/a" if res["active_units"] is None
             else f"{res['active_units']} / {res['latent_dim']}"),
            ("KL (nats)", fmt(res["kl_nats"])),
            ("MAE z=0", fmt(res["mae_zero"])), ("MAE z sample", fmt(res["mae_sample"])),
            ("MAE z shuffled", fmt(res["mae_shuffle"])),
            ("z-advantage (%)", fmt(res["z_advantage_pct"], "{:+.2f}")),
            ("shuffle advantage (%)", fmt(res["shuffle_advantage_pct"], "{:+.2f}"))]
    pc = res.get("planted_choice")
    if pc:
        rows.append(("choice probe accuracy", fmt(pc.get("accuracy"), "{:.3f}")))
        rows.append(("choice probe chance", fmt(pc.get("chance"), "{:.3f}")))
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def cmd_probe(args) -> int:
    import torch

    from .core.checkpoint import load_checkpoint
    from .core.probes import run_probes

    device = _device(args.device)
    loaded = load_checkpoint(args.checkpoint, device=device)
    if args.json and Path(args.json).is_dir():
        raise ValueError(f"--json {args.json} is a directory")
    batches, ids = _probe_batches(loaded, args.data, args.episodes, args.starts_per_episode,
                                  args.batch_size, args.seed, device)
    with torch.no_grad():
        res = run_probes(loaded.model, batches, seed=args.seed)
    res.update({"checkpoint": str(loaded.weights_path), "checkpoint_sha256": loaded.sha256,
                "data_dir": str(args.data), "episodes": ids,
                "starts_per_episode": args.starts_per_episode, "seed": args.seed})
    print(format_probe_table(res))
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps(res, indent=2))
        os.replace(tmp, out)
    return 0


def cmd_info(args) -> int:
    from .core.checkpoint import load_checkpoint
    from .core.model import count_parameters

    loaded = load_checkpoint(args.checkpoint)
    prov = loaded.meta.get("provenance", {})
    info = {"checkpoint": str(loaded.weights_path), "sha256": loaded.sha256,
            "variant": loaded.config.variant, "parameters": count_parameters(loaded.model),
            "encoder_parameters": (count_parameters(loaded.model.vae_encoder)
                                   if loaded.model.has_encoder else 0),
            "step": prov.get("step"), "seed": prov.get("seed"),
            "dataset_hash": prov.get("dataset_hash"), "code_revision": prov.get("code_revision"),
            "losses": prov.get("losses"), "best_val": prov.get("best_val"),
            "stored_as": loaded.meta.get("export", {}).get("weights_dtype", "float32"),
            "config": loaded.config.to_dict()}
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        for k, v in info.items():
            if k != "config":
                print(f"{k:<20} {v}")
        print("config:")
        for k, v in info["config"].items():
            print(f"  {k:<24} {v}")
    return 0


def cmd_export(args) -> int:
    from .core.checkpoint import checkpoint_sha256, export_checkpoint

    weights = export_checkpoint(args.checkpoint, args.out, args.dtype, args.reproduce)
    print(f"{weights} ({weights.stat().st_size / 2**20:.1f} MiB, {args.dtype} parameters) "
          f"sha256 {checkpoint_sha256(args.out)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="act-policy", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train an ACT variant on a directory of HDF5 episodes")
    t.add_argument("--config", required=True, help="preset YAML, e.g. config/policy/cpu.yaml")
    t.add_argument("--variant", choices=VARIANTS)
    t.add_argument("--data", required=True, help="dataset directory (episode_<i>.hdf5)")
    t.add_argument("--seed", type=int)
    t.add_argument("--steps", type=int)
    t.add_argument("--out", required=True, help="run directory (resumed if it holds 'last')")
    t.add_argument("--beta", type=float, help="KL weight (encoder variant)")
    t.add_argument("--free-bits", type=float, help="per-dimension KL allowance in nats")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config field")
    t.add_argument("--device", default="auto", help="cpu, cuda, cuda:0 or auto")
    t.add_argument("--threads", type=int, help="torch CPU threads")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    pr = sub.add_parser("probe", help="latent probes of a checkpoint on a dataset")
    pr.add_argument("checkpoint", help="checkpoint stem, .safetensors or .json")
    pr.add_argument("--data", required=True)
    pr.add_argument("--json", help="write the results here as JSON")
    pr.add_argument("--episodes", choices=("all", "train", "val"), default="all",
                    help="probe every episode, or the checkpoint's train/val split")
    pr.add_argument("--starts-per-episode", type=int, default=8)
    pr.add_argument("--batch-size", type=int, default=16)
    pr.add_argument("--seed", type=int, default=0, help="start steps and latent sampling")
    pr.add_argument("--device", default="cpu")
    pr.add_argument("--threads", type=int)
    pr.set_defaults(func=cmd_probe)

    i = sub.add_parser("info", help="config, variant, parameter count and sha256 of a checkpoint")
    i.add_argument("checkpoint")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.add_argument("--threads", type=int)
    i.set_defaults(func=cmd_info)

    e = sub.add_parser("export", help="copy a checkpoint with its parameters stored in a "
                                      "smaller float type (for the committed zoo)")
    e.add_argument("checkpoint")
    e.add_argument("out", help="new checkpoint stem (must not exist)")
    e.add_argument("--dtype", choices=("bfloat16", "float16", "float32"), default="bfloat16")
    e.add_argument("--reproduce", action="append", metavar="COMMAND",
                   help="a command that reproduces the source checkpoint (repeatable)")
    e.set_defaults(func=cmd_export)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, "threads", None):
            import torch
            torch.set_num_threads(args.threads)
        return args.func(args)
    except (FileNotFoundError, ValueError, OSError, KeyError, yaml.YAMLError) as exc:
        msg = " ".join(str(exc).split()) or type(exc).__name__
        print(f"act-policy: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
