"""Process entry point shared by every node of the stack.

``run_node`` initialises rclpy from the command line (so ``--ros-args``
remappings and ``-p`` parameters apply), builds the node's adapter, spins until
SIGINT/SIGTERM, then closes the adapter and shuts down cleanly. A failure while
building is printed as one line, ``<node>: cannot start: <reason>``, and the
process exits with status ``STARTUP_FAILED`` (2) -- the same for every node of
the stack, and never a traceback: a ``StartupError`` (bad parameters, a bad
parameter, vehicle or map file) gives its own reason, any other exception its
type and message.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from planning_common.ros.chaining import declare_chain_on_arrival
from planning_common.ros.lockstep import declare_lockstep


#: Exit status of a node that could not start.
STARTUP_FAILED = 2


class StartupError(Exception):
    """A node cannot start (bad parameters, missing files); the message says why."""


@dataclass(frozen=True)
class PlannerNodeSettings:
    """The ROS parameters every map-based planning node declares."""

    map_name: str  # a shipped map name or a Lanelet2 .osm path
    params_file: str | None  # None: the package's shipped file
    vehicle_file: str | None  # None: the shipped vehicle file
    period: float  # s, (0, 1]: the cycle, on the node clock
    lockstep: bool  # answer the simulator's lock-step protocol after every cycle
    lockstep_after: tuple[str, ...]  # nodes whose cycle at t runs before this one's (planning_common.ros.lockstep)
    chain_on_arrival: bool = True  # outside lock-step, cycle when a trigger input arrives (planning_common.ros.chaining)


def declare_planner_parameters(node: Node) -> PlannerNodeSettings:
    """Declare and check ``map`` (required), ``params_file``, ``vehicle_file``, ``period``, ``lockstep``,
    ``lockstep_after`` and ``chain_on_arrival``; StartupError names a bad one."""

    map_name = node.declare_parameter("map", "").value
    if not map_name:
        raise StartupError("the parameter 'map' (a shipped map name or an .osm file) is required")
    params_file = node.declare_parameter("params_file", "").value or None
    vehicle_file = node.declare_parameter("vehicle_file", "").value or None
    period = node.declare_parameter("period", 0.1).value
    if not 0.0 < period <= 1.0:
        raise StartupError(f"period = {period} s is outside (0, 1]")
    lockstep = declare_lockstep(node)
    return PlannerNodeSettings(map_name, params_file, vehicle_file, period, lockstep.enabled, lockstep.after,
                               declare_chain_on_arrival(node))


def run_node(name: str, build: Callable[[Node], Any], argv: list[str] | None = None, *,
             parameter_overrides: list | None = None) -> int:
    """Create node ``name``, build its adapter with ``build(node)``, spin; returns the exit status.

    An adapter with a ``close()`` method has it called on the way out (buses, files).
    """
    rclpy.init(args=sys.argv if argv is None else argv)
    node = rclpy.create_node(name, parameter_overrides=parameter_overrides or [])
    adapter = None
    try:
        try:
            adapter = build(node)
        except StartupError as error:
            print(f"{name}: cannot start: {error}", file=sys.stderr)
            return STARTUP_FAILED
        except (KeyboardInterrupt, ExternalShutdownException):
            raise
        except Exception as error:  # noqa: BLE001 -- e.g. a map that fails to load: one line, not a traceback
            print(f"{name}: cannot start: {type(error).__name__}: {error}", file=sys.stderr)
            return STARTUP_FAILED
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if adapter is not None and hasattr(adapter, "close"):
            adapter.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
