"""The stop-line rule (planning_common.maps.stop_lines) and the validator's stop-line check on the urban
map's J10 west approach: light 5004, stop line at x = 84 m, the ego eastbound at y = -1.75 m.

The check's threshold is ``max_overshoot``: a candidate whose front bumper reaches beyond the farther of
the line and the hardest stop by 1.05x of it fails, by 0.95x passes."""

from __future__ import annotations

import numpy as np
import pytest

from planning_common.maps import HDMap, LineObservation, RouteStopLines, StopLineRule, StopLineRuleParams
from planning_common.braking import stopping_distance
from planning_common.scene import EgoState, LightState, ObjectList, Pose2D, TrafficLight, TrafficLightStates
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext, ValidatorParams

VEHICLE = load_vehicle()
FRONT = VEHICLE.dimensions.rear_axle_to_front_bumper
LINE_X, LANE_Y, LIGHT = 84.0, -1.75, 5004
P = ValidatorParams()
TOL = P.stop_line.max_overshoot
HARDEST = P.stop_line.rule.max_deceleration


@pytest.fixture(scope="module")
def urban() -> HDMap:
    return HDMap.load_shipped("urban")


@pytest.fixture(scope="module")
def route(urban):
    return urban.plan_route(Pose2D(20.0, LANE_Y, 0.0), Pose2D(150.0, LANE_Y, 0.0)).to_route(0.0)


def lights(state: LightState, stamp: float) -> TrafficLightStates:
    return TrafficLightStates(stamp, (TrafficLight(LIGHT, state),))


def ego_front_at(front_x: float, speed: float, stamp: float) -> EgoState:
    return EgoState(stamp, Pose2D(front_x - FRONT, LANE_Y, 0.0), speed, 0.0, 0.0, 0.0)


def reaching(ego: EgoState, front_x: float) -> Trajectory:
    """A 5 s trajectory from the ego whose front bumper ends (at rest) at ``front_x``."""
    distance = front_x - (ego.pose.x + FRONT)
    steps = 50
    # Constant speed, then at rest at the end: cover ``distance`` in the first 4 s.
    speed = distance / 4.0
    t = np.arange(steps + 1) * 0.1
    x = ego.pose.x + np.minimum(t, 4.0) * speed
    v = np.where(t < 4.0, speed, 0.0)
    zeros = np.zeros(steps + 1)
    return Trajectory(stamp=ego.stamp, source=TrajectorySource.FALLBACK, sequence_number=1,
                      initialized_from_vehicle_state=False, t=t, x=x, y=np.full(steps + 1, LANE_Y), heading=zeros,
                      velocity=v, acceleration=zeros, curvature=zeros, steering_angle=zeros, s=x - x[0], jerk=zeros,
                      steering_rate=zeros)


class Cycle:
    """One validator judged cycle after cycle, as the switch runs it (10 Hz)."""

    def __init__(self, urban, route) -> None:
        self.validator = TrajectoryValidator(P, VEHICLE.limits.validator, VEHICLE.dimensions)
        self.view = RouteStopLines(urban, route, FRONT)
        self.now = 0.0

    def stop_line(self, ego: EgoState, state: LightState | None, trajectory: Trajectory):
        ctx = ValidationContext(now=ego.stamp, ego=ego, objects=ObjectList(ego.stamp),
                                lights=None if state is None else lights(state, ego.stamp), stop_lines=self.view)
        return next(r for r in self.validator.validate(trajectory, ctx).results if r.name == "stop_line")


def test_the_route_view_locates_the_line(urban, route):
    view = RouteStopLines(urban, route, FRONT)
    assert [line.regulatory_element_id for line in view.lines] == [LIGHT]
    front, lines = view.observe(70.0, LANE_Y, 0.0, 3.0, -0.5, lights(LightState.RED, 0.0))
    assert lines[0].front_distance == pytest.approx(LINE_X - (70.0 + FRONT), abs=1e-6)
    assert lines[0].state is LightState.RED and lines[0].speed == 3.0 and lines[0].acceleration == -0.5


@pytest.mark.parametrize("factor, passes", [(0.95, True), (1.05, False)])
def test_a_standing_vehicle_may_not_move_over_a_red_line(urban, route, factor, passes):
    ego = ego_front_at(LINE_X - 5.0, 0.0, 1.0)
    result = Cycle(urban, route).stop_line(ego, LightState.RED, reaching(ego, LINE_X + factor * TOL))
    assert result.passed is passes, result.message
    if not passes:
        assert "light 5004 (RED)" in result.message


@pytest.mark.parametrize("factor, passes", [(0.95, True), (1.05, False)])
def test_the_hardest_stop_is_accepted_even_past_the_line(urban, route, factor, passes):
    """10 m/s, 5 m before a red line: braking built up at the rule's jerk to its deceleration ends about 18 m
    on. A plan that brakes that hard is the best there is; one that goes farther is rejected."""
    ego = ego_front_at(LINE_X - 5.0, 10.0, 1.0)
    hardest = ego.pose.x + FRONT + stopping_distance(10.0, 0.0, HARDEST, P.stop_line.rule.jerk)
    result = Cycle(urban, route).stop_line(ego, LightState.RED, reaching(ego, hardest + factor * TOL))
    assert result.passed is passes, result.message


def test_green_passes_and_a_yellow_the_ego_cannot_stop_for_commits_it(urban, route):
    cycle = Cycle(urban, route)
    ego = ego_front_at(LINE_X - 5.0, 10.0, 1.0)
    through = reaching(ego, LINE_X + 30.0)
    assert cycle.stop_line(ego, LightState.GREEN, through).passed
    assert cycle.stop_line(ego_front_at(LINE_X - 4.0, 10.0, 1.1), LightState.YELLOW, through).passed
    # Committed at yellow (11.1 m to stop, 4 m to the line, 1 m allowance): the red that follows changes nothing.
    assert cycle.stop_line(ego_front_at(LINE_X - 3.0, 10.0, 1.2), LightState.RED, through).passed


def test_a_yellow_the_ego_can_stop_for_must_be_stopped_for(urban, route):
    ego = ego_front_at(LINE_X - 30.0, 10.0, 1.0)  # 11.1 m to stop, 30 m to go
    assert not Cycle(urban, route).stop_line(ego, LightState.YELLOW, reaching(ego, LINE_X + 30.0)).passed


def test_a_vehicle_that_crept_over_the_red_line_stays(urban, route):
    cycle = Cycle(urban, route)
    approach = ego_front_at(LINE_X - 2.0, 1.0, 1.0)
    assert cycle.stop_line(approach, LightState.RED, reaching(approach, LINE_X - 0.25)).passed
    crept = ego_front_at(LINE_X + 0.1, 0.0, 1.5)
    assert cycle.stop_line(crept, LightState.RED, reaching(crept, LINE_X + 0.1)).passed  # standing: fine
    later = ego_front_at(LINE_X + 0.1, 0.0, 1.6)
    assert not cycle.stop_line(later, LightState.RED_YELLOW, reaching(later, LINE_X + 10.0)).passed
    green = ego_front_at(LINE_X + 0.1, 0.0, 1.7)
    assert cycle.stop_line(green, LightState.GREEN, reaching(green, LINE_X + 10.0)).passed


def test_without_recent_lights_a_line_on_the_route_cannot_be_checked(urban, route):
    ego = ego_front_at(LINE_X - 20.0, 5.0, 1.0)
    result = Cycle(urban, route).stop_line(ego, None, reaching(ego, LINE_X - 1.0))
    assert not result.passed and "no traffic lights" in result.message


# --------------------------------------------------------------------------- the rule alone


RULE = StopLineRuleParams(max_deceleration=4.0, jerk=2.0, overrun_allowance=1.0, committed_speed=0.1)


@pytest.mark.parametrize("speed, acceleration, jerk", [(10.0, 0.0, 2.0), (10.0, 1.0, 2.0), (3.0, -3.5, 4.0),
                                                       (1.74, -3.2, 4.0), (0.2, -1.0, 2.0), (12.0, -4.0, 2.0)])
def test_stopping_distance_matches_a_fine_integration(speed, acceleration, jerk):
    """Ramp at ``jerk`` to -2 m/s^2 (build-up or release), then hold; 0.1 ms Euler steps."""
    v, a, d, dt = speed, acceleration, 0.0, 1e-4
    while v > 0.0:
        a = max(a - jerk * dt, -2.0) if a > -2.0 else min(a + jerk * dt, -2.0)
        d += v * dt
        v += a * dt
    assert stopping_distance(speed, acceleration, 2.0, jerk) == pytest.approx(d, abs=2e-3)


@pytest.mark.parametrize("state, committed", [(LightState.GREEN, True), (LightState.YELLOW, True),
                                              (LightState.RED, False), (LightState.RED_YELLOW, False)])
def test_commitment_needs_a_light_at_or_before_yellow(state, committed):
    rule = StopLineRule(RULE)
    line = LineObservation("line", 2.0, 10.0, state)  # 12.5 m to stop > 2 + 1 m
    rule.observe([line])
    assert rule.committed("line") is committed


@pytest.mark.parametrize("factor, committed", [(0.95, False), (1.05, True)])
def test_commitment_threshold_is_the_stopping_distance_past_the_allowance(factor, committed):
    """Committed once braking (built up at 2 m/s^3 to 4 m/s^2) would end more than overrun_allowance past the line."""
    rule = StopLineRule(RULE)
    speed = 8.0
    stopping = stopping_distance(speed, 0.0, RULE.max_deceleration, RULE.jerk)
    rule.observe([LineObservation("line", (stopping - RULE.overrun_allowance) / factor, speed, LightState.YELLOW)])
    assert rule.committed("line") is committed


def test_crossing_on_green_commits_and_a_line_out_of_view_is_forgotten():
    rule = StopLineRule(RULE)
    rule.observe([LineObservation("line", -0.2, 1.0, LightState.GREEN)])
    assert rule.may_pass(LineObservation("line", -0.3, 1.0, LightState.RED))
    rule.observe([])
    assert not rule.committed("line")


@pytest.mark.parametrize("front_distance, speed, state, committed", [
    (0.2, 0.0, LightState.RED, False),    # recorded: stopped 0.2 m before the line it had committed to at yellow
    (-0.5, 0.05, LightState.RED, False),  # came to rest a little over it: still a stop
    (0.2, 0.0, LightState.GREEN, True),   # green: nothing to stop for
    (0.2, 2.0, LightState.RED, True),     # still rolling: the judgement stands
    (-3.0, 0.0, LightState.RED, True),    # standing in the junction beyond the line: it clears it
])
def test_a_commitment_ends_when_the_vehicle_stops_at_the_line_after_all(front_distance, speed, state, committed):
    rule = StopLineRule(RULE)
    rule.observe([LineObservation("line", 10.0, 12.0, LightState.YELLOW, acceleration=1.3)])  # too close to stop
    assert rule.committed("line")
    rule.observe([LineObservation("line", front_distance, speed, state)])
    assert rule.committed("line") is committed
    assert rule.may_pass(LineObservation("line", front_distance, speed, state)) is (committed or state is LightState.GREEN)
