"""The one ROS 2 adapter of every planner (``planning_common.planning.Planner``).

A planning node is a :class:`PlannerNode` subclass that names its node key, its input
ports and how to build its core from the shared parameters (``map``, ``params_file``,
``vehicle_file``, ``period``, ``lockstep``), and -- if it publishes more than a
trajectory -- what it publishes beside it. The adapter does the rest, the same way for
every planner:

* each message is converted to its core type on arrival and the latest of each input
  kept; one that cannot be converted is kept as rejected -- the planner sees None in
  its place and ``PlanningInput.problems`` says why;
* one cycle per timer tick on the node clock (``use_sim_time`` drives it): the planner
  runs through ``planning_common.planning.timed_plan`` (timed; an exception becomes an
  ERROR cycle, logged at most every ``ERROR_LOG_PERIOD``), the trajectory is published
  on ``~/output/trajectory`` when there is one, then what the node publishes beside it,
  then a status on ``/diagnostics`` with the planner's values, its reason, any input
  problems and the timing (this cycle and the longest so far);
* in lock-step, a ``StepAck`` after every cycle, also one that published nothing;
* outside it, a cycle also on the arrival of each of ``TRIGGERS`` (``chain_on_arrival``, see
  ``planning_common.ros.chaining``), the timer then being the watchdog.

No message and no planner output stops the node.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.time import Time

from planning_common.interfaces import T
from planning_common.maps import HDMap
from planning_common.planning import FailedCycle, Health, Planner, PlannerOutput, PlanningInput, timed_plan
from planning_common.ros.conversions import (ego_state_from_msg, object_list_from_msg, route_from_msg,
                                             traffic_lights_from_msg, trajectory_from_msg, trajectory_to_msg)
from planning_common.ros.chaining import CycleOnArrival
from planning_common.ros.lockstep import LockstepAnnouncer
from planning_common.ros.parameters import declare_core_parameters
from planning_common.ros.qos import create_port_publisher, create_port_subscription, create_topic_publisher
from planning_common.ros.runner import PlannerNodeSettings, StartupError, declare_planner_parameters
from planning_common.vehicle import VehicleParams, load_vehicle

#: s, the shortest interval between two logs of a repeating error (a bad input arrives at 10 Hz).
ERROR_LOG_PERIOD = 5.0


@dataclass(frozen=True)
class InputPort:
    """A subscribed input: its port, the ``PlanningInput`` field it fills, and message -> core type."""

    port: str
    key: str
    convert: Callable[[Any], Any]


#: The planners' inputs, on their usual ports (``planning_common.interfaces``).
EGO_STATE_INPUT = InputPort("~/input/ego_state", "ego", ego_state_from_msg)
OBJECTS_INPUT = InputPort("~/input/objects", "objects", object_list_from_msg)
TRAFFIC_LIGHTS_INPUT = InputPort("~/input/traffic_lights", "lights", traffic_lights_from_msg)
ROUTE_INPUT = InputPort("~/input/route", "route", route_from_msg)
REFERENCE_INPUT = InputPort("~/input/reference", "reference", trajectory_from_msg)


@dataclass(frozen=True)
class Rejected:
    """A received message that could not be converted; the planner is given None in its place."""

    error: str


class PlannerNode:
    """Caches the converted inputs and runs one planner cycle per timer tick (see the module docstring).

    Subclasses set ``NODE_KEY``, ``HARDWARE_ID`` and ``INPUTS`` and implement :meth:`build_planner`;
    they may override :meth:`publish_beside` and :meth:`failed_output`.
    """

    NODE_KEY: str = ""
    HARDWARE_ID: str = ""
    INPUTS: Sequence[InputPort] = ()
    #: Input keys whose arrival runs a cycle at once outside lock-step (``planning_common.ros.chaining``).
    TRIGGERS: tuple[str, ...] = ()

    def __init__(self, node: Node) -> None:
        self.node = node
        self.settings = declare_planner_parameters(node)
        self.planner: Planner = self.build_planner(self.settings)
        self.latest: dict[str, object] = {port.key: None for port in self.INPUTS}
        for port in self.INPUTS:
            create_port_subscription(node, self.NODE_KEY, port.port,
                                     lambda msg, port=port: self._receive(port, msg))
        self.trajectory_publisher = create_port_publisher(node, self.NODE_KEY, "~/output/trajectory")
        self.diagnostics_publisher = create_topic_publisher(node, T.DIAGNOSTICS)
        self.create_publishers()
        self.timer = node.create_timer(self.settings.period, self.cycle)
        self.last_output: PlannerOutput | None = None
        self.max_compute_time = 0.0  # s, the longest planner call so far
        self._last_error_log = -float("inf")
        # Last: the announcement lists the subscriptions made above.
        self.lockstep = (LockstepAnnouncer(node, self.timer, self.settings.lockstep_after)
                         if self.settings.lockstep else None)
        chain = self.settings.chain_on_arrival and self.TRIGGERS and not self.settings.lockstep
        self.chain = CycleOnArrival(node, self.timer, self.settings.period) if chain else None

    # ------------------------------------------------------------------ what subclasses provide

    def build_planner(self, settings: PlannerNodeSettings) -> Planner:
        """The core, from the shared parameters (see :meth:`load_files`); raise ``StartupError`` on a bad file."""
        raise NotImplementedError

    def load_files(self, settings: PlannerNodeSettings,
                   load_params: Callable[[str | None], Any]) -> tuple[Any, VehicleParams, HDMap]:
        """The planner's parameters (``load_params(params_file)``, then declared as ROS parameters, so
        ``--params-file`` and ``-p`` override them: ``planning_common.ros.parameters``), the vehicle and
        the map named by the shared parameters; a bad file or override is a ``StartupError`` naming it."""
        try:
            params, vehicle = load_params(settings.params_file), load_vehicle(settings.vehicle_file)
        except ValueError as error:  # ParameterError and the vehicle file's nesting check
            raise StartupError(str(error)) from None
        return declare_core_parameters(self.node, params), vehicle, HDMap.load_named(settings.map_name)

    def create_publishers(self) -> None:
        """Create what :meth:`publish_beside` publishes on (called before the timer starts)."""

    def create_port_publisher(self, port_name: str) -> Any:
        """A publisher on one of this node's output ports (for :meth:`create_publishers`)."""
        return create_port_publisher(self.node, self.NODE_KEY, port_name)

    def publish_beside(self, output: PlannerOutput, inputs: PlanningInput, now_msg: Time) -> None:
        """Publish what the planner produces beside its trajectory (after the trajectory)."""

    def failed_output(self, inputs: PlanningInput, reason: str) -> PlannerOutput:
        """The output of a cycle whose planner raised."""
        return FailedCycle(reason)

    # ------------------------------------------------------------------ the cycle

    def _receive(self, port: InputPort, msg: Any) -> None:
        try:
            self.latest[port.key] = port.convert(msg)
        except Exception as error:  # noqa: BLE001 -- e.g. an unknown enum value: kept as rejected
            self.latest[port.key] = Rejected(f"{type(error).__name__}: {error}")
        if self.chain is not None and port.key in self.TRIGGERS:
            self.chain.arrived()

    def planning_input(self, now: float) -> PlanningInput:
        values, problems = {}, []
        for key, value in self.latest.items():
            if isinstance(value, Rejected):
                problems.append(f"{key} message unusable ({value.error})")
                value = None
            values[key] = value
        return PlanningInput(now=now, lockstep=self.settings.lockstep, problems=tuple(problems), **values)

    def cycle(self) -> None:
        started = time.perf_counter()
        now_msg = self.node.get_clock().now()
        inputs = self.planning_input(now_msg.nanoseconds * 1e-9)
        timed = timed_plan(self.planner, inputs)
        output = timed.output if timed.error is None else self.failed_output(inputs, timed.output.reason)
        failures = [] if timed.error is None else [output.reason]
        self.max_compute_time = max(self.max_compute_time, timed.compute_time)
        for publish in (self._publish_trajectory, self.publish_beside):
            try:
                publish(output, inputs, now_msg)
            except Exception as error:  # noqa: BLE001 -- e.g. a value a message field cannot hold
                failures.append(f"{publish.__name__.strip('_')} failed: {error!r}")
        for failure in failures:
            self._log_error(failure)
        self._publish_diagnostics(output, inputs, failures, timed.compute_time, time.perf_counter() - started,
                                  now_msg)
        self.last_output = output
        if self.lockstep is not None:
            self.lockstep.cycle_done()

    def _publish_trajectory(self, output: PlannerOutput, inputs: PlanningInput, now_msg: Time) -> None:
        if output.trajectory is not None:
            self.trajectory_publisher.publish(trajectory_to_msg(output.trajectory))

    def _log_error(self, text: str) -> None:
        now = time.monotonic()
        if now - self._last_error_log >= ERROR_LOG_PERIOD:
            self._last_error_log = now
            self.node.get_logger().error(text)

    def _publish_diagnostics(self, output: PlannerOutput, inputs: PlanningInput, failures: list[str],
                             compute_time: float, cycle_time: float, now_msg: Time) -> None:
        level = Health.ERROR if failures else output.health
        message = "; ".join(dict.fromkeys([output.reason, *inputs.problems, *failures]))  # each once, in order
        values: Mapping[str, str] = {**output.diagnostic_values(),
                                     "input_problems": "; ".join(inputs.problems),
                                     "processing_time_ms": f"{compute_time * 1e3:.2f}",
                                     "max_processing_time_ms": f"{self.max_compute_time * 1e3:.2f}",
                                     "cycle_time_ms": f"{cycle_time * 1e3:.2f}"}
        status = DiagnosticStatus(name=self.NODE_KEY, hardware_id=self.HARDWARE_ID, level=bytes([level]),
                                  message=message)
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = now_msg.to_msg()
        self.diagnostics_publisher.publish(array)
