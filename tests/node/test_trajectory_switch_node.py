"""The trajectory switch node in-process: ports wired to the global topics, selection, decisions,
diagnostics, a data-collection bag on a switch to the fallback, sim time and lock-step."""

from __future__ import annotations

import dataclasses

import pytest

from planning_msgs.msg import PlannerExplanation, StepAck, SupervisionStatus
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from planning_common.interfaces import T, ros_remap_args
from planning_common.recording import BagReader
from planning_common.resampling import straight_line_trajectory
from planning_common.ros.conversions import (ego_state_to_msg, object_list_to_msg, seconds_to_time, time_to_seconds,
                                             trajectory_to_msg)
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import EgoState, ObjectList, Pose2D
from planning_common.trajectory import TrajectorySource
from trajectory_switch_node import load_node_parameters
from trajectory_switch_node.node import TrajectorySwitchNode
from trajectory_switch_node.switch import Reason

SPEED = 5.0  # m/s
SEQ = 12


def node_params(event_folder):
    shipped = load_node_parameters()
    return dataclasses.replace(
        shipped,
        switch=dataclasses.replace(shipped.switch, hysteresis_cycles=2),
        events=dataclasses.replace(shipped.events, folder=str(event_folder), pre=1.0, post=0.3))


class Inputs:
    """Publishes the switch's inputs on the global topics; ``send`` says which ones."""

    def __init__(self, node) -> None:
        self.node = node
        self.publishers = {key: create_topic_publisher(node, key) for key in
                           (T.SUPERVISED, T.SUPERVISION_STATUS, T.FALLBACK, T.EGO_STATE, T.OBJECTS, T.CLOCK,
                            T.REFERENCE, T.EXPLANATION)}
        self.send = {T.SUPERVISED, T.SUPERVISION_STATUS, T.FALLBACK, T.EGO_STATE, T.OBJECTS, T.REFERENCE,
                     T.EXPLANATION}
        self.stamps: set[float] = set()  # s, of every trajectory published

    def publish(self, now: float | None = None) -> None:
        """One set of fresh inputs, stamped ``now`` (s; default: the node's clock)."""
        now = self.node.get_clock().now().nanoseconds * 1e-9 if now is None else now
        messages = {
            T.EGO_STATE: ego_state_to_msg(EgoState(now, Pose2D(0.0, 0.0, 0.0), SPEED, 0.0, 0.0, 0.0)),
            T.OBJECTS: object_list_to_msg(ObjectList(now)),
            T.SUPERVISED: self._trajectory(now, TrajectorySource.SUPERVISED, SEQ),
            T.FALLBACK: self._trajectory(now, TrajectorySource.FALLBACK, 3),
            T.SUPERVISION_STATUS: SupervisionStatus(output_sequence_number=SEQ, success=True),
            T.REFERENCE: self._trajectory(now, TrajectorySource.LEARNED_REFERENCE, SEQ),  # recorded only
            T.EXPLANATION: PlannerExplanation(reference_sequence_number=SEQ),  # recorded only
        }
        messages[T.SUPERVISION_STATUS].header.stamp = seconds_to_time(now)
        self.stamps.add(time_to_seconds(messages[T.FALLBACK].header.stamp))
        for key in self.send:
            self.publishers[key].publish(messages[key])

    @staticmethod
    def _trajectory(now: float, source: TrajectorySource, sequence_number: int):
        trajectory = straight_line_trajectory(0.0, 0.0, 0.0, SPEED, 0.1, 50, stamp=now, source=source)
        return trajectory_to_msg(dataclasses.replace(trajectory, sequence_number=sequence_number))


def listen(node, *keys: T) -> dict[T, list]:
    heard = {key: [] for key in keys}
    for key in keys:
        create_topic_subscription(node, key, heard[key].append)
    return heard


def switch_statuses(diagnostics: list) -> list:
    return [s for array in diagnostics for s in array.status if s.name == "trajectory_switch"]


def test_selects_supervised_then_falls_back_and_records_an_event(ros, tmp_path):
    switch_node = ros.node("trajectory_switch", cli_args=ros_remap_args("trajectory_switch"),
                           parameter_overrides=[Parameter("map", value="test_track")])
    switch = TrajectorySwitchNode(switch_node, node_params(tmp_path))
    tester = ros.node("tester")
    heard = listen(tester, T.SELECTED, T.SWITCH_DECISION, T.DIAGNOSTICS)
    inputs = Inputs(tester)

    # Before any input: nothing selected, and diagnostics stay OK.
    assert ros.spin_until(lambda: switch_statuses(heard[T.DIAGNOSTICS]), timeout=3.0)
    assert switch_statuses(heard[T.DIAGNOSTICS])[0].level == b"\x00"
    assert heard[T.SWITCH_DECISION][0].reason_code == Reason.BOTH_INVALID and not heard[T.SELECTED]

    publisher = tester.create_timer(0.05, inputs.publish)
    assert ros.spin_until(lambda: heard[T.SWITCH_DECISION][-1].reason_code == Reason.SUPERVISED_OK, timeout=3.0)
    # the selection travels on its own topic and may arrive after the decision: an empty list is "not yet"
    assert ros.spin_until(lambda: heard[T.SELECTED] and heard[T.SELECTED][-1].source == TrajectorySource.SUPERVISED,
                          timeout=1.0)
    decision = heard[T.SWITCH_DECISION][-1]
    assert decision.selected_source == TrajectorySource.SUPERVISED and decision.selected_sequence_number == SEQ
    assert list(decision.input_names) == ["supervised", "supervision_status", "fallback", "ego_state", "objects",
                                          "traffic_lights", "route"]
    ages = dict(zip(decision.input_names, decision.input_ages))
    # Fresh enough is the validator's judgement (SUPERVISED_OK says it was); here: measured, on the node clock.
    assert all(0.0 <= ages[name] < float("inf") for name in ("supervised", "supervision_status", "fallback",
                                                             "ego_state", "objects"))
    assert ages["traffic_lights"] == ages["route"] == float("inf")  # never sent here: no stop line to check

    inputs.send.discard(T.SUPERVISED)  # the supervised plan goes stale
    assert ros.spin_until(lambda: heard[T.SWITCH_DECISION][-1].reason_code == Reason.SUPERVISED_STALE, timeout=3.0)
    assert ros.spin_until(lambda: heard[T.SELECTED][-1].source == TrajectorySource.FALLBACK, timeout=1.0)
    assert ros.spin_until(lambda: switch_statuses(heard[T.DIAGNOSTICS])[-1].level == b"\x01", timeout=1.0)  # WARN

    assert ros.spin_until(lambda: switch.events.written, timeout=3.0), "no event bag after the switch"
    with BagReader(switch.events.written[0]) as reader:
        topics = {m.topic for m in reader.messages()}
        span_s = reader.duration_ns * 1e-9
    assert {"/planning/supervised", "/planning/fallback", "/env/ego_state", "/planning/switch_decision",
            "/planning/reference", "/planning/explanation"} <= topics  # what the learned planner proposed, too
    assert 0.3 <= span_s <= 1.3 + 0.2  # pre + post, plus a cycle of slack

    # Both candidates gone: the switch publishes nothing (never an old plan re-stamped) and raises ERROR.
    publisher.cancel()
    assert ros.spin_until(lambda: heard[T.SWITCH_DECISION][-1].reason_code == Reason.BOTH_INVALID, timeout=3.0)
    # Decisions and selections travel on separate topics, so a selection of the cycle before may still
    # arrive after the first BOTH_INVALID decision: count from a later BOTH_INVALID cycle on.
    first_invalid = len(heard[T.SWITCH_DECISION])
    assert ros.spin_until(lambda: len(heard[T.SWITCH_DECISION]) >= first_invalid + 2, timeout=3.0)
    assert all(d.reason_code == Reason.BOTH_INVALID for d in heard[T.SWITCH_DECISION][first_invalid - 1:])
    selected_before, decisions_before = len(heard[T.SELECTED]), len(heard[T.SWITCH_DECISION])
    assert ros.spin_until(lambda: len(heard[T.SWITCH_DECISION]) >= decisions_before + 3, timeout=3.0)
    assert len(heard[T.SELECTED]) == selected_before  # three more cycles, nothing selected
    assert switch_statuses(heard[T.DIAGNOSTICS])[-1].level == b"\x02"  # ERROR at once
    # Every selected message is a received plan as it came: its stamp is one the planners sent.
    assert {time_to_seconds(m.header.stamp) for m in heard[T.SELECTED]} <= inputs.stamps


def test_runs_on_sim_time_in_lockstep(ros, tmp_path):
    switch_node = ros.node("trajectory_switch", cli_args=ros_remap_args("trajectory_switch"),
                           parameter_overrides=[Parameter("use_sim_time", value=True),
                                                Parameter("lockstep", value=True),
                                                Parameter("map", value="test_track")])
    TrajectorySwitchNode(switch_node, node_params(tmp_path))
    tester = ros.node("tester")
    heard = listen(tester, T.SWITCH_DECISION, T.SELECTED)
    acks: list = []
    create_topic_subscription(tester, T.STEP_ACK, acks.append)
    inputs = Inputs(tester)
    assert ros.spin_until(lambda: acks, timeout=3.0), "no lock-step announcement"
    assert StepAck in {type(a) for a in acks}

    now = 50.0
    for _ in range(6):  # 0.6 s of simulated time, inputs fresh at every step
        now += 0.1
        inputs.publishers[T.CLOCK].publish(Clock(clock=seconds_to_time(now)))
        ros.spin_for(0.05)
        inputs.publish(now)
        ros.spin_for(0.05)
    assert ros.spin_until(lambda: heard[T.SELECTED] and heard[T.SELECTED][-1].source == TrajectorySource.SUPERVISED,
                          timeout=1.0)
    stamps = [time_to_seconds(d.header.stamp) for d in heard[T.SWITCH_DECISION]]
    assert stamps and all(50.0 < s <= now + 1e-6 for s in stamps)  # the simulated clock, not the wall clock
    assert len([a for a in acks if time_to_seconds(a.header.stamp) > 50.0]) >= 3  # one per cycle, on its clock


def test_a_params_file_overrides_a_core_parameter_that_ros_then_shows(ros, tmp_path):
    events = tmp_path / "events"
    overrides = tmp_path / "overrides.yaml"
    overrides.write_text("/**:\n  ros__parameters:\n    validator:\n      age:\n        max_age: 0.4\n"
                         f"    events:\n      folder: {events}\n"
                         "    rules:\n      geofence:\n        polygon: [0.0, 0.0, 10.0, 0.0, 10.0, 10.0]\n")
    node = ros.node("trajectory_switch", cli_args=["--ros-args", "--params-file", str(overrides)],
                    parameter_overrides=[Parameter("map", value="test_track")])
    switch = TrajectorySwitchNode(node)
    assert switch.params.validator.age.max_age == 0.4 and switch.events.folder == events  # absolute, as given
    assert switch.params.rules.geofence.polygon == (0.0, 0.0, 10.0, 0.0, 10.0, 10.0)  # declared though empty
    assert node.get_parameter("validator.age.max_age").value == 0.4
    assert "[s]" in node.describe_parameter("validator.age.max_age").description
    switch.close()


def test_an_unknown_override_stops_the_start_with_its_name(ros, tmp_path):
    from planning_common.ros.runner import StartupError

    overrides = tmp_path / "overrides.yaml"
    overrides.write_text("/**:\n  ros__parameters:\n    validator:\n      age:\n        max_agee: 0.4\n")
    node = ros.node("trajectory_switch", cli_args=["--ros-args", "--params-file", str(overrides)],
                    parameter_overrides=[Parameter("map", value="test_track")])
    with pytest.raises(StartupError, match="validator.age.max_agee"):
        TrajectorySwitchNode(node)


@pytest.mark.parametrize("chain", [True, False])
def test_off_lockstep_a_new_status_or_fallback_runs_a_cycle_at_once(ros, tmp_path, chain):
    """On the car (no lock-step) the switch decides when the supervision's status or the fallback's plan
    arrives, not on its next tick; the tick (here every 1 s) stays as the watchdog. With
    ``chain_on_arrival: false`` it waits for the tick."""
    params = node_params(tmp_path)
    params = dataclasses.replace(params, period=1.0, switch=dataclasses.replace(params.switch, hysteresis_cycles=1))
    switch_node = ros.node("trajectory_switch", cli_args=ros_remap_args("trajectory_switch"),
                           parameter_overrides=[Parameter("map", value="test_track"),
                                                Parameter("chain_on_arrival", value=chain)])
    switch = TrajectorySwitchNode(switch_node, params)
    tester = ros.node("tester")
    heard = listen(tester, T.SWITCH_DECISION)
    inputs = Inputs(tester)
    assert ros.spin_until(lambda: heard[T.SWITCH_DECISION], timeout=5.0)  # the first tick: nothing yet
    ticks = len(heard[T.SWITCH_DECISION])
    inputs.send = {T.EGO_STATE, T.OBJECTS}  # the ego state first, as the 50 Hz stream has it there on the car
    inputs.publish()
    ros.spin_for(0.1)
    inputs.send = {T.SUPERVISED, T.SUPERVISION_STATUS, T.FALLBACK}
    inputs.publish()
    ros.spin_for(0.3)  # well before the next tick
    if chain:
        assert switch.chain.chained_cycles >= 2  # the status and the fallback
        assert heard[T.SWITCH_DECISION][-1].reason_code == Reason.SUPERVISED_OK
        assert heard[T.SWITCH_DECISION][-1].selected_source == TrajectorySource.SUPERVISED
    else:
        assert switch.chain is None and len(heard[T.SWITCH_DECISION]) == ticks
