"""Process entry point shared by every node of the stack.

``run_node`` initialises rclpy from the command line (so ``--ros-args``
remappings and ``-p`` parameters apply), builds the node's adapter, spins until
SIGINT/SIGTERM, then closes the adapter and shuts down cleanly. A failure while
building (bad parameters, a bad parameter file) is printed as one line and the
process exits with status 2 -- not with a traceback.
"""

from __future__ import annotations

import sys
from typing import Any, Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


class StartupError(Exception):
    """A node cannot start (bad parameters, missing files); the message says why."""


def run_node(name: str, build: Callable[[Node], Any], argv: list[str] | None = None, *,
             parameter_overrides: list | None = None) -> int:
    """Create node ``name``, build its adapter with ``build(node)``, spin; returns the exit status.

    An adapter with a ``close()`` method has it called on the way out (buses, files).
    """
    rclpy.init(args=sys.argv if argv is None else argv)
    node = rclpy.create_node(name, parameter_overrides=parameter_overrides or [])
    adapter = None
    try:
        adapter = build(node)
        rclpy.spin(node)
    except StartupError as error:
        print(f"{name}: cannot start: {error}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if adapter is not None and hasattr(adapter, "close"):
            adapter.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
