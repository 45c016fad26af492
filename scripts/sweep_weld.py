#!/usr/bin/env python3
"""Measure how many scripted demonstrations succeed for a given end-effector weld setting.

    source env.sh && python scripts/sweep_weld.py [--episodes 50] ['solimp="0.9 0.99 0.001"' ...]

For each weld setting (the attribute text that replaces the stock `solref="0.01 1"
solimp=".25 .25 0.001"` of both mocap welds) and each task: poses drawn with
np.random.default_rng(0), the scripted waypoint policy rolled out in the end-effector scene,
its joint trajectory replayed in the joint-space scene (what decides whether the original keeps
an episode). Prints replays reaching reward 4 and end-effector rollouts reaching reward 4.
This produced the table in docs/deviations.md.
"""
import argparse

import mujoco
import numpy as np

from act_sim_node.core import scenes
from act_sim_node.core.config import SimConfig
from act_sim_node.core.demos import scripted_joint_targets
from act_sim_node.core.poses import sample_initial_pose
from act_sim_node.core.rewards import is_success
from act_sim_node.core.sim import AlohaEESim, AlohaSim
from act_sim_node.core.tasks import get_task, task_names

DEFAULT_SETTINGS = ['solimp="0.9 0.95 0.001"', 'solimp="0.95 0.99 0.001"', 'solimp="0.8 0.9 0.001"',
                    'solref="0.02 1" solimp="0.9 0.95 0.001"', 'solimp="0.9 0.99 0.001"']


def ee_sim_with_weld(task: str, weld: str) -> AlohaEESim:
    if "solref" not in weld:
        weld = 'solref="0.01 1" ' + weld
    xml = scenes.scene_xml(task, end_effector=True).replace(scenes.STIFF_WELD_SOLIMP, weld)
    sim = AlohaEESim(SimConfig(task=task, cameras=[]))   # no cameras: no renderer tied to the model
    sim.model = mujoco.MjModel.from_xml_string(xml, assets=scenes._asset_bytes())
    sim.data = mujoco.MjData(sim.model)
    return sim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="*", default=DEFAULT_SETTINGS)
    parser.add_argument("--episodes", type=int, default=50)
    args = parser.parse_args()
    print(f"{'weld setting':45s} {'task':14s} {'replays kept':>13s} {'EE reward 4':>12s}")
    for weld in args.settings:
        for task in sorted(task_names()):   # insertion first, as the table in docs/deviations.md
            ee, joint = ee_sim_with_weld(task, weld), AlohaSim(SimConfig(task=task, cameras=[]))
            rng = np.random.default_rng(0)
            kept = ee_ok = 0
            for _ in range(args.episodes):
                pose = sample_initial_pose(task, rng)
                targets, ee_max = scripted_joint_targets(ee, task, pose, get_task(task).episode_length_steps)
                joint.reset(pose)
                for target in targets:
                    obs = joint.step(target)
                kept += is_success(obs.max_reward)
                ee_ok += is_success(ee_max)
            print(f"{weld:45s} {task:14s} {kept:>6d}/{args.episodes:<6d} {ee_ok:>5d}/{args.episodes}", flush=True)


if __name__ == "__main__":
    main()
