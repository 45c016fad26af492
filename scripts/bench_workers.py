#!/usr/bin/env python3
"""Benchmark: episodes per minute of `act-eval run` with 1 and 2 workers, side by side.

    source env.sh && python scripts/bench_workers.py [--poses 6] [--steps 400] [--checkpoint runs/x/best]

Uses the scripted policy node unless --checkpoint is given (then chunked ACT). Each worker is
a sim/policy pair in its own ROS domain; on 2 cores the gain is bounded by the CPU.
"""
import argparse
import json
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=6)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--checkpoint", default=None)
    args = parser.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_workers_"))
    arm = ({"name": "act", "policy": "act", "execution": "chunked", "checkpoints": {0: args.checkpoint}}
           if args.checkpoint else {"name": "scripted", "policy": "scripted", "seeds": [0]})
    print(f"{args.poses} Transfer Cube episodes of {args.steps} steps, arm {arm['name']}")
    for workers in (1, 2):
        exp = {"name": f"w{workers}", "task": "transfer_cube",
               "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
               "pose_indices": list(range(args.poses)), "episode_length_steps": args.steps,
               "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "every_k",
               "record_every_k": 20, "arms": [arm]}
        path = tmp / f"w{workers}.yaml"
        path.write_text(json.dumps(exp))
        started = time.perf_counter()
        subprocess.run(["act-eval", "run", str(path), "--bags", str(tmp / "bags"), "--quiet", "--no-report",
                        "--workers", str(workers)], check=True, capture_output=True)
        elapsed = time.perf_counter() - started
        print(f"  {workers} worker(s): {elapsed:6.1f} s wall, {60 * args.poses / elapsed:5.1f} episodes/min "
              f"(including node start-up)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
