"""The Ackermann controller as a ROS node: caches inputs, runs the core, publishes and sends CAN.

Run: ``python -m ackermann_controller_node.node --ros-args -r <remaps> -p params_file:=FILE``.

ROS parameters:

* ``params_file`` (str): the controller's YAML (default: the package's
  ``config/params.yaml``); a bad file stops the node with the reason, exit status 2;
* every parameter of that file, declared under its dotted name (``controller.inputs.max_ego_age``)
  with unit and range, so ``--params-file`` and ``-p`` override it (an unknown name is refused);
* ``vehicle_file`` (str): the vehicle description (default: the shipped ``vehicle.yaml``);
* ``can_interface`` (str): ``udp_multicast`` (default, host-only), ``virtual`` (tests) or ``socketcan``;
* ``can_channel`` (str): bus channel; empty for the interface's default;
* ``lockstep`` (bool, default false): answer the simulator's lock-step protocol;
* ``lockstep_after`` (string array): nodes whose cycle at the same time runs first (``planning_common.ros.lockstep``);
* ``use_sim_time`` (bool): ROS's own; the cycle runs on the node clock either way.

Ports (``planning_common.interfaces.NODE_PORTS["ackermann_controller"]``):
``~/input/trajectory``, ``~/input/ego_state`` in, ``~/output/command`` out;
``/diagnostics`` for the status (mode, reason, processing time, bus state).

Each cycle takes the latest trajectory and ego state, steps the core and
sends the command on ROS and as CAN frames. Frames are sent without blocking
(timeout 0): one the bus cannot take at once is dropped and counted
(``frames_dropped``), so a congested bus never delays the 50-100 Hz loop. A bus
that cannot be opened or refuses a frame is reported as a diagnostic ERROR; the
node keeps cycling and keeps trying (a failed open is retried once per
diagnostics period).
"""

from __future__ import annotations

import sys
import time

import can
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from planning_msgs.msg import ActuatorCommand
from rclpy.node import Node

from planning_common.ros.runner import StartupError, run_node
from planning_common.interfaces import T
from planning_common.params import ParameterError
from planning_common.ros.conversions import ego_state_from_msg, seconds_to_time, trajectory_from_msg
from planning_common.ros.lockstep import LockstepAnnouncer, declare_lockstep
from planning_common.ros.parameters import declare_core_parameters
from planning_common.ros.qos import create_port_publisher, create_port_subscription, create_topic_publisher
from planning_common.vehicle import load_vehicle
from planning_common.vehicle_interface import STATUS_IDS, FrameEncoder, VehicleMode, open_bus, send_frame

from .core import (AckermannController, ControlMode, ControllerInputs, ControllerOutput, StopReason,
                   default_params_file, load_controller_file)

NODE_KEY = "ackermann_controller"
_NS = 1e-9

_VEHICLE_MODE = {ControlMode.ACTIVE: VehicleMode.ACTIVE, ControlMode.CONTROLLED_STOP: VehicleMode.CONTROLLED_STOP}
_COMMAND_MODE = {ControlMode.ACTIVE: ActuatorCommand.MODE_ACTIVE,
                 ControlMode.CONTROLLED_STOP: ActuatorCommand.MODE_CONTROLLED_STOP}


class ControllerNode:
    """Wires :class:`AckermannController` to a ROS node and the CAN bus."""

    def __init__(self, node: Node) -> None:
        self.node = node
        params_file = node.declare_parameter("params_file", str(default_params_file())).value
        vehicle_file = node.declare_parameter("vehicle_file", "").value
        self._interface = node.declare_parameter("can_interface", "udp_multicast").value
        self._channel = node.declare_parameter("can_channel", "").value or None
        lockstep = declare_lockstep(node)
        try:
            loaded = load_controller_file(params_file)
            vehicle = load_vehicle(vehicle_file or None)
        except (ParameterError, ValueError) as error:
            raise StartupError(f"bad parameters: {error}") from None
        config = declare_core_parameters(node, loaded)  # visible to ROS, overridable by --params-file
        self.settings = config.node
        self.controller = AckermannController(config.controller, vehicle)
        self._period = 1.0 / self.settings.rate

        self.encoder = FrameEncoder()
        self.bus: can.BusABC | None = None
        self.bus_error = ""  # the last bus failure; empty while the bus works
        self.bus_failures = 0
        self.frames_dropped = 0  # command frames the bus did not take at once
        self._last_open_attempt: float | None = None
        try:
            self._open_bus(now=None)
        except ValueError as error:  # a refused configuration, not a bus fault: nothing to retry
            raise StartupError(f"bad CAN parameters: {error}") from None

        self._trajectory = None
        self._ego = None
        self._last_cycle: float | None = None
        self._last_diagnostics: float | None = None
        self.last_output: ControllerOutput | None = None
        self._processing: list[float] = []  # s, per cycle since the last diagnostics

        create_port_subscription(node, NODE_KEY, "~/input/trajectory", self._on_trajectory)
        create_port_subscription(node, NODE_KEY, "~/input/ego_state", self._on_ego)
        self._command_publisher = create_port_publisher(node, NODE_KEY, "~/output/command")
        self._diagnostics_publisher = create_topic_publisher(node, T.DIAGNOSTICS)
        self.timer = node.create_timer(self._period, self.cycle)
        # Last: the announcement lists the subscriptions made above.
        self.lockstep = LockstepAnnouncer(node, self.timer, lockstep.after) if lockstep.enabled else None

    # -------------------------------------------------------------- inputs

    def _on_trajectory(self, msg) -> None:
        try:
            self._trajectory = trajectory_from_msg(msg)
        except ValueError as error:
            # Dropping the trajectory makes the core stop; following an older one would hide the fault.
            self._trajectory = None
            self.node.get_logger().warning(f"unusable trajectory dropped: {error}", throttle_duration_sec=1.0)

    def _on_ego(self, msg) -> None:
        try:
            self._ego = ego_state_from_msg(msg)
        except ValueError as error:
            # Dropping it makes the core stop on a stale ego state; a callback that raised would end the node.
            self._ego = None
            self.node.get_logger().warning(f"unusable ego state dropped: {error}", throttle_duration_sec=1.0)

    # -------------------------------------------------------------- cycle

    def cycle(self) -> None:
        started = time.perf_counter()
        now = self.node.get_clock().now().nanoseconds * _NS
        # A clock that did not advance (sim time at a step boundary) still gets a nominal cycle.
        dt = self._period if self._last_cycle is None or now <= self._last_cycle else now - self._last_cycle
        self._last_cycle = now
        output = self.controller.step(ControllerInputs(now=now, trajectory=self._trajectory, ego=self._ego), dt)
        self.last_output = output
        self._publish_command(output)
        self._send_can(output, now)
        self._processing.append(time.perf_counter() - started)
        if self._last_diagnostics is None or now - self._last_diagnostics >= self.settings.diagnostics_period:
            self._publish_diagnostics(now)
        if self.lockstep is not None:
            self.lockstep.cycle_done()

    def _publish_command(self, output: ControllerOutput) -> None:
        msg = ActuatorCommand(mode=_COMMAND_MODE[output.mode], steering_angle=output.steering_angle,
                              steering_rate=output.steering_rate, acceleration=output.acceleration,
                              jerk=output.jerk, target_velocity=output.target_velocity)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        if output.followed is not None:  # the trace back to the plan; a controlled stop follows none
            msg.selected_stamp = seconds_to_time(output.followed.stamp)
            msg.selected_source = int(output.followed.source)
            msg.selected_sequence_number = int(output.followed.sequence_number)
        self._command_publisher.publish(msg)

    # -------------------------------------------------------------- CAN

    def _open_bus(self, now: float | None) -> None:
        self._last_open_attempt = now
        try:
            self.bus = open_bus(self._interface, self._channel, receive_ids=STATUS_IDS)
        except (OSError, can.CanError) as error:
            self.bus = None
            self._bus_failed(f"cannot open {self._interface} bus: {error}")

    def _bus_failed(self, reason: str) -> None:
        self.bus_failures += 1
        if reason != self.bus_error:
            self.node.get_logger().error(f"CAN: {reason}")
        self.bus_error = reason

    def _send_can(self, output: ControllerOutput, now: float) -> None:
        if self.bus is None:
            # Reopening costs a socket per try; once per diagnostics period is often enough.
            if self._last_open_attempt is not None and now - self._last_open_attempt < self.settings.diagnostics_period:
                return
            self._open_bus(now)
            if self.bus is None:
                return
        mode = _VEHICLE_MODE[output.mode]
        try:
            frames = (self.encoder.steering(output.steering_angle, output.steering_rate, mode),
                      self.encoder.acceleration(output.acceleration, output.jerk, mode))
        except ValueError as error:  # a command the frame cannot carry: send nothing, the by-wire watchdog stops
            self._bus_failed(f"command not encodable: {error}")
            return
        # Never block the control loop on the bus: a full transmit queue drops the frame (counted, and the
        # by-wire watchdog sees the gap) rather than delaying every later command by a timeout.
        failures = [result.reason for result in (send_frame(self.bus, frame, timeout=0.0) for frame in frames)
                    if not result]
        if failures:
            self.frames_dropped += len(failures)
            self._bus_failed("; ".join(failures))
        else:
            self.bus_error = ""

    # -------------------------------------------------------------- diagnostics

    def _publish_diagnostics(self, now: float) -> None:
        self._last_diagnostics = now
        output = self.last_output
        status = DiagnosticStatus(name=self.node.get_fully_qualified_name(), hardware_id="ackermann_controller")
        if self.bus_error or self.bus is None:
            status.level, status.message = DiagnosticStatus.ERROR, f"CAN bus failing: {self.bus_error}"
        elif output is not None and output.mode is ControlMode.CONTROLLED_STOP:
            status.level, status.message = DiagnosticStatus.WARN, f"controlled stop: {output.reason.value} {output.detail}".strip()
        else:
            status.level, status.message = DiagnosticStatus.OK, "active"
        times = self._processing or [0.0]
        self._processing = []
        values = {
            "mode": output.mode.name if output else "none",
            "reason": output.reason.value if output else StopReason.NONE.value,
            "processing_time_mean_ms": f"{1e3 * sum(times) / len(times):.3f}",
            "processing_time_max_ms": f"{1e3 * max(times):.3f}",
            "limited": ",".join(output.limited) if output else "",
            "bus_failures": str(self.bus_failures),
            "frames_dropped": str(self.frames_dropped),
            "bus_error": self.bus_error,
        }
        status.values = [KeyValue(key=key, value=value) for key, value in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.node.get_clock().now().to_msg()
        self._diagnostics_publisher.publish(array)

    def close(self) -> None:
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = ControllerNode


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
