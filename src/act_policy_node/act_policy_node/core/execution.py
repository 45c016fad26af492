"""How a policy's action chunks become one command per control step.

Two small stateful helpers with the same interface (`reset()`, `needs_chunk(step)`,
`step(chunk)`), so execution mode is a config switch:

- `ChunkQueue` (chunked execution): query the model every `n_action_steps` steps and execute
  the first `n_action_steps` actions of the chunk open-loop.
- `TemporalEnsembler`: query every step; the action for step t is the weighted mean of all
  predictions made for t by the chunks issued at t-chunk+1 .. t, with weights
  w_i = exp(-k * i), normalized, where i = 0 is the OLDEST prediction (original ACT). State is
  O(chunk * action_dim): for each pending future step a weighted sum, a weight sum and a count
  (a prediction's rank among those for its step is fixed when it is made, because every older
  prediction for that step was made earlier). Equal to the original O(T^2) buffer to ~1e-12.

`ExecutionConfig` is the one description of these settings (one default per field, validated
once); experiment arms, the policy node's ROS parameters and episode records all convert to
and from it.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Mapping, Optional

import numpy as np

#: Execution modes, in the order the docs list them.
MODES = ("chunked", "temporal_ensemble")
#: The most CPU intra-op threads a served policy may use (an experiment arm's `num_threads`,
#: the node's `num_threads` parameter): more than any host here has cores, few enough that a
#: typo cannot ask torch for thousands of threads.
MAX_POLICY_THREADS = 64


def check_num_threads(value) -> int:
    """`value` as a thread count, 1..MAX_POLICY_THREADS; ValueError (one line) otherwise."""
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_POLICY_THREADS:
        raise ValueError(f"num_threads must be an integer from 1 to {MAX_POLICY_THREADS}, got {value!r}")
    return value


#: How a served policy's model query is run (an experiment arm's `torch_compile`, the node's
#: `torch_compile` parameter): "eager" = plain PyTorch; "inductor_frozen" = torch.compile with
#: inductor on the CPU and freezing (weights folded in as constants, oneDNN's prepacked
#: layouts), compiled and warmed up once when the policy is loaded. Part of the numerics (the
#: commands differ from eager ones in the last bits and are reproducible), so it is recorded
#: with the arm and re-run by the audit (docs/performance.md).
TORCH_COMPILE_MODES = ("eager", "inductor_frozen")


def check_torch_compile(value) -> str:
    """`value` as one of TORCH_COMPILE_MODES; ValueError (one line) otherwise."""
    if not isinstance(value, str) or value not in TORCH_COMPILE_MODES:
        raise ValueError(f"torch_compile must be one of {TORCH_COMPILE_MODES}, got {value!r}")
    return value


@dataclass(frozen=True)
class ExecutionConfig:
    """How action chunks become commands: the one home of these settings.

    Fields:
        mode: "chunked" (query every `n_action_steps` control steps and run that many actions
            of the chunk open-loop) or "temporal_ensemble" (query every step, average the
            overlapping predictions for the step).
        n_action_steps: chunked only: control steps (0.02 s each) executed per query, >= 1;
            None = the checkpoint's chunk size (checked against it in `make_executor`).
        ensemble_k: temporal ensembling weight decay, w_i = exp(-k * i) with i = 0 the oldest
            prediction (any finite real; kept, and recorded, in chunked mode too).

    Raises ValueError naming the field when a value is of the wrong type or out of range.
    """

    mode: str = "chunked"
    n_action_steps: Optional[int] = None
    ensemble_k: float = 0.01

    def __post_init__(self):
        if not isinstance(self.mode, str) or self.mode not in MODES:
            raise ValueError(f"execution must be one of {', '.join(MODES)} (got {self.mode!r})")
        n = self.n_action_steps
        if n is not None:
            if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
                raise ValueError(f"n_action_steps must be a positive integer or None (got {n!r})")
            if self.mode != "chunked":
                raise ValueError("n_action_steps applies to execution=chunked only "
                                 "(temporal_ensemble queries every step)")
            object.__setattr__(self, "n_action_steps", int(n))
        k = self.ensemble_k
        if isinstance(k, bool) or not isinstance(k, numbers.Real) or not math.isfinite(k):
            raise ValueError(f"ensemble_k must be a finite number (got {k!r})")
        object.__setattr__(self, "ensemble_k", float(k))

    # ROS parameters: typed values, n_action_steps 0 for "the chunk size" (no None in ROS).
    def to_ros_params(self) -> dict:
        """{"execution": str, "n_action_steps": int (0 = None), "ensemble_k": float}."""
        return {"execution": self.mode, "n_action_steps": int(self.n_action_steps or 0),
                "ensemble_k": float(self.ensemble_k)}

    @classmethod
    def from_ros_params(cls, params: Mapping[str, Any]) -> "ExecutionConfig":
        """Inverse of `to_ros_params`; missing keys take the defaults, n_action_steps 0 -> None."""
        d = cls()
        n = params.get("n_action_steps", 0)
        return cls(mode=params.get("execution", d.mode),
                   n_action_steps=None if (n == 0 and not isinstance(n, bool)) else n,
                   ensemble_k=params.get("ensemble_k", d.ensemble_k))

    # Episode records (episode.json): the same three keys, n_action_steps None when unset.
    def to_record(self) -> dict:
        """{"execution": str, "n_action_steps": int or None, "ensemble_k": float}."""
        return {"execution": self.mode, "n_action_steps": self.n_action_steps,
                "ensemble_k": self.ensemble_k}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> "ExecutionConfig":
        """From an episode record's `execution`, `n_action_steps`, `ensemble_k` (all required;
        n_action_steps 0 is read as None, as the policy node's parameter)."""
        missing = [k for k in ("execution", "n_action_steps", "ensemble_k") if k not in record]
        if missing:
            raise ValueError(f"execution record lacks {', '.join(missing)}")
        n = record["n_action_steps"]
        return cls(mode=record["execution"],
                   n_action_steps=None if (n == 0 and not isinstance(n, bool)) else n,
                   ensemble_k=record["ensemble_k"])


class ChunkQueue:
    """Open-loop execution of `n_action_steps` actions per model query.

    Args:
        chunk_size: actions per chunk (the model's output length).
        n_action_steps: actions executed from each chunk, 1 <= n <= chunk_size.
    """

    def __init__(self, chunk_size: int, n_action_steps: Optional[int] = None):
        n_action_steps = chunk_size if n_action_steps is None else int(n_action_steps)
        if not 1 <= n_action_steps <= chunk_size:
            raise ValueError(f"n_action_steps must be in [1, {chunk_size}], got {n_action_steps}")
        self.chunk_size, self.n_action_steps = int(chunk_size), n_action_steps
        self.reset()

    def reset(self) -> None:
        self._queue: Optional[np.ndarray] = None
        self._next = 0

    def needs_chunk(self) -> bool:
        return self._queue is None or self._next >= self.n_action_steps

    def step(self, chunk: Optional[np.ndarray] = None) -> np.ndarray:
        """Next action (action_dim,). Pass a (chunk_size, action_dim) chunk when needs_chunk()."""
        if self.needs_chunk():
            if chunk is None:
                raise ValueError("a new chunk is needed at this step")
            chunk = np.asarray(chunk, dtype=np.float64)
            if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
                raise ValueError(f"chunk must be ({self.chunk_size}, action_dim), got {chunk.shape}")
            self._queue, self._next = chunk.copy(), 0
        action = self._queue[self._next]
        self._next += 1
        return action.copy()


class TemporalEnsembler:
    """Online temporal ensembling over overlapping chunks (one chunk per step).

    Args:
        chunk_size: actions per chunk.
        k: weight decay; w_i = exp(-k * i), i = 0 the oldest prediction (any real k, also < 0).
    """

    def __init__(self, chunk_size: int, k: float = 0.01):
        self.chunk_size, self.k = int(chunk_size), float(k)
        self.reset()

    def reset(self) -> None:
        self._sum: Optional[np.ndarray] = None   # (chunk, dim) weighted sums for steps t..t+chunk-1
        self._weight = np.zeros(self.chunk_size)  # (chunk,) sums of weights
        self._count = np.zeros(self.chunk_size, dtype=np.int64)  # predictions made per step

    def needs_chunk(self) -> bool:
        return True

    def step(self, chunk: np.ndarray) -> np.ndarray:
        """Add the chunk issued at this step ((chunk, dim)); return the action for this step."""
        chunk = np.asarray(chunk, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[0] != self.chunk_size:
            raise ValueError(f"chunk must be ({self.chunk_size}, action_dim), got {chunk.shape}")
        if self._sum is None:
            self._sum = np.zeros_like(chunk)
        weights = np.exp(-self.k * self._count.astype(np.float64))  # rank = older predictions so far
        self._sum += weights[:, None] * chunk
        self._weight += weights
        self._count += 1
        action = self._sum[0] / self._weight[0]
        # Shift: step t is done, the window now starts at t+1; the new last slot is empty.
        self._sum = np.roll(self._sum, -1, axis=0)
        self._sum[-1] = 0.0
        self._weight = np.roll(self._weight, -1)
        self._weight[-1] = 0.0
        self._count = np.roll(self._count, -1)
        self._count[-1] = 0
        return action


def make_executor(config: ExecutionConfig, chunk_size: int):
    """The executor of `config` (mode "chunked" -> ChunkQueue, "temporal_ensemble" ->
    TemporalEnsembler) for a model with `chunk_size` actions per chunk."""
    if not isinstance(config, ExecutionConfig):
        raise TypeError(f"make_executor takes an ExecutionConfig (got {type(config).__name__})")
    if config.mode == "chunked":
        return ChunkQueue(chunk_size, config.n_action_steps)
    return TemporalEnsembler(chunk_size, config.ensemble_k)
