"""One entry point for every checkpoint the harness serves, chosen by what the path holds.

- a folder: a LeRobot ACT `pretrained_model/` (config.json + model.safetensors, statistics in
  the processor files or, before LeRobot 0.4, in the weights) -> LeRobotActPolicy;
- anything else: our own checkpoint `<stem>` (`<stem>.safetensors` + `<stem>.json`) -> ActPolicy.

The policy node and the audit's re-policy load through here, and checkpoint.checkpoint_sha256
(the recorded identity) accepts both, so a LeRobot checkpoint is evaluated, recorded and
audited exactly like ours (docs/lerobot.md).
The execution (chunked / temporal ensembling) is always the caller's ExecutionConfig: the
harness decides how a policy is executed, for LeRobot checkpoints too (LeRobot's own
`n_action_steps` / `temporal_ensemble_coeff` are in `LeRobotActPolicy.checkpoint`).
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence, Union

from act_sim_node.core.constants import SCENE_CAMERAS

from .checkpoint import checkpoint_paths
from .execution import ExecutionConfig
from .inference import DEFAULT_EXECUTION, ActPolicy
from .lerobot_policy import LeRobotActPolicy

LEROBOT, OURS = "lerobot", "act"


def checkpoint_format(path) -> str:
    """"lerobot" for a folder (a LeRobot pretrained_model), "act" for our `<stem>`."""
    return LEROBOT if Path(path).is_dir() else OURS


def load_policy(checkpoint, execution: ExecutionConfig = DEFAULT_EXECUTION, device: str = "cpu",
                cameras: Optional[Sequence[str]] = SCENE_CAMERAS
                ) -> Union[ActPolicy, LeRobotActPolicy]:
    """The policy serving `checkpoint` with `execution` on `device`.

    `cameras`: the cameras the simulation can render (default: the stock scenes'); a LeRobot
    checkpoint that needs another camera is refused. Raises CheckpointError (one line).
    """
    if checkpoint_format(checkpoint) == LEROBOT:
        if not (Path(checkpoint) / "config.json").is_file() and any(Path(checkpoint).glob("*.json")):
            checkpoint_paths(checkpoint)  # a folder of ours: says "name a checkpoint in it, one of ..."
        return LeRobotActPolicy(checkpoint, execution=execution, device=device, cameras=cameras)
    return ActPolicy(checkpoint, execution=execution, device=device)

