"""`DropLog`: how a node reports what it drops - a counter per kind, and a log line for the
first drop of each kind and again at every power of ten (10, 100, ...), each with the count.

A flood of 100,000 bad messages thus costs 6 log lines, not 100,000, and the counts stay
exact. Pure Python: the node passes its logger (`node.get_logger()`) and a severity name.

Why a logger and a severity name, not a logger method: rclpy's `RcutilsLogger` keeps state per
call site - the (function, file, line, bytecode offset) of the first frame outside rclpy - in
the logger object, and raises `ValueError: Logger severity cannot be changed between calls.`
when one call site logs at a second severity. A node's `get_logger()` is one object, so two
DropLogs of one node that logged from the same line here at two severities (the sim: errors for
rejected commands, warnings for stale ones) raised in the callback of whichever logged second,
and `contract.spin.guard`, logging that drop from the same line, raised again and ended the
node. Each severity therefore logs from a line of its own (`_EMIT`), whatever the DropLog, and
a logger that still raises costs one line on stderr, never the drop (`log_failures`).
"""
from __future__ import annotations

import collections
import sys
from typing import Callable, Dict


def _is_power_of_ten(n: int) -> bool:
    while n % 10 == 0 and n >= 10:
        n //= 10
    return n == 1


# One function, and so one call site, per severity: see the module docstring. Do not merge
# them into one `getattr(logger, severity)(line)`.
def _emit_debug(logger, line: str) -> None:
    logger.debug(line)


def _emit_info(logger, line: str) -> None:
    logger.info(line)


def _emit_warning(logger, line: str) -> None:
    logger.warning(line)


def _emit_error(logger, line: str) -> None:
    logger.error(line)


def _emit_fatal(logger, line: str) -> None:
    logger.fatal(line)


#: The severities a DropLog logs at (the logger's method of that name is called).
_EMIT: Dict[str, Callable[[object, str], None]] = {
    "debug": _emit_debug, "info": _emit_info, "warning": _emit_warning, "error": _emit_error,
    "fatal": _emit_fatal}
SEVERITIES = tuple(_EMIT)


class DropLog:
    """Counts drops per kind; logs a line at `severity` for the 1st, 10th, 100th, ... of each kind.

    Args:
        logger: e.g. `node.get_logger()`; anything with a method named `severity` that takes
            the line (a `logging.Logger` too). Several DropLogs may share it, at any severities.
        what: the word the log line starts with, e.g. "dropped" or "command rejected".
        severity: one of SEVERITIES ("debug", "info", "warning", "error", "fatal").
    """

    def __init__(self, logger, what: str = "dropped", *, severity: str):
        if severity not in _EMIT:
            raise ValueError(f"DropLog severity {severity!r}: want one of {', '.join(SEVERITIES)}")
        if not callable(getattr(logger, severity, None)):
            raise TypeError(f"DropLog needs a logger with a {severity}() method (e.g. node.get_logger()), "
                            f"got {type(logger).__name__}")
        self._logger, self._what, self.severity = logger, what, severity
        self._emit = _EMIT[severity]
        self.counts: Dict[str, int] = collections.Counter()
        #: Log lines the logger raised on (written once to stderr instead; counts stay exact).
        self.log_failures = 0

    def drop(self, kind: str, detail: str = "") -> None:
        """Count one drop of `kind`; `detail` (this message's specifics) goes into the log line.
        The detail is cut to 300 characters: a hostile field cannot make the log line huge."""
        self.counts[kind] += 1
        n = self.counts[kind]
        if _is_power_of_ten(n):
            detail = detail if len(detail) <= 300 else detail[:300] + "..."
            line = (f"{self._what} {kind}{': ' + detail if detail else ''} "
                    f"[{kind}: {n} so far; logged at 1, 10, 100, ...]")
            try:
                self._emit(self._logger, line)
            except Exception as exc:  # noqa: BLE001  (a failing logger must not end the node)
                self.log_failures += 1
                if self.log_failures == 1:
                    print(f"{line} (the logger raised {type(exc).__name__}: {str(exc)[:200]}; "
                          "later lines it refuses are counted only)", file=sys.stderr, flush=True)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        """One line with every kind's count, e.g. "malformed reward=3, foreign episode=1"."""
        return ", ".join(f"{k}={v}" for k, v in sorted(self.counts.items())) or "nothing"
