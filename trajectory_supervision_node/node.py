"""The trajectory supervision as a ROS 2 node: :class:`trajectory_supervision_node.core.TrajectorySupervisor` at 10 Hz.

Run: ``python -m trajectory_supervision_node.node --ros-args -p map:=urban [-p params_file:=FILE]
[-p vehicle_file:=FILE] [-p period:=0.1] [-p use_sim_time:=true] [-p lockstep:=true]``
plus the remappings of ``planning_common.interfaces.ros_remap_args("trajectory_supervision")``.

ROS parameters (the supervision's own are in ``config/params.yaml``, validated at start):

* ``map`` (required): a shipped map name (``urban``, ``test_track``) or a Lanelet2 ``.osm`` path;
* ``params_file`` / ``vehicle_file``: "" for the shipped files;
* ``period`` (s, (0, 1]): the cycle, on the node clock, so ``use_sim_time`` drives it;
* ``lockstep``: answer the simulator's lock-step protocol after every cycle, and let the core
  cap the solve by iterations and a generous wall time instead of the real-time budget.

Each message is converted to its core type on arrival and the latest of each input kept (a
message that cannot be converted is kept as rejected: the core sees no input, the status and
``/diagnostics`` say why). Each cycle the core judges the inputs against the node clock and
solves; the node publishes the supervised trajectory on ``~/output/trajectory`` only on
success, and on every cycle the ``planning_msgs/SupervisionStatus`` on ``~/output/status``,
the markers on ``~/output/markers`` and a status on ``/diagnostics``. An exception in the core
becomes a failed status; the node never dies of an input.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from planning_common.interfaces import T
from planning_common.maps import HDMap
from planning_common.ros.conversions import (ego_state_from_msg, object_list_from_msg, route_from_msg,
                                             supervision_report_to_msg, trajectory_from_msg, trajectory_to_msg)
from planning_common.ros.lockstep import LockstepAnnouncer
from planning_common.ros.qos import create_port_publisher, create_port_subscription, create_topic_publisher
from planning_common.ros.runner import StartupError, declare_planner_parameters, run_node
from planning_common.vehicle import load_vehicle
from trajectory_supervision_node.checker import CONSTRAINT_GROUPS
from trajectory_supervision_node.core import (Initialization, SupervisionInput, SupervisionReport, SupervisionResult,
                                              TrajectorySupervisor)
from trajectory_supervision_node.markers import supervision_markers
from trajectory_supervision_node.params import load_supervision_params

NODE_KEY = "trajectory_supervision"

#: Input port -> (key in SupervisionInput, message -> core type).
INPUTS: dict[str, tuple[str, Callable[[Any], Any]]] = {
    "~/input/reference": ("reference", trajectory_from_msg),
    "~/input/ego_state": ("ego", ego_state_from_msg),
    "~/input/objects": ("objects", object_list_from_msg),
    "~/input/route": ("route", route_from_msg),
}


@dataclass(frozen=True)
class Rejected:
    """A received message that could not be converted; the core is given None in its place."""

    error: str


class TrajectorySupervisionNode:
    """Caches the converted inputs and runs one supervision cycle per timer tick (see the module docstring)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        settings = declare_planner_parameters(node)
        self.lockstep_mode = settings.lockstep
        try:
            params = load_supervision_params(settings.params_file)
            vehicle = load_vehicle(settings.vehicle_file)
        except ValueError as error:  # ParameterError and the vehicle file's nesting check
            raise StartupError(str(error)) from None
        self.supervisor = TrajectorySupervisor(HDMap.load_named(settings.map_name), params, vehicle)

        self.latest: dict[str, object] = {key: None for key, _ in INPUTS.values()}
        for port_name, (key, convert) in INPUTS.items():
            create_port_subscription(node, NODE_KEY, port_name,
                                     lambda msg, key=key, convert=convert: self._receive(key, convert, msg))
        self.trajectory_publisher = create_port_publisher(node, NODE_KEY, "~/output/trajectory")
        self.status_publisher = create_port_publisher(node, NODE_KEY, "~/output/status")
        self.markers_publisher = create_port_publisher(node, NODE_KEY, "~/output/markers")
        self.diagnostics_publisher = create_topic_publisher(node, T.DIAGNOSTICS)
        self.timer = node.create_timer(settings.period, self.cycle)
        self.last_result: SupervisionResult | None = None
        # Last: the announcement lists the subscriptions made above.
        self.lockstep = LockstepAnnouncer(node, self.timer) if self.lockstep_mode else None

    def _receive(self, key: str, convert: Callable[[Any], Any], msg: Any) -> None:
        try:
            self.latest[key] = convert(msg)
        except Exception as error:  # noqa: BLE001 -- e.g. an unknown enum or a zero quaternion: kept as rejected
            self.latest[key] = Rejected(f"{type(error).__name__}: {error}")

    def _inputs(self, now: float) -> tuple[SupervisionInput, list[str]]:
        values, problems = {}, []
        for key, value in self.latest.items():
            if isinstance(value, Rejected):
                problems.append(f"{key} message unusable ({value.error})")
                value = None
            values[key] = value
        return SupervisionInput(now=now, lockstep=self.lockstep_mode, **values), problems

    def cycle(self) -> None:
        started = time.perf_counter()
        now_msg = self.node.get_clock().now()
        now = now_msg.nanoseconds * 1e-9
        inputs, problems = self._inputs(now)
        failed_internally = False
        try:
            result = self.supervisor.step(inputs)
        except Exception as error:  # noqa: BLE001 -- the supervision must outlive any input it cannot handle
            self.node.get_logger().error(f"supervision cycle failed: {error!r}")
            result = _internal_failure(inputs, f"internal error: {error!r}")
            failed_internally = True
        report = result.report
        if problems and not report.success:  # the core saw no input; say why there was none
            report = dataclasses.replace(report, reason="; ".join([report.reason, *problems]))
            result = dataclasses.replace(result, report=report)
        if report.success and result.trajectory is not None:
            self.trajectory_publisher.publish(trajectory_to_msg(result.trajectory))
        try:
            self.status_publisher.publish(supervision_report_to_msg(report))
        except ValueError as error:  # an unrepresentable report (e.g. a negative stamp) must not stop the cycle
            self.node.get_logger().error(f"status not publishable: {error}")
            failed_internally = True
        ego = inputs.ego
        text_at = (ego.pose.x, ego.pose.y) if ego is not None and ego.is_finite() else None
        self.markers_publisher.publish(supervision_markers(result, now_msg.to_msg(), text_position=text_at))
        self._publish_diagnostics(result, problems, failed_internally, time.perf_counter() - started, now_msg)
        self.last_result = result
        if self.lockstep is not None:
            self.lockstep.cycle_done()

    def _publish_diagnostics(self, result: SupervisionResult, problems: list[str], failed_internally: bool,
                             cycle_time: float, now_msg) -> None:
        report = result.report
        level = DiagnosticStatus.OK if report.success else DiagnosticStatus.WARN
        if failed_internally:
            level = DiagnosticStatus.ERROR
        message = "supervised" if report.success else f"failed: {report.reason}"
        status = DiagnosticStatus(name=NODE_KEY, hardware_id="trajectory_supervision_node", level=level,
                                  message="; ".join([message, *problems]) if report.success and problems else message)
        values = {"success": str(report.success).lower(), "reason": report.reason,
                  "solver_status": report.solver_status, "iterations": str(report.iterations),
                  "solve_time_ms": f"{report.solve_time * 1e3:.2f}", "cycle_time_ms": f"{cycle_time * 1e3:.2f}",
                  "realtime_budget_exceeded": str(report.realtime_budget_exceeded).lower(),
                  "initialization": report.initialization.name,
                  "reference_sequence_number": str(report.reference_sequence_number),
                  "output_sequence_number": str(report.output_sequence_number),
                  "input_problems": "; ".join(problems)}
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = now_msg.to_msg()
        self.diagnostics_publisher.publish(array)


def _internal_failure(inputs: SupervisionInput, reason: str) -> SupervisionResult:
    """The result of a cycle whose core raised: a failed report, nothing to publish but the status."""
    zeros = {group: 0.0 for group in CONSTRAINT_GROUPS}
    reference = inputs.reference
    report = SupervisionReport(stamp=max(inputs.now, 0.0),
                               reference_sequence_number=reference.sequence_number if reference is not None else 0,
                               output_sequence_number=0, success=False, solver_status="internal_error", iterations=0,
                               solve_time=0.0, realtime_budget_exceeded=False,
                               initialization=Initialization.VEHICLE_STATE, max_violation=zeros,
                               max_slack=dict(zeros), reason=reason)
    return SupervisionResult(None, report, None, 0.0, None, None)


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, TrajectorySupervisionNode, argv)


if __name__ == "__main__":
    sys.exit(main())
