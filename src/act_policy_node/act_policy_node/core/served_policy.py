"""ServedPolicy: what every checkpoint-serving policy (ActPolicy, LeRobotActPolicy) shares.

One home for the facts both kinds of checkpoint agree on: the checkpoint's sha256 is the
policy's identity, `reset()` starts an episode by clearing the executor (chunk queue or
temporal ensembler) and the query count, and an observation must carry every camera the
checkpoint was trained on. Subclasses load their checkpoint, then call `_serve(...)`, and
implement `predict_chunk` / `act`.
"""
from __future__ import annotations

from typing import Mapping

from .execution import ExecutionConfig, make_executor


class ServedPolicy:
    """Base of the checkpoint-serving policies (see the module docstring).

    Attributes (set by `_serve`): `checkpoint` (has `.sha256`), `config` (our PolicyConfig),
    `execution_config`, `execution` (its mode string), `executor`, `camera_names` (the
    checkpoint's cameras, in the order the model takes them), `device`, `queries` (model
    queries since the last reset).
    """

    def _serve(self, checkpoint, execution: ExecutionConfig, device: str) -> None:
        """Set the shared attributes once the checkpoint is loaded (checkpoint.config is a
        PolicyConfig); the executor is checked against the checkpoint's chunk size."""
        if not isinstance(execution, ExecutionConfig):
            raise TypeError(f"execution must be an ExecutionConfig (got {type(execution).__name__})")
        self.checkpoint, self.config, self.device = checkpoint, checkpoint.config, device
        self.execution_config = execution
        self.execution = execution.mode
        self.executor = make_executor(execution, self.config.chunk_size_steps)
        self.camera_names = list(self.config.camera_names)
        self.queries = 0

    @property
    def sha256(self) -> str:
        """sha256 hex of the checkpoint's weights file."""
        return self.checkpoint.sha256

    def reset(self) -> None:
        """Start a new episode: clear the chunk queue or the ensemble."""
        self.executor.reset()
        self.queries = 0

    def check_cameras(self, images: Mapping[str, object]) -> None:
        """Raise ValueError when `images` lacks a camera the checkpoint needs."""
        missing = [c for c in self.camera_names if c not in images]
        if missing:
            raise ValueError(f"observation lacks camera(s) {missing} the checkpoint needs")


__all__ = ["ServedPolicy"]
