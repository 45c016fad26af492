#!/usr/bin/env python3
"""Benchmark: wall time of an episode through the ROS 2 nodes vs the same sim and policy
looped in one process, for both execution modes, measured side by side in one run, and where
the time of a ROS step goes.

    source env.sh && python scripts/bench_eval.py [--checkpoint zoo/cpu_encoder_s0/best [more ...]] \
        [--episodes 2] [--steps 400] [--modes chunked temporal_ensemble] [--no-breakdown] \
        [--executors events single] [--threads 1 2] [--torch-compile eager inductor_frozen]

Default checkpoint: zoo/cpu_encoder_s0/best when present, else an untrained model of the
`cpu` preset (inference cost does not depend on the weights). `--lerobot-untrained` adds a
LeRobot ACT of the cpu preset's size with random weights, built by LeRobot (issue 9's "the
LeRobot arm's episode time through ROS beside ours"). Several checkpoints, ours or
LeRobot `pretrained_model/` folders (docs/lerobot.md), are measured one after another in the
same run, each through ROS beside its own in-process loop (the in-process policy is loaded as
the node loads it, `policy_loader.load_policy`). The ROS path is the real harness: `act-eval
run` machinery with the sim and policy nodes as separate processes and every message recorded
to MCAP.

`--threads 1 2` repeats every run with the arm's `num_threads` at each count (the policy node
and the in-process policy alike; the count is part of the numerics, so each ROS run is compared
with the in-process loop at its own count). `--torch-compile eager inductor_frozen` does the same
for the arm's `torch_compile` (the node compiles at its start, the in-process policy before its
loop; compile time is in neither episode time, it is printed as the run's wall time).

The breakdown (on unless --no-breakdown) sets ACT_TIMING_DIR for the run, so every node and
the recorder keep per-step durations and time marks (act_sim_node.contract.timing); it adds
~20 clock reads per step and changes nothing that is published or recorded. It prints p50 /
p99 per step of: the sim (command check, physics, render, publish), the DDS hops (publish ->
callback entry in the other process: transport, executor wake-up, deserialization), the
policy (reading messages, compute = preprocess + model + ensembling, model alone, publish),
the recorder's callbacks, and the fixed costs per episode (connect, parameter set, reset,
draining the recording, bag write, steps the sim's unused episode 0 ran).
"""
import argparse
import dataclasses
import json
import os
import pathlib
import sys
import tempfile
import time

import numpy as np
from act_policy_node.core import numerics

numerics.apply(numerics.requested_profile())   # as the policy nodes: before torch loads
import torch  # noqa: E402  # before MuJoCo (docs/known_issues.md)

ROOT = pathlib.Path(__file__).resolve().parents[1]
DEFAULT_CHECKPOINT = ROOT / "zoo/cpu_encoder_s0/best"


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


def untrained_lerobot_checkpoint(folder: pathlib.Path, preset: pathlib.Path) -> pathlib.Path:
    """A LeRobot ACT at `preset`'s size (width, layers, chunk, image size; the top camera),
    random weights and statistics, saved by LeRobot itself (its `save_pretrained`, in
    ACT_LEROBOT_PYTHON: the LeRobot venv of scripts/setup_lerobot_env.sh) as a
    `pretrained_model/` folder. The same builder the LeRobot equivalence tests use."""
    import subprocess

    from act_policy_node.core.config import load_config

    sys.path.insert(0, str(ROOT / "src/act_policy_node/test"))
    from lerobot_cases import lerobot_env

    python = os.environ.get("ACT_LEROBOT_PYTHON", "")
    if not python or not pathlib.Path(python).is_file():
        raise SystemExit(f"bench_eval: error: --lerobot-untrained needs LeRobot's Python: "
                         f"ACT_LEROBOT_PYTHON={python!r} (source env.sh after scripts/setup_lerobot_env.sh)")
    cfg = load_config(preset)
    out = folder / f"lerobot_untrained_{preset.stem}"
    case = {"name": out.name, "checkpoint_dir": str(out), "state_dim": cfg.state_dim,
            "action_dim": cfg.action_dim, "image_hw": [cfg.image_height_px, cfg.image_width_px],
            "chunk_size": cfg.chunk_size_steps, "n_action_steps": cfg.chunk_size_steps,
            "dim_model": cfg.hidden_dim, "n_heads": cfg.n_heads, "dim_feedforward": cfg.ff_dim,
            "n_encoder_layers": cfg.enc_layers, "n_decoder_layers": cfg.dec_layers,
            "n_vae_encoder_layers": cfg.vae_enc_layers, "latent_dim": cfg.latent_dim,
            "use_vae": True, "cameras": ["top"], "seed": 0}
    spec = folder / "lerobot_spec.json"
    spec.write_text(json.dumps({"cases": [case], "threads": 1}))
    proc = subprocess.run([python, str(ROOT / "src/act_policy_node/test/lerobot_reference.py"), str(spec)],
                          capture_output=True, text=True, env=lerobot_env(folder), timeout=1200)
    if proc.returncode != 0:
        raise SystemExit(f"bench_eval: error: building the LeRobot checkpoint failed: "
                         f"{proc.stderr.strip().splitlines()[-1:]}")
    return out


def _ms(values_ns, n_steps: int):
    """(p50, p99 over the samples, sum / n_steps, samples) in ms; None without samples."""
    arr = np.asarray(list(values_ns), dtype=np.float64) / 1e6
    if not arr.size:
        return None
    return (float(np.percentile(arr, 50)), float(np.percentile(arr, 99)), float(arr.sum()) / n_steps, int(arr.size))


def in_process_breakdown(sim, policy, poses, steps, rollout):
    """Wall time per episode of the in-process loop, and its per-step render / model / policy
    durations (wrappers around the same objects; ~3 clock reads per step)."""
    render, predict = sim.render, policy.model_query
    act = policy.act
    rows = {"render": [], "model": [], "policy act": []}

    def timed(fn, row):
        def call(*a, **k):
            t = time.monotonic_ns()
            out = fn(*a, **k)
            rows[row].append(time.monotonic_ns() - t)
            return out
        return call

    sim.render, policy.model_query, policy.act = timed(render, "render"), timed(predict, "model"), \
        timed(act, "policy act")
    try:
        walls = [rollout(sim, policy, pose, steps)["wall_time_s"] for pose in poses]
    finally:
        del sim.render, policy.model_query, policy.act
    return walls, rows


def ros_breakdown(folder: pathlib.Path, steps: int):
    """Per-step rows {name: [ns per step]} and fixed costs {name: [values]} from the timing
    files of one run (episodes >= 1: the runner's; episode 0 is the sim's start-up one)."""
    from act_sim_node.contract.timing import read_timing

    files = {}
    for path in folder.glob("*.json"):
        data = read_timing(path)
        files.setdefault(data["role"], []).append(data)
    if not {"sim", "policy", "runner"} <= set(files):
        return None, None
    sim, pol, run = (files[r][0] for r in ("sim", "policy", "runner"))
    episodes = sorted({e for (e, _s) in run["marks_ns"].get("recorder received joint_states", {}) if e >= 1})

    def dur(table, name):
        rows = table["durations_ns"].get(name, {})
        return [v for (e, s), v in rows.items() if e in episodes]

    def hop(src, a, dst, b, shift=0):
        ma, mb = src["marks_ns"].get(a, {}), dst["marks_ns"].get(b, {})
        return [mb[(e, s + shift)] - t for (e, s), t in ma.items() if e in episodes and (e, s + shift) in mb]

    sim_js = sim["marks_ns"].get("sim publishes joint_states", {})
    period = [sim_js[(e, s + 1)] - t for (e, s), t in sim_js.items() if e in episodes and (e, s + 1) in sim_js]
    compute = pol["durations_ns"].get("policy compute", {})
    model = pol["durations_ns"].get("policy model", {})
    rest = [v - model.get(k, 0) for k, v in compute.items() if k[0] in episodes]
    rows = {
        "sim: command check": dur(sim, "sim command check"),
        "sim: physics (10 mj_step + mj_forward, reward)": dur(sim, "sim physics"),
        "sim: render": dur(sim, "sim render"),
        "sim: build + publish 5 messages": dur(sim, "sim publish"),
        "DDS sim -> policy: image (publish -> callback)": hop(sim, "sim publishes images", pol,
                                                              "policy received top image"),
        "DDS sim -> policy: joint_states (publish -> callback)": hop(sim, "sim publishes joint_states", pol,
                                                                    "policy received joint_states"),
        "policy: read messages (all topics)": dur(pol, "policy read messages"),
        "policy: compute (preprocess+model+executor)": [v for k, v in compute.items() if k[0] in episodes],
        "policy:   of which model": [v for k, v in model.items() if k[0] in episodes],
        "policy:   of which the rest": rest,
        "policy: build + publish command": dur(pol, "policy publish"),
        "DDS policy -> sim: command (publish -> callback)": hop(pol, "policy publishes command", sim,
                                                                "sim received command"),
        "sim waits (joint_states out -> command in)": hop(sim, "sim publishes joint_states", sim,
                                                          "sim received command"),
        "recorder: callbacks (6 messages)": dur(run, "recorder callbacks"),
        "recorder lag: command (publish -> callback)": hop(pol, "policy publishes command", run,
                                                           "recorder received joint_command"),
        "step period (sim joint_states k -> k+1)": period,
    }
    fixed = dict(run["values"])
    for name, values in sim["values"].items():
        fixed[name] = values
    return rows, fixed


def offline_deserialize_ns(height: int, width: int, repeats: int = 2000) -> dict:
    """rclpy's (de)serialization of same-sized messages, timed alone (what a callback's
    message costs before the callback runs)."""
    from rclpy.serialization import deserialize_message, serialize_message

    from act_sim_node.contract import messages

    msgs = {"image": messages.image_msg(1, 5, np.zeros((height, width, 3), np.uint8)),
            "joint_states": messages.joint_state_msg(1, 5, np.zeros(14), np.zeros(14), np.zeros(14)),
            "reward": messages.reward_msg(1, 5, 0, 0, False),
            "sim_state": messages.sim_state_msg(1, 5, np.zeros(60)),
            "command": messages.command_msg(1, 5, np.zeros(14))}
    out = {}
    for name, msg in msgs.items():
        data = serialize_message(msg)
        started = time.perf_counter_ns()
        for _ in range(repeats):
            deserialize_message(data, type(msg))
        out[name] = (time.perf_counter_ns() - started) / repeats
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", nargs="+", default=None,
                        help="one or more checkpoints (ours: <stem>; LeRobot: a pretrained_model folder)")
    parser.add_argument("--lerobot-untrained", action="store_true",
                        help="also measure a LeRobot ACT at the cpu preset's size (random weights, built by "
                             "LeRobot in ACT_LEROBOT_PYTHON), after the checkpoints")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--sim-config", default=str(ROOT / "config/sim_cpu.yaml"))
    parser.add_argument("--modes", nargs="+", default=["chunked", "temporal_ensemble"])
    parser.add_argument("--executors", nargs="+", default=[None],
                        help="ROS runs with each ACT_RCLPY_EXECUTOR (events | single | multi), side by side; "
                             "default: the harness's default")
    parser.add_argument("--threads", nargs="+", type=int, default=[1],
                        help="the arm's num_threads (policy node and in-process); several: one run each")
    parser.add_argument("--torch-compile", nargs="+", default=["eager"], choices=["eager", "inductor_frozen"],
                        help="the arm's torch_compile (policy node and in-process); several: one run each")
    parser.add_argument("--image-period", nargs="+", type=int, default=[1],
                        help="the experiment's image_period_steps (the sim renders every N-th step only; "
                             "chunked only: temporal_ensemble runs with 1)")
    parser.add_argument("--no-breakdown", action="store_true", help="no per-step timing (ratios only)")
    parser.add_argument("--json", default=None, help="also write all figures to this JSON file")
    args = parser.parse_args()
    from act_eval_orchestrator.core.inprocess import make_sim, rollout_in_process
    from act_eval_orchestrator.runner import RunRequest, run_main
    from act_policy_node.core.execution import ExecutionConfig
    from act_policy_node.core.policy_loader import checkpoint_format, load_policy
    from act_sim_node.contract.spin import EXECUTOR_ENV, executor_name
    from act_sim_node.core.config import load_sim_config

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="bench_eval_"))
    if args.checkpoint:
        checkpoints = [pathlib.Path(c) for c in args.checkpoint]
    elif DEFAULT_CHECKPOINT.with_suffix(".safetensors").is_file():
        checkpoints = [DEFAULT_CHECKPOINT]
    else:
        checkpoints = [untrained_checkpoint(tmp)]
    if args.lerobot_untrained:
        checkpoints.append(untrained_lerobot_checkpoint(tmp, ROOT / "config/policy/cpu.yaml"))
    suite = ROOT / "config/poses/transfer_cube_50.yaml"
    import yaml

    poses = yaml.safe_load(suite.read_text())["poses"][: args.episodes]
    torch.set_num_threads(1)  # the policy node's default, for a like-for-like comparison
    sim_cfg = load_sim_config(args.sim_config)

    def periods_of(mode):   # the image periods measured in `mode`: ensembled queries need every frame
        return list(dict.fromkeys(args.image_period)) if mode == "chunked" else [1]

    sims = {p: make_sim("transfer_cube", dataclasses.replace(sim_cfg, image_period_steps=p), args.steps)
            for p in sorted({p for mode in args.modes for p in periods_of(mode)})}
    print(f"checkpoint(s) {', '.join(map(str, checkpoints))}: {args.episodes} episode(s) of {args.steps} "
          f"steps, Transfer Cube, "
          f"sim config {pathlib.Path(args.sim_config).name}; load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores", flush=True)
    results = {}
    n_steps = args.episodes * args.steps
    for index, checkpoint in enumerate(checkpoints):
        kind = f"{index}:{checkpoint_format(checkpoint)}"   # in the labels when there are several
        for mode in args.modes:
            for threads, compiled, period in [(t, c, p) for t in args.threads for c in args.torch_compile
                                              for p in periods_of(mode)]:
                torch.set_num_threads(threads)   # in process as the node (the arm's num_threads)
                policy = load_policy(checkpoint, execution=ExecutionConfig(mode=mode), device="cpu")
                policy.compile_model(compiled)
                local, local_rows = in_process_breakdown(sims[period], policy, poses, args.steps,
                                                         rollout_in_process)
                for executor in args.executors:
                    if executor:
                        os.environ[EXECUTOR_ENV] = executor
                    label = (f"{kind}/" if len(checkpoints) > 1 else "") + f"{mode}/{executor_name()}" + \
                        (f"/{threads} threads" if args.threads != [1] else "") + \
                        (f"/{compiled}" if args.torch_compile != ["eager"] else "") + \
                        (f"/images every {period}" if args.image_period != [1] else "")
                    results[label] = ros_run(args, mode, executor_name(), checkpoint, suite, tmp, local,
                                             local_rows, run_main, RunRequest, n_steps, threads, index, compiled,
                                             period)
    torch.set_num_threads(1)
    print(f"\n{'[checkpoint/]execution/executor[/options]':44s} {'in-process s/ep':>16s} {'ROS s/ep':>10s} "
          f"{'ROS/in-process':>15s} {'ROS episodes/min':>17s} {'run wall s':>11s}")
    for mode, r in results.items():
        lo, ro = float(np.mean(r["in_process_s"])), float(np.mean(r["ros_s"]))
        print(f"{mode:44s} {lo:16.2f} {ro:10.2f} {ro / lo:15.3f} {60.0 / ro:17.1f} {r['run_wall_s']:11.1f}")
    print_breakdown(args, results, sim_cfg)
    print(f"(bags and timing files of this run: {tmp}); load average now {os.getloadavg()[0]:.2f}")
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=1, default=str))
    return 0


def ros_run(args, mode, executor, checkpoint, suite, tmp, local, local_rows, run_main, RunRequest, n_steps,
            threads=1, index=0, compiled="eager", period=1):
    """One `act-eval run` of the benchmark's episodes; its figures beside the in-process ones."""
    from act_sim_node.contract.timing import TIMING_DIR_ENV, forget_process_timing, process_timing

    name = f"bench_c{index}_{mode}_{executor}_t{threads}_{compiled}_p{period}"
    exp = {"name": name, "task": "transfer_cube", "pose_suite": str(suite),
           "pose_indices": list(range(args.episodes)), "episode_length_steps": args.steps,
           "sim_config": args.sim_config, "record_images": "every_k", "record_every_k": 20,
           "arms": [{"name": mode, "policy": "act", "execution": mode, "num_threads": threads,
                     "torch_compile": compiled, "checkpoints": {0: str(checkpoint)}}],
           "image_period_steps": period}
    exp_path = tmp / f"{name}.yaml"
    exp_path.write_text(json.dumps(exp))
    timing_dir = tmp / f"timing_{name}"
    if not args.no_breakdown:
        os.environ[TIMING_DIR_ENV] = str(timing_dir)
    forget_process_timing("runner")
    started = time.monotonic()
    try:
        run_main(RunRequest(config=exp_path, bags_root=tmp / "bags", progress=False, report=False))
    finally:
        os.environ.pop(TIMING_DIR_ENV, None)
    run_wall = time.monotonic() - started
    if not args.no_breakdown:
        process_timing("runner").write()
        forget_process_timing("runner")
    ros = [json.loads(p.read_text())["wall_time_s"]
           for p in sorted((tmp / "bags" / name).glob("*/seed0/pose*/episode.json"))]
    lo, ro = float(np.mean(local)), float(np.mean(ros))
    result = {"in_process_s": local, "ros_s": ros, "ratio": ro / lo, "run_wall_s": run_wall,
              "in_process_rows": {k: _ms(v, n_steps) for k, v in local_rows.items()}}
    if not args.no_breakdown:
        rows, fixed = ros_breakdown(timing_dir, args.steps)
        result["ros_rows"] = {k: _ms(v, n_steps) for k, v in (rows or {}).items()}
        result["fixed"] = fixed
    return result


def print_breakdown(args, results, sim_cfg) -> None:
    if not args.no_breakdown:
        for mode, r in results.items():
            print(f"\n{mode}: ms; p50 / p99 over the samples (a step, or a model query), and their sum "
                  f"per step ({args.episodes} x {args.steps} steps)")
            print(f"  {'':55s} {'p50':>8s} {'p99':>8s} {'per step':>8s} {'samples':>7s}")
            lo = float(np.mean(r["in_process_s"]))
            print(f"  {'in-process step (wall / steps)':55s} {'':>8s} {'':>8s} {1000 * lo / args.steps:8.3f}")
            for name, v in r["in_process_rows"].items():
                if v:
                    print(f"  {'in-process ' + name:55s} {v[0]:8.3f} {v[1]:8.3f} {v[2]:8.3f} {v[3]:7d}")
            print(f"  {'ROS step (wall / steps)':55s} {'':>8s} {'':>8s} "
                  f"{1000 * float(np.mean(r['ros_s'])) / args.steps:8.3f}")
            for name, v in r.get("ros_rows", {}).items():
                if v:
                    print(f"  {name:55s} {v[0]:8.3f} {v[1]:8.3f} {v[2]:8.3f} {v[3]:7d}")
            print("  fixed costs per episode (s; one value per episode):")
            for name, values in (r.get("fixed") or {}).items():
                print(f"    {name:53s} {' '.join(f'{v:.3f}' for v in values)}")
        print("\nrclpy deserialize_message alone, us per message (offline, same sizes): " + ", ".join(
            f"{k} {v / 1000:.1f}" for k, v in offline_deserialize_ns(sim_cfg.image_height_px,
                                                                      sim_cfg.image_width_px).items()))


if __name__ == "__main__":
    sys.exit(main())
