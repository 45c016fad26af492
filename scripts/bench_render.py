#!/usr/bin/env python3
"""Benchmark: what a frame costs with gym-aloha's render settings, ours, and gym-aloha itself.

    source env.sh && python scripts/bench_render.py [--frames 10] [--task transfer_cube]

Renders the same Transfer Cube (or Insertion) states, a short rollout of slow sinusoidal joint
commands, with
  - our AlohaSim under config/sim_gym_aloha.yaml (top camera, 480x640, shadows, 4x MSAA),
  - gym-aloha's own dm_control physics.render of the top camera (same settings),
  - gym-aloha's full observation (top, angle and front_close, all 480x640: what AlohaEnv.step,
    and so LeRobot's eval loop, renders every step although its policies use `top` only),
  - our config/sim.yaml (480x640, no shadows, no MSAA) and config/sim_cpu.yaml (120x160, same),
interleaved frame by frame so that load from other jobs hits every row alike. Prints the median
and mean seconds per frame of each row, the ratio to our gym-aloha-like row, and how our frames
compare with gym-aloha's for each of its three cameras (identical pixels, mean/max |diff|).
"""
import argparse
import pathlib
import statistics
import time

import mujoco
import numpy as np

from act_sim_node.core import constants as C
from act_sim_node.core.config import SimConfig, load_sim_config
from act_sim_node.core.gym_aloha_frames import GymAlohaReference, frame_difference
from act_sim_node.core.poses import sample_initial_poses
from act_sim_node.core.sim import FULL_STATE_SPEC, AlohaSim

ROOT = pathlib.Path(__file__).resolve().parents[1]
GYM_CAMERAS = ("top", "angle", "front_close")  # gym-aloha's get_observation, in its order


def rollout_states(task: str, frames: int) -> list:
    """`frames` integration states: the reset state of pose 0 of seed 0, then every 5th step."""
    sim = AlohaSim(SimConfig(task=task, cameras=[]))
    sim.reset(sample_initial_poses(task, 1, seed=0)[0])
    start = np.array(C.START_ARM_POSE[:6] + (0.5,) + C.START_ARM_POSE[:6] + (0.5,))
    states = [sim.full_state()]
    k = 0
    while len(states) < frames:
        for _ in range(5):
            sim.step(start + 0.3 * np.sin(0.08 * k + np.arange(14)))
            k += 1
        states.append(sim.full_state())
    return states


def timed(fn) -> float:
    begin = time.perf_counter()
    fn()
    return time.perf_counter() - begin


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=10, help="states rendered per row (>= 2)")
    parser.add_argument("--task", default="transfer_cube", choices=["transfer_cube", "insertion"])
    args = parser.parse_args()
    if args.frames < 2:
        parser.error("--frames must be >= 2")
    states = rollout_states(args.task, args.frames)
    over = {"task": args.task}
    sims = {
        "ours, sim_gym_aloha.yaml (top)": AlohaSim(load_sim_config(ROOT / "config/sim_gym_aloha.yaml", over)),
        "ours, sim_gym_aloha.yaml, 3 cameras": AlohaSim(load_sim_config(
            ROOT / "config/sim_gym_aloha.yaml", dict(over, cameras=list(GYM_CAMERAS)))),
        "ours, sim.yaml (480x640 fast)": AlohaSim(load_sim_config(ROOT / "config/sim.yaml", over)),
        "ours, sim_cpu.yaml (120x160 fast)": AlohaSim(load_sim_config(ROOT / "config/sim_cpu.yaml", over)),
    }
    reference = GymAlohaReference(args.task)
    gym_rows = {"gym-aloha physics.render (top)": ("top",),
                "gym-aloha observation (3 cameras)": GYM_CAMERAS}
    times = {name: [] for name in list(sims)[:1] + list(gym_rows) + list(sims)[1:]}
    diffs = {cam: [] for cam in GYM_CAMERAS}
    for index, state in enumerate(states):
        reference.set_state(state)
        for sim in sims.values():
            mujoco.mj_setState(sim.model, sim.data, state, FULL_STATE_SPEC)
            mujoco.mj_forward(sim.model, sim.data)
        for name, sim in sims.items():
            times[name].append(timed(sim.render))
        for name, cams in gym_rows.items():
            times[name].append(timed(lambda cams=cams: reference.render(cams, 480, 640)))
        ours = sims["ours, sim_gym_aloha.yaml, 3 cameras"].render()
        theirs = reference.render(GYM_CAMERAS, 480, 640)
        for cam in GYM_CAMERAS:
            diffs[cam].append(frame_difference(ours[cam], theirs[cam]))
        print(f"frame {index + 1}/{len(states)} done", flush=True)
    base = "ours, sim_gym_aloha.yaml (top)"
    # The first frame of each row also pays for lazy set-up (dm_control makes its GL context
    # on the first render); it is left out of the figures.
    base_median = statistics.median(times[base][1:])
    print(f"\n{args.task}, MUJOCO_GL={__import__('os').environ.get('MUJOCO_GL')}, "
          f"{len(states) - 1} frames per row (first dropped), interleaved")
    print(f"{'row':40s} {'median s/frame':>15s} {'mean s/frame':>13s} {'x ours-gym-like':>16s}")
    for name, values in times.items():
        values = values[1:]
        median = statistics.median(values)
        print(f"{name:40s} {median:15.4f} {statistics.mean(values):13.4f} {median / base_median:16.2f}")
    print("\nours (sim_gym_aloha.yaml) vs gym-aloha, same states:")
    for cam, values in diffs.items():
        worst = min(values, key=lambda d: d.identical_fraction)
        print(f"  {cam:12s} worst of {len(values)} frames: {worst}")
    for sim in sims.values():
        sim.close()
    reference.close()


if __name__ == "__main__":
    main()
