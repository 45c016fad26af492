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
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np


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


def make_executor(mode: str, chunk_size: int, n_action_steps: Optional[int] = None, k: float = 0.01):
    """"chunked" -> ChunkQueue, "temporal_ensemble" -> TemporalEnsembler."""
    if mode == "chunked":
        return ChunkQueue(chunk_size, n_action_steps)
    if mode == "temporal_ensemble":
        if not math.isfinite(k):
            raise ValueError(f"ensemble_k must be finite, got {k}")
        return TemporalEnsembler(chunk_size, k)
    raise ValueError(f"execution must be 'chunked' or 'temporal_ensemble', got {mode!r}")
