"""Loading the ALOHA scenes from gym-aloha's assets, with the one documented patch.

The stock end-effector scenes weld each gripper to a mocap body with solimp ".25 .25 0.001";
on MuJoCo 3.x the weld then lags the mocap target by ~12 cm and scripted demonstrations fail.
We stiffen both welds to solimp "0.9 0.99 0.001" (measured choice: docs/deviations.md). The joint-space
scenes, which policies are evaluated in, are loaded unmodified.
"""
from __future__ import annotations

import functools
import pathlib
from typing import Dict, Union

import mujoco

from .tasks import Task, as_task

STOCK_WELD_SOLIMP = 'solref="0.01 1" solimp=".25 .25 0.001"'
STIFF_WELD_SOLIMP = 'solref="0.01 1" solimp="0.9 0.99 0.001"'


def assets_dir() -> pathlib.Path:
    """gym-aloha's asset folder (scene XMLs and meshes)."""
    import gym_aloha  # imported lazily: it pulls in gymnasium, needed only for the path

    return pathlib.Path(gym_aloha.__file__).parent / "assets"


@functools.lru_cache(maxsize=1)
def _asset_bytes() -> Dict[str, bytes]:
    folder = assets_dir()
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def scene_xml(task: Union[str, Task], end_effector: bool) -> str:
    """The task's scene XML text (tasks.Task.scene_file or .ee_scene_file), with the weld
    patch applied to end-effector scenes."""
    task = as_task(task)
    name = task.ee_scene_file if end_effector else task.scene_file
    xml = _asset_bytes()[name].decode()
    if end_effector:
        if xml.count(STOCK_WELD_SOLIMP) != 2:
            raise RuntimeError(
                f"{name}: expected two welds with {STOCK_WELD_SOLIMP}; gym-aloha's assets changed"
            )
        xml = xml.replace(STOCK_WELD_SOLIMP, STIFF_WELD_SOLIMP)
    return xml


def load_model(task: Union[str, Task], end_effector: bool = False) -> mujoco.MjModel:
    """Compile the task's scene (joint-space by default, end-effector for scripted demos).

    Raises:
        RuntimeError: the scene's qpos size is not the registry's robot + objects layout.
    """
    task = as_task(task)
    model = mujoco.MjModel.from_xml_string(scene_xml(task, end_effector), assets=_asset_bytes())
    if model.nq != task.model_nq:
        raise RuntimeError(f"{task.name} scene has nq={model.nq}, but its registry entry lays out "
                           f"{task.robot_qpos_size} robot + {task.pose_length} object values")
    return model
