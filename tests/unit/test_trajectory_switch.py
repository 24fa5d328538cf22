"""The trajectory switch core: the decision table, diagnostics escalation, rules and data-collection events."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from planning_msgs.msg import EgoState as EgoStateMsg
from rclpy.serialization import serialize_message

from planning_common.params import ParameterError, from_mapping
from planning_common.recording import BagReader
from planning_common.resampling import straight_line_trajectory
from planning_common.scene import EgoState, ObjectList, Pose2D
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_switch_node.events import EventParams, EventRecorder, MessageRingBuffer, BufferedMessage, NS
from planning_common.resampling import from_kinematic_rollout
from trajectory_switch_node.switch import (CompetenceParams, CompetenceRule, GeofenceRule, Level, ProgressParams,
                                           ProgressRule, Reason, RuleParams, GeofenceParams, SupervisionVerdict,
                                           SwitchInputs, SwitchParams, TrajectorySwitch, build_rules)
from planning_common.geometry import points_in_polygon
from trajectory_switch_node.validator import TrajectoryValidator, ValidatorParams

TABLE_DIR = Path(__file__).resolve().parents[1] / "fixtures" / "switch_decisions"
TABLE = yaml.safe_load((TABLE_DIR / "decisions.yaml").read_text())
VEHICLE = load_vehicle()
VALIDATOR = ValidatorParams()
PERIOD = 0.1  # s
SPEED = 10.0  # m/s
SUPERVISED_SEQ = 42
LAG = 0.02  # s: how much older than the cycle the fresh inputs are


# --------------------------------------------------------------------------- input vocabulary of the table


def path(now: float, source: TrajectorySource, sequence_number: int, stamp: float | None = None) -> Trajectory:
    trajectory = straight_line_trajectory(0.0, 0.0, 0.0, SPEED, 0.1, 50, stamp=now - LAG if stamp is None else stamp,
                                          source=source)
    return dataclasses.replace(trajectory, sequence_number=sequence_number)


def with_nan(trajectory: Trajectory) -> Trajectory:
    velocity = trajectory.velocity.copy()
    velocity[3] = math.nan
    return trajectory.with_points(velocity=velocity)


def supervised(kind: str, now: float) -> Trajectory | None:
    base = path(now, TrajectorySource.SUPERVISED, SUPERVISED_SEQ)
    return {
        "good": base,
        "missing": None,
        "stale": path(now, TrajectorySource.SUPERVISED, SUPERVISED_SEQ, stamp=now - 2.0 * VALIDATOR.age.max_age),
        "nan": with_nan(base),
        "off_ego": base.with_points(y=np.full(len(base), 1.5 * VALIDATOR.ego_deviation.max_lateral)),
    }[kind]


def status(kind: str, now: float) -> SupervisionVerdict | None:
    confirm = SupervisionVerdict(stamp=now - LAG, output_sequence_number=SUPERVISED_SEQ, success=True)
    return {
        "confirm": confirm,
        "missing": None,
        "stale": dataclasses.replace(confirm, stamp=now - 2.0 * SwitchParams().status_max_age),
        "failed": SupervisionVerdict(stamp=now - LAG, output_sequence_number=0, success=False, reason="infeasible"),
        "other_sequence": dataclasses.replace(confirm, output_sequence_number=SUPERVISED_SEQ - 1),
    }[kind]


def fallback(kind: str, now: float) -> Trajectory | None:
    base = path(now, TrajectorySource.FALLBACK, 7)
    return {
        "good": base,
        "missing": None,
        "stale": path(now, TrajectorySource.FALLBACK, 7, stamp=now - 2.0 * VALIDATOR.age.max_age),
        "nan": with_nan(base),
        "safe_stop": dataclasses.replace(base, source=TrajectorySource.SAFE_STOP),
    }[kind]


RULES = {
    "geofence_around": lambda: GeofenceRule(np.array([[-10.0, -10.0], [100.0, -10.0], [100.0, 10.0], [-10.0, 10.0]])),
    "geofence_elsewhere": lambda: GeofenceRule(np.array([[500.0, 500.0], [600.0, 500.0], [600.0, 600.0]])),
    "competence_low": lambda: CompetenceRule(max_speed=0.5 * SPEED),
}


def table_inputs(row_inputs: dict, now: float) -> SwitchInputs:
    ego = EgoState(now - LAG, Pose2D(0.0, 0.0, 0.0), SPEED, 0.0, 0.0, 0.0)
    objects = {"clear": ObjectList(now - LAG), "missing": None}[row_inputs["objects"]]
    return SwitchInputs(now=now, supervised=supervised(row_inputs["supervised"], now),
                        status=status(row_inputs["status"], now), fallback=fallback(row_inputs["fallback"], now),
                        ego=ego, objects=objects)


def make_switch(**params) -> TrajectorySwitch:
    validator = TrajectoryValidator(VALIDATOR, VEHICLE.limits.validator, VEHICLE.dimensions)
    return TrajectorySwitch(SwitchParams(**params), validator)


def run_row(row: dict):
    switch = make_switch(hysteresis_cycles=TABLE["hysteresis_cycles"])
    cycles = [step for step in row["steps"] for _ in range(step["cycles"])] + [row["inputs"]]
    decision = None
    for k, cycle in enumerate(cycles):
        switch.rules = [RULES[name]() for name in cycle["rules"]]
        decision = switch.step(table_inputs(cycle, now=1000.0 + k * PERIOD))
    return decision


# --------------------------------------------------------------------------- the table


def test_table_is_what_its_generator_writes():
    spec = importlib.util.spec_from_file_location("make_table", TABLE_DIR / "make_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.render() == (TABLE_DIR / "decisions.yaml").read_text()


def test_table_covers_the_required_rows():
    reasons = {row["expect"]["reason"] for row in TABLE["rows"]}
    assert reasons == {reason.name for reason in Reason}  # every reason code appears at least once
    names = {row["name"] for row in TABLE["rows"]}
    assert {"both_invalid", "status_missing", "status_for_another_sequence_number",
            "recovery_after_n_minus_1_good_cycles", "recovery_after_n_good_cycles"} <= names


@pytest.mark.parametrize("row", TABLE["rows"], ids=[row["name"] for row in TABLE["rows"]])
def test_decision_table(row):
    decision = run_row(row)
    assert (decision.source.name, decision.reason_code.name) == (row["expect"]["source"], row["expect"]["reason"]), \
        decision.reason
    if decision.reason_code == Reason.BOTH_INVALID:
        assert decision.trajectory is None and decision.level == Level.ERROR


# --------------------------------------------------------------------------- behaviour around the table


def good_inputs(now: float, **changes) -> SwitchInputs:
    row = {"supervised": "good", "status": "confirm", "fallback": "good", "objects": "clear", **changes}
    return table_inputs(row, now)


def test_selected_trajectory_is_the_received_one_and_never_an_old_one_restamped():
    switch = make_switch(hysteresis_cycles=1)
    first = good_inputs(10.0)
    assert switch.step(first).trajectory is first.supervised
    nothing = switch.step(good_inputs(10.1, supervised="missing", fallback="missing"))
    assert nothing.trajectory is None and nothing.reason_code == Reason.BOTH_INVALID


@pytest.mark.parametrize("fallback_kind, lost", [("good", ""), ("missing", "no fallback trajectory received"),
                                                 ("stale", "the latest fallback trajectory is 0.50 s old"),
                                                 ("nan", "the latest fallback trajectory holds NaN or infinity")])
def test_driving_the_supervised_plan_without_a_fallback_behind_it_is_a_warning(fallback_kind, lost):
    switch = make_switch(hysteresis_cycles=1)
    decision = switch.step(good_inputs(10.0, fallback=fallback_kind))
    assert decision.trajectory.source == TrajectorySource.SUPERVISED and decision.reason_code == Reason.SUPERVISED_OK
    assert decision.level == (Level.WARN if lost else Level.OK)
    assert (f"fallback lost: {lost}" in decision.reason) if lost else "fallback lost" not in decision.reason


def test_diagnostics_escalate_with_consecutive_failures_and_recover():
    switch = make_switch(hysteresis_cycles=2, warn_after=2, error_after=4)
    levels = [switch.step(good_inputs(10.0 + k * PERIOD, supervised="missing")).level for k in range(5)]
    assert levels == [Level.OK, Level.WARN, Level.WARN, Level.ERROR, Level.ERROR]
    recovering = switch.step(good_inputs(10.5))
    assert recovering.reason_code == Reason.HYSTERESIS and recovering.level == Level.OK


def test_diagnostics_stay_ok_before_the_first_trajectory():
    switch = make_switch()
    waiting = switch.step(SwitchInputs(now=1.0))
    assert waiting.reason_code == Reason.BOTH_INVALID and waiting.level == Level.OK
    switch.step(good_inputs(1.1, supervised="missing"))
    assert switch.step(SwitchInputs(now=1.2)).level == Level.ERROR


@pytest.mark.parametrize("factor, reason", [(0.95, Reason.SUPERVISED_OK), (1.05, Reason.STATUS_MISSING)])
def test_a_status_stamped_ahead_of_the_clock_beyond_the_tolerance_confirms_nothing(factor, reason):
    now, switch = 1000.0, make_switch(hysteresis_cycles=1)
    inputs = good_inputs(now)
    ahead = dataclasses.replace(inputs.status, stamp=now + factor * switch.params.future_tolerance)
    decision = switch.step(dataclasses.replace(inputs, status=ahead))
    assert decision.reason_code == reason, decision.reason
    if reason == Reason.STATUS_MISSING:
        assert "in the future" in decision.reason and decision.trajectory is inputs.fallback


def test_leaving_the_supervised_plan_is_flagged_once():
    switch = make_switch(hysteresis_cycles=1)
    flags = [switch.step(good_inputs(10.0 + k * PERIOD, supervised=kind)).left_supervised
             for k, kind in enumerate(["good", "good", "missing", "missing", "good", "nan"])]
    assert flags == [False, False, True, False, False, True]


def test_rules_run_in_order_and_the_first_veto_is_reported():
    switch = make_switch(hysteresis_cycles=1)
    switch.rules = [RULES["competence_low"](), RULES["geofence_elsewhere"]()]
    decision = switch.step(good_inputs(10.0))
    assert decision.reason_code == Reason.RULE and "rule competence" in decision.reason


@pytest.mark.parametrize("source, vetoed", [(TrajectorySource.LEARNED_REFERENCE, True),
                                            (TrajectorySource.UNKNOWN, True),  # not stated: judged, cautiously
                                            (TrajectorySource.FALLBACK, False)])
def test_the_learned_planner_rules_judge_only_a_plan_supervised_from_a_learned_reference(source, vetoed):
    switch = make_switch(hysteresis_cycles=1)
    switch.rules = [RULES["competence_low"](), RULES["geofence_elsewhere"]()]
    inputs = good_inputs(10.0)
    decision = switch.step(dataclasses.replace(inputs, status=dataclasses.replace(inputs.status,
                                                                                  reference_source=source)))
    assert (decision.reason_code == Reason.RULE) is vetoed, decision.reason
    assert decision.trajectory is (inputs.fallback if vetoed else inputs.supervised)


# --------------------------------------------------------------------------- the progress rule (a freezing planner)


def rollout(now: float, speed: float, accel, source: TrajectorySource, sequence_number: int) -> Trajectory:
    """5 s at 0.1 s from the origin along x, from ``speed`` (m/s) at ``accel`` (m/s^2: one value, or one per
    step), no reversing."""
    return from_kinematic_rollout(0.0, 0.0, 0.0, speed, np.broadcast_to(accel, (50,)), np.zeros(50), 0.1, 2.8,
                                  now - LAG, source, sequence_number=sequence_number)


def stall_inputs(now: float, *, ego_speed: float = 0.0, supervised_accel=0.0,
                 fallback_accel: float = 1.0) -> SwitchInputs:
    """The ego on the origin at ``ego_speed``; both plans start from that speed: the supervised one at rest,
    braking (``supervised_accel`` < 0) or driving off, the fallback driving off (> 0) or as still as it."""
    ego = EgoState(now - LAG, Pose2D(0.0, 0.0, 0.0), ego_speed, 0.0, 0.0, 0.0)
    return SwitchInputs(now=now, supervised=rollout(now, ego_speed, supervised_accel, TrajectorySource.SUPERVISED,
                                                    SUPERVISED_SEQ),
                        status=SupervisionVerdict(now - LAG, SUPERVISED_SEQ, True,
                                                  reference_source=TrajectorySource.LEARNED_REFERENCE),
                        fallback=rollout(now, ego_speed, fallback_accel, TrajectorySource.FALLBACK, 7),
                        ego=ego, objects=ObjectList(now - LAG))


def progress_rule(stall_time: float) -> ProgressRule:
    """The rule judging stalls at rest only (crawl_speed 0.1 m/s), at half the fallback's distance."""
    return ProgressRule(stall_time=stall_time, window=3.0, min_gain=3.0, max_share=0.5, crawl_speed=0.1)


def shipped_progress_rule() -> ProgressRule:
    (rule,) = build_rules(RuleParams())
    assert isinstance(rule, ProgressRule)
    return rule


def stall_switch(stall_time: float = 1.0) -> TrajectorySwitch:
    switch = make_switch(hysteresis_cycles=3)
    switch.rules = [progress_rule(stall_time)]
    return switch


def run_cycles(switch: TrajectorySwitch, start: float, cycles: int, **inputs) -> list:
    return [switch.step(stall_inputs(start + k * PERIOD, **inputs)) for k in range(cycles)]


def test_a_learned_plan_that_holds_the_ego_at_rest_while_the_fallback_would_drive_is_vetoed_after_the_stall_time():
    switch = stall_switch(stall_time=1.0)
    decisions = run_cycles(switch, 10.0, 15)
    reasons = [d.reason_code for d in decisions]
    # 3 cycles of hysteresis, then the still plan is driven (a stop is allowed) until it has held for 1 s.
    assert reasons[:2] == [Reason.HYSTERESIS] * 2 and reasons[2:10] == [Reason.SUPERVISED_OK] * 8, reasons
    assert reasons[10:] == [Reason.RULE] * 5, reasons
    assert decisions[10].trajectory.source == TrajectorySource.FALLBACK
    assert ("held the ego at or below 0.1 m/s for 1.0 s: it travels 0.0 m in the next 3.0 s, the fallback 4.6 m"
            in decisions[10].reason)
    assert decisions[10].left_supervised  # the stall is a fallback event: its bag becomes training data


def test_the_veto_holds_while_the_ego_rolls_on_the_fallback_and_the_learned_plan_still_stops_then_releases():
    switch = stall_switch(stall_time=0.5)
    assert run_cycles(switch, 10.0, 12)[-1].reason_code == Reason.RULE
    # Rolling on the fallback at 0.5 m/s, the learned plan still brakes to rest 0.5 m ahead: still vetoed.
    rolling = run_cycles(switch, 11.2, 10, ego_speed=0.5, supervised_accel=-0.25, fallback_accel=0.5)
    assert {d.reason_code for d in rolling} == {Reason.RULE}, [d.reason for d in rolling]
    assert "still fall short: it travels 0.5 m in the next 3.0 s, the fallback 3.8 m" in rolling[0].reason
    # The learned plan drives on: released, and the hysteresis brings it back.
    back = run_cycles(switch, 12.2, 4, ego_speed=0.5, supervised_accel=0.5, fallback_accel=0.5)
    assert [d.reason_code for d in back] == [Reason.HYSTERESIS] * 2 + [Reason.SUPERVISED_OK] * 2


def test_plans_that_always_wait_before_setting_off_are_a_stall_too():
    # What the shipped model did at the real-map T-junction: every cycle's plan waits 1.6 s, then sets off.
    wait_then_go = np.r_[np.zeros(16), np.full(34, 0.25)]
    decisions = run_cycles(stall_switch(stall_time=1.0), 10.0, 15, supervised_accel=wait_then_go)
    assert [d.reason_code for d in decisions][10:] == [Reason.RULE] * 5, [d.reason for d in decisions]
    assert "it travels 0.3 m in the next 3.0 s, the fallback 4.6 m" in decisions[10].reason


def test_a_plan_a_little_slower_than_the_fallbacks_is_no_shortfall():
    rule = progress_rule(stall_time=0.5)
    for k in range(20):  # at rest, both setting off; the learned plan at 0.6 of the fallback's acceleration
        inputs = stall_inputs(10.0 + k * PERIOD, supervised_accel=0.6)
        assert rule.veto(inputs.supervised, inputs) == ""


@pytest.mark.parametrize("case", ["fallback_stops_too", "ego_rolling"])
def test_no_stall_when_the_fallback_stops_as_soon_or_the_ego_is_not_at_rest(case):
    switch = stall_switch(stall_time=0.5)
    inputs = ({"fallback_accel": 0.0} if case == "fallback_stops_too"  # e.g. both wait at a red light
              else {"ego_speed": 0.5, "supervised_accel": -0.25})  # braking to a stop is no stall yet
    decisions = run_cycles(switch, 10.0, 30, **inputs)
    assert {d.reason_code for d in decisions[3:]} == {Reason.SUPERVISED_OK}, [d.reason for d in decisions]


def test_with_the_fallback_unusable_the_stalled_plan_is_driven_rather_than_nothing():
    # The Karlsruhe roundabout: where the learned plan parked the ego the fallback's path turns too tightly.
    switch = stall_switch(stall_time=0.5)
    assert run_cycles(switch, 10.0, 12)[-1].reason_code == Reason.RULE
    inputs = stall_inputs(11.2)
    kinked = inputs.fallback.with_points(curvature=np.full(len(inputs.fallback), 1.0))  # far above the limit
    decision = switch.step(dataclasses.replace(inputs, fallback=kinked))
    assert decision.trajectory is inputs.supervised and decision.reason_code == Reason.SUPERVISED_OK
    assert "fallback unusable; validated supervised trajectory used despite rule progress" in decision.reason
    # A distrusting rule (competence) still publishes nothing when the fallback is unusable.
    switch.rules = [RULES["competence_low"]()]
    moving = good_inputs(11.3)
    decision = switch.step(dataclasses.replace(moving, fallback=moving.fallback.with_points(
        curvature=np.full(len(moving.fallback), 1.0))))
    assert decision.trajectory is None and decision.reason_code == Reason.BOTH_INVALID


def test_a_fallback_with_nan_is_no_yardstick_for_the_progress_rule():
    # Found by the long fuzz run: a NaN in the fallback's points made the rule's distance raise, ending the node.
    rule = progress_rule(stall_time=0.1)
    for k in range(5):
        inputs = stall_inputs(10.0 + k * PERIOD)
        x = inputs.fallback.x.copy()
        x[0] = math.nan
        broken = dataclasses.replace(inputs, fallback=inputs.fallback.with_points(x=x))
        assert rule.veto(broken.supervised, broken) == ""
    nan_stamp = dataclasses.replace(inputs, fallback=dataclasses.replace(inputs.fallback, stamp=math.nan))
    assert rule.veto(nan_stamp.supervised, nan_stamp) == ""


def test_a_pause_in_the_evaluations_starts_the_stall_time_afresh():
    rule = progress_rule(stall_time=1.0)
    inputs = [stall_inputs(10.0 + k * PERIOD) for k in range(8)]
    assert all(rule.veto(i.supervised, i) == "" for i in inputs)  # held 0.7 s
    later = [stall_inputs(11.5 + k * PERIOD) for k in range(11)]  # after 0.8 s without an evaluation
    assert [bool(rule.veto(i.supervised, i)) for i in later] == [False] * 10 + [True]  # 1.0 s after the pause


def test_a_veto_that_has_fired_survives_a_pause_in_the_evaluations():
    # Red light turned green, recorded: one cycle after the veto the supervised plan failed validation for
    # 0.6 s; the veto was forgotten, the hysteresis handed the ego back, and the learned plan stopped it again.
    rule = progress_rule(stall_time=0.5)
    fired = [bool(rule.veto(i.supervised, i)) for i in (stall_inputs(10.0 + k * PERIOD) for k in range(7))]
    assert fired[-1]
    rolling = stall_inputs(11.4, ego_speed=1.0, supervised_accel=-0.3)  # 0.8 s later, rolling on the fallback
    assert "still fall short" in rule.veto(rolling.supervised, rolling)
    keeping_up = stall_inputs(11.5, ego_speed=1.0, supervised_accel=1.0)
    assert rule.veto(keeping_up.supervised, keeping_up) == ""  # released once it keeps up


def test_the_shipped_rule_vetoes_a_learned_plan_that_keeps_the_ego_crawling():
    # After the red light turned green (recorded on the shipped model): the ego at 1.5 m/s, the supervised
    # plans holding about that speed, the fallback's setting off at 1 m/s^2.
    rule = shipped_progress_rule()
    crawl = [stall_inputs(10.0 + k * PERIOD, ego_speed=1.5, supervised_accel=0.1) for k in range(40)]
    vetoes = [rule.veto(i.supervised, i) for i in crawl]
    assert not any(vetoes[:30]) and all(vetoes[30:]), vetoes  # after 3.0 s
    assert ("held the ego at or below 3.0 m/s for 3.0 s: it travels 5.0 m in the next 3.0 s, the fallback 9.1 m"
            in vetoes[30])


@pytest.mark.parametrize("case", ["faster_than_a_crawl", "three_quarters_of_the_fallback"])
def test_the_shipped_rule_leaves_a_plan_alone_that_drives_or_nearly_keeps_up(case):
    rule = shipped_progress_rule()
    inputs = ({"ego_speed": 5.0, "supervised_accel": 0.0} if case == "faster_than_a_crawl"
              else {"ego_speed": 1.5, "supervised_accel": 0.7})  # about 0.85 of the fallback's distance
    assert all(rule.veto(i.supervised, i) == "" for i in (stall_inputs(10.0 + k * PERIOD, **inputs)
                                                            for k in range(60)))


def test_points_in_polygon():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    inside = points_in_polygon(np.array([[1.0, 1.0], [3.0, 1.0], [1.0, -0.5], [1.9, 1.9]]), square)
    assert inside.tolist() == [True, False, False, True]


def test_build_rules_from_parameters():
    assert [rule.name for rule in build_rules(RuleParams())] == ["progress"]  # the shipped default
    assert build_rules(RuleParams(progress=ProgressParams(enable=False))) == []
    every = RuleParams(geofence=GeofenceParams(enable=True, polygon=(0.0, 0.0, 1.0, 0.0, 1.0, 1.0)),
                       competence=CompetenceParams(enable=True))
    assert [rule.name for rule in build_rules(every)] == ["geofence", "competence", "progress"]
    with pytest.raises(ValueError, match="even number"):
        build_rules(RuleParams(geofence=GeofenceParams(enable=True, polygon=(0.0, 0.0, 1.0))))


def test_switch_parameters_are_validated():
    with pytest.raises(ParameterError, match="error_after"):
        from_mapping(SwitchParams, {"warn_after": 5, "error_after": 2})
    with pytest.raises(ParameterError, match="hysteresis_cycles"):
        from_mapping(SwitchParams, {"hysteresis_cycles": 0})


# --------------------------------------------------------------------------- data-collection events


def ego_msg(t_ns: int) -> EgoStateMsg:
    msg = EgoStateMsg()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, NS)
    return msg


def feed(recorder: EventRecorder, start_s: float, end_s: float, step_s: float = 0.1) -> None:
    for t in np.arange(start_s, end_s + 1e-9, step_s):
        t_ns = round(t * NS)
        recorder.record("/env/ego_state", "planning_msgs/msg/EgoState", t_ns, ego_msg(t_ns))


def test_ring_buffer_keeps_its_span_and_resets_when_the_clock_goes_back():
    buffer = MessageRingBuffer(span_ns=NS)
    for k in range(30):
        buffer.append(BufferedMessage("/a", "std_msgs/msg/Empty", k * NS // 10, None))
    assert len(buffer) == 11  # 1.9 s .. 2.9 s
    buffer.append(BufferedMessage("/a", "std_msgs/msg/Empty", 0, None))
    assert len(buffer) == 1


def test_event_bag_holds_the_inputs_from_pre_before_to_post_after(tmp_path):
    recorder = EventRecorder(EventParams(folder=str(tmp_path), pre=1.0, post=0.5, min_interval=0.0), serialize_message)
    feed(recorder, 0.0, 3.0)
    assert recorder.trigger(3 * NS, "supervised missing")
    assert recorder.poll(round(3.4 * NS)) == 0  # post window still open
    feed(recorder, 3.1, 4.0)
    assert recorder.poll(round(3.5 * NS)) == 1 and recorder.drain()
    (bag,) = recorder.written
    with BagReader(bag) as reader:
        times = [m.log_time_ns / NS for m in reader.messages()]
    assert times == pytest.approx(np.arange(2.0, 3.5 + 1e-9, 0.1))


def test_every_event_bag_holds_the_latest_route_and_names_the_map(tmp_path):
    from planning_msgs.msg import Route as RouteMsg

    recorder = EventRecorder(EventParams(folder=str(tmp_path), pre=1.0, post=0.0, min_interval=0.0), serialize_message,
                             latched_topics=("/env/route",), note={"hplan.map": "urban"})
    route = RouteMsg(map_id="urban", lanelet_ids=[1, 2])
    recorder.record("/env/route", "planning_msgs/msg/Route", round(0.2 * NS), route)  # once, long before the window
    feed(recorder, 0.0, 5.0)
    assert recorder.trigger(5 * NS, "supervised missing") and recorder.poll(5 * NS) == 1 and recorder.drain()
    (bag,) = recorder.written
    with BagReader(bag) as reader:
        topics = [(m.topic, m.log_time_ns) for m in reader.messages()]
        custom = reader.custom_data
    assert topics[0] == ("/env/route", round(0.2 * NS))  # at its own receive time, ahead of the window
    assert [t for t, _ in topics[1:]] == ["/env/ego_state"] * 11
    assert custom["hplan.map"] == "urban" and custom["reason"] == "supervised missing"


def test_events_are_rate_limited(tmp_path):
    recorder = EventRecorder(EventParams(folder=str(tmp_path), pre=0.5, post=0.0, min_interval=10.0), serialize_message)
    feed(recorder, 0.0, 1.0)
    assert recorder.trigger(1 * NS, "a")
    assert not recorder.trigger(round(5.0 * NS), "b")
    assert recorder.trigger(round(11.0 * NS), "c")
    assert recorder.dropped_rate == 1


def test_events_respect_the_disk_budget(tmp_path):
    recorder = EventRecorder(EventParams(folder=str(tmp_path), pre=5.0, post=0.0, min_interval=0.0,
                                         max_disk_mb=0.001), serialize_message)  # about 1 kB: room for one small event at most
    feed(recorder, 0.0, 0.1)
    recorder.trigger(round(0.1 * NS), "small")
    recorder.poll(round(0.1 * NS))
    assert recorder.drain() and len(recorder.written) == 1
    feed(recorder, 0.2, 5.0)
    recorder.trigger(5 * NS, "large")
    recorder.poll(5 * NS)
    assert recorder.drain() and len(recorder.written) == 1 and recorder.dropped_disk == 1


def test_an_unwritable_folder_is_counted_and_reported_and_the_recorder_goes_on(tmp_path):
    """The folder lies below a regular file, so it cannot be created (a read-only mount fails alike; this
    also fails as root, who may write to a read-only directory)."""
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("")
    recorder = EventRecorder(EventParams(folder=str(blocker / "events"), pre=0.5, post=0.0, min_interval=0.0),
                             serialize_message)
    for k in range(3):
        feed(recorder, k, k + 0.5)
        assert recorder.trigger(round((k + 0.5) * NS), "supervised missing")
        assert recorder.poll(round((k + 0.5) * NS)) == 1  # handed over: the cycle never sees the disk
    assert recorder.drain()
    assert recorder.failed == 3 and not recorder.written and "not_a_directory" in recorder.last_error
    recorder.close()


def test_a_full_writer_queue_drops_and_counts_events_without_blocking_the_cycle(tmp_path):
    entered, release = threading.Event(), threading.Event()

    def stalled_serializer(message):  # a disk that hangs: the writer thread stalls on the first event
        entered.set()
        release.wait(10.0)
        return serialize_message(message)

    params = EventParams(folder=str(tmp_path), pre=0.2, post=0.0, min_interval=0.0, queue_size=2)
    recorder = EventRecorder(params, stalled_serializer)
    accepted = []
    for k in range(6):
        feed(recorder, k, k + 0.2)
        recorder.trigger(round((k + 0.2) * NS), f"event {k}")
        accepted.append(recorder.poll(round((k + 0.2) * NS)))
        if k == 0:
            assert entered.wait(10.0)  # the writer holds the first event
    # One in the writer's hands (stalled), two waiting; the other three dropped at once.
    assert sum(accepted) == 3 and recorder.dropped_queue == 3
    release.set()
    assert recorder.drain() and len(recorder.written) == 3 and recorder.failed == 0
    recorder.close()


def test_close_writes_the_pending_event_and_stops_the_writer(tmp_path):
    recorder = EventRecorder(EventParams(folder=str(tmp_path), pre=1.0, post=5.0, min_interval=0.0),
                             serialize_message)
    feed(recorder, 0.0, 1.0)
    recorder.trigger(1 * NS, "shutdown mid-window")
    recorder.close()
    assert len(recorder.written) == 1 and not recorder._writer.is_alive()


@pytest.mark.parametrize("required, reason", [(True, Reason.STATUS_MISSING), (False, Reason.SUPERVISED_OK)])
def test_only_the_unsupervised_ablation_selects_a_plan_no_status_confirms(required, reason):
    switch = make_switch(hysteresis_cycles=1, require_supervision_status=required)
    decision = switch.step(good_inputs(10.0, status="missing"))
    assert decision.reason_code == reason, decision.reason
