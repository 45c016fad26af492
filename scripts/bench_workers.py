#!/usr/bin/env python3
"""Benchmark: episodes per minute of `act-eval run` with 1 and 2 workers, side by side.

    source env.sh && python scripts/bench_workers.py [--poses 6] [--steps 400] [--checkpoint runs/x/best]

Uses the scripted policy node unless --checkpoint is given (then chunked ACT). Each worker is
a sim/policy pair in its own ROS domain; on 2 cores the gain is bounded by the CPU.

Also prints the CPU time of the run's whole process tree (act-eval, its recorders and every
node: RUSAGE_CHILDREN, which counts each process once its parent has reaped it) over the wall
time, i.e. how many cores the run kept busy, and from the 1-worker figure the most 2 workers
can gain here: (cores of the machine) / (cores 1 worker already uses), since in lockstep one
pair's sim and policy take turns on one core while its recorder and DDS threads use the other.
"""
import argparse
import json
import os
import pathlib
import resource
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
    walls, cores = {}, {}
    for workers in (1, 2):
        exp = {"name": f"w{workers}", "task": "transfer_cube",
               "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
               "pose_indices": list(range(args.poses)), "episode_length_steps": args.steps,
               "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "every_k",
               "record_every_k": 20, "arms": [arm]}
        path = tmp / f"w{workers}.yaml"
        path.write_text(json.dumps(exp))
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        started = time.perf_counter()
        subprocess.run(["act-eval", "run", str(path), "--bags", str(tmp / "bags"), "--quiet", "--no-report",
                        "--workers", str(workers)], check=True, capture_output=True)
        elapsed = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        walls[workers], cores[workers] = elapsed, cpu_s / elapsed
        print(f"  {workers} worker(s): {elapsed:6.1f} s wall, {60 * args.poses / elapsed:5.1f} episodes/min "
              f"(including node start-up), {cpu_s:6.1f} CPU s = {cores[workers]:.2f} cores busy", flush=True)
    machine = len(os.sched_getaffinity(0))
    print(f"  2 workers / 1: {walls[1] / walls[2]:.2f}x; at most {machine / cores[1]:.2f}x on {machine} cores "
          f"(1 worker keeps {cores[1]:.2f} busy), and {walls[1] / walls[2] / (machine / cores[1]):.0%} of that")
    return 0


if __name__ == "__main__":
    sys.exit(main())
