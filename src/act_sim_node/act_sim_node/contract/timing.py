"""Per-step timing of the lockstep path, off unless `ACT_TIMING_DIR` is set (pure Python).

`scripts/bench_eval.py` sets `ACT_TIMING_DIR` before it starts the harness; every node process
(sim, policy) and the runner's recorder then keep, per (episode, step):

- durations (`add(phase, key, ns)`, summed when a phase occurs more than once for one key,
  e.g. the recorder's callbacks of one step), and
- time marks (`mark(event, key)`: the first `time.monotonic_ns()` of that event for that key).

`time.monotonic_ns()` is CLOCK_MONOTONIC, one clock for all processes of the host, so a mark
of the sim ("published joint_states") and one of the policy ("received joint_states") give
the DDS transit between them. On shutdown each process writes `<dir>/<role>.<pid>.json`.

When the variable is unset, `add` and `mark` return at once (one attribute test) and nothing
is kept or written: nothing that is published or recorded depends on this module.
"""
from __future__ import annotations

import json
import os
import time
from collections import defaultdict
from typing import Dict, Optional, Tuple

#: Environment variable naming the folder timing files go to; unset = timing off.
TIMING_DIR_ENV = "ACT_TIMING_DIR"

Key = Tuple[int, int]
now_ns = time.monotonic_ns


class Timing:
    """Durations and marks of one process (`role`: "sim", "policy", "runner")."""

    def __init__(self, role: str, folder: Optional[str] = None):
        self.role = role
        self.folder = folder if folder is not None else os.environ.get(TIMING_DIR_ENV) or None
        self.enabled = self.folder is not None
        self.durations: Dict[str, Dict[Key, int]] = defaultdict(lambda: defaultdict(int))
        self.marks: Dict[str, Dict[Key, int]] = defaultdict(dict)
        self.values: Dict[str, list] = defaultdict(list)

    def add(self, phase: str, key: Optional[Key], ns: int) -> None:
        """Add `ns` nanoseconds to `phase` of `key` (an (episode, step); None is skipped)."""
        if self.enabled and key is not None:
            self.durations[phase][key] += ns

    def mark(self, event: str, key: Optional[Key], at_ns: Optional[int] = None) -> None:
        """The time (`now_ns()` unless given) `event` first happened for `key`."""
        if self.enabled and key is not None:
            self.marks[event].setdefault(key, now_ns() if at_ns is None else at_ns)

    def value(self, name: str, value: float) -> None:
        """A value not tied to a step (e.g. a per-episode cost in seconds)."""
        if self.enabled:
            self.values[name].append(value)

    def to_dict(self) -> dict:
        def keyed(table):
            return {name: {f"{e},{s}": v for (e, s), v in rows.items()} for name, rows in table.items()}

        return {"role": self.role, "pid": os.getpid(), "durations_ns": keyed(self.durations),
                "marks_ns": keyed(self.marks), "values": dict(self.values)}

    def write(self) -> Optional[str]:
        """Write `<folder>/<role>.<pid>.json` (when enabled); returns its path."""
        if not self.enabled:
            return None
        os.makedirs(self.folder, exist_ok=True)
        path = os.path.join(self.folder, f"{self.role}.{os.getpid()}.json")
        with open(path, "w") as f:
            json.dump(self.to_dict(), f)
        return path


def read_timing(path) -> dict:
    """A file written by `Timing.write`, with (episode, step) tuple keys again."""
    with open(path) as f:
        raw = json.load(f)

    def unkeyed(table):
        return {name: {tuple(int(v) for v in k.split(",")): ns for k, ns in rows.items()}
                for name, rows in table.items()}

    raw["durations_ns"] = unkeyed(raw["durations_ns"])
    raw["marks_ns"] = unkeyed(raw["marks_ns"])
    return raw


_PROCESS: Dict[str, Timing] = {}


def process_timing(role: str) -> Timing:
    """This process's `Timing` of `role`, made (and the variable read) on first use."""
    if role not in _PROCESS:
        _PROCESS[role] = Timing(role)
    return _PROCESS[role]


def forget_process_timing(role: str) -> None:
    """Drop this process's `Timing` of `role` (a benchmark that runs the harness twice)."""
    _PROCESS.pop(role, None)
