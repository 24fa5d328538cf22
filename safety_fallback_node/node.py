"""The safety fallback as a ROS 2 node: :class:`safety_fallback_node.core.FallbackPlanner` at 10 Hz.

Run: ``python -m safety_fallback_node.node --ros-args -p map:=urban [-p params_file:=FILE]
[-p vehicle_file:=FILE] [-p period:=0.1] [-p use_sim_time:=true] [-p lockstep:=true]``
plus the remappings of ``planning_common.interfaces.ros_remap_args("safety_fallback")``.

ROS parameters (the planner's own are in ``config/params.yaml``, validated at start):

* ``map`` (required): a shipped map name (``urban``, ``test_track``) or a Lanelet2 ``.osm`` path;
* ``params_file`` / ``vehicle_file``: "" for the shipped files;
* ``period`` (s, (0, 1]): the cycle, on the node clock, so ``use_sim_time`` drives it;
* ``lockstep``: answer the simulator's lock-step protocol after every cycle.

Each cycle the node hands the latest message of each input to the core (the core judges
staleness against the node clock: objects and lights periodic, the latched route valid until
replaced, the ego state needed for any trajectory), publishes the trajectory on
``~/output/trajectory`` when there is one, and its state, reason and processing time on
``/diagnostics``.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from planning_common.ros.runner import StartupError, declare_planner_parameters, run_node
from planning_common.interfaces import T
from planning_common.maps import HDMap
from planning_common.ros.conversions import (ego_state_from_msg, object_list_from_msg, route_from_msg,
                                             traffic_lights_from_msg, trajectory_to_msg)
from planning_common.ros.lockstep import LockstepAnnouncer
from planning_common.ros.qos import create_port_publisher, create_port_subscription, create_topic_publisher
from planning_common.vehicle import load_vehicle
from safety_fallback_node.core import FallbackInput, FallbackOutput, FallbackPlanner, FallbackState, \
    load_fallback_params

NODE_KEY = "safety_fallback"

_LEVELS = {FallbackState.FOLLOW_ROUTE: DiagnosticStatus.OK, FallbackState.STANDSTILL: DiagnosticStatus.OK,
           FallbackState.SAFE_STOP: DiagnosticStatus.WARN, FallbackState.NO_PUBLISH: DiagnosticStatus.ERROR}


class SafetyFallbackNode:
    """Caches the inputs and runs one planner cycle per timer tick (see the module docstring)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        settings = declare_planner_parameters(node)
        try:
            params, vehicle = load_fallback_params(settings.params_file), load_vehicle(settings.vehicle_file)
        except ValueError as error:  # ParameterError and the vehicle file's nesting check
            raise StartupError(str(error)) from None
        self.planner = FallbackPlanner(HDMap.load_named(settings.map_name), params, vehicle)

        self._latest: dict[str, object] = {"ego": None, "objects": None, "lights": None, "route": None}
        for port, key in (("~/input/ego_state", "ego"), ("~/input/objects", "objects"),
                          ("~/input/traffic_lights", "lights"), ("~/input/route", "route")):
            create_port_subscription(node, NODE_KEY, port, lambda msg, key=key: self._latest.__setitem__(key, msg))
        self.trajectory_publisher = create_port_publisher(node, NODE_KEY, "~/output/trajectory")
        self.diagnostics_publisher = create_topic_publisher(node, T.DIAGNOSTICS)
        self.timer = node.create_timer(settings.period, self.cycle)
        # Last: the announcement lists the subscriptions made above.
        self.lockstep = LockstepAnnouncer(node, self.timer) if settings.lockstep else None
        self.last_output: FallbackOutput | None = None

    def _inputs(self, now: float) -> FallbackInput:
        latest = self._latest
        convert = ((ego_state_from_msg, "ego"), (object_list_from_msg, "objects"),
                   (traffic_lights_from_msg, "lights"), (route_from_msg, "route"))
        return FallbackInput(now=now, **{key: None if latest[key] is None else fn(latest[key]) for fn, key in convert})

    def cycle(self) -> None:
        now_msg = self.node.get_clock().now()
        now = now_msg.nanoseconds * 1e-9
        try:
            output = self.planner.plan(self._inputs(now))
        except Exception as error:  # noqa: BLE001 -- the fallback must outlive any input it cannot handle
            self.node.get_logger().error(f"planner cycle failed: {error!r}")
            output = FallbackOutput(None, FallbackState.NO_PUBLISH, f"internal error: {error!r}", 0.0)
        if output.trajectory is not None:
            self.trajectory_publisher.publish(trajectory_to_msg(output.trajectory))
        self._publish_diagnostics(output, now_msg)
        self.last_output = output
        if self.lockstep is not None:
            self.lockstep.cycle_done()

    def _publish_diagnostics(self, output: FallbackOutput, now_msg) -> None:
        status = DiagnosticStatus(name="safety_fallback", hardware_id="safety_fallback_node",
                                  level=_LEVELS[output.state], message=f"{output.state.value}: {output.reason}")
        sequence = output.trajectory.sequence_number if output.trajectory is not None else -1
        status.values = [KeyValue(key="state", value=output.state.value), KeyValue(key="reason", value=output.reason),
                         KeyValue(key="processing_time_ms", value=f"{output.compute_time * 1e3:.2f}"),
                         KeyValue(key="sequence_number", value=str(sequence))]
        array = DiagnosticArray(status=[status])
        array.header.stamp = now_msg.to_msg()
        self.diagnostics_publisher.publish(array)


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, SafetyFallbackNode, argv)


if __name__ == "__main__":
    sys.exit(main())
