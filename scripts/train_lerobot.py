#!/usr/bin/env python3
"""Train LeRobot's ACT with LeRobot's own trainer (`lerobot-train`, LeRobot 0.6.1 in
ACT_LEROBOT_PYTHON) on a dataset made by `act-sim export-lerobot`, at the size of one of our
policy presets (default config/policy/cpu.yaml). Resumable: rerun the same command and it
continues from the run's last checkpoint (LeRobot's --resume); a finished run is left alone.

    source env.sh
    act-sim export-lerobot data/transfer_cube_50 --out data/transfer_cube_50_lerobot
    python scripts/train_lerobot.py --dataset data/transfer_cube_50_lerobot \
        --variant encoder --seed 0 --out runs/lerobot/cpu_encoder_s0
    # -> runs/lerobot/cpu_encoder_s0/checkpoints/last/pretrained_model, which
    #    `ros2 run act_policy_node policy -p checkpoint:=<that folder>` serves.

Our preset's fields map onto LeRobot's ACTConfig / TrainPipelineConfig as MAPPED below; the
ones LeRobot cannot match are listed in UNMATCHED (printed at start; docs/lerobot.md).
`--set field=value` overrides preset fields (as `act-policy train --set`), e.g. for a smoke run.
Exit 2 with one line for a bad dataset, preset or output folder.

Same demonstrations as ours: a new run compares the export's source content hash
(meta/act_harness.json, written by `act-sim export-lerobot`) with the training data of our zoo's
runs of the same task (their sidecars' dataset_hash, under --zoo) and refuses (exit 2) when it is
none of them, unless --allow-other-data: the scripted demos of one command differ between kinds
of CPU (docs/evaluation.md, Determinism), and LeRobot trained on other demos than ours would
mix the implementation with the data in the comparison.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("act_policy_node", "act_sim_node"):
    sys.path.insert(0, str(ROOT / "src" / pkg))

#: our PolicyConfig field -> LeRobot `lerobot-train` flag (same meaning, same value).
MAPPED = {
    "chunk_size_steps": "policy.chunk_size", "hidden_dim": "policy.dim_model",
    "n_heads": "policy.n_heads", "ff_dim": "policy.dim_feedforward",
    "enc_layers": "policy.n_encoder_layers", "dec_layers": "policy.n_decoder_layers",
    "vae_enc_layers": "policy.n_vae_encoder_layers", "latent_dim": "policy.latent_dim",
    "dropout": "policy.dropout", "beta": "policy.kl_weight", "backbone": "policy.vision_backbone",
    "lr": "policy.optimizer_lr", "lr_backbone": "policy.optimizer_lr_backbone",
    "weight_decay": "policy.optimizer_weight_decay", "batch_size": "batch_size",
    "steps": "steps", "checkpoint_every_steps": "save_freq", "num_workers": "num_workers",
}
#: our fields LeRobot's ACT / trainer has no equivalent for (what LeRobot does instead).
UNMATCHED = {
    "backbone_norm": "LeRobot always uses FrozenBatchNorm2d; from scratch it stays at its "
                     "initial statistics (ours: trainable BatchNorm when from scratch)",
    "l1_normalization": "LeRobot averages the L1 over non-padded entries (ours 'original')",
    "free_bits_nats": "no free bits in LeRobot (ours 0: no difference at this preset)",
    "bf16_autocast": "LeRobot's use_amp is off (fp32 training; ours bf16 autocast on this CPU)",
    "channels_last": "not a LeRobot option (a speed setting only)",
    "split/train_fraction/split_seed": "LeRobot trains on every episode, no validation split",
    "val_every_steps/val_starts_per_episode": "no validation loss, so no best-validation "
                                              "checkpoint: evaluate `last` (ours: `best`)",
    "deterministic": "LeRobot seeds torch/numpy/random (seed) but has no deterministic mode on CPU",
    "image normalization": "LeRobot: the dataset's per-channel mean/std (ours: ImageNet's)",
    "sampling": "LeRobot draws frames uniformly with the chunk padded past the episode end "
                "(ours: the original's random start per episode)",
}


def lerobot_args(cfg, variant: str, dataset: Path, out: Path, seed: int) -> list:
    """`lerobot-train` arguments for PolicyConfig `cfg`."""
    args = [f"--dataset.repo_id=act-harness/{dataset.name}", f"--dataset.root={dataset}",
            "--policy.type=act", f"--policy.use_vae={str(variant == 'encoder').lower()}",
            f"--policy.n_action_steps={cfg.chunk_size_steps}",
            f"--policy.pretrained_backbone_weights={cfg.backbone_weights or 'null'}",
            f"--policy.device={os.environ.get('LEROBOT_DEVICE', 'cpu')}", "--policy.push_to_hub=false",
            f"--seed={seed}", f"--log_freq={cfg.val_every_steps}", "--wandb.enable=false",
            f"--output_dir={out}"]
    for ours, theirs in MAPPED.items():
        args.append(f"--{theirs}={getattr(cfg, ours)}")
    return args


def zoo_training_data(zoo: Path, task: str) -> dict:
    """{dataset content hash: [zoo run names trained on it]} over our zoo's checkpoint sidecars
    (zoo/<name>/{best,final}.json) of `task`; unreadable sidecars are skipped."""
    from zoo_readme import SELECTIONS, checkpoint_task

    found: dict = {}
    for sidecar in sorted(p for which in SELECTIONS for p in zoo.glob(f"*/{which}.json")):
        try:
            meta = json.loads(sidecar.read_text())
            prov, reproduce = meta["provenance"], meta.get("export", {}).get("reproduce", [])
            digest = prov["dataset_hash"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if isinstance(digest, str) and checkpoint_task(prov, reproduce) == task:
            names = found.setdefault(digest, [])
            if sidecar.parent.name not in names:
                names.append(sidecar.parent.name)
    return found


def check_same_data(dataset: Path, zoo: Path, allow_other: bool) -> str | None:
    """None when the export's demonstrations are those our zoo's runs of its task trained on;
    else a note to print. Raises ValueError (one line) when they are not and not `allow_other`."""
    prov_path = dataset / "meta" / "act_harness.json"
    try:
        prov = json.loads(prov_path.read_text())
        source_hash, task = prov["source_content_hash"], prov["task"]
    except FileNotFoundError:
        return (f"{dataset} has no meta/act_harness.json (not from `act-sim export-lerobot`): "
                "which demonstrations it holds is unknown, so they are not compared with our zoo's")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{prov_path}: unreadable ({exc})") from None
    if not isinstance(source_hash, str):
        return (f"{prov_path} names no content hash of its source demonstrations, so they are not "
                "compared with our zoo's")
    zoo_data = zoo_training_data(zoo, task) if isinstance(task, str) else {}
    if not zoo_data:
        return f"our zoo ({zoo}) has no {task} runs to compare these demonstrations with"
    if source_hash in zoo_data:
        return None
    host = prov.get("demos_host") if isinstance(prov.get("demos_host"), dict) else {}
    theirs = ", ".join(f"{h[:12]} ({' '.join(names)})" for h, names in sorted(zoo_data.items()))
    what = (f"{dataset} holds demonstrations with content hash {source_hash[:12]} (made on "
            f"{host.get('model') or 'an unrecorded CPU'}), our zoo's {task} runs trained on {theirs}")
    if not allow_other:
        raise ValueError(f"{what}: the two implementations would learn from different demos; make "
                         "them on the kind of CPU that made the zoo's (docs/evaluation.md, "
                         "Determinism), or pass --allow-other-data")
    return f"{what}; training on them anyway (--allow-other-data)"


def check_dataset(dataset: Path, cfg) -> None:
    info_path = dataset / "meta" / "info.json"
    if not info_path.is_file():
        raise ValueError(f"{dataset}: no meta/info.json (not a LeRobot dataset; make one with "
                         "`act-sim export-lerobot`)")
    features = json.loads(info_path.read_text()).get("features", {})
    cams = sorted(k.removeprefix("observation.images.") for k in features
                  if k.startswith("observation.images."))
    if cams != sorted(cfg.camera_names):
        raise ValueError(f"{dataset}: cameras {cams}, the preset trains on {sorted(cfg.camera_names)}")
    for cam in cams:
        h, w = features[f"observation.images.{cam}"]["shape"][:2]
        if (h, w) != (cfg.image_height_px, cfg.image_width_px):
            raise ValueError(f"{dataset}: {cam} images are {h}x{w}, the preset trains on "
                             f"{cfg.image_height_px}x{cfg.image_width_px} (LeRobot does not resize)")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", required=True, help="a LeRobotDataset folder (act-sim export-lerobot)")
    parser.add_argument("--out", required=True, help="the run folder (LeRobot's output_dir)")
    parser.add_argument("--config", default=str(ROOT / "config/policy/cpu.yaml"))
    parser.add_argument("--variant", choices=("encoder", "no_encoder"), default="encoder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--lerobot-python", default=os.environ.get("ACT_LEROBOT_PYTHON", ""))
    parser.add_argument("--zoo", default=str(ROOT / "zoo"),
                        help="our zoo, whose training data the dataset must match (default: zoo/)")
    parser.add_argument("--allow-other-data", action="store_true",
                        help="train on demonstrations other than our zoo's (a note says so)")
    args = parser.parse_args(argv)
    from act_policy_node.core.config import load_config

    try:
        cfg = load_config(args.config, args.set)
        dataset, out = Path(args.dataset).resolve(), Path(args.out).resolve()
        check_dataset(dataset, cfg)
        if not args.lerobot_python or not Path(args.lerobot_python).is_file():
            raise ValueError(f"needs LeRobot's Python: ACT_LEROBOT_PYTHON={args.lerobot_python!r} "
                             "(run scripts/setup_env.sh, then `source env.sh`)")
    except (ValueError, OSError) as exc:
        print(f"train_lerobot: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    last = out / "checkpoints" / "last" / "pretrained_model"
    step_file = out / "checkpoints" / "last" / "training_state" / "training_step.json"
    if step_file.is_file() and json.loads(step_file.read_text()).get("step", 0) >= cfg.steps:
        print(f"train_lerobot: {out} has finished {cfg.steps} steps; checkpoint {last}")
        return 0
    if last.is_dir():
        cmd = ["--resume=true", f"--config_path={last / 'train_config.json'}", f"--steps={cfg.steps}"]
        print(f"train_lerobot: resuming {out} from {last}")
    elif out.exists():
        print(f"train_lerobot: error: {out} exists but holds no LeRobot checkpoint to resume",
              file=sys.stderr)
        return 2
    else:
        try:
            note = check_same_data(dataset, Path(args.zoo), args.allow_other_data)
        except ValueError as exc:
            print(f"train_lerobot: error: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        print(f"train_lerobot: note: {note}" if note else
              "train_lerobot: the dataset's demonstrations are those our zoo trained on")
        cmd = lerobot_args(cfg, args.variant, dataset, out, args.seed)
        print("train_lerobot: settings LeRobot cannot match (docs/lerobot.md):")
        for field, why in UNMATCHED.items():
            print(f"  {field}: {why}")
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
    env.setdefault("HF_HUB_OFFLINE", "1")
    full = [args.lerobot_python, "-m", "lerobot.scripts.lerobot_train", *cmd]
    print("train_lerobot: " + " ".join(full), flush=True)
    rc = subprocess.call(full, env=env)
    if rc == 0:
        print(f"train_lerobot: done; checkpoint {last}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
