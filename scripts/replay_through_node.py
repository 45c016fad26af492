#!/usr/bin/env python3
"""Drive the sim node over ROS 2 with a recorded episode's actions and compare.

    python scripts/replay_through_node.py data/.../episode_0.hdf5 [--config config/sim_cpu.yaml]

Starts `ros2 run act_sim_node sim` (found through the ament index) in its own process with
the episode's task and initial pose, sends the recorded actions one per observation in
lockstep, and prints the max reward reached and whether every joint state equals the one
recorded in the file (it should: the simulation is deterministic).
"""
import argparse
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("episode")
    parser.add_argument("--config", default="config/sim_cpu.yaml")
    args = parser.parse_args()
    from act_sim_node.core.hdf5_io import read_episode
    from act_sim_node.core.rewards import is_success

    try:
        ep = read_episode(args.episode)
    except (OSError, KeyError) as exc:
        print(f"replay: error: {args.episode}: {exc}", file=sys.stderr)
        return 2
    task = str(ep["attrs"]["task"])
    pose = json.loads(ep["attrs"]["initial_pose"])
    actions = ep["action"]
    root = pathlib.Path(__file__).resolve().parents[1]
    cmd = [sys.executable, str(root / "scripts/bin/ros2"), "run", "act_sim_node", "sim", "--ros-args",
           "-p", f"config:={pathlib.Path(args.config).resolve()}", "-p", f"task:={task}",
           "-p", f"initial_pose:={json.dumps(pose)}", "-p", f"episode_length_steps:={len(actions)}"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    import rclpy
    from act_sim_node.client import SimClient

    rclpy.init()
    client = SimClient(name="episode_replayer")
    try:
        obs = client.wait_obs(0, 0, timeout=30)
        if obs is None:
            print("replay: error: the sim node published no observation within 30 s", file=sys.stderr)
            return 1
        identical = True
        started = time.time()
        for k, action in enumerate(actions):
            identical &= bool(np.array_equal(np.array(obs.position), ep["qpos"][k]))
            client.send(0, k, action)
            obs = client.wait_obs(0, k + 1, timeout=10)
            if obs is None:
                print(f"replay: error: no observation for step {k + 1}", file=sys.stderr)
                return 1
        elapsed = time.time() - started
        deadline = time.time() + 5
        while (0, len(actions)) not in client.rewards and time.time() < deadline:
            client.spin(0.05)
        final = client.rewards.get((0, len(actions)), {})
        max_reward = final.get("max_reward", -1)
        print(f"  {task}: {len(actions)} lockstep steps in {elapsed:.1f} s "
              f"({len(actions) / elapsed:.0f} steps/s), max reward {max_reward} "
              f"({'success' if is_success(max_reward) else 'failure'}), "
              f"joint states identical to the recording: {'yes' if identical else 'NO'}")
        return 0 if identical and is_success(max_reward) else 1
    finally:
        client.close()
        rclpy.shutdown()
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


if __name__ == "__main__":
    sys.exit(main())
