#!/usr/bin/env python3
"""Benchmark: wall time of an episode through the ROS 2 nodes vs the same sim and policy
looped in one process, for both execution modes, measured side by side in one run.

    source env.sh && python scripts/bench_eval.py [--checkpoint runs/x/best] [--episodes 2] [--steps 400]

Without --checkpoint it builds an untrained model of the `cpu` preset (inference cost does
not depend on the weights). The ROS path is the real harness: `act-eval run` machinery with
the sim and policy nodes as separate processes and every message recorded to MCAP.
"""
import argparse
import json
import pathlib
import sys
import tempfile

import numpy as np
import torch  # before MuJoCo (docs/known_issues.md)

ROOT = pathlib.Path(__file__).resolve().parents[1]


def untrained_checkpoint(folder: pathlib.Path) -> pathlib.Path:
    from act_policy_node.core.checkpoint import save_checkpoint
    from act_policy_node.core.config import load_config
    from act_policy_node.core.model import ACT
    from act_policy_node.core.normalization import NormStats

    torch.manual_seed(0)
    cfg = load_config(ROOT / "config/policy/cpu.yaml")
    model = ACT(cfg).eval()
    base = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.5] * 2)
    norm = NormStats.from_arrays([base + 0.1 * np.random.default_rng(0).standard_normal((50, 14))],
                                 [base + 0.1 * np.random.default_rng(1).standard_normal((50, 14))])
    stem = folder / "untrained_cpu"
    save_checkpoint(stem, model, norm, {"note": "untrained, for benchmarking only"})
    return stem


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--sim-config", default=str(ROOT / "config/sim_cpu.yaml"))
    args = parser.parse_args()
    from act_eval_orchestrator.core.inprocess import make_sim, rollout_in_process
    from act_eval_orchestrator.runner import RunRequest, run_main
    from act_policy_node.core.execution import ExecutionConfig
    from act_policy_node.core.inference import ActPolicy
    from act_sim_node.core.config import load_sim_config

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_eval_"))
    checkpoint = pathlib.Path(args.checkpoint) if args.checkpoint else untrained_checkpoint(tmp)
    suite = ROOT / "config/poses/transfer_cube_50.yaml"
    import yaml

    poses = yaml.safe_load(suite.read_text())["poses"][: args.episodes]
    torch.set_num_threads(1)  # the policy node's default, for a like-for-like comparison
    sim = make_sim("transfer_cube", load_sim_config(args.sim_config), args.steps)
    print(f"checkpoint {checkpoint}, {args.episodes} episode(s) of {args.steps} steps, Transfer Cube, "
          f"sim config {pathlib.Path(args.sim_config).name}")
    print(f"{'execution':18s} {'in-process s/ep':>16s} {'ROS s/ep':>10s} {'ROS/in-process':>15s} "
          f"{'ROS episodes/min':>17s}")
    for mode in ("chunked", "temporal_ensemble"):
        policy = ActPolicy(checkpoint, execution=ExecutionConfig(mode))
        local = [rollout_in_process(sim, policy, pose, args.steps)["wall_time_s"] for pose in poses]
        exp = {"name": f"bench_{mode}", "task": "transfer_cube", "pose_suite": str(suite),
               "pose_indices": list(range(args.episodes)), "episode_length_steps": args.steps,
               "sim_config": args.sim_config, "record_images": "every_k", "record_every_k": 20,
               "arms": [{"name": mode, "policy": "act", "execution": mode,
                         "checkpoints": {0: str(checkpoint)}}]}
        exp_path = tmp / f"{mode}.yaml"
        exp_path.write_text(json.dumps(exp))
        run_main(RunRequest(config=exp_path, bags_root=tmp / "bags", progress=False, report=False))
        ros = [json.loads(p.read_text())["wall_time_s"]
               for p in sorted((tmp / "bags" / f"bench_{mode}").glob("*/seed0/pose*/episode.json"))]
        lo, ro = float(np.mean(local)), float(np.mean(ros))
        print(f"{mode:18s} {lo:16.2f} {ro:10.2f} {ro / lo:15.2f} {60.0 / ro:17.1f}", flush=True)
    print(f"(bags of this run: {tmp / 'bags'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
