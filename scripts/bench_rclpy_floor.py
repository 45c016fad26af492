#!/usr/bin/env python3
"""Benchmark: the floor of a lockstep step on this rclpy stack - an empty ping-pong between
two rclpy node processes with the harness's messages, QoS and sizes, per executor.

    source env.sh && python scripts/bench_rclpy_floor.py [--steps 400] [--height 120 --width 160]
        [--executors single multi events] [--setups minimal full full+recorder]

Setups (no physics, rendering or model: what is left is rclpy + DDS):
- `minimal`: the "sim" publishes one `joint_states` per step, the "policy" answers one
  `joint_command`: one round trip.
- `full`: the sim publishes the harness's five messages per step (rgb8 image HxW, sim_state
  of 264 float64, reward, /clock, joint_states last, built with contract.messages), the policy
  subscribes to image, reward and joint_states and answers when all three of a step arrived.
- `full+recorder`: as `full`, plus a third process subscribing raw (serialized bytes) to the
  six topics like the harness's recorder, with the same deep QoS and no other work.

Executors: rclpy.executors.SingleThreadedExecutor, MultiThreadedExecutor and
rclpy.experimental.EventsExecutor (C++, shipped with rclpy 7.1.x). Every process of a setup
uses the same executor. Prints ms per step (p50, p99, mean over --steps after 20 warm-up steps).
"""
import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

SIM_STATE_SIZE = 262   # mjSTATE_INTEGRATION of Transfer Cube (the sim node sends 2 + this)
WARMUP_STEPS = 20


def make_executor(name: str, context):
    from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor

    if name == "single":
        return SingleThreadedExecutor(context=context)
    if name == "multi":
        return MultiThreadedExecutor(context=context)
    if name == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ValueError(name)


def spin_until_shutdown(executor_name, context, node) -> None:
    """Spin `node` with the named executor until the context shuts down or Ctrl-C."""
    executor = make_executor(executor_name, context)
    executor.add_node(node)
    try:
        while context.ok():
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass


def run_sim(args) -> None:
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray, Int32MultiArray

    from act_sim_node.contract import messages
    from act_sim_node.contract.qos import CLOCK_QOS, COMMAND_QOS, OBSERVATION_QOS

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("floor_sim", context=context)
    full = args.setup != "minimal"
    image = np.zeros((args.height, args.width, 3), np.uint8)
    zeros = np.zeros(14)
    state = np.zeros(SIM_STATE_SIZE)
    pubs = {"js": node.create_publisher(JointState, "joint_states", OBSERVATION_QOS)}
    if full:
        pubs.update(img=node.create_publisher(Image, "camera/top/image_raw", OBSERVATION_QOS),
                    state=node.create_publisher(Float64MultiArray, "sim_state", OBSERVATION_QOS),
                    reward=node.create_publisher(Int32MultiArray, "reward", OBSERVATION_QOS),
                    clock=node.create_publisher(Clock, "/clock", CLOCK_QOS))
    stamps, done = [], []

    def publish(step: int) -> None:
        stamps.append(time.monotonic_ns())
        if full:
            pubs["img"].publish(messages.image_msg(1, step, image))
            pubs["state"].publish(messages.sim_state_msg(1, step, state))
            pubs["reward"].publish(messages.reward_msg(1, step, 0, 0, step == args.steps + WARMUP_STEPS))
            pubs["clock"].publish(messages.clock_msg(step))
        pubs["js"].publish(messages.joint_state_msg(1, step, zeros, zeros, zeros))

    def on_command(msg) -> None:
        key = messages.header_key(msg)
        if key is None or key[1] != len(stamps) - 1:
            return
        if len(stamps) > args.steps + WARMUP_STEPS:
            done.append(True)
            return
        publish(len(stamps))

    node.create_subscription(JointState, "joint_command", on_command, COMMAND_QOS)
    executor = make_executor(args.executor, context)
    executor.add_node(node)
    want = 2 if args.setup == "full+recorder" else 1
    deadline = time.monotonic() + 60
    while pubs["js"].get_subscription_count() < want and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)   # the other publishers' matches
    publish(0)
    while not done and time.monotonic() < deadline + 600:
        executor.spin_once(timeout_sec=0.1)
    periods = np.diff(np.asarray(stamps[WARMUP_STEPS:], dtype=np.float64)) / 1e6
    print(json.dumps({"p50": float(np.percentile(periods, 50)), "p99": float(np.percentile(periods, 99)),
                      "mean": float(periods.mean()), "steps": int(periods.size)}), flush=True)
    executor.shutdown()
    node.destroy_node()
    context.shutdown()


def run_policy(args) -> None:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Int32MultiArray

    from act_sim_node.contract import messages
    from act_sim_node.contract.qos import COMMAND_QOS, CONTROLLER_QOS

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("floor_policy", context=context)
    pub = node.create_publisher(JointState, "joint_command", COMMAND_QOS)
    full = args.setup != "minimal"
    need = 3 if full else 1
    slots = {}
    command = np.zeros(14)

    def got(key, what) -> None:
        if key is None:
            return
        slot = slots.setdefault(key, set())
        slot.add(what)
        if len(slot) == need:
            del slots[key]
            pub.publish(messages.command_msg(key[0], key[1], command))

    node.create_subscription(JointState, "joint_states", lambda m: got(messages.header_key(m), "js"),
                             CONTROLLER_QOS)
    if full:
        node.create_subscription(Image, "camera/top/image_raw", lambda m: got(messages.header_key(m), "img"),
                                 CONTROLLER_QOS)
        node.create_subscription(Int32MultiArray, "reward", lambda m: got((int(m.data[0]), int(m.data[1])), "r"),
                                 CONTROLLER_QOS)
    spin_until_shutdown(args.executor, context, node)


def run_recorder(args) -> None:
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock  # noqa: F401
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64MultiArray, Int32MultiArray

    from act_sim_node.contract.qos import RECORDER_QOS

    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("floor_recorder", context=context)
    kept = []
    for msg_type, topic in ((JointState, "joint_states"), (JointState, "joint_command"),
                            (Int32MultiArray, "reward"), (Float64MultiArray, "sim_state"),
                            (Image, "camera/top/image_raw")):
        node.create_subscription(msg_type, topic, kept.append, RECORDER_QOS, raw=True)
    spin_until_shutdown(args.executor, context, node)


def measure(args, executor: str, setup: str) -> dict:
    from act_eval_orchestrator.launch import claim_ros_domain, mapped_shm_files, remove_orphaned_shm

    lock = claim_ros_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lock.domain))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    base = [sys.executable, __file__, "--steps", str(args.steps), "--height", str(args.height),
            "--width", str(args.width), "--executor", executor, "--setup", setup]
    others = [subprocess.Popen(base + ["--role", "policy"], env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)]
    if setup == "full+recorder":
        others.append(subprocess.Popen(base + ["--role", "recorder"], env=env, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.DEVNULL))
    sim = subprocess.Popen(base + ["--role", "sim"], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    segments = set()   # Fast DDS shared-memory files the three processes map, removed at the end
    try:
        deadline = time.monotonic() + 900
        while sim.poll() is None and time.monotonic() < deadline:
            for proc in [sim, *others]:
                segments |= mapped_shm_files(proc.pid)
            time.sleep(0.5)
        stdout, stderr = sim.communicate(timeout=max(1.0, deadline - time.monotonic()))
        lines = [line for line in stdout.splitlines() if line.startswith("{")]
        if not lines:
            raise RuntimeError(f"sim process printed no result: {stderr[-500:]}")
        return json.loads(lines[-1])
    finally:
        for proc in [sim, *others]:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        remove_orphaned_shm(segments)   # what a killed or untidy process left in /dev/shm
        lock.release()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--executors", nargs="+", default=["single", "multi", "events"])
    parser.add_argument("--setups", nargs="+", default=["minimal", "full", "full+recorder"])
    parser.add_argument("--repeats", type=int, default=1, help="rounds over all (setup, executor) pairs")
    parser.add_argument("--role", choices=["sim", "policy", "recorder"], help=argparse.SUPPRESS)
    parser.add_argument("--executor", help=argparse.SUPPRESS)
    parser.add_argument("--setup", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:
        {"sim": run_sim, "policy": run_policy, "recorder": run_recorder}[args.role](args)
        return 0
    print(f"lockstep ping-pong floor, {args.steps} steps, image {args.height}x{args.width}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'setup':15s} {'executor':8s} {'p50 ms':>8s} {'p99 ms':>8s} {'mean ms':>8s}")
    for _ in range(args.repeats):   # interleaved rounds: load drifts hit every pair alike
        for setup in args.setups:
            for executor in args.executors:
                r = measure(args, executor, setup)
                print(f"{setup:15s} {executor:8s} {r['p50']:8.3f} {r['p99']:8.3f} {r['mean']:8.3f}", flush=True)
    print(f"load average now {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
