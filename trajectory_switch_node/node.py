"""The trajectory switch as a ROS 2 node: converts messages at the edge, the cores decide.

Every cycle (10 Hz) it publishes the selected trajectory -- the received
message itself, never re-stamped -- or nothing when both candidates are
invalid, a ``planning_msgs/SwitchDecision``, and a ``/diagnostics`` status
with the cycle's processing time. Every received input also goes into the
data-collection event buffer (see :mod:`trajectory_switch_node.events`).

Run: ``python -m trajectory_switch_node.node --ros-args -r ... -p map:=NAME -p params_file:=FILE
-p use_sim_time:=true -p lockstep:=true``; ``map`` (a shipped map name or an ``.osm`` file, required)
is where the validator finds the stop lines of the latched route (``hplan`` wires the ports with
``planning_common.interfaces.ros_remap_args("trajectory_switch")``).
"""

from __future__ import annotations

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from planning_msgs.msg import SwitchDecision
from rclpy.node import Node
from rclpy.serialization import serialize_message

from planning_common.maps import HDMap, RouteStopLines
from planning_common.recording import map_note
from planning_common.ros.runner import StartupError, run_node
from planning_common.interfaces import NODE_PORTS, TOPICS, T
from planning_common.ros.conversions import (ego_state_from_msg, object_list_from_msg, route_from_msg,
                                             seconds_to_time, time_to_seconds, traffic_lights_from_msg,
                                             trajectory_from_msg)
from planning_common.ros.chaining import CycleOnArrival, declare_chain_on_arrival
from planning_common.ros.lockstep import LockstepAnnouncer, declare_lockstep
from planning_common.ros.parameters import declare_core_parameters
from planning_common.ros.qos import create_port_publisher, create_port_subscription, create_topic_publisher
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_switch_node import NodeParameters, load_node_parameters
from trajectory_switch_node.events import EventRecorder
from trajectory_switch_node.switch import Decision, SupervisionVerdict, SwitchInputs, TrajectorySwitch, build_rules
from trajectory_switch_node.validator import TrajectoryValidator

NODE_KEY = "trajectory_switch"
#: Input port -> short name used in SwitchDecision.input_names.
INPUTS = {
    "~/input/supervised": "supervised",
    "~/input/supervision_status": "supervision_status",
    "~/input/fallback": "fallback",
    "~/input/ego_state": "ego_state",
    "~/input/objects": "objects",
    "~/input/traffic_lights": "traffic_lights",
    "~/input/route": "route",
}
#: Ports the switch only records into its event bags (what the learned planner proposed and why),
#: so that an event holds every /env/* topic, the reference and its explanation: training data.
#: Inputs whose arrival runs a cycle at once outside lock-step (``planning_common.ros.chaining``): the
#: supervision's status comes right after its trajectory and says whether there is one; the fallback's plan.
TRIGGERS = ("supervision_status", "fallback")

RECORDED = {
    "~/input/reference": "reference",
    "~/input/explanation": "explanation",
}


class TrajectorySwitchNode:
    """Wires :class:`TrajectorySwitch` to a node's ports; ``params`` overrides the ``params_file`` parameter."""

    def __init__(self, node: Node, params: NodeParameters | None = None) -> None:
        self.node = node
        params_file = node.declare_parameter("params_file", "").value
        lockstep = declare_lockstep(node)
        chain = declare_chain_on_arrival(node) and not lockstep.enabled
        map_name = node.declare_parameter("map", "").value
        if not map_name:
            raise StartupError("the parameter 'map' (a shipped map name or an .osm file) is required: "
                               "the validator checks the route's stop lines on it")
        try:
            loaded = params if params is not None else load_node_parameters(params_file or None)
        except ValueError as error:  # ParameterError
            raise StartupError(str(error)) from None
        self.params = declare_core_parameters(node, loaded)  # visible to ROS, overridable by --params-file
        if not self.params.switch.require_supervision_status and not (
                lockstep.enabled and node.get_parameter("use_sim_time").value):
            raise StartupError("switch.require_supervision_status: false is for simulation only (the "
                               "learned-unsupervised ablation): it needs lockstep:=true and use_sim_time:=true")
        try:
            vehicle = load_vehicle(self.params.vehicle_file or None)
        except ValueError as error:  # and the vehicle file's nesting check
            raise StartupError(str(error)) from None
        self.hdmap = HDMap.load_named(map_name)
        self._front = vehicle.dimensions.rear_axle_to_front_bumper
        self._stop_lines: RouteStopLines | None = None  # for the latest route
        self._converted: dict[str, tuple[object, object, str]] = {}  # key -> (message, converted, problem)
        validator = TrajectoryValidator(self.params.validator, vehicle.limits.validator, vehicle.dimensions)
        self.switch = TrajectorySwitch(self.params.switch, validator, build_rules(self.params.rules))
        self.latest: dict[str, object | None] = dict.fromkeys(INPUTS.values())
        self._topics: dict[str, tuple[str, str]] = {}  # short name -> (resolved topic, msg type), for the bags
        port_types = {p.name: TOPICS[p.topic].msg_type for p in NODE_PORTS[NODE_KEY]}
        for port_name, key in INPUTS.items():
            subscription = create_port_subscription(node, NODE_KEY, port_name,
                                                    lambda msg, key=key: self._receive(key, msg))
            self._topics[key] = (subscription.topic_name, port_types[port_name])
        for port_name, key in RECORDED.items():
            subscription = create_port_subscription(node, NODE_KEY, port_name,
                                                    lambda msg, key=key: self._record(key, msg))
            self._topics[key] = (subscription.topic_name, port_types[port_name])
        # Every event bag carries the route (latched, published once) and names the map, so
        # that hplan data import can turn it into training data.
        self.events = EventRecorder(self.params.events, serialize_message, latched_topics=(self._topics["route"][0],),
                                    note=map_note(map_name))
        self.trajectory_publisher = create_port_publisher(node, NODE_KEY, "~/output/trajectory")
        self.decision_publisher = create_port_publisher(node, NODE_KEY, "~/output/decision")
        self._decision_topic = (self.decision_publisher.topic_name, port_types["~/output/decision"])
        self.diagnostics_publisher = create_topic_publisher(node, T.DIAGNOSTICS)
        self.last_decision: Decision | None = None
        self.timer = node.create_timer(self.params.period, self.cycle)
        # Last: the announcement lists the subscriptions created above.
        self.lockstep = LockstepAnnouncer(node, self.timer, lockstep.after) if lockstep.enabled else None
        self.chain = CycleOnArrival(node, self.timer, self.params.period) if chain else None

    def _now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _receive(self, key: str, msg: object) -> None:
        self.latest[key] = msg
        self._record(key, msg)
        if self.chain is not None and key in TRIGGERS:
            self.chain.arrived()

    def _record(self, key: str, msg: object) -> None:
        topic, msg_type = self._topics[key]
        self.events.record(topic, msg_type, self._now_ns(), msg)

    def cycle(self) -> None:
        started = time.perf_counter()
        now_ns = self._now_ns()
        now = now_ns * 1e-9
        inputs, problems = self._inputs(now)
        decision = self.switch.step(inputs)
        self.last_decision = decision
        if decision.trajectory is not None:
            chosen = "supervised" if decision.trajectory is inputs.supervised else "fallback"
            self.trajectory_publisher.publish(self.latest[chosen])
        decision_msg = self._decision_msg(decision, now)
        self.decision_publisher.publish(decision_msg)
        self.events.record(*self._decision_topic, now_ns, decision_msg)
        if decision.left_supervised:
            self.events.trigger(now_ns, decision.reason)
        self.events.poll(now_ns)
        self._publish_diagnostics(decision, now, problems, time.perf_counter() - started)
        if self.lockstep is not None:
            self.lockstep.cycle_done()

    def _inputs(self, now: float) -> tuple[SwitchInputs, list[str]]:
        """The latest messages as core types; a message that cannot be converted counts as missing."""
        converters = {"supervised": trajectory_from_msg, "fallback": trajectory_from_msg,
                      "ego_state": ego_state_from_msg, "objects": object_list_from_msg,
                      "supervision_status": _verdict_from_msg, "traffic_lights": traffic_lights_from_msg,
                      "route": route_from_msg}
        values, problems = {}, []
        for key, convert in converters.items():
            msg = self.latest[key]
            cached = self._converted.get(key)
            if cached is not None and cached[0] is msg:  # unchanged since the last cycle (the latched route)
                values[key] = cached[1]
                if cached[2]:
                    problems.append(cached[2])
                continue
            problem = ""
            try:
                values[key] = convert(msg) if msg is not None else None
            except Exception as error:  # noqa: BLE001 -- e.g. an unknown source enum: counts as missing
                values[key] = None
                problem = f"{key} unusable: {error}"
                problems.append(problem)
            self._converted[key] = (msg, values[key], problem)
        stop_lines, problem = self._route_stop_lines(values["route"])
        if problem:
            problems.append(problem)
        return SwitchInputs(now=now, supervised=values["supervised"], status=values["supervision_status"],
                            fallback=values["fallback"], ego=values["ego_state"], objects=values["objects"],
                            lights=values["traffic_lights"], stop_lines=stop_lines), problems

    def _route_stop_lines(self, route) -> tuple[RouteStopLines | None, str]:
        """The route's stop lines on this node's map, built once per route; (None, why) when unusable."""
        if route is None or not route.is_valid():
            self._stop_lines = None
            return None, ""
        if self._stop_lines is not None and self._stop_lines.route == route:
            return self._stop_lines, ""
        if route.map_id != self.hdmap.map_id:
            return None, f"route for map {route.map_id!r}, this is {self.hdmap.map_id!r}: stop lines unchecked"
        try:
            self._stop_lines = RouteStopLines(self.hdmap, route, self._front)
        except (KeyError, ValueError) as error:
            self._stop_lines = None
            return None, f"route not drivable on the map ({error}): stop lines unchecked"
        return self._stop_lines, ""

    def _decision_msg(self, decision: Decision, now: float) -> SwitchDecision:
        msg = SwitchDecision()
        msg.header.stamp = seconds_to_time(max(now, 0.0))
        msg.header.frame_id = "map"
        msg.selected_source = int(decision.source)
        msg.selected_sequence_number = int(decision.trajectory.sequence_number) if decision.trajectory else 0
        msg.reason_code = int(decision.reason_code)
        msg.reason = decision.reason
        msg.input_names = list(self.latest)
        msg.input_ages = [now - time_to_seconds(m.header.stamp) if m is not None else math.inf
                          for m in self.latest.values()]
        return msg

    def _publish_diagnostics(self, decision: Decision, now: float, problems: list[str], cycle_time: float) -> None:
        status = DiagnosticStatus(name="trajectory_switch", hardware_id="trajectory_switch_node")
        status.level = bytes([int(decision.level)])
        status.message = "; ".join([decision.reason, *problems])
        if not self.switch.seen_input:
            status.message = "waiting for the first trajectory"
        values = {"reason_code": int(decision.reason_code), "selected_source": decision.source.name,
                  "consecutive_failures": self.switch.failure_cycles, "cycle_time_ms": f"{cycle_time * 1e3:.2f}",
                  "events_written": len(self.events.written), "events_dropped_rate": self.events.dropped_rate,
                  "events_dropped_queue": self.events.dropped_queue, "events_dropped_disk": self.events.dropped_disk,
                  "events_failed": self.events.failed, "event_error": self.events.last_error}
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = seconds_to_time(max(now, 0.0))
        self.diagnostics_publisher.publish(array)

    def close(self) -> None:
        """Write pending events with what has been buffered, then stop the writer (at shutdown)."""
        self.events.close()


def _verdict_from_msg(msg) -> SupervisionVerdict:
    return SupervisionVerdict(stamp=time_to_seconds(msg.header.stamp), output_sequence_number=msg.output_sequence_number,
                              success=msg.success, reason=msg.reason,
                              reference_source=TrajectorySource(msg.reference_source))


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = TrajectorySwitchNode


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
