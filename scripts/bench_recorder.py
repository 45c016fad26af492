#!/usr/bin/env python3
"""Benchmark: the recorder's cost per step, reading keys from the CDR bytes vs deserializing
every message with rclpy, side by side in one run (rounds interleaved).

    source env.sh && python scripts/bench_recorder.py [--steps 400] [--rounds 5] \
        [--sim-config config/sim_cpu.yaml] [--image-mode every_k --every-k 20]

Two real EpisodeRecorder nodes (one `read_bytes=True`, the default, one `read_bytes=False`)
get the serialized messages of one episode - what the sim and the policy publish per step:
joint_states, joint_command, reward, sim_state and one image per camera at the sim config's
size - through their subscriptions' callbacks, called directly (no DDS traffic, in a ROS
domain of their own unless ROS_DOMAIN_ID is set), so the figures are the callbacks alone: what
the recorder's process spends per step beside the sim and the policy.
Prints microseconds per step, per topic and in total (median over the rounds), and checks
that both recorders kept the same.
"""
import argparse
import os
import pathlib
import statistics
import sys
import time

import numpy as np
import rclpy
from rclpy.serialization import serialize_message

ROOT = pathlib.Path(__file__).resolve().parents[1]


def episode_bytes(steps: int, cameras, height: int, width: int):
    """[(topic, bytes)] of one episode (episode 1), in publishing order."""
    from act_sim_node.contract import messages

    rng = np.random.default_rng(0)
    out = []
    for step in range(steps + 1):
        qpos = rng.standard_normal(14)
        out.append(("/joint_states", serialize_message(messages.joint_state_msg(1, step, qpos, qpos, qpos))))
        for cam in cameras:
            frame = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
            out.append((f"/camera/{cam}/image_raw", serialize_message(messages.image_msg(1, step, frame))))
        out.append(("/reward", serialize_message(messages.reward_msg(1, step, 1, 4, step == steps))))
        out.append(("/sim_state", serialize_message(messages.sim_state_msg(1, step, rng.standard_normal(32)))))
        if step < steps:
            out.append(("/joint_command", serialize_message(messages.command_msg(1, step, qpos))))
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sim-config", default=str(ROOT / "config/sim_cpu.yaml"))
    parser.add_argument("--image-mode", default="every_k", choices=["all", "every_k", "none"])
    parser.add_argument("--every-k", type=int, default=20)
    args = parser.parse_args()
    from act_eval_orchestrator.launch import claim_ros_domain_id
    from act_eval_orchestrator.recorder import EpisodeRecorder
    from act_sim_node.core.config import load_sim_config

    if "ROS_DOMAIN_ID" not in os.environ:   # a domain of its own, held until exit
        os.environ["ROS_DOMAIN_ID"] = str(claim_ros_domain_id())
    cfg = load_sim_config(args.sim_config)
    cameras = list(cfg.cameras)
    stream = episode_bytes(args.steps, cameras, cfg.image_height_px, cfg.image_width_px)
    context = rclpy.Context()
    rclpy.init(context=context)
    variants = {"bytes (CDR readers)": True, "deserialize (rclpy)": False}
    recorders = {name: EpisodeRecorder(cameras, image_mode=args.image_mode, every_k=args.every_k,
                                       name=f"bench_recorder_{int(read)}", context=context,
                                       max_step=args.steps, read_bytes=read)
                 for name, read in variants.items()}
    totals = {name: [] for name in variants}
    per_topic = {name: {} for name in variants}
    kept = {}
    print(f"{args.steps} steps, cameras {cameras} at {cfg.image_height_px}x{cfg.image_width_px}, "
          f"image_mode {args.image_mode}, {args.rounds} rounds", flush=True)
    for _ in range(args.rounds):
        for name, rec in recorders.items():
            callbacks = {t: sub.callback for t, sub in rec.subscriptions_by_topic.items()}
            spent = dict.fromkeys(callbacks, 0)
            for topic, data in stream:
                started = time.perf_counter_ns()
                callbacks[topic](data)
                spent[topic] += time.perf_counter_ns() - started
            assert rec.finished(1, args.steps), f"{name}: the episode was not recorded whole"
            taken = rec.take(1)
            kept[name] = ([(t, d) for (t, _n, _time, d) in taken["messages"]], taken["rewards"],
                          taken["frame_sha256"])
            totals[name].append(sum(spent.values()) / (args.steps + 1) / 1000)
            for topic, ns in spent.items():
                per_topic[name].setdefault(topic, []).append(ns / (args.steps + 1) / 1000)
    same = len({repr(v) for v in kept.values()}) == 1
    print(f"\n{'us per step (median of rounds)':32s} " + " ".join(f"{n:>22s}" for n in variants))
    for topic in per_topic[next(iter(variants))]:
        print(f"  {topic:30s} " + " ".join(f"{statistics.median(per_topic[n][topic]):22.1f}" for n in variants))
    print(f"  {'all callbacks':30s} " + " ".join(f"{statistics.median(totals[n]):22.1f}" for n in variants))
    fast, slow = (statistics.median(totals[n]) for n in variants)
    print(f"\nbytes / deserialize: {fast / slow:.3f}; both recorders kept the same: {same}")
    for rec in recorders.values():
        rec.destroy_node()
    rclpy.shutdown(context=context)
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
