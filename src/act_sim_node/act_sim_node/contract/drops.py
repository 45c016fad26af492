"""`DropLog`: how a node reports what it drops - a counter per kind, and a log line for the
first drop of each kind and again at every power of ten (10, 100, ...), each with the count.

A flood of 100,000 bad messages thus costs 6 log lines, not 100,000, and the counts stay
exact. Pure Python: the node passes its logger's method.
"""
from __future__ import annotations

import collections
from typing import Callable, Dict


def _is_power_of_ten(n: int) -> bool:
    while n % 10 == 0 and n >= 10:
        n //= 10
    return n == 1


class DropLog:
    """Counts drops per kind; `log(line)` is called for the 1st, 10th, 100th, ... of each kind.

    Args:
        log: e.g. `node.get_logger().warn`.
        what: the word the log line starts with, e.g. "dropped" or "command rejected".
    """

    def __init__(self, log: Callable[[str], object], what: str = "dropped"):
        self._log, self._what = log, what
        self.counts: Dict[str, int] = collections.Counter()

    def drop(self, kind: str, detail: str = "") -> None:
        """Count one drop of `kind`; `detail` (this message's specifics) goes into the log line.
        The detail is cut to 300 characters: a hostile field cannot make the log line huge."""
        self.counts[kind] += 1
        n = self.counts[kind]
        if _is_power_of_ten(n):
            detail = detail if len(detail) <= 300 else detail[:300] + "..."
            self._log(f"{self._what} {kind}{': ' + detail if detail else ''} "
                      f"[{kind}: {n} so far; logged at 1, 10, 100, ...]")

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        """One line with every kind's count, e.g. "malformed reward=3, foreign episode=1"."""
        return ", ".join(f"{k}={v}" for k, v in sorted(self.counts.items())) or "nothing"
