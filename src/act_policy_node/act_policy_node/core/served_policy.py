"""ServedPolicy: what every checkpoint-serving policy (ActPolicy, LeRobotActPolicy) shares.

One home for the facts both kinds of checkpoint agree on: the checkpoint's sha256 is the
policy's identity, `reset()` starts an episode by clearing the executor (chunk queue or
temporal ensembler) and the query count, and an observation must carry every camera the
checkpoint was trained on. Subclasses load their checkpoint, then call `_serve(...)`, and
implement `predict_chunk` / `act`.
"""
from __future__ import annotations

import shutil
from typing import Mapping

from .execution import ExecutionConfig, check_torch_compile, make_executor


#: C++ compilers inductor can use for `torch_compile` (one must be on PATH).
CXX_COMPILERS = ("g++", "c++", "clang++")


def has_cxx_compiler() -> bool:
    """Whether one of CXX_COMPILERS is on PATH."""
    return any(shutil.which(c) for c in CXX_COMPILERS)


class ServedPolicy:
    """Base of the checkpoint-serving policies (see the module docstring).

    Attributes (set by `_serve`): `checkpoint` (has `.sha256`), `config` (our PolicyConfig),
    `execution_config`, `execution` (its mode string), `executor`, `camera_names` (the
    checkpoint's cameras, in the order the model takes them), `device`, `queries` (model
    queries since the last reset), `torch_compile` (how queries run: "eager" until
    `compile_model`).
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
        self.torch_compile = "eager"
        self._compiled_query = None

    def model_query(self, state, images):
        """One forward pass: state (1, state_dim) and images (1, cameras, 3, H, W), both
        normalized float32 tensors -> (1, chunk, action_dim) normalized actions; the model's
        `predict_chunk`, or its compiled form after `compile_model`."""
        if self._compiled_query is not None:
            return self._compiled_query(state, images)
        return self.model.predict_chunk(state, images)

    def compile_model(self, mode: str) -> None:
        """Run every later model query as `mode` says (execution.TORCH_COMPILE_MODES).

        "inductor_frozen": torch.compile the model's `predict_chunk` with inductor, freezing on
        (weights become constants, so oneDNN can use prepacked layouts), static shapes and the
        C++ compiled in this process. Inputs are made contiguous first (the preprocessed images
        come channels-last-strided, and a graph is specialised to one layout). It is queried
        once, eagerly and then compiled, with zeros of the query's shapes (state
        (1, state_dim), images (1, cameras, 3, H, W)), so the compilation (seconds to a
        minute) happens here and not at an episode's first step. Freezing is inductor's
        process-wide setting (`torch._inductor.config.freezing`), left on: set only for the
        compilation (`options`), the graph ran about as slowly as eager (cpu preset, one
        thread: 77 ms against 39 ms with the setting on, eager 73-92 ms). CPU only.
        ValueError (one line) for an unknown mode, another device, no C++ compiler, or a
        compilation that fails.
        """
        check_torch_compile(mode)
        if mode == "eager":
            return
        if self.device != "cpu":
            raise ValueError(f"torch_compile {mode} is for device cpu, not {self.device}")
        if not has_cxx_compiler():
            raise ValueError(f"torch_compile {mode} needs a C++ compiler ({', '.join(CXX_COMPILERS)}) on PATH")
        import torch
        import torch._inductor.config as inductor_config

        inductor_config.freezing = True
        graph = torch.compile(self.model.predict_chunk, dynamic=False, options={"compile_threads": 1})

        def compiled(state, images):
            return graph(state.contiguous(), images.contiguous())
        state = torch.zeros(1, self.config.state_dim)
        images = torch.zeros(1, len(self.camera_names), 3, self.config.image_height_px,
                             self.config.image_width_px)
        try:
            with torch.no_grad():    # as every query runs: freezing applies to inference only
                # eager first: it fills what the model builds lazily (its position-table cache),
                # so the graph is traced with it in place and guards on it being there
                self.model.predict_chunk(state, images)
                compiled(state, images)
        except Exception as exc:  # noqa: BLE001 - inductor raises many kinds; one line for the user
            first = (str(exc).strip().splitlines() or [""])[0][:200]
            raise ValueError(f"torch_compile {mode} failed: {type(exc).__name__}: {first}") from None
        # kept here, not set on the model: dynamo guards on the module, and an attribute added
        # to it after the warm-up would make the first real query compile all over again
        self._compiled_query = compiled
        self.torch_compile = mode

    @property
    def sha256(self) -> str:
        """sha256 hex of the checkpoint's weights file."""
        return self.checkpoint.sha256

    def reset(self) -> None:
        """Start a new episode: clear the chunk queue or the ensemble."""
        self.executor.reset()
        self.queries = 0

    @property
    def query_period_steps(self) -> int:
        """Control steps between model queries: n_action_steps chunked, 1 ensembled (the
        queries fall on steps 0, p, 2p, ... of an episode)."""
        return int(getattr(self.executor, "n_action_steps", 1))

    def check_image_period(self, image_period_steps: int) -> None:
        """Raise ValueError (one line) unless observations with images every
        `image_period_steps` steps (the sim's SimConfig.image_period_steps) hold images at
        every step this policy queries."""
        period = image_period_steps
        if type(period) is not int or period < 1:
            raise ValueError(f"image_period_steps must be an integer >= 1, got {period!r}")
        if self.query_period_steps % period:
            raise ValueError(f"image_period_steps={period}: this policy queries every "
                             f"{self.query_period_steps} step(s) ({self.execution}), and would meet "
                             f"steps without images; use a divisor of {self.query_period_steps}")

    def check_cameras(self, images: Mapping[str, object]) -> None:
        """Raise ValueError when `images` lacks a camera the checkpoint needs."""
        missing = [c for c in self.camera_names if c not in images]
        if missing:
            raise ValueError(f"observation lacks camera(s) {missing} the checkpoint needs")


__all__ = ["CXX_COMPILERS", "ServedPolicy", "has_cxx_compiler"]
