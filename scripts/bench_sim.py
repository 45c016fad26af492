#!/usr/bin/env python3
"""Benchmark: control steps per second of the simulation, in process and through ROS 2.

    source env.sh && python scripts/bench_sim.py [--steps 100]

Prints, for Transfer Cube: the core without rendering; with one top camera at 480x640 and
120x160, each at the stock render settings (shadows, 4x multisampling) and the fast ones
(both off); and the same loop driven through the sim node by this process as a lockstep
client, with the ROS / in-process time ratio measured side by side in this run.
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np

from act_sim_node.core.config import SimConfig
from act_sim_node.core.sim import AlohaSim

POSE = [0.1, 0.5, 0.05, 1.0, 0.0, 0.0, 0.0]  # floats: a ROS double array cannot mix ints


def commands(n):
    base = np.array([0, -0.96, 1.16, 0, -0.3, 0, 0.5] * 2)
    return base + 0.1 * np.sin(0.1 * np.arange(n)[:, None] + np.arange(14)[None, :])


def in_process(cfg: SimConfig, steps: int) -> float:
    sim = AlohaSim(cfg)
    sim.reset(POSE)
    cmds = commands(steps)
    sim.step(cmds[0])  # warm-up (first render allocates)
    start = time.perf_counter()
    for c in cmds:
        sim.step(c)
    elapsed = time.perf_counter() - start
    sim.close()
    return steps / elapsed


def through_ros(cfg: SimConfig, steps: int) -> float:
    from act_sim_node.client import SimClient

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    # cameras [""] = no cameras (ROS has no typed empty list)
    params = {"cameras": json.dumps(cfg.cameras or [""]), "image_height_px": cfg.image_height_px,
              "image_width_px": cfg.image_width_px, "render_shadows": str(cfg.render_shadows).lower(),
              "render_offscreen_samples": cfg.render_offscreen_samples,
              "episode_length_steps": steps + 1, "initial_pose": json.dumps(POSE)}
    args = [sys.executable, os.path.join(root, "scripts/bin/ros2"), "run", "act_sim_node", "sim", "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    proc = subprocess.Popen(args, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    client = SimClient(name="bench_client", cameras=tuple(cfg.cameras))
    try:
        if client.wait_obs(0, 0, timeout=30) is None:
            raise RuntimeError("sim node did not start")
        cmds = commands(steps + 1)
        client.send(0, 0, cmds[0])
        client.wait_obs(0, 1)
        start = time.perf_counter()
        for k in range(1, steps + 1):
            client.send(0, k, cmds[k])
            if client.wait_obs(0, k + 1) is None:
                raise RuntimeError(f"no observation for step {k + 1}")
            # the step's images must have arrived too
            while cfg.cameras and (cfg.cameras[0], 0, k + 1) not in client.images:
                client.spin(0.01)
        return steps / (time.perf_counter() - start)
    finally:
        client.close()
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=10)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    import rclpy

    rclpy.init()
    rows = [("no rendering", SimConfig(cameras=[]))]
    for h, w in ((480, 640), (120, 160)):
        rows.append((f"top {h}x{w} stock render", SimConfig(image_height_px=h, image_width_px=w,
                                                            render_shadows=True, render_offscreen_samples=4)))
        rows.append((f"top {h}x{w} fast render", SimConfig(image_height_px=h, image_width_px=w)))
    print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}, {args.steps} control steps each, Transfer Cube")
    print(f"{'configuration':34s} {'in-process steps/s':>18s} {'via ROS steps/s':>16s} {'ROS/in-process time':>20s}")
    for name, cfg in rows:
        local = in_process(cfg, args.steps)
        ros = through_ros(cfg, args.steps) if "stock" not in name else None
        ratio = f"{local / ros:20.2f}" if ros else f"{'-':>20s}"
        print(f"{name:34s} {local:18.1f} {ros if ros else float('nan'):16.1f} {ratio}", flush=True)
    rclpy.shutdown()


if __name__ == "__main__":
    main()
