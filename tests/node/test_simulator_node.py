"""The simulator node at its edges: topic rates, latched route, fault injection, CAN frame checks."""

from __future__ import annotations

import dataclasses
import math
import os

import pytest

from planning_common.interfaces import T
from planning_common.vehicle_interface import FrameEncoder, VehicleMode, open_bus
from planning_sim.node import Simulator, SimulatorParams
from planning_sim.scenario import Fault, load_shipped_scenario
from planning_sim.world import World

NS = 1_000_000_000


def _stamp(message) -> float:
    stamp = message.header.stamp
    return stamp.sec + stamp.nanosec / NS


@pytest.fixture
def channel(request):
    """A virtual CAN channel of this test alone."""
    return f"hplan-test-{os.getpid()}-{request.node.name}"


def _run(ros, simulator: Simulator, seconds: float, between_steps=None) -> None:
    steps = round(seconds * NS / simulator.world.step_ns)
    for _ in range(steps):
        if between_steps is not None:
            between_steps(simulator.world.time)
        simulator.step()
        ros.executor.spin_once(timeout_sec=0.0)


def _deliver(ros, heard: dict[T, list], last_ego_stamp: float, clock_messages: int) -> None:
    """Spin until the run's last EgoState and its every /clock message have arrived, then a little
    longer for anything that should not be there. A fixed 0.3 s drain lost the last nine EgoStates of
    a run under full load."""
    def delivered() -> bool:
        return (any(abs(_stamp(m) - last_ego_stamp) < 1e-6 for m in heard[T.EGO_STATE])
                and len(heard[T.CLOCK]) >= clock_messages)

    assert ros.spin_until(delivered, 20.0), "the run's last messages never arrived"
    ros.spin_for(0.1)


def _listen(ros, *keys: T) -> dict[T, list]:
    node = ros.node("listener")
    heard: dict[T, list] = {key: [] for key in keys}
    for key in keys:
        node.create_subscription(*_sub_args(key, heard[key]))
    return heard


def _sub_args(key: T, sink: list):
    from rclpy.qos import QoSProfile

    from planning_common.interfaces import TOPICS
    from planning_common.ros.qos import message_class, qos_profile

    profile = qos_profile(TOPICS[key].qos)
    depth_profile = QoSProfile(history=profile.history, depth=1000, reliability=profile.reliability,
                               durability=profile.durability)  # a test must hear every sample
    return message_class(TOPICS[key].msg_type), key.value, sink.append, depth_profile


def _simulator(ros, scenario, channel) -> Simulator:
    return Simulator(World(scenario), SimulatorParams(lockstep=False, can_interface="virtual", can_channel=channel),
                     context=ros.context)


def test_rates_latched_route_and_clock(ros, channel):
    heard = _listen(ros, T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS, T.ROUTE, T.CLOCK)
    simulator = _simulator(ros, dataclasses.replace(load_shipped_scenario("follow_slower_lead"), duration=2.0), channel)
    try:
        assert ros.spin_until(lambda: simulator._publishers[T.EGO_STATE].get_subscription_count() == 1, 10.0)
        ros.spin_for(0.3)
        _run(ros, simulator, 1.0)
        _deliver(ros, heard, last_ego_stamp=0.98, clock_messages=50)
    finally:
        simulator.close()
    assert [round(_stamp(m), 3) for m in heard[T.EGO_STATE]] == [round(0.02 * k, 3) for k in range(50)]  # 50 Hz
    assert [round(_stamp(m), 3) for m in heard[T.OBJECTS]] == [round(0.1 * k, 3) for k in range(10)]  # 10 Hz
    assert len(heard[T.TRAFFIC_LIGHTS]) == 10
    assert len(heard[T.ROUTE]) == 1 and len(heard[T.ROUTE][0].lanelet_ids) > 0  # latched: sent once
    assert len(heard[T.CLOCK]) == 50
    lead = heard[T.OBJECTS][0].objects[0]
    assert lead.predicted_paths and len(lead.predicted_paths[0].poses) == 17  # 8 s at 0.5 s


def test_faults_are_injected_while_time_goes_on(ros, channel):
    faults = (Fault(at=0.4, kind="stop_ego_state", until=0.6), Fault(at=0.5, kind="nan_objects"),
              Fault(at=0.7, kind="empty_route"), Fault(at=0.3, kind="stop_traffic_lights"),
              Fault(at=0.0, kind="delay", topic="/env/traffic_lights", delay=0.2, until=0.25))
    scenario = dataclasses.replace(load_shipped_scenario("follow_slower_lead"), duration=2.0, faults=faults)
    heard = _listen(ros, T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS, T.ROUTE, T.CLOCK)
    simulator = _simulator(ros, scenario, channel)
    arrivals = []  # (sim time at publication, stamp) of the lights, to see the delay
    try:
        assert ros.spin_until(lambda: simulator._publishers[T.EGO_STATE].get_subscription_count() == 1, 10.0)
        ros.spin_for(0.3)
        seen = 0

        def note_lights(now):
            nonlocal seen
            for message in heard[T.TRAFFIC_LIGHTS][seen:]:
                arrivals.append((round(now, 2), round(_stamp(message), 2)))
            seen = len(heard[T.TRAFFIC_LIGHTS])

        _run(ros, simulator, 1.0, between_steps=note_lights)
        _deliver(ros, heard, last_ego_stamp=0.98, clock_messages=50)
    finally:
        simulator.close()
    ego_stamps = [round(_stamp(m), 2) for m in heard[T.EGO_STATE]]
    assert not any(0.4 <= t < 0.6 for t in ego_stamps) and 0.38 in ego_stamps and 0.6 in ego_stamps
    assert len(heard[T.CLOCK]) == 50  # time goes on through every fault
    objects = {round(_stamp(m), 2): m for m in heard[T.OBJECTS]}
    assert all(math.isfinite(o.pose.position.x) for o in objects[0.4].objects)
    assert objects[0.5].objects and all(math.isnan(o.pose.position.x) for o in objects[0.5].objects)
    assert [len(r.lanelet_ids) for r in heard[T.ROUTE]] == [len(heard[T.ROUTE][0].lanelet_ids), 0]
    assert math.isnan(heard[T.ROUTE][1].goal_pose.position.x)
    light_stamps = [round(_stamp(m), 2) for m in heard[T.TRAFFIC_LIGHTS]]
    assert light_stamps == [0.0, 0.1, 0.2]  # none from 0.3 s on
    assert all(at >= stamp + 0.2 for at, stamp in arrivals if stamp <= 0.2)  # delayed by 0.2 s


def test_frames_with_a_bad_crc_or_a_repeated_counter_are_rejected_and_counted(ros, channel):
    simulator = _simulator(ros, dataclasses.replace(load_shipped_scenario("test_track_lap"), duration=2.0), channel)
    controller = open_bus("virtual", channel)
    encoder = FrameEncoder()
    try:
        def send(now):
            if abs(now - 0.2) < 1e-9:
                good = encoder.acceleration(1.5, 0.0, VehicleMode.ACTIVE)
                controller.send(good)
                controller.send(good)  # the same counter again: a replayed or stuck frame
                corrupt = encoder.acceleration(1.5, 0.0, VehicleMode.ACTIVE)
                corrupt.data[3] ^= 0x10  # one flipped bit in the acceleration request
                controller.send(corrupt)
            elif now > 0.2:
                controller.send(encoder.acceleration(1.5, 0.0, VehicleMode.ACTIVE))
                controller.send(encoder.steering(0.0, 0.0, VehicleMode.ACTIVE))

        start_speed = simulator.world.ego_state().velocity
        _run(ros, simulator, 1.0, between_steps=send)
        summary = simulator.summary(wall_time=0.0)
    finally:
        controller.shutdown()
        simulator.close()
    rejected = summary["can"]["rejected_frames"]
    assert rejected["crc_error"] == 1 and rejected["repeated_counter"] == 1
    assert summary["can"]["accepted_frames"] == 1 + 2 * 39
    assert simulator.world.ego_state().velocity > start_speed + 0.5  # the accepted requests drove the plant


def test_the_initial_actuator_state_holds_for_one_command_timeout_then_the_silent_vehicle_brakes(ros, channel):
    scenario = dataclasses.replace(load_shipped_scenario("red_light_stop_and_go"), duration=0.5)
    simulator = _simulator(ros, scenario, channel)
    accelerations = []
    try:
        assert scenario.ego.velocity > 0.0  # a run that starts in motion: the vehicle was being driven
        _run(ros, simulator, 0.5, between_steps=lambda now: accelerations.append(
            (round(now, 2), simulator.world.ego_state().acceleration)))
    finally:
        simulator.close()
    timeout = simulator.params.command_timeout
    # No node sent anything. Up to the command timeout the plant keeps the handed-over state (no
    # braking jerk before any node was due); after it, the driver-less brake takes over.
    assert all(a == 0.0 for t, a in accelerations if t <= timeout + 0.02)
    assert accelerations[-1][1] < -1.0


def test_without_lockstep_the_simulator_waits_until_its_participants_are_up_and_subscribed(ros, channel):
    """Nodes driving in real time (the containers): the run starts only once each named node is in the graph
    with its subscriptions to the simulator's topics; one that never comes is named."""
    scenario = load_shipped_scenario("test_track_demo")
    params = SimulatorParams(lockstep=False, can_interface="virtual", can_channel=channel,
                             participants=("/safety_fallback",), startup_timeout=1.0)
    simulator = Simulator(World(scenario), params, context=ros.context)
    try:
        with pytest.raises(RuntimeError, match=r"participants not up within 1.0 s: /safety_fallback, /env/ego_state "
                                               r"\(0 of 1 subscriptions\)"):
            simulator.wait_for_participants()
        stand_in = ros.node("safety_fallback")
        for key in (T.EGO_STATE, T.OBJECTS, T.TRAFFIC_LIGHTS):
            stand_in.create_subscription(*_sub_args(key, []))
        with pytest.raises(RuntimeError, match=r"/env/route \(0 of 1 subscriptions\)"):
            simulator.wait_for_participants()
        stand_in.create_subscription(*_sub_args(T.ROUTE, []))
        simulator.wait_for_participants()  # returns: everything it waits for is there
    finally:
        simulator.close()


def test_supervision_failures_are_counted_by_kind_and_malformed_cycle_times_are_skipped(ros, channel):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from planning_msgs.msg import SupervisionStatus

    simulator = _simulator(ros, dataclasses.replace(load_shipped_scenario("stopped_vehicle"), duration=1.0), channel)
    try:
        for reason, success in (("ends 0.31 m past the reference's standstill point", False),
                                ("ends 1.2 m past the reference's standstill point; solver did not converge (x)", False),
                                ("", True)):
            simulator._on_supervision_status(SupervisionStatus(success=success, reason=reason))
        for value in ("2.5", "4.5", "not a number", "nan"):
            status = DiagnosticStatus(name="trajectory_switch", values=[KeyValue(key="cycle_time_ms", value=value)])
            simulator._on_diagnostics(DiagnosticArray(status=[status]))
        summary = simulator.summary(wall_time=0.0)
    finally:
        simulator.close()
    assert summary["supervision_failures"] == {"ends # m past the reference's standstill point": 2,
                                               "solver did not converge (x)": 1}
    assert summary["node_cycle_ms"] == {"trajectory_switch": {"p50": 3.5, "p99": pytest.approx(4.48), "samples": 2}}
