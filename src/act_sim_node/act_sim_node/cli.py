"""`act-sim`: the simulation package's command line.

    act-sim demos --task transfer_cube --episodes 50 --seed 0 --out data/transfer_cube
    act-sim inspect data/transfer_cube
    act-sim sample-poses --task insertion --count 3 --seed 0
    act-sim export-lerobot data/transfer_cube --out data/transfer_cube_lerobot

Errors (bad config, existing output, unknown task) print one line and exit with status 2.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys

from .core import safe_files

DEFAULT_CONFIG = "config/sim_cpu.yaml"


def _default_config_path() -> pathlib.Path:
    root = pathlib.Path(os.environ.get("ACT_HARNESS_ROOT", "."))
    return root / DEFAULT_CONFIG


def _cmd_demos(args) -> int:
    from .core.config import load_sim_config, parse_overrides
    from .core.demos import generate_demos

    overrides = parse_overrides(args.set)
    overrides["task"] = args.task
    config = load_sim_config(args.config or _default_config_path(), overrides)
    manifest = generate_demos(config, args.episodes, args.seed, args.out,
                              planted_choice=args.planted_choice, workers=args.workers,
                              max_attempts=args.max_attempts, compression_level=args.compression,
                              progress=not args.quiet)
    print(f"{config.task}: kept {manifest['kept']} of {manifest['attempts']} attempts "
          f"({100 * manifest['keep_rate']:.1f}%) in {manifest['wall_time_s']} s -> {args.out}")
    _print_dataset_summary(pathlib.Path(args.out))
    return 0


def _print_dataset_summary(folder: pathlib.Path) -> None:
    import h5py

    manifest = safe_files.read_json(folder / "manifest.json", ValueError)   # bounded: one line
    files = [folder / e["file"] for e in manifest["episodes"]]
    size_mb = sum(f.stat().st_size for f in files) / 1e6
    print(f"  dataset {folder}: {len(files)} episodes, task {manifest['task']}, "
          f"{manifest['episode_length_steps']} steps each, {size_mb:.1f} MB, "
          f"content hash {manifest['content_hash'][:16]}")
    host = manifest.get("host")
    if isinstance(host, dict):   # recorded since the demos were found to differ across CPU kinds
        model, flags = host.get("model"), host.get("vector_flags")
        flags = flags if isinstance(flags, list) and all(isinstance(f, str) for f in flags) else []
        print(f"  made on {model[:80] if isinstance(model, str) and model else 'an unnamed CPU'} "
              f"({' '.join(flags)[:200] or 'flags unknown'})")
    if files:
        with h5py.File(files[0], "r") as f:
            def show(name, obj):
                if isinstance(obj, h5py.Dataset):
                    print(f"    /{name}: {obj.shape} {obj.dtype}")
            f.visititems(show)
    if manifest.get("planted_choice"):
        highs = sum(e.get("planted_choice", 0) for e in manifest["episodes"])
        print(f"  planted choice: {highs} high / {len(files) - highs} low handovers")


def _cmd_inspect(args) -> int:
    folder = pathlib.Path(args.dataset)
    if not (folder / "manifest.json").is_file():
        raise FileNotFoundError(f"{folder}: no manifest.json (not a dataset made by act-sim demos)")
    try:
        _print_dataset_summary(folder)
    except (KeyError, TypeError, AttributeError, IndexError) as exc:   # a manifest of another shape
        raise ValueError(f"{folder / 'manifest.json'}: not an act-sim demos manifest "
                         f"({type(exc).__name__}: {str(exc)[:80]})") from None
    return 0


def _cmd_sample_poses(args) -> int:
    from .core.poses import sample_initial_poses

    for pose in sample_initial_poses(args.task, args.count, args.seed):
        print(json.dumps([round(float(v), 6) for v in pose]))
    return 0


def _cmd_export_lerobot(args) -> int:
    from .core.lerobot_export import export_lerobot

    summary = export_lerobot(args.dataset, args.out, python=args.lerobot_python,
                             repo_id=args.repo_id, progress=not args.quiet)
    print(f"exported {summary['episodes']} episodes, {summary['frames']} frames at "
          f"{summary['fps']} fps, cameras {summary['cameras']} {summary['image_hw']}, with LeRobot "
          f"{summary['lerobot_version']} -> {summary['out']}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .core.tasks import planted_choice_tasks, task_names   # the registry; imports no mujoco

    parser = argparse.ArgumentParser(prog="act-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    demos = sub.add_parser("demos", help="generate scripted demonstrations (HDF5, original ACT layout)")
    demos.add_argument("--task", required=True, choices=task_names())
    demos.add_argument("--episodes", type=int, required=True, help="successful episodes to keep")
    demos.add_argument("--seed", type=int, required=True)
    demos.add_argument("--out", required=True, help="new dataset folder (must not exist or be empty)")
    demos.add_argument("--config", help=f"sim config YAML (default {DEFAULT_CONFIG})")
    demos.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a sim config field, e.g. --set image_height_px=240")
    demos.add_argument("--planted-choice", action="store_true",
                       help=f"{'/'.join(planted_choice_tasks())}: a seeded coin flip picks a high or "
                            "low handover per episode")
    demos.add_argument("--workers", type=int, default=2)
    demos.add_argument("--max-attempts", type=int, default=None)
    demos.add_argument("--compression", type=int, default=1, help="gzip level for images (0 = none)")
    demos.add_argument("--quiet", action="store_true", help="no progress bar")
    demos.set_defaults(func=_cmd_demos)

    inspect = sub.add_parser("inspect", help="summarise a dataset folder")
    inspect.add_argument("dataset")
    inspect.set_defaults(func=_cmd_inspect)

    poses = sub.add_parser("sample-poses", help="print initial poses drawn from the task's ranges")
    poses.add_argument("--task", required=True, choices=task_names())
    poses.add_argument("--count", type=int, default=1)
    poses.add_argument("--seed", type=int, required=True)
    poses.set_defaults(func=_cmd_sample_poses)
    export = sub.add_parser("export-lerobot", help="write a demos folder as a LeRobotDataset "
                            "(LeRobot's own writer, run in ACT_LEROBOT_PYTHON; docs/lerobot.md)")
    export.add_argument("dataset", help="a folder made by `act-sim demos`")
    export.add_argument("--out", required=True, help="new dataset folder (must not exist or be empty)")
    export.add_argument("--repo-id", help="the dataset's repo_id (default act-harness/<task>)")
    export.add_argument("--lerobot-python", help="LeRobot's Python (default $ACT_LEROBOT_PYTHON)")
    export.add_argument("--quiet", action="store_true", help="no progress bar")
    export.set_defaults(func=_cmd_export_lerobot)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError, OSError) as exc:
        print(f"act-sim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("act-sim: interrupted; nothing partial was left in the output folder", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
