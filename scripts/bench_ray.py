#!/usr/bin/env python3
"""Benchmark: episodes/min of `act-eval run` locally (--workers 1, 2) and on Ray (1, 2 actors).

    source env.sh && python scripts/bench_ray.py [--poses 6] [--steps 400] [--repeats 1]

Side by side in one run, on one machine: a Ray cluster of a head without CPUs (the driver's
node) and two worker nodes of one CPU each (ray.cluster_utils.Cluster, as tests/test_ray.py)
is started once (its start-up time is printed on its own), then each configuration runs the
same scripted Transfer Cube experiment into a fresh bags folder, node start-up included (every
run starts its own sim/policy pairs, as bench_workers.py). With --repeats R the four
configurations are interleaved R times and the median is reported. The overhead of Ray is
(local episodes/min - Ray episodes/min) / local at equal parallelism.

That cluster puts three hosts' Ray daemons (GCS, 3 raylets and their agents) on one machine,
where a real host runs one raylet. So the script also prints what Ray's own processes cost
while idle (CPU seconds per second, from /proc, over --idle-s) for that cluster and for a
single-node Ray of 2 CPUs (one host's share), and then runs `--ray --actors 2` once more on
the single node: the overhead that one host of a real cluster pays. The load average before
and after is printed: on a shared machine the figures move with it. Both clusters listen on
127.0.0.1 only (ray_cluster.start_cluster; checked after the start).
"""
import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def experiment(tmp: pathlib.Path, name: str, poses: int, steps: int) -> pathlib.Path:
    exp = {"name": name, "task": "transfer_cube", "pose_suite": str(ROOT / "config/poses/transfer_cube_50.yaml"),
           "pose_indices": list(range(poses)), "episode_length_steps": steps,
           "sim_config": str(ROOT / "config/sim_cpu.yaml"), "record_images": "every_k", "record_every_k": 20,
           "arms": [{"name": "scripted", "policy": "scripted", "seeds": [0]}]}
    path = tmp / f"{name}.yaml"
    path.write_text(json.dumps(exp))
    return path


def timed_run(args) -> float:
    started = time.perf_counter()
    out = subprocess.run(["act-eval", "run", *map(str, args), "--quiet", "--no-report"], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"bench_ray: act-eval run {' '.join(map(str, args))} failed: {out.stderr.strip()[-500:]}")
    return time.perf_counter() - started


def idle_daemon_load(seconds: float) -> float:
    """CPU seconds per second that this process's descendants (the Ray cluster it started; no
    run is going on) use over `seconds`: 1.0 = one core busy."""
    from act_eval_orchestrator.ray_cluster import cpu_seconds, descendants

    pids = descendants(os.getpid())
    before = cpu_seconds(pids)
    time.sleep(seconds)
    return (cpu_seconds(pids) - before) / seconds


def bound_addresses(cluster) -> str:
    """Where the cluster's processes listen (ray_cluster.listening_sockets); SystemExit if any
    socket is on an address other than loopback."""
    from act_eval_orchestrator.ray_cluster import listening_sockets
    from act_eval_orchestrator.ray_config import is_loopback

    sockets = listening_sockets(cluster.processes())
    exposed = sorted({f"{ip}:{port}" for _, _, ip, port in sockets if not is_loopback(ip)})
    if exposed:
        raise SystemExit(f"bench_ray: the Ray cluster listens beyond loopback: {', '.join(exposed)}")
    return f"its {len(sockets)} listening sockets are all on loopback"


def commit_cost(bag_dir: pathlib.Path, tmp: pathlib.Path, repeats: int = 3):
    """(median seconds, MiB) the driver spends committing one such episode (write_episode_bag of
    the messages and record an actor returns): the driver's serial work per episode."""
    from rosbags.rosbag2 import Reader

    from act_eval_orchestrator.core.bagfile import EPISODE_TOPIC, write_episode_bag

    record = json.loads((bag_dir / "episode.json").read_text())
    with Reader(bag_dir) as reader:
        messages = [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in reader.messages() if c.topic != EPISODE_TOPIC]
    size = sum(len(m[3]) for m in messages) / 2 ** 20
    walls = []
    for i in range(repeats):
        started = time.perf_counter()
        write_episode_bag(tmp / "commit" / f"pose{i}", messages, record)
        walls.append(time.perf_counter() - started)
    return statistics.median(walls), size


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=6)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--idle-s", type=float, default=30.0,
                        help="seconds over which the idle Ray daemons' CPU use is measured")
    args = parser.parse_args()
    from act_eval_orchestrator.ray_cluster import start_cluster

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_ray_"))
    print(f"{args.poses} Transfer Cube episodes of {args.steps} steps, scripted, images every 20th step; "
          f"load average before: {' '.join(f'{v:.1f}' for v in os.getloadavg())} on {os.cpu_count()} CPUs")
    started = time.perf_counter()
    cluster = start_cluster(worker_nodes=2, object_store_mb=100)
    try:
        print(f"  Ray cluster start-up (head + 2 worker nodes): {time.perf_counter() - started:.1f} s", flush=True)
        print(f"  {bound_addresses(cluster)}", flush=True)
        idle_three = idle_daemon_load(args.idle_s)
        print(f"  its Ray processes while idle: {idle_three:.3f} CPU-s/s over {args.idle_s:.0f} s", flush=True)
        configs = [("local --workers 1", ["--workers", 1]),
                   ("ray --actors 1", ["--ray", cluster.address, "--actors", 1]),
                   ("local --workers 2", ["--workers", 2]),
                   ("ray --actors 2", ["--ray", cluster.address, "--actors", 2])]
        walls = {label: [] for label, _ in configs}
        for r in range(args.repeats):
            for j, (label, extra) in enumerate(configs):
                name = f"b{r}_{j}"
                wall = timed_run([experiment(tmp, name, args.poses, args.steps), "--bags", tmp / "bags", *extra])
                walls[label].append(wall)
                print(f"  {label:18s} {wall:6.1f} s wall, {60 * args.poses / wall:5.1f} episodes/min "
                      f"(repeat {r + 1}, node start-up included)", flush=True)
    finally:
        cluster.shutdown()
    single = start_cluster(worker_nodes=0, object_store_mb=100, head_cpus=2)
    try:
        print(f"  single-node Ray: {bound_addresses(single)}", flush=True)
        idle_one = idle_daemon_load(args.idle_s)
        print(f"  single-node Ray (2 CPUs) while idle: {idle_one:.3f} CPU-s/s", flush=True)
        label = "ray 1-node --actors 2"
        walls[label] = []
        for r in range(args.repeats):
            wall = timed_run([experiment(tmp, f"s{r}", args.poses, args.steps), "--bags", tmp / "bags",
                              "--ray", single.address, "--actors", 2])
            walls[label].append(wall)
            print(f"  {label:18s} {wall:6.1f} s wall, {60 * args.poses / wall:5.1f} episodes/min "
                  f"(repeat {r + 1}, after the runs above)", flush=True)
    finally:
        single.shutdown()
    rate = {label: 60 * args.poses / statistics.median(w) for label, w in walls.items()}
    print("median episodes/min: " + ", ".join(f"{k} {v:.1f}" for k, v in rate.items()))
    for n, ray_label in ((1, "ray --actors 1"), (2, "ray --actors 2"), (2, "ray 1-node --actors 2")):
        local, ray = rate[f"local --workers {n}"], rate[ray_label]
        print(f"  overhead of {ray_label} at parallelism {n}: {100 * (local - ray) / local:+.1f}% "
              f"({ray:.1f} vs {local:.1f} episodes/min)")
    print(f"  Ray's idle daemons: {idle_three:.3f} CPU-s/s as 3 nodes on this host, {idle_one:.3f} as one "
          f"node ({100 * idle_one / (os.cpu_count() or 1):.1f}% of this host's {os.cpu_count()} CPUs)")
    seconds, mib = commit_cost(next((tmp / "bags").glob(f"b0_{len(configs) - 1}/scripted/seed0/pose*")), tmp)
    print(f"driver commit of one episode ({mib:.2f} MiB of messages): {1000 * seconds:.0f} ms")
    print(f"load average after: {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
