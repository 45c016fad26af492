"""`spin_node`: the one `main()` body every harness node shares.

Initializes rclpy, builds the node, spins until Ctrl-C / SIGTERM (ExternalShutdownException),
turns a configuration error raised while building it into one line on stderr and exit code 2,
and always tears down (node.close() if it has one, destroy_node, shutdown).
"""
from __future__ import annotations

import sys
from typing import Callable, Tuple, Type

import rclpy
from rclpy.executors import ExternalShutdownException


def spin_node(make_node: Callable, program: str, args=None,
              config_errors: Tuple[Type[BaseException], ...] = (ValueError, FileNotFoundError)) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except config_errors as exc:
        print(f"{program}: error: {' '.join(str(exc).split())}", file=sys.stderr, flush=True)
        return 2
    finally:
        if node is not None:
            if hasattr(node, "close"):
                node.close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0
