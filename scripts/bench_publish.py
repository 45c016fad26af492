#!/usr/bin/env python3
"""Benchmark: what the sim node spends per step building and publishing its five messages (and
the policy node its command), as message objects vs as CDR bytes from contract/cdr.py, side by
side in one run (rounds interleaved).

    source env.sh && python scripts/bench_publish.py [--steps 400] [--rounds 5] \
        [--sim-config config/sim_cpu.yaml]

Real rclpy publishers with the contract's QoS, in a ROS domain of their own (one the harness's
domain lock gives, unless ROS_DOMAIN_ID is set) and without subscribers, so the figures are the
publishing process's own cost: building the message, rclpy's conversion and serialization,
and Fast DDS's write of the same payload (a matched reader adds the same delivery work to both
paths). Prints microseconds per step (median over the rounds) and checks that both paths give
messages rclpy reads as equal.
"""
import argparse
import os
import pathlib
import statistics
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sim-config", default=str(ROOT / "config/sim_cpu.yaml"))
    args = parser.parse_args()
    from act_eval_orchestrator.launch import claim_ros_domain_id

    if "ROS_DOMAIN_ID" not in os.environ:   # a domain of its own, held until exit
        os.environ["ROS_DOMAIN_ID"] = str(claim_ros_domain_id())
    import rclpy
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray, Int32MultiArray

    from act_sim_node.contract import cdr, messages
    from act_sim_node.contract.qos import CLOCK_QOS, COMMAND_QOS, OBSERVATION_QOS
    from act_sim_node.core.config import load_sim_config

    cfg = load_sim_config(args.sim_config)
    rng = np.random.default_rng(0)
    frames = {cam: rng.integers(0, 256, (cfg.image_height_px, cfg.image_width_px, 3), dtype=np.uint8)
              for cam in cfg.cameras}
    qpos, qvel, effort, state = (rng.standard_normal(n) for n in (14, 14, 14, 32))
    rclpy.init()
    node = rclpy.create_node("bench_publish")
    pubs = {"images": {cam: node.create_publisher(Image, f"camera/{cam}/image_raw", OBSERVATION_QOS)
                       for cam in frames},
            "sim_state": node.create_publisher(Float64MultiArray, "sim_state", OBSERVATION_QOS),
            "reward": node.create_publisher(Int32MultiArray, "reward", OBSERVATION_QOS),
            "clock": node.create_publisher(Clock, "/clock", CLOCK_QOS),
            "joint_states": node.create_publisher(JointState, "joint_states", OBSERVATION_QOS),
            "command": node.create_publisher(JointState, "joint_command", COMMAND_QOS)}
    paths = {
        "message objects (before)": (messages.image_msg, messages.sim_state_msg, messages.reward_msg,
                                     messages.clock_msg, messages.joint_state_msg, messages.command_msg),
        "CDR bytes (cdr.py)": (cdr.image_cdr, cdr.sim_state_cdr, cdr.reward_cdr, cdr.clock_cdr,
                               cdr.joint_state_cdr, cdr.command_cdr),
    }

    def step(builders, k):
        """One step as the sim node's _publish and the lockstep's answer do it -> (sim ns, policy ns)."""
        image, sim_state, reward, clock, joint_state, command = builders
        started = time.perf_counter_ns()
        for cam, frame in frames.items():
            pubs["images"][cam].publish(image(1, k, frame))
        pubs["sim_state"].publish(sim_state(1, k, state))
        pubs["reward"].publish(reward(1, k, 1, 4, False))
        pubs["clock"].publish(clock(k))
        pubs["joint_states"].publish(joint_state(1, k, qpos, qvel, effort))
        sim_done = time.perf_counter_ns()
        pubs["command"].publish(command(1, k, qpos))
        return sim_done - started, time.perf_counter_ns() - sim_done

    sim_us = {name: [] for name in paths}
    policy_us = {name: [] for name in paths}
    for _ in range(args.rounds):
        for name, builders in paths.items():
            spent = np.array([step(builders, k) for k in range(args.steps)], dtype=np.float64)
            sim_us[name].append(spent[:, 0].mean() / 1000)
            policy_us[name].append(spent[:, 1].mean() / 1000)
    # Both paths say the same: rclpy reads the bytes as the builders' messages.
    same = all(deserialize_message(cdr_fn(*a), type(msg_fn(*a))) == msg_fn(*a) for msg_fn, cdr_fn, a in zip(
        paths["message objects (before)"], paths["CDR bytes (cdr.py)"],
        ((1, 7, next(iter(frames.values()))), (1, 7, state), (1, 7, 1, 4, False), (7,),
         (1, 7, qpos, qvel, effort), (1, 7, qpos)), strict=True))
    print(f"{args.steps} steps x {args.rounds} rounds, cameras {list(frames)} at "
          f"{cfg.image_height_px}x{cfg.image_width_px}, no subscribers; load average {os.getloadavg()[0]:.2f}")
    print(f"{'us per step (median of rounds)':34s} {'sim: 5 observation messages':>28s} {'policy: command':>16s}")
    for name in paths:
        print(f"  {name:32s} {statistics.median(sim_us[name]):28.1f} {statistics.median(policy_us[name]):16.1f}")
    before, after = (statistics.median(sim_us[n]) for n in paths)
    cmd_before, cmd_after = (statistics.median(policy_us[n]) for n in paths)
    print(f"\nbytes / objects: sim {after / before:.3f}, policy {cmd_after / cmd_before:.3f}; "
          f"rclpy reads both alike: {same}")
    node.destroy_node()
    rclpy.shutdown()
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
