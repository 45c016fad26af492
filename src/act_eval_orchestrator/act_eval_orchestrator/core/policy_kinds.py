"""Policy kinds: what an arm's `policy:` names, in one table.

Each kind says which `act_policy_node` executable serves it, whether its arms need one
checkpoint per training seed, the ROS parameters (`-p name:=value`) its node gets, what the
episode record says about its execution, and how the audit re-creates it (`make_repolicy`) to
re-compute every command. A new kind is one `PolicyKind` entry here plus its node.

The re-policy interface (`RePolicy`), used in closed loop by the audit:
    cameras: tuple of camera names whose images `act` reads (may be empty);
    reset(full_state): start an episode from the (n,) float64 mjSTATE_INTEGRATION state of
        step 0 (the state the sim published on `/sim_state` after its reset);
    act(step, qpos, images) -> (14,) float64 command for control step `step` (0-based) from
        the observed qpos (14,) float64 rad and {camera: (H, W, 3) uint8} images.

No rclpy here; torch and MuJoCo are imported only when a re-policy is made.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from act_policy_node.core.execution import MODES as EXECUTION_MODES

from .paths import resolve_path


def _resolve(path: str, root=None):
    return resolve_path(path, root)


@dataclasses.dataclass(frozen=True)
class PolicyKind:
    """One kind of policy an experiment arm can name.

    Fields:
        name: the `policy:` value in experiment configs and `policy` in episode.json.
        executable: the `act_policy_node` console script serving it (`ros2 run act_policy_node X`).
        needs_checkpoint: arms of this kind have `checkpoints: {seed: path}` (else `seeds:`).
        node_params: (arm, seed, task, steps) -> {parameter: value} for the node.
        execution_record: arm -> the `execution` string episode.json records.
        make_repolicy: (arm, seed, task, steps, root) -> RePolicy (see the module docstring).
        recorded_executions: every string `execution_record` can give (episode records are
            checked against the union over the kinds).
        reads_images: its policy reads camera images, so its node takes the experiment's
            `image_period_steps` (and refuses one its queries do not fit).
        node_name: the ROS node name of its executable (its lifecycle services live under it).
        reconfigurable: the node parameters a lifecycle swap may change (deactivate, cleanup,
            set them, configure, activate) instead of starting a new process; () = never.
    """

    name: str
    executable: str
    needs_checkpoint: bool
    node_params: Callable[[Any, int, str, int], Dict[str, object]]
    execution_record: Callable[[Any], str]
    make_repolicy: Callable[..., Any]
    recorded_executions: Tuple[str, ...]
    reads_images: bool = False
    node_name: str = ""
    reconfigurable: Tuple[str, ...] = ()

    def checkpoint(self, arm, seed: int) -> Optional[str]:
        """The checkpoint path (as written in the config) of (arm, seed); None if none needed."""
        return arm.checkpoints.get(seed) if self.needs_checkpoint else None


# ---------------------------------------------------------------------------------- act
def _act_params(arm, seed: int, task: str, steps: int) -> Dict[str, object]:
    return {"checkpoint": str(_resolve(arm.checkpoints[seed])), **arm.execution_config.to_ros_params(),
            "device": arm.device, "num_threads": arm.num_threads, "torch_compile": arm.torch_compile}


class ActRePolicy:
    """The ACT checkpoint of (arm, seed) with the arm's execution settings, inference threads,
    torch_compile mode and device, as the policy node runs it."""

    def __init__(self, checkpoint_path, execution, device: str = "cpu", num_threads: int = 1,
                 torch_compile: str = "eager"):
        import torch

        from act_policy_node.core.policy_loader import load_policy

        # as the policy node's num_threads: the thread count is part of the numerics
        torch.set_num_threads(int(num_threads))
        # ours or a LeRobot pretrained_model folder, as the node chooses (docs/lerobot.md)
        self.policy = load_policy(checkpoint_path, execution=execution, device=device)
        self.policy.compile_model(torch_compile)    # as the node does, before its first query
        self.cameras: Tuple[str, ...] = tuple(self.policy.camera_names)

    def reset(self, full_state: np.ndarray) -> None:
        self.policy.reset()

    def act(self, step: int, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        """`images` may lack cameras at steps the sim does not render (image_period_steps):
        the policy needs them only when it queries (ValueError otherwise)."""
        return np.asarray(self.policy.act(qpos, {c: images[c] for c in self.cameras if c in images}),
                          np.float64)


def _act_repolicy(arm, seed: int, task: str, steps: int, root=None) -> ActRePolicy:
    return ActRePolicy(_resolve(arm.checkpoints[seed], root), arm.execution_config, arm.device,
                       arm.num_threads, arm.torch_compile)


# ----------------------------------------------------------------------------- scripted
def _scripted_params(arm, seed: int, task: str, steps: int) -> Dict[str, object]:
    return {"task": task, "episode_length_steps": steps}


class ScriptedRePolicy:
    """The scripted waypoint planner, as `scripted_policy` runs it: planned at step 0 from the
    objects' pose in the step-0 state, then step k answered with the rollout's joints at k."""

    cameras: Tuple[str, ...] = ()

    def __init__(self, task: str, steps: int):
        from act_policy_node.core.scripted import ScriptedPolicy

        self.task, self.steps = task, int(steps)
        self._policy = ScriptedPolicy(task, self.steps)

    def reset(self, full_state: np.ndarray) -> None:
        from act_sim_node.core.tasks import object_pose_from_state

        self._policy.reset(object_pose_from_state(self.task, np.asarray(full_state, np.float64)))

    def act(self, step: int, qpos: np.ndarray, images: Dict[str, np.ndarray]) -> np.ndarray:
        return np.asarray(self._policy.act(step), np.float64)


def _scripted_repolicy(arm, seed: int, task: str, steps: int, root=None) -> ScriptedRePolicy:
    return ScriptedRePolicy(task, steps)


#: Every policy kind by name.
POLICY_KINDS: Dict[str, PolicyKind] = {
    "act": PolicyKind("act", "policy", True, _act_params, lambda arm: arm.execution_config.mode, _act_repolicy,
                      recorded_executions=EXECUTION_MODES, reads_images=True, node_name="act_policy",
                      # the checkpoint and its execution; numerics, device, threads and
                      # torch_compile are the process's (a new process when they change)
                      reconfigurable=("checkpoint", "execution", "n_action_steps", "ensemble_k")),
    "scripted": PolicyKind("scripted", "scripted_policy", False, _scripted_params,
                           lambda arm: "scripted", _scripted_repolicy, recorded_executions=("scripted",),
                           node_name="scripted_policy", reconfigurable=("task", "episode_length_steps")),
}


def policy_kind(name: str) -> PolicyKind:
    """The PolicyKind called `name`; ValueError naming the known kinds."""
    try:
        return POLICY_KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"policy {name!r} is not a known policy kind "
                         f"({', '.join(POLICY_KINDS)})") from None


def recorded_executions() -> Tuple[str, ...]:
    """Every `execution` an episode record may hold (the kinds' recorded_executions, in order)."""
    return tuple(dict.fromkeys(e for kind in POLICY_KINDS.values() for e in kind.recorded_executions))


def policy_names() -> Tuple[str, ...]:
    """The kinds' names, in table order (experiment configs' `policy:` choices)."""
    return tuple(POLICY_KINDS)
