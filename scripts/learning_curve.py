#!/usr/bin/env python3
"""Learning curve of one training run: every periodic checkpoint (step_NNNNNN), `best` and
`final` of RUN_DIR rolled out in process on the first N poses of a pose suite, with the
run's validation criterion beside it (history.jsonl). Issue 15 asks for this before a zoo's
length is chosen: does the cpu preset reach the original's ~50% on Insertion, and when?

    python scripts/learning_curve.py runs/zoo/cpu_insertion_encoder_s0 --task insertion \
        --poses config/poses/insertion_50.yaml --n-poses 10 --execution temporal_ensemble
    python scripts/learning_curve.py RUN_DIR ... --execution chunked --image-period 20   # cheap

The in-process rollout is the ROS path's twin (tests/test_determinism.py checks they agree bit
for bit), so a point here is what `act-eval run` would record on those poses. Writes
<out>.json (per checkpoint: step, successes, Wilson 95% interval, stage reach counts,
checkpoint sha256; plus the pose-suite hash, sim config and code revision) and <out>.png.
Prints one line per checkpoint as it goes (tqdm over episodes).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import re
import sys

from act_policy_node.core import numerics

numerics.apply(numerics.requested_profile())   # as the policy nodes: before torch loads
import torch  # noqa: E402  # noqa: F401  (before MuJoCo/OSMesa: docs/known_issues.md)

STEP_STEM = re.compile(r"^step_(\d{6,})$")


def checkpoint_stems(run_dir: pathlib.Path, include_periodic: bool = True, every_steps: int = 0):
    """[(label, step or None, stem path)] of the run: periodic by step (only those at multiples
    of `every_steps` when it is > 0), then best, final."""
    found = []
    for weights in sorted(run_dir.glob("*.safetensors")):
        stem = weights.with_suffix("")
        if not stem.with_suffix(".json").is_file():
            continue
        match = STEP_STEM.match(stem.name)
        if match and include_periodic and (every_steps <= 0 or int(match.group(1)) % every_steps == 0):
            found.append((stem.name, int(match.group(1)), stem))
        elif stem.name in ("best", "final"):
            found.append((stem.name, None, stem))
    found.sort(key=lambda item: (item[1] is None, item[1] or 0, item[0]))
    return found


def validation_by_step(run_dir: pathlib.Path):
    """{step: validation criterion} from history.jsonl (empty when absent or unreadable)."""
    out = {}
    path = run_dir / "history.jsonl"
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            row = json.loads(line)
            out[int(row["step"])] = float(row["val"]["criterion"])
        except (ValueError, KeyError, TypeError):
            continue
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=pathlib.Path)
    parser.add_argument("--task", required=True)
    parser.add_argument("--poses", required=True, help="pose suite YAML (config/poses/...)")
    parser.add_argument("--n-poses", type=int, default=10, help="the suite's first N poses")
    parser.add_argument("--execution", default="temporal_ensemble", choices=("chunked", "temporal_ensemble"))
    parser.add_argument("--sim-config", default="config/sim_cpu.yaml")
    parser.add_argument("--steps", type=int, default=0, help="episode length (0: the task's)")
    parser.add_argument("--image-period", type=int, default=1,
                        help="render the camera only at the steps divisible by this (chunked: a "
                             "divisor of the query period; same commands, ~6x faster episodes)")
    parser.add_argument("--only", choices=("all", "best_final"), default="all",
                        help="best_final: skip the periodic checkpoints")
    parser.add_argument("--every-steps", type=int, default=0,
                        help="only the periodic checkpoints at multiples of this step (0: all)")
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="output stem (default RUN_DIR/learning_curve_<execution>)")
    args = parser.parse_args(argv)

    from tqdm import tqdm

    from act_eval_orchestrator.core import stats
    from act_eval_orchestrator.core.inprocess import make_sim, rollout_in_process
    from act_eval_orchestrator.core.pose_suite import load_pose_suite
    from act_eval_orchestrator.core.scoring import score_episode
    from act_policy_node.core.execution import ExecutionConfig
    from act_policy_node.core.inference import ActPolicy
    from act_sim_node.core.config import load_sim_config
    from act_sim_node.core.provenance import code_revision

    try:
        suite = load_pose_suite(args.poses, expected_task=args.task)
        sim_cfg = load_sim_config(args.sim_config, {"task": args.task, "image_period_steps": args.image_period})
    except (ValueError, OSError) as exc:
        print(f"learning_curve: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    stems = checkpoint_stems(args.run_dir, include_periodic=args.only == "all", every_steps=args.every_steps)
    if not stems:
        print(f"learning_curve: error: {args.run_dir}: no checkpoints (<stem>.safetensors + .json)",
              file=sys.stderr)
        return 2
    if not 1 <= args.n_poses <= len(suite["poses"]):
        print(f"learning_curve: error: --n-poses must be 1..{len(suite['poses'])}", file=sys.stderr)
        return 2
    steps = args.steps or sim_cfg.episode_steps
    torch.set_num_threads(1)     # as the policy node: the same commands as a recorded run
    sim = make_sim(args.task, sim_cfg, steps)
    val = validation_by_step(args.run_dir)
    points = []
    bar = None   # opened once the first checkpoint has passed the image-period check
    for label, step, stem in stems:
        policy = ActPolicy(stem, execution=ExecutionConfig(args.execution))
        try:
            policy.check_image_period(sim_cfg.image_period_steps)
        except ValueError as exc:
            if bar is not None:
                bar.close()
            print(f"learning_curve: error: {stem}: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
        if bar is None:
            bar = tqdm(total=len(stems) * args.n_poses, unit="ep", desc=args.run_dir.name)
        if step is None:
            step = int(policy.checkpoint.meta["provenance"]["step"])
        scores = []
        for pose in suite["poses"][:args.n_poses]:
            scores.append(score_episode(rollout_in_process(sim, policy, pose, steps)["rewards"].tolist()))
            bar.update(1)
        successes = sum(s["success"] for s in scores)
        low, high = stats.wilson_interval(successes, len(scores))
        point = {"label": label, "step": step, "successes": successes, "episodes": len(scores),
                 "wilson_95": [low, high],
                 "stage_reach_counts": [sum(s["stages_reached"][k] for s in scores) for k in range(4)],
                 "val_criterion": val.get(step), "checkpoint_sha256": policy.sha256}
        points.append(point)
        tqdm.write(f"{label:>12} step {step:>6}: {successes}/{len(scores)} "
                   f"[{100 * low:.0f}, {100 * high:.0f}]%  stages {point['stage_reach_counts']}  "
                   f"val {point['val_criterion']}")
    bar.close()
    out = args.out or args.run_dir / f"learning_curve_{args.execution}"
    record = {"format": "act-learning-curve/1", "run_dir": str(args.run_dir), "task": args.task,
              "execution": args.execution, "pose_suite": args.poses,
              "pose_suite_hash": suite["content_hash"], "pose_indices": list(range(args.n_poses)),
              "episode_length_steps": steps, "sim_config": sim_cfg.to_dict(),
              "code_revision": code_revision(), "points": points}
    out.parent.mkdir(parents=True, exist_ok=True)
    json_path = out.with_name(out.name + ".json")
    json_path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    png_path = plot(record, out.with_name(out.name + ".png"))
    print(f"curve: {json_path}\nplot: {png_path}")
    return 0


def plot(record, path: pathlib.Path) -> pathlib.Path:
    """Success (with Wilson intervals) against the training step; validation criterion on a
    second axis; best and final marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    periodic = [p for p in record["points"] if p["label"].startswith("step_")]
    fig, ax = plt.subplots(figsize=(7, 4))
    if periodic:
        x = [p["step"] for p in periodic]
        y = [100 * p["successes"] / p["episodes"] for p in periodic]
        err = [[y_i - 100 * p["wilson_95"][0] for y_i, p in zip(y, periodic, strict=True)],
               [100 * p["wilson_95"][1] - y_i for y_i, p in zip(y, periodic, strict=True)]]
        ax.errorbar(x, y, yerr=err, fmt="o-", capsize=3, label="periodic checkpoints")
    markers = {"best": "*", "final": "s"}
    for p in record["points"]:
        if p["label"] in markers:
            marker = markers[p["label"]]
            ax.plot([p["step"]], [100 * p["successes"] / p["episodes"]], marker, ms=11, label=p["label"])
    ax.set_xlabel("training step")
    ax.set_ylabel(f"success on {len(record['pose_indices'])} poses (%), Wilson 95%")
    ax.set_ylim(-2, 102)
    vals = [(p["step"], p["val_criterion"]) for p in record["points"] if p["val_criterion"] is not None]
    if vals:
        twin = ax.twinx()
        twin.plot(*zip(*sorted(set(vals)), strict=True), color="grey", ls=":", label="validation criterion")
        twin.set_ylabel("validation criterion (L1 [+ beta KL])", color="grey")
    ax.set_title(f"{pathlib.Path(record['run_dir']).name}: {record['task']}, {record['execution']}", fontsize=10)
    # Below the axes, with the validation line's entry: inside, the box hid whichever marker
    # fell under it (the best checkpoint's, in the first Insertion run's plot).
    handles, labels = ax.get_legend_handles_labels()
    if vals:
        more_handles, more_labels = twin.get_legend_handles_labels()
        handles, labels = handles + more_handles, labels + more_labels
    ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=len(labels), fontsize=8,
              frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


if __name__ == "__main__":
    raise SystemExit(main())
