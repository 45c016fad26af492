"""`spin_node`: the one `main()` body every harness node shares, and `guard` for callbacks.

`spin_node` initializes rclpy, builds the node, spins it with `make_executor()` until Ctrl-C /
SIGTERM (ExternalShutdownException) and always tears down (node.close() if it has one,
destroy_node, shutdown). Errors are told apart by *where* they happen:

- raised while building the node (bad parameters, config file, checkpoint): one line on stderr
  and exit code 2 - a configuration error;
- raised inside a callback: never a configuration error. Message callbacks catch what a
  message can cause where they handle it (a logged drop, see `DropLog`) and are wrapped in
  `guard` as a last line; anything that still escapes spin is a bug in the node, reported with
  its traceback and exit code 1.
"""
from __future__ import annotations

import functools
import io
import os
import sys
import traceback
from typing import Callable, Tuple, Type

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.exceptions import ParameterException

from .drops import DropLog


#: Environment variable choosing the executor every harness node and the runner spin with.
EXECUTOR_ENV = "ACT_RCLPY_EXECUTOR"
#: "events": rclpy.experimental.EventsExecutor (C++; shipped with rclpy 7.1, measured fastest
#: here: docs/performance.md); "single": SingleThreadedExecutor; "multi": MultiThreadedExecutor.
EXECUTORS = ("events", "single", "multi")
DEFAULT_EXECUTOR = "events"


def executor_name() -> str:
    """The executor `make_executor` builds: $ACT_RCLPY_EXECUTOR, else DEFAULT_EXECUTOR;
    ValueError (one line) for another value."""
    name = os.environ.get(EXECUTOR_ENV) or DEFAULT_EXECUTOR
    if name not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={name!r}: want one of {', '.join(EXECUTORS)}")
    return name


def make_executor(context=None):
    """A new executor of the kind `executor_name()` names, for `context` (None = default).
    Callbacks run one at a time in all kinds the harness uses them with (one node each,
    default mutually exclusive callback group)."""
    name = executor_name()
    if name == "events":
        return _events_executor(context)
    if name == "multi":
        return MultiThreadedExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def _events_executor(context):
    """rclpy's EventsExecutor. Its constructor calls faulthandler.enable() on sys.stderr, which
    raises io.UnsupportedOperation where stderr is no real file (pytest's capture, a notebook,
    an embedding program): then the process's original stderr is used for those tracebacks,
    or, without one, the SingleThreadedExecutor."""
    from rclpy.experimental import EventsExecutor

    try:
        sys.stderr.fileno()
    except (AttributeError, ValueError, io.UnsupportedOperation):
        original = sys.__stderr__
        try:
            original.fileno()
        except (AttributeError, ValueError, io.UnsupportedOperation):
            return SingleThreadedExecutor(context=context)
        captured, sys.stderr = sys.stderr, original
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = captured
    return EventsExecutor(context=context)


def guard(callback: Callable, drops: DropLog, kind: str) -> Callable:
    """`callback(*args)` (a message or timer callback) that turns any exception into a drop of
    `kind` (counted and logged once per kind with its type and text), so no message can end or
    stop the node's spin."""

    @functools.wraps(callback)
    def guarded(*args):
        try:
            return callback(*args)
        except Exception as exc:  # the last line: a message must never end the node
            drops.drop(kind, f"{type(exc).__name__}: {' '.join(str(exc).split())[:200]}")
            return None

    return guarded


def spin_node(make_node: Callable, program: str, args=None,
              config_errors: Tuple[Type[BaseException], ...] = (ValueError, FileNotFoundError)) -> int:
    """Build `make_node()` and spin it; returns the exit code (0 ok, 2 config error, 1 bug)."""
    rclpy.init(args=args)
    node = executor = None
    try:
        try:
            executor = make_executor()
            node = make_node()
        except (*config_errors, ParameterException) as exc:   # e.g. -p name:=abc for an int
            print(f"{program}: error: {' '.join(str(exc).split())}", file=sys.stderr, flush=True)
            return 2
        executor.add_node(node)
        # spin_once in a loop rather than spin(): rclpy 7.1's EventsExecutor.spin() does not
        # return when a signal shuts the context down (it keeps a core busy); spin_once raises
        # ExternalShutdownException (SIGTERM) or KeyboardInterrupt (SIGINT) as wanted.
        while executor.context.ok():
            executor.spin_once(timeout_sec=0.25)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # escaped a callback: a bug of the node, not of its configuration
        print(f"{program}: internal error while spinning:\n{traceback.format_exc()}", file=sys.stderr,
              flush=True)
        return 1
    finally:
        if node is not None:
            if hasattr(node, "close"):
                node.close()
            if executor is not None:
                executor.remove_node(node)
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
