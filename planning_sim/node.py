"""The simulator node: the stand-in for the car.

It steps a :class:`planning_sim.world.World` and is, to the nodes under test,
just another publisher of the environment-model topics: EgoState at 50 Hz,
ObjectList and TrafficLightStates at 10 Hz, the Route latched, and
``/clock`` for ``use_sim_time``. Actuator commands come back the way they do
on the car: as CAN frames (``planning_common.vehicle_interface``), checked
for CRC and alive counter; rejected frames are counted.

Lock-step (the default): every step publishes the data stamped ``t``,
then ``/clock = t``,
and waits until every participant that owes an answer for a deadline at or
before ``t`` has answered (``planning_msgs/StepAck``, see
``planning_common.ros.lockstep``). A participant that has not answered within
``step_timeout`` seconds of wall time is recorded as a missed deadline and
the run goes on. Then the world is stepped with the commands in force: the CAN frames
sent before this step (a frame acts from the step after the cycle that sent it; the
simulator waits for the frames the controller's cycles owe, see ``_read_commands``).
So the outcome depends on the nodes' answers, not on machine load.

Fault injection comes from the scenario (``World.active_faults``) and is
applied here, at the transport edge, while the plant and ``/clock`` keep
running.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import struct
import time
from collections import Counter, defaultdict, deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable

import can
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from builtin_interfaces.msg import Time
from planning_msgs.msg import StepAck
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from planning_common.interfaces import NODE_PORTS, T
from planning_common.params import parameter
from planning_common.ros.conversions import (ego_state_to_msg, object_list_to_msg, route_to_msg, seconds_to_time,
                                             time_to_nanoseconds, traffic_lights_to_msg, trajectory_from_msg)
from planning_common.ros.lockstep import NEVER_SECONDS, NOT_WIRING
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import ObjectList, Pose2D, Route, TrackedObject
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle_interface import (COMMAND_IDS, AccelerationCommand, FrameChecker, FrameEncoder,
                                               SteeringCommand, VehicleMode, open_bus, receive_frame, send_frame)
from planning_sim.lockstep import LockstepBook, Wiring
from planning_sim.metrics import lateral_deviation
from planning_sim.world import World

if TYPE_CHECKING:
    from planning_sim.inprocess import InProcessStack

NS = 1_000_000_000
CLOCK_REPEAT = 0.05  # s of wall time between repeats of /clock while waiting for answers
LIVENESS_PERIOD = 0.1  # s of wall time between checks for participants whose process exited


@dataclass(frozen=True)
class SimulatorParams:
    lockstep: bool = parameter(True, unit="-", description="advance /clock only when the participants answered")
    participants: tuple[str, ...] = parameter((), unit="-", description=(
        "fully qualified names of the nodes to wait for: in lock-step at every step; without it only before the "
        "start, until they are up and subscribed to the simulator's topics (nodes driving in real time)"))
    # Generous: in lock-step a deadline is about a node that hangs or died, not about real-time
    # budgets (those are measured by benchmarks); a loaded 2-core machine can stall a node for 1 s.
    step_timeout: float = parameter(5.0, unit="s", low=0.01, high=60.0,
                                    description="wall time to wait for a participant before a missed deadline")
    startup_timeout: float = parameter(30.0, unit="s", low=0.1, high=600.0,
                                       description="wall time to wait for every participant's first announcement")
    realtime_factor: float = parameter(0.0, unit="-", low=0.0, high=100.0,
                                       description="without lock-step: simulated/wall time ratio; 0 = as fast as possible")
    environment_period: float = parameter(0.1, unit="s", low=0.02, high=1.0,
                                          description="period of ObjectList and TrafficLightStates (10 Hz)")
    command_timeout: float = parameter(0.1, unit="s", low=0.02, high=1.0,
                                       description="sim time after which a CAN command no longer applies")
    can_senders: tuple[str, ...] = parameter((), unit="-", description=(
        "lock-step participants that send one frame per command id each cycle (the controller): before a step "
        "the simulator waits, up to can_settle_timeout, for the frames of their cycles in the step before"))
    can_settle_timeout: float = parameter(0.5, unit="s", low=0.0, high=10.0,
                                          description="wall time to wait for the frames owed by can_senders")
    node_statistics: bool = parameter(False, unit="-", description=(
        "read every node's /diagnostics and the supervision's status for the summary's node_cycle_ms (p50, p99) "
        "and supervision_failures (hplan suite); off by default: the extra callbacks in the stepping loop are "
        "not needed by a drive, and with them on DDS CAN frames came late once in a determinism test"))
    wall_stamps: bool = parameter(False, unit="-", description=(
        "without lock-step at realtime_factor 1: stamp every published message with system time (the simulated "
        "time plus the wall time at the start), for nodes on their own clocks (use_sim_time false), as on the car; "
        "stamps received are taken back to simulated time"))
    can_interface: str = parameter("udp_multicast", unit="-", description="python-can interface: virtual, udp_multicast")
    can_channel: str = parameter("", unit="-", description="bus channel; empty = the interface's default")


def failure_kind(reason: str) -> str:
    """A supervision failure's reason with its numbers left out ("ends # m past the reference's standstill
    point"): failures of one kind count together however far they missed."""
    return re.sub(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?", "#", reason.strip()) or "no reason given"


class _Actuators:
    """The latest accepted CAN request per actuator, with its (simulated) arrival time.

    Before the first command the actuators hold the scenario's initial state, as if it had been
    commanded at t = 0 (the run starts from a vehicle in motion, handed over), so the usual
    command timeout applies from the start: a stack that sends nothing within it gets the
    driver-less brake. Without this the plant braked at once in the first step, before any
    node was due, and every run began with a 14 m/s^3 jerk no planner had asked for.
    """

    def __init__(self, initial_acceleration: float, initial_steering: float) -> None:
        self.steering: SteeringCommand | None = None
        self.acceleration: AccelerationCommand | None = None
        self.steering_at = self.acceleration_at = -math.inf
        self._initial = (initial_acceleration, initial_steering)

    def accept(self, frame: Any, now: float) -> None:
        if isinstance(frame, SteeringCommand):
            self.steering, self.steering_at = frame, now
        elif isinstance(frame, AccelerationCommand):
            self.acceleration, self.acceleration_at = frame, now

    def requests(self, now: float, timeout: float) -> tuple[float | None, float | None]:
        """(acceleration, steering angle) requests in force; None where absent, stale or not active."""
        def active(command, at):
            return command is not None and now - at <= timeout and command.mode != VehicleMode.OFF

        accel = self.acceleration.acceleration if active(self.acceleration, self.acceleration_at) else None
        steer = self.steering.steering_angle if active(self.steering, self.steering_at) else None
        if now <= timeout:  # the handover at t = 0 (see the class docstring)
            accel = self._initial[0] if self.acceleration is None else accel
            steer = self._initial[1] if self.steering is None else steer
        return accel, steer


class Simulator:
    """One scenario run. Create, then :meth:`run`; it owns its node and CAN bus until :meth:`close`."""

    def __init__(self, world: World, params: SimulatorParams, *, context: Any = None,
                 node_name: str = "simulator", exited: Callable[[], Iterable[str]] | None = None,
                 in_process: "InProcessStack | None" = None) -> None:
        """``exited`` names the participants whose process has exited (``run_scenario`` passes its
        stack's): the simulator stops waiting for them and the summary lists them. With ``in_process``
        (``planning_sim.inprocess``) the simulator's node is one of that engine's, and each step runs the
        due nodes' cycles instead of waiting for answers over DDS."""
        if params.lockstep and not params.participants:
            raise ValueError("lock-step needs participants to wait for; pass them or set lockstep: false")
        if in_process is not None and (not params.lockstep or params.can_interface != "virtual"):
            raise ValueError("the in-process engine runs in lock-step, with CAN on the in-process 'virtual' bus")
        if params.wall_stamps and (params.lockstep or params.realtime_factor != 1.0):
            raise ValueError("wall_stamps needs free running at real time: lockstep false, realtime_factor 1")
        self._stamp_offset = 0.0  # s, system time minus simulated time (wall_stamps; set at the start)
        self.world = world
        self.params = params
        self._exited = exited
        self._in_process = in_process
        self._last_liveness_check = -math.inf
        self.node = (rclpy.create_node(node_name, context=context) if in_process is None
                     else in_process.engine.create_node(node_name))
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._publishers = {key: create_topic_publisher(self.node, key) for key in
                            (T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS, T.ROUTE, T.CLOCK, T.DIAGNOSTICS)}
        # Which source the stack's switch selected, per decision (absent from stacks without a switch).
        self.selected_sources: dict[int, int] = {}
        create_topic_subscription(self.node, T.SWITCH_DECISION, self._on_decision)
        # The selected plan, for the stopping error of every standstill (metrics.StandstillLog).
        create_topic_subscription(self.node, T.SELECTED, self._on_selected)
        # The learned reference against what the supervision made of it: is the planner doing the driving?
        self._reference = None
        self.reference_deviations: list[np.ndarray] = []  # m, per supervised plan, per point
        create_topic_subscription(self.node, T.REFERENCE, self._on_reference)
        create_topic_subscription(self.node, T.SUPERVISED, self._on_supervised)
        # Why the supervision failed, by kind of reason; each node's cycle times (wall clock) from its diagnostics.
        self.supervision_failures: Counter[str] = Counter()
        self.node_cycle_ms: dict[str, list[float]] = defaultdict(list)
        if params.node_statistics:
            create_topic_subscription(self.node, T.SUPERVISION_STATUS, self._on_supervision_status)
            create_topic_subscription(self.node, T.DIAGNOSTICS, self._on_diagnostics, depth=100)
        self.book = LockstepBook(params.participants) if params.lockstep else None
        if self.book is not None:
            create_topic_subscription(self.node, T.STEP_ACK, self._on_ack)
            # To answer for a participant whose process exited, so its successors stop waiting for it.
            self._ack_publisher = create_topic_publisher(self.node, T.STEP_ACK)
        self.bus = open_bus(params.can_interface, params.can_channel or None, receive_ids=COMMAND_IDS)
        self.checker = FrameChecker(COMMAND_IDS)
        self.encoder = FrameEncoder()
        start = world.ego_state()
        self.actuators = _Actuators(start.acceleration, start.steering_angle)
        self.bus_errors: list[str] = []
        self._delayed: deque[tuple[int, T, Any]] = deque()  # (release time ns, topic, message)
        self._route_sent: Route | None = None
        # Command frames that the CAN senders' completed cycles sent and that have not been read yet, per id.
        self._frames_owed: dict[int, int] = {frame_id: 0 for frame_id in COMMAND_IDS}
        self._last_frames: dict[int, can.Message] = {}  # per id, the last command frame received uncorrupted
        self._can_cycle_ns: dict[str, int] = {}  # CAN sender -> the stamp of its last answer
        self.late_frames = 0  # owed frames that did not arrive within can_settle_timeout
        self._can_silent = False  # owed frames did not come: do not wait until a frame arrives again
        # s of wall time per phase of the steps: reading CAN, publishing the step's data and /clock, the
        # nodes' answers (on DDS: waiting, transit and their cycles; in process: their cycles), the plant.
        self.wall_breakdown = dict.fromkeys(("read_commands", "publish", "answers", "plant"), 0.0)
        # What reached the plant, step by step (time, acceleration and steering requests, NaN where none):
        # two runs -- two engines -- drove alike exactly when the summary's digests of these are equal.
        self.applied_commands: list[tuple[int, float, float]] = []  # (ns, m/s^2, rad), NaN where none

    # ------------------------------------------------------------ protocol

    def _on_ack(self, message: Any) -> None:
        completed = time_to_nanoseconds(message.header.stamp)
        if (message.node_name in self.params.can_senders and completed > self._can_cycle_ns.get(message.node_name, -1)
                and message.next_due.sec < NEVER_SECONDS):  # not the answer for a sender that exited
            if message.node_name in self._can_cycle_ns:  # its announcement before any cycle sent nothing
                for frame_id in COMMAND_IDS:
                    self._frames_owed[frame_id] += 1
            self._can_cycle_ns[message.node_name] = completed
        self.book.on_ack(message.node_name, completed, time_to_nanoseconds(message.next_due),
                         Wiring(tuple(message.input_topics), tuple(message.input_matched),
                                tuple(message.output_topics), tuple(message.output_matched)))

    def _on_selected(self, message: Any) -> None:
        try:
            trajectory = trajectory_from_msg(message)
            if self._stamp_offset:  # back to simulated time
                trajectory = dataclasses.replace(trajectory, stamp=trajectory.stamp - self._stamp_offset)
            self.world.observe_selected(trajectory)
        except ValueError:
            pass  # an unusable plan promises no rest point; the controller rejects it too

    def _on_reference(self, message: Any) -> None:
        try:
            self._reference = trajectory_from_msg(message)
        except ValueError:
            self._reference = None

    def _on_supervised(self, message: Any) -> None:
        if self._reference is None:
            return
        try:
            self.reference_deviations.append(lateral_deviation(self._reference, trajectory_from_msg(message)))
        except ValueError:
            pass  # an unusable plan: the switch rejects it, and there is nothing to compare

    def _on_supervision_status(self, status: Any) -> None:
        if not status.success:
            for part in (status.reason or "no reason given").split("; "):
                self.supervision_failures[failure_kind(part)] += 1

    def _on_diagnostics(self, array: Any) -> None:
        for status in array.status:
            for kv in status.values:
                # the planning nodes and the switch: one status per cycle; the controller: its period's mean
                if kv.key in ("cycle_time_ms", "processing_time_mean_ms"):
                    try:
                        value = float(kv.value)
                    except ValueError:  # another publisher's malformed figure: not a cycle time
                        continue
                    if math.isfinite(value):
                        self.node_cycle_ms[status.name.lstrip("/")].append(value)

    def _on_decision(self, decision: Any) -> None:
        self.selected_sources[decision.selected_source] = self.selected_sources.get(decision.selected_source, 0) + 1

    def wait_for_participants(self) -> None:
        """Block until every participant announced its first deadline (in lock-step), or is up and subscribed
        (without it); RuntimeError naming the absent ones."""
        if self.book is None:
            self._wait_for_free_running_participants()
            return
        if self._in_process is not None:
            # The nodes were built before this one and announced themselves; their latched answers arrive now.
            # One that could not start is retired, as a process that exited before announcing itself.
            self._in_process.engine.deliver_history()
            self._retire_exited(now_ns=0, force=True)
            if self.book.unannounced():
                raise RuntimeError(f"lock-step participants of the in-process stack never announced themselves: "
                                   f"{', '.join(self.book.unannounced())}")
            return
        deadline = time.monotonic() + self.params.startup_timeout
        while self.book.unannounced() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            self._retire_exited(now_ns=0, force=True)
        if self.book.unannounced():
            raise RuntimeError(f"lock-step participants never announced themselves within "
                               f"{self.params.startup_timeout} s: {', '.join(self.book.unannounced())}")
        # Discovery is asynchronous: start only when every endpoint of the run has matched every endpoint it
        # talks to, or the first messages would reach some runs' nodes and not others' (a reliable, volatile
        # sample written before its writer matched a reader is never delivered to it). Each side of a match
        # is made on its own: this process sees its own endpoints' matches, the participants announce
        # theirs (StepAck's match counts, re-announced while they change before the start).
        while (unmatched := self._unmatched()) and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        if unmatched:
            raise RuntimeError(f"lock-step endpoints never matched within {self.params.startup_timeout} s: "
                               f"{'; '.join(unmatched)}")

    def _local_endpoints(self) -> tuple[list[Any], list[Any]]:
        """The publishers and subscriptions of this process's nodes (the simulator's, the recorder's, an
        observer's) that talk to the participants: the lock-step answers and ROS's own topics left out."""
        nodes = self.executor.get_nodes()
        return ([p for node in nodes for p in node.publishers if p.topic_name not in NOT_WIRING],
                [s for node in nodes for s in node.subscriptions if s.topic_name not in NOT_WIRING])

    def _unmatched(self) -> list[str]:
        """What is not wired yet before a lock-step start (empty: every match is made), each with its counts."""
        publishers, subscriptions = self._local_endpoints()
        local_publishers = Counter(p.topic_name for p in publishers)
        local_subscriptions = Counter(s.topic_name for s in subscriptions)
        short = [f"the simulator's process publishes {p.topic_name} to {p.get_subscription_count()} of "
                 f"{self.book.subscribers_expected(p.topic_name)} subscriptions"
                 for p in publishers if p.get_subscription_count() < self.book.subscribers_expected(p.topic_name)]
        short += [f"the simulator's process subscribes to {s.topic_name} from {s.get_publisher_count()} of "
                  f"{self.book.publishers_expected(s.topic_name)} publishers"
                  for s in subscriptions if s.get_publisher_count() < self.book.publishers_expected(s.topic_name)]
        return short + self.book.unmatched(local_subscriptions, local_publishers)

    def _wait_for_free_running_participants(self) -> None:
        """Without lock-step, nodes that run on their own (containers on the vehicle PC, against ``/clock``)
        are waited for only once: until each is in the ROS graph and every simulator topic has as many
        subscriptions as the interface table gives those nodes (a node creates them while it starts, after
        loading its map and model). Otherwise the scenario's handover at t = 0 would find nobody driving."""
        if not self.params.participants:
            return
        expected: dict[str, int] = {}
        for name in self.params.participants:
            for port in NODE_PORTS.get(name.lstrip("/"), ()):
                if port.is_input:
                    expected[port.topic.value] = expected.get(port.topic.value, 0) + 1

        def absent() -> list[str]:
            present = {f"{namespace.rstrip('/')}/{node}" for node, namespace in
                       self.node.get_node_names_and_namespaces()}
            missing = [name for name in self.params.participants if name not in present]
            missing += [f"{p.topic_name} ({p.get_subscription_count()} of {expected[p.topic_name]} subscriptions)"
                        for p in self._publishers.values()
                        if p.get_subscription_count() < expected.get(p.topic_name, 0)]
            return missing

        deadline = time.monotonic() + self.params.startup_timeout
        while missing := absent():
            if time.monotonic() >= deadline:
                raise RuntimeError(f"participants not up within {self.params.startup_timeout} s: {', '.join(missing)}")
            self.executor.spin_once(timeout_sec=0.05)

    # ------------------------------------------------------------ one step

    def _environment_messages(self, now_ns: int) -> list[tuple[T, Any]]:
        """What the environment model publishes at ``now_ns``, faults applied."""
        world, now = self.world, now_ns / NS
        active = world.active_faults(now)
        faults = {fault.kind: fault for fault in active}
        out: list[tuple[T, Any]] = []
        if "stop_ego_state" not in faults:
            out.append((T.EGO_STATE, ego_state_to_msg(self._stamped(world.ego_state()))))
        period_ns = round(self.params.environment_period * NS)
        if now_ns % period_ns == 0:
            objects = world.objects()
            if "nan_objects" in faults:
                objects = _poisoned(objects)
            out.append((T.OBJECTS, object_list_to_msg(self._stamped(objects))))
            if "stop_traffic_lights" not in faults:
                out.append((T.TRAFFIC_LIGHTS, traffic_lights_to_msg(self._stamped(world.traffic_lights()))))
        route = world.route()
        if "empty_route" in faults:
            route = Route(stamp=now, map_id=route.map_id, lanelet_ids=(), goal=Pose2D(math.nan, math.nan, math.nan))
        if self._route_sent is None or route.lanelet_ids != self._route_sent.lanelet_ids:
            self._route_sent = route  # latched: sent once, and again only when it changes
            out.append((T.ROUTE, route_to_msg(self._stamped(route))))
        delays = {fault.topic: fault.delay for fault in active if fault.kind == "delay"}
        due: list[tuple[T, Any]] = []
        for key, message in out:
            if key.value in delays:
                self._delayed.append((now_ns + round(delays[key.value] * NS), key, message))
            else:
                due.append((key, message))
        while self._delayed and self._delayed[0][0] <= now_ns:
            _, key, message = self._delayed.popleft()
            due.append((key, message))
        return due

    def _stamped(self, item: Any) -> Any:
        """A message's core object stamped for the nodes: simulated time, or with ``wall_stamps`` system time."""
        return dataclasses.replace(item, stamp=item.stamp + self._stamp_offset) if self._stamp_offset else item

    def _publish_step(self, now_ns: int) -> None:
        messages = self._environment_messages(now_ns)
        # Data stamped t goes out before /clock says t. With synchronous publication (the rmw
        # default, pinned by isolate_environment) each write is handed to the transport in the
        # calling thread, in this order, so a node's reader holds the data before its clock ticks.
        # (Waiting for acknowledgements instead costs Fast DDS's heartbeat period, ~3 s, per step.)
        for key, message in messages:
            self._publishers[key].publish(message)
        self._publishers[T.CLOCK].publish(Clock(clock=seconds_to_time(now_ns / NS)))

    def _await_answers(self, now_ns: int) -> None:
        if self.book is None:
            self.executor.spin_once(timeout_sec=0.0)
            return
        if self._in_process is not None:
            self._in_process.engine.deliver_history()
            self._in_process.run_cycles(now_ns)
            # A node that ended now is answered for ("next cycle never"): the nodes ordered after it, waiting
            # for its answer, run their cycles as that answer reaches them, as on DDS.
            self._retire_exited(now_ns, force=True)
            owing = self.book.waiting_for(now_ns)
            if owing:  # a node due that did not answer: what a timeout records on DDS
                self.book.mark_missed(owing, now_ns)
            return
        started = last_clock = time.monotonic()
        self._retire_exited(now_ns)
        while self.book.waiting_for(now_ns):
            waited = time.monotonic()
            if self._retire_exited(now_ns):
                continue
            if waited - started >= self.params.step_timeout:
                self.book.mark_missed(self.book.waiting_for(now_ns), now_ns)
                break
            if waited - last_clock >= CLOCK_REPEAT:
                # rclpy subscribes to /clock best-effort: a tick lost under load would leave the node
                # waiting for a time that never comes. Repeating the same time changes nothing else.
                self._publishers[T.CLOCK].publish(Clock(clock=seconds_to_time(now_ns / NS)))
                last_clock = waited
            self.executor.spin_once(timeout_sec=0.005)

    def _retire_exited(self, now_ns: int, force: bool = False) -> bool:
        """Stop waiting for participants whose process exited (checked at most every LIVENESS_PERIOD of
        wall time, unless ``force``); True when one was retired now."""
        if self._exited is None or self.book is None:
            return False
        checked = time.monotonic()
        if not force and checked - self._last_liveness_check < LIVENESS_PERIOD:
            return False
        self._last_liveness_check = checked
        retired = [name for name in self._exited() if self.book.retire(name, now_ns)]
        for name in retired:
            self.node.get_logger().error(f"participant {name} exited at t = {now_ns / NS:.2f} s; "
                                         f"no longer waiting for it")
            # Its answer, "done, next cycle never", releases the nodes ordered after it in a step.
            self._ack_publisher.publish(StepAck(header=Header(stamp=seconds_to_time(now_ns / NS)), node_name=name,
                                                next_due=Time(sec=NEVER_SECONDS)))
        return bool(retired)

    def _read_commands(self, now_ns: int) -> None:
        """Take the command frames sent before this step: they apply from this step on.

        A frame sent in a cycle at t acts on the plant from the step after t (one step of actuation
        latency), with either engine: the read happens before this step's data and ``/clock`` go out,
        so no frame of this step's cycles can be among them, and it waits (up to
        ``can_settle_timeout``) for every frame the CAN senders' cycles owe, so none of theirs is late
        -- on UDP a frame can reach the simulator after the sender's lock-step answer.
        """
        deadline = time.monotonic() + self.params.can_settle_timeout
        faults = {fault.kind for fault in self.world.active_faults(now_ns / NS)}
        while True:
            # After owed frames failed to come once, wait again only when frames come again (a bus fault
            # must not slow every later step by the settle time).
            owed = not self._can_silent and any(n > 0 for n in self._frames_owed.values())
            received = receive_frame(self.bus, timeout=max(0.0, deadline - time.monotonic()) if owed else 0.0)
            if received.error:
                self.bus_errors.append(received.error)
                return
            if not received:
                if any(n > 0 for n in self._frames_owed.values()):  # not within the settle time, or silent
                    self.late_frames += sum(self._frames_owed.values())
                    self._frames_owed = dict.fromkeys(self._frames_owed, 0)
                    self._can_silent = True
                return
            self._can_silent = False
            frame_id = received.message.arbitration_id
            if self._frames_owed.get(frame_id, 0) > 0:
                self._frames_owed[frame_id] -= 1
            result = self.checker.check(self._as_received(received.message, faults))
            if result:
                self.actuators.accept(result.frame, now_ns / NS)

    def _as_received(self, message: can.Message, kinds: set[str]) -> can.Message:
        """A command frame as the vehicle receives it: under a CAN fault of the scenario (``kinds``: the active
        ones) corrupted -- one bit flipped (``can_bad_crc``), or replaced by the last frame of its id before the
        fault (``can_repeated_counter``: a stuck sender, whose counter repeats under a good CRC)."""
        frame_id = message.arbitration_id
        if "can_repeated_counter" in kinds and frame_id in self._last_frames:
            message = self._last_frames[frame_id]
        else:
            self._last_frames[frame_id] = message
        if "can_bad_crc" in kinds:
            data = bytearray(message.data)
            data[-1] ^= 0x01
            message = can.Message(arbitration_id=frame_id, data=bytes(data), is_extended_id=message.is_extended_id,
                                  timestamp=message.timestamp)
        return message

    def _send_status(self) -> None:
        ego = self.world.ego_state()
        frame = self.encoder.vehicle_status(speed=ego.velocity, steering_angle=ego.steering_angle,
                                            acceleration=ego.acceleration, mode=VehicleMode.ACTIVE, ready=True)
        sent = send_frame(self.bus, frame)
        if not sent:
            self.bus_errors.append(sent.reason)

    def step(self) -> None:
        now_ns = self.world.time_ns
        clock = time.perf_counter
        started = clock()
        self._read_commands(now_ns)
        read = clock()
        self._publish_step(now_ns)
        published = clock()
        self._await_answers(now_ns)
        answered = clock()
        accel, steer = self.actuators.requests(now_ns / NS, self.params.command_timeout)
        self.applied_commands.append((now_ns, math.nan if accel is None else accel,
                                      math.nan if steer is None else steer))
        self.world.apply_command(accel, steer)
        self._send_status()
        if now_ns % NS == 0:
            self._publish_diagnostics(now_ns)
        self.world.step()
        for phase, seconds in (("read_commands", read - started), ("publish", published - read),
                               ("answers", answered - published), ("plant", clock() - answered)):
            self.wall_breakdown[phase] += seconds

    # ------------------------------------------------------------ run

    def run(self, *, progress: Callable[[float, float], None] | None = None) -> dict:
        """Simulate until the world is finished; returns the summary."""
        self.wait_for_participants()
        started = time.monotonic()
        if self.params.wall_stamps:
            self._stamp_offset = time.time() - self.world.time_ns / NS
        while not self.world.finished():
            self.step()
            if progress is not None:
                progress(self.world.time_ns / NS, self.world.scenario.duration)
            if self.book is None and self.params.realtime_factor > 0.0:
                ahead = self.world.time_ns / NS / self.params.realtime_factor - (time.monotonic() - started)
                if ahead > 0:
                    time.sleep(ahead)
        return self.summary(wall_time=time.monotonic() - started)

    def summary(self, wall_time: float) -> dict:
        summary = dict(self.world.summary())
        summary["wall_time_s"] = wall_time
        summary["wall_breakdown_s"] = dict(self.wall_breakdown)
        summary["dead_participants"] = [{"participant": name, "noticed_at_s": at / NS}
                                        for name, at in (self.book.retired.items() if self.book else [])]
        summary["missed_deadlines"] = [
            {"participant": m.participant, "due_s": m.due_ns / NS, "gave_up_at_s": m.step_ns / NS}
            for m in (self.book.missed if self.book else [])]
        decisions = sum(self.selected_sources.values())
        fallback = sum(n for source, n in self.selected_sources.items()
                       if source in (TrajectorySource.FALLBACK, TrajectorySource.SAFE_STOP))
        summary["switch_decisions"] = {TrajectorySource(k).name: v for k, v in sorted(self.selected_sources.items())}
        summary["fallback_share"] = fallback / decisions if decisions else None
        summary["supervision_failures"] = dict(sorted(self.supervision_failures.items()))
        summary["node_cycle_ms"] = {name: {"p50": float(np.percentile(times, 50)), "p99": float(np.percentile(times, 99)),
                                           "samples": len(times)}
                                    for name, times in sorted(self.node_cycle_ms.items()) if times}
        deviations = np.concatenate(self.reference_deviations) if self.reference_deviations else np.zeros(0)
        summary["reference_deviation"] = ({"median_m": float(np.median(deviations)),
                                           "p95_m": float(np.percentile(deviations, 95)),
                                           "plans": len(self.reference_deviations)} if deviations.size else None)
        digest = hashlib.sha256(b"".join(struct.pack("<qdd", *applied) for applied in self.applied_commands))
        summary["actuator_commands"] = {"steps": len(self.applied_commands), "sha256": digest.hexdigest()}
        summary["can"] = {"accepted_frames": self.checker.accepted,
                          "rejected_frames": {str(getattr(k, "value", k)): v for k, v in self.checker.rejections.items()},
                          "bus_errors": len(self.bus_errors), "late_frames": self.late_frames}
        return summary

    def _publish_diagnostics(self, now_ns: int) -> None:
        status = DiagnosticStatus(name="simulator", hardware_id="planning_sim")
        rejected = sum(self.checker.rejections.values())
        missed = len(self.book.missed) if self.book else 0
        status.level = DiagnosticStatus.WARN if (rejected or missed or self.bus_errors) else DiagnosticStatus.OK
        status.message = f"t={now_ns / NS:.1f} s, rejected CAN frames {rejected}, missed deadlines {missed}"
        status.values = [KeyValue(key="rejected_frames", value=str(rejected)), KeyValue(key="missed_deadlines", value=str(missed)),
                         KeyValue(key="bus_errors", value=str(len(self.bus_errors)))]
        array = DiagnosticArray(status=[status])
        array.header.stamp = seconds_to_time(now_ns / NS + self._stamp_offset)
        self._publishers[T.DIAGNOSTICS].publish(array)

    def close(self) -> None:
        self.bus.shutdown()
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()


def _poisoned(objects: ObjectList) -> ObjectList:
    """The fault `nan_objects`: every object's pose and velocity become NaN (what a broken tracker sends)."""
    nan = math.nan
    return ObjectList(stamp=objects.stamp, frame_id=objects.frame_id, objects=tuple(
        TrackedObject(id=o.id, object_class=o.object_class, pose=Pose2D(nan, nan, nan), velocity=(nan, nan),
                      acceleration=(nan, nan), length=o.length, width=o.width, height=o.height,
                      existence_probability=o.existence_probability) for o in objects.objects))


def write_summary(summary: dict, path: str | Path) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
