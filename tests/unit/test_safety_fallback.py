"""safety_fallback_node.core on the shipped maps: stops at red lights (never past the line),
drives through a light it cannot stop for, stops behind objects, yields, caps curve speed,
follows lane changes, and answers every bad or stale input with a safe stop or no trajectory.

Closed-loop checks follow the planner's own output perfectly: each 0.1 s cycle the ego takes
the trajectory's state at t = 0.1 s and the planner plans again from there.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planning_common.maps import HDMap
from planning_common.params import ParameterError
from planning_common.planning import Health, PlanningInput
from planning_common.resampling import state_at
from planning_common.scene import (EgoState, LightState, ObjectClass, ObjectList, Pose2D, PredictedPath, Route,
                                   TrackedObject, TrafficLight, TrafficLightStates)
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle import load_vehicle
from planning_common.braking import stopping_distance
from safety_fallback_node.core import (FallbackParams, FallbackPlanner, FallbackState,
                                       default_params_file, load_fallback_params)

NORTH, EAST, WEST, SOUTH = math.pi / 2, 0.0, math.pi, -math.pi / 2
DIMS = load_vehicle().dimensions
FRONT = DIMS.rear_axle_to_front_bumper
PARAMS = load_fallback_params()
DT = PARAMS.time_step

# urban J10 approached from the south on lanelet 1023: light 5006, stop line at y = -16 m.
LIGHT = 5006
LINE_Y = -16.0


@pytest.fixture(scope="module")
def urban() -> HDMap:
    return HDMap.load_shipped("urban")


@pytest.fixture(scope="module")
def track() -> HDMap:
    return HDMap.load_shipped("test_track")


def ego_at(x: float, y: float, heading: float, velocity: float, stamp: float = 0.0) -> EgoState:
    return EgoState(stamp, Pose2D(x, y, heading), velocity, 0.0, 0.0, 0.0)


def lights(state: LightState | None, stamp: float = 0.0) -> TrafficLightStates:
    return TrafficLightStates(stamp, () if state is None else (TrafficLight(LIGHT, state),))


def car(object_id: int, x: float, y: float, heading: float, velocity=(0.0, 0.0), paths=()) -> TrackedObject:
    return TrackedObject(object_id, ObjectClass.CAR, Pose2D(x, y, heading), velocity, (0.0, 0.0), 4.5, 1.8, 1.5,
                         1.0, tuple(paths))


def north_route(urban: HDMap) -> Route:
    return urban.plan_route(Pose2D(103.5, -48.0, NORTH), Pose2D(103.5, 40.0, NORTH)).to_route(0.0)


def straight_route(track: HDMap) -> Route:
    return track.plan_route(Pose2D(10.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)


def inputs(ego, route, *, objects=(), light=LightState.GREEN, now=None) -> PlanningInput:
    now = ego.stamp if now is None else now
    return PlanningInput(now=now, ego=ego, objects=ObjectList(now, tuple(objects)), lights=lights(light, now),
                         route=route)


def drive(planner: FallbackPlanner, ego: EgoState, route: Route, seconds: float, **scene):
    """Follow the planner's output for ``seconds``; returns the ego states and the outputs.
    Every output stays within the jerk bound and the validator's acceleration limits."""
    low, high = load_vehicle().limits.validator.acceleration
    states, outputs = [ego], []
    for _ in range(round(seconds / DT)):
        out = planner.plan(inputs(ego, route, **scene))
        assert out.trajectory is not None, out.reason
        assert np.max(np.abs(out.trajectory.jerk)) <= PARAMS.max_jerk + 1e-9
        assert low <= np.min(out.trajectory.acceleration) and np.max(out.trajectory.acceleration) <= high
        nxt = state_at(out.trajectory, DT, extrapolate=False)
        ego = EgoState(ego.stamp + DT, Pose2D(nxt["x"], nxt["y"], nxt["heading"]), nxt["velocity"],
                       nxt["acceleration"], 0.0, nxt["steering_angle"])
        states.append(ego)
        outputs.append(out)
    return states, outputs


# --------------------------------------------------------------------------- the output


def test_trajectory_carries_the_full_state_for_5_s_at_0_1_s(urban):
    ego = ego_at(103.5, -45.0, NORTH, 8.0, stamp=12.3)
    out = FallbackPlanner(urban, PARAMS).plan(inputs(ego, north_route(urban)))
    traj = out.trajectory
    assert out.state == FallbackState.FOLLOW_ROUTE and traj.source == TrajectorySource.FALLBACK
    assert len(traj) == 51 and traj.stamp == 12.3
    np.testing.assert_allclose(traj.t, np.arange(51) * 0.1, atol=1e-12)
    assert traj.is_finite() and np.all(np.diff(traj.s) >= 0.0) and traj.s[0] == 0.0
    np.testing.assert_allclose(traj.steering_angle, np.arctan(DIMS.wheelbase * traj.curvature))
    np.testing.assert_allclose(traj.jerk[:-1], np.diff(traj.acceleration) / DT, atol=1e-9)
    np.testing.assert_allclose(np.diff(traj.velocity), traj.acceleration[:-1] * DT, atol=1e-9)
    assert np.max(np.abs(traj.jerk)) <= PARAMS.max_jerk + 1e-9
    np.testing.assert_allclose(traj.x, 103.5, atol=1e-6)  # on the centerline, heading north
    np.testing.assert_allclose(traj.heading, NORTH, atol=1e-6)
    assert out.health == Health.OK and out.diagnostic_values()["state"] == "follow_route"


# --------------------------------------------------------------------------- lights


def test_stops_with_the_front_bumper_just_before_a_red_stop_line_never_past(urban):
    route, planner = north_route(urban), FallbackPlanner(urban, PARAMS)
    states, outputs = drive(planner, ego_at(103.5, -48.0, NORTH, 8.0), route, 30.0, light=LightState.RED)
    bumpers = np.array([s.pose.y + FRONT for s in states])
    assert np.all(bumpers <= LINE_Y + 1e-9), "the front bumper crossed the stop line"
    assert states[-1].velocity < 1e-3
    assert 0.0 <= LINE_Y - bumpers[-1] <= 0.5
    assert outputs[-1].state == FallbackState.STANDSTILL and "5006" in outputs[-1].reason
    # Green: it moves off again.
    states, outputs = drive(planner, dataclasses.replace(states[-1], stamp=0.0), route, 8.0)
    assert states[-1].pose.y + FRONT > LINE_Y + 5.0 and outputs[-1].state == FallbackState.FOLLOW_ROUTE


@pytest.mark.parametrize("state", [LightState.RED, LightState.YELLOW, LightState.RED_YELLOW, LightState.UNKNOWN, None])
def test_every_light_but_green_plans_a_standstill_at_the_line(urban, state):
    out = FallbackPlanner(urban, PARAMS).plan(inputs(ego_at(103.5, -45.0, NORTH, 8.0), north_route(urban),
                                                     light=state))
    gap = 34.0 - (out.profile.standstill_s + FRONT)  # the line is at corridor s = 34 m
    assert 0.0 <= gap <= 0.5


def test_a_green_light_lets_the_route_through(urban):
    out = FallbackPlanner(urban, PARAMS).plan(inputs(ego_at(103.5, -45.0, NORTH, 8.0), north_route(urban)))
    assert not _stops_before_the_line(out)


def _stops_before_the_line(out) -> bool:
    """Whether the plan comes to rest before light 5006's line (corridor s = 34 m); the goal is beyond it."""
    return out.profile.standstill_s is not None and out.profile.standstill_s + FRONT <= 34.0 + 1e-9


def test_drives_through_a_yellow_light_it_cannot_stop_for_at_max_deceleration(urban):
    v = 10.0
    rule = PARAMS.stop_lines
    hardest = stopping_distance(v, 0.0, rule.max_deceleration, rule.jerk)  # 21.8 m: 4 m/s^2, built up at 2 m/s^3
    route = north_route(urban)
    # Stopping would end 0.2 * 21.8 = 4.4 m past the line, beyond the 1 m overrun allowance: committed.
    near = ego_at(103.5, LINE_Y - FRONT - 0.8 * hardest, NORTH, v)
    planner = FallbackPlanner(urban, PARAMS)
    out = planner.plan(inputs(near, route, light=LightState.YELLOW))
    assert out.state == FallbackState.FOLLOW_ROUTE and not _stops_before_the_line(out)
    assert out.trajectory.y[-1] + FRONT > LINE_Y + 10.0  # through the junction within the 5 s
    # Committed: the red that follows 0.1 s later does not make it brake in the junction.
    later = ego_at(103.5, near.pose.y + v * DT, NORTH, v, stamp=DT)
    assert planner.plan(inputs(later, route, light=LightState.RED)).trajectory.y[-1] + FRONT > LINE_Y + 10.0
    far = ego_at(103.5, LINE_Y - FRONT - 1.2 * hardest, NORTH, v)  # just far enough: brakes hard, stops before it
    out = FallbackPlanner(urban, PARAMS).plan(inputs(far, route, light=LightState.YELLOW))
    assert _stops_before_the_line(out) and "5006" in out.reason


def test_a_red_light_it_cannot_stop_for_still_gets_the_hardest_stop(urban):
    """Commitment needs a light at or before yellow: at red (a light that skipped its yellow) the vehicle
    brakes as hard as it plans to, even though it comes to rest past the line."""
    v = 10.0
    hardest = stopping_distance(v, 0.0, PARAMS.max_deceleration, PARAMS.max_jerk)  # braking builds up at max_jerk
    near = ego_at(103.5, LINE_Y - FRONT - 0.8 * hardest, NORTH, v)
    out = FallbackPlanner(urban, PARAMS).plan(inputs(near, north_route(urban), light=LightState.RED))
    start_s = out.profile.s[0]
    assert out.profile.standstill_s == pytest.approx(start_s + hardest, abs=0.5)  # the profile's hardest stop
    assert "5006" in out.reason


@pytest.mark.parametrize("state", [LightState.RED, LightState.RED_YELLOW])
def test_a_vehicle_that_crept_over_the_line_while_stopping_stays_until_green(urban, state):
    """The red-light overrun of the shipped suite: the ego stops for red, creeps with its bumper over the
    line, and must not treat the line as passed."""
    route, planner = north_route(urban), FallbackPlanner(urban, PARAMS)
    approach = ego_at(103.5, LINE_Y - FRONT - 5.0, NORTH, 3.0)
    assert _stops_before_the_line(planner.plan(inputs(approach, route, light=state)))
    for k, (over, speed) in enumerate([(-0.05, 0.3), (0.05, 0.2), (0.15, 0.1), (0.2, 0.0)], start=1):
        # Stopping, so braking (at the comfortable deceleration); bounded by where that ends, plus 5 cm.
        ego = dataclasses.replace(ego_at(103.5, LINE_Y - FRONT + over, NORTH, speed, stamp=k * DT),
                                  acceleration=-PARAMS.comfort_deceleration if speed > 0.0 else 0.0)
        out = planner.plan(inputs(ego, route, light=state))
        assert float(np.max(out.trajectory.y)) + FRONT <= LINE_Y + over + speed * speed / 2.0 + 0.05
    assert out.state == FallbackState.STANDSTILL and "5006" in out.reason
    ego = dataclasses.replace(ego, stamp=10 * DT)
    out = planner.plan(inputs(ego, route, light=LightState.GREEN, now=10 * DT))
    assert out.state == FallbackState.FOLLOW_ROUTE and out.trajectory.y[-1] > ego.pose.y + 1.0


def test_a_vehicle_that_crossed_on_green_drives_on_when_the_light_changes(urban):
    route, planner = north_route(urban), FallbackPlanner(urban, PARAMS)
    over = ego_at(103.5, LINE_Y - FRONT + 0.5, NORTH, 2.0)  # crossed moving on green: committed
    planner.plan(inputs(over, route, light=LightState.GREEN))
    out = planner.plan(inputs(dataclasses.replace(over, stamp=DT), route, light=LightState.YELLOW, now=DT))
    assert out.state == FallbackState.FOLLOW_ROUTE and not _stops_before_the_line(out)
    assert out.profile.standstill_s is None or out.profile.standstill_s > 34.0 + 10.0


# --------------------------------------------------------------------------- objects


def test_slows_to_standstill_behind_a_stopped_object(track):
    route = straight_route(track)
    obstacle = car(7, 120.0, 0.0, EAST)
    states, outputs = drive(FallbackPlanner(track, PARAMS), ego_at(20.0, 0.0, EAST, 12.0), route, 30.0,
                            objects=[obstacle])
    gap = (120.0 - 4.5 / 2) - (states[-1].pose.x + FRONT)
    assert states[-1].velocity < 1e-3
    assert PARAMS.objects.stop_gap - 0.5 <= gap <= PARAMS.objects.stop_gap + 0.5
    assert outputs[-1].state == FallbackState.STANDSTILL and "object 7" in outputs[-1].reason
    assert np.min(np.diff([s.velocity for s in states])) >= -PARAMS.max_deceleration * DT - 1e-9


def test_follows_a_moving_lead_vehicle_at_a_safe_distance_without_stopping(track):
    route, planner = straight_route(track), FallbackPlanner(track, PARAMS)
    ego, lead_x = ego_at(20.0, 0.0, EAST, 10.0), 60.0
    for step in range(200):
        lead = car(5, lead_x + 0.8 * step, 0.0, EAST, velocity=(8.0, 0.0))  # 8 m/s
        out = planner.plan(inputs(ego, route, objects=[lead]))
        nxt = state_at(out.trajectory, DT, extrapolate=False)
        ego = EgoState(ego.stamp + DT, Pose2D(nxt["x"], nxt["y"], nxt["heading"]), nxt["velocity"],
                       nxt["acceleration"], 0.0, 0.0)
        gap = lead.pose.x - 2.25 - (ego.pose.x + FRONT)
        assert gap >= PARAMS.objects.stop_gap
        if step >= 50:
            assert 7.0 <= ego.velocity <= 9.0 and out.state == FallbackState.FOLLOW_ROUTE


@pytest.mark.parametrize("x, y, velocity, stops", [
    (60.0, 0.0, 0.0, True),  # ahead in the lane
    (60.0, 3.5, 0.0, False),  # ahead in the next lane
    (15.0, 0.0, 15.0, False),  # behind in the lane, faster: predicted onto the ego's path, but from behind
])
def test_only_objects_ahead_on_the_path_stop_it(track, x, y, velocity, stops):
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego_at(30.0, 0.0, EAST, 12.0), straight_route(track),
                                                     objects=[car(7, x, y, EAST, velocity=(velocity, 0.0))]))
    assert (out.profile.standstill_s is not None) == stops


def test_an_object_too_close_for_a_comfortable_stop_gets_the_hardest_stop_the_output_can_follow(track):
    """A pedestrian who steps out 2 m beyond the comfortable stop: the stop is as close as braking built up
    at max_jerk allows, and the output brakes down to it -- it does not jump to rest at an unreachable one."""
    ego = EgoState(0.0, Pose2D(30.0, 0.0, EAST), 3.9, -0.2, 0.0, 0.0)
    walker = TrackedObject(3, ObjectClass.PEDESTRIAN, Pose2D(30.0 + FRONT + PARAMS.objects.stop_gap + 2.0, 0.0, NORTH),
                           (0.0, 0.0), (0.0, 0.0), 0.5, 0.5, 1.8, 1.0, ())
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego, straight_route(track), objects=[walker]))
    hardest = stopping_distance(3.9, -0.2, PARAMS.max_deceleration, PARAMS.max_jerk)
    assert hardest > 4.0  # the case: v^2 / (2 max_deceleration) = 1.9 m would be out of reach
    traj = out.trajectory
    assert out.profile.standstill_s - out.profile.s[0] == pytest.approx(hardest, abs=0.3)
    assert traj.velocity[-1] == 0.0 and "object 3" in out.reason
    assert np.max(np.abs(np.diff(traj.velocity))) <= PARAMS.max_deceleration * DT + 1e-9
    assert np.max(np.abs(traj.jerk)) <= PARAMS.max_jerk + 1e-9
    assert traj.x[-1] + FRONT < walker.pose.x - 0.25


def test_a_crossing_object_predicted_on_the_path_when_the_ego_gets_there_stops_it(track):
    # A pedestrian 4 m right of the lane walks across it (1.2 m/s) 40 m ahead: on the path in ~3 s.
    walk = PredictedPath(1.0, 0.5, [(60.0, -4.0 + 1.2 * 0.5 * k, NORTH) for k in range(11)])
    walker = TrackedObject(3, ObjectClass.PEDESTRIAN, Pose2D(60.0, -4.0, NORTH), (0.0, 1.2), (0.0, 0.0), 0.5, 0.5,
                           1.8, 1.0, (walk,))
    ego = ego_at(20.0, 0.0, EAST, 10.0)
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego, straight_route(track), objects=[walker]))
    assert out.profile.standstill_s is not None and out.profile.standstill_s + FRONT < 60.0 - 0.25
    late = dataclasses.replace(walker, pose=Pose2D(60.0, -40.0, NORTH),  # reaches the lane long after the ego
                               predicted_paths=(PredictedPath(1.0, 0.5, walk.poses - (0.0, 36.0, 0.0)),))
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego, straight_route(track), objects=[late]))
    assert out.profile.standstill_s is None


def test_a_held_stop_for_a_crossing_object_never_moves_ahead_while_one_behind_a_lead_vehicle_follows_it(track):
    # The crossing car's conflicting boxes shift as it drives: 2 m further along the path each cycle
    # (the way the time window's edge moves over a car crossing at a slant). A stop that followed them
    # would run away from an ego braking for it; only a vehicle driving ahead along the path is followed.
    route, ego = straight_route(track), ego_at(20.0, 0.0, EAST, 6.0)

    def crossing_at(x: float) -> TrackedObject:
        return car(3, x, 0.0, NORTH)  # standing across the lane: no speed along the path

    planner = FallbackPlanner(track, PARAMS)
    first = planner.plan(inputs(ego, route, objects=[crossing_at(60.0)])).profile.standstill_s
    later = [planner.plan(inputs(ego, route, objects=[crossing_at(60.0 + 2.0 * k)])).profile.standstill_s
             for k in range(1, 4)]
    assert first is not None and later == pytest.approx([first] * 3)
    nearer = planner.plan(inputs(ego, route, objects=[crossing_at(55.0)])).profile.standstill_s
    assert nearer == pytest.approx(first - 5.0, abs=0.2)  # closer: taken at once

    planner = FallbackPlanner(track, PARAMS)
    behind_lead = [planner.plan(inputs(ego, route, objects=[car(5, 60.0 + 2.0 * k, 0.0, EAST, velocity=(4.0, 0.0))]))
                   .profile.standstill_s for k in range(3)]
    assert behind_lead[0] is not None and np.diff(behind_lead) == pytest.approx([2.0, 2.0], abs=0.2)


def test_an_object_stop_is_released_only_after_several_clear_cycles_then_the_speed_rises_gradually(track):
    route, planner = straight_route(track), FallbackPlanner(track, PARAMS)
    ego = ego_at(20.0, 0.0, EAST, 5.0)
    assert planner.plan(inputs(ego, route, objects=[car(7, 60.0, 0.0, EAST)])).profile.standstill_s is not None
    for _ in range(PARAMS.objects.release_cycles - 1):
        held = planner.plan(inputs(ego, route))
        assert held.profile.standstill_s is not None and "held" in held.reason
    released = planner.plan(inputs(ego, route))
    assert released.profile.standstill_s is None
    assert np.max(released.profile.velocity) <= 5.0 + 1e-6  # the cap starts at the current speed
    later = planner.plan(inputs(dataclasses.replace(ego, stamp=2.0), route, now=2.0))
    assert np.max(later.profile.velocity) == pytest.approx(5.0 + 2.0 * PARAMS.objects.release_acceleration)


# --------------------------------------------------------------------------- right of way


def test_yields_at_the_give_way_line_only_while_crossing_traffic_is_near(track):
    # The back straight (1012, westwards) gives way to the crossing road (1016, southwards) at x = 256 m.
    route = track.plan_route(Pose2D(295.0, 100.0, WEST), Pose2D(100.0, 100.0, WEST)).to_route(0.0)
    corridor = track.corridor(route.lanelet_ids)
    ego = ego_at(295.0, 100.0, WEST, 6.0)
    crossing = car(9, 250.0, 130.0, SOUTH, velocity=(0.0, -6.0))
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego, route, objects=[crossing]))
    bumper_x = float(corridor.at(out.profile.standstill_s + FRONT).x[0])
    assert 256.0 <= bumper_x <= 256.5 + 1e-6 and "yield 5001, object 9" in out.reason
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego, route))
    assert out.profile.standstill_s is None


def test_an_all_way_stop_is_a_full_stop_at_the_line_then_go_once_the_junction_is_clear(urban):
    # urban J00 from the west on lanelet 1001: all-way stop 5001, line at x = -10 m.
    route = urban.plan_route(Pose2D(-40.0, -1.75, EAST), Pose2D(40.0, -1.75, EAST)).to_route(0.0)
    states, outputs = drive(FallbackPlanner(urban, PARAMS), ego_at(-40.0, -1.75, EAST, 8.0), route, 20.0)
    bumpers = np.array([s.pose.x + FRONT for s in states])
    speeds = np.array([s.velocity for s in states])
    stopped = np.flatnonzero(speeds < 1e-3)
    assert len(stopped) >= round(PARAMS.right_of_way.all_way_dwell / DT)
    assert np.all((-10.5 <= bumpers[stopped]) & (bumpers[stopped] <= -10.0))
    assert np.all(bumpers[: stopped[0]] <= -10.0) and bumpers[-1] > 0.0  # stopped first, then went
    assert any("all_way_stop 5001" in o.reason for o in outputs)

    planner = FallbackPlanner(urban, PARAMS)
    waiting = ego_at(-10.25 - FRONT, -1.75, EAST, 0.0)
    crossing = car(4, 1.75, -20.0, NORTH, velocity=(0.0, 4.0))  # from the south, towards the junction
    for t in np.arange(0.0, 3.0, DT):
        out = planner.plan(inputs(dataclasses.replace(waiting, stamp=t), route, objects=[crossing]))
        assert out.state == FallbackState.STANDSTILL and "object 4" in out.reason


# --------------------------------------------------------------------------- reference


def test_curve_speed_keeps_lateral_acceleration_below_its_limit(track):
    # Into the east turn (radius 50 m, limit 8.33 m/s): with a_lat 1 m/s^2 the curve cap (7.07 m/s) binds.
    route = track.plan_route(Pose2D(480.0, 0.0, EAST), Pose2D(400.0, 100.0, WEST)).to_route(0.0)
    for a_lat in (PARAMS.lateral_acceleration, 1.0):
        params = dataclasses.replace(PARAMS, lateral_acceleration=a_lat)
        out = FallbackPlanner(track, params).plan(inputs(ego_at(480.0, 0.0, EAST, 8.0), route))
        corridor_s = out.profile.s
        kappa = np.abs(track.corridor(route.lanelet_ids).at(corridor_s).curvature)
        assert np.all(out.profile.velocity ** 2 * kappa <= a_lat + 1e-6)
        assert np.all(out.trajectory.velocity ** 2 * np.abs(out.trajectory.curvature) <= a_lat + 0.05)
    in_turn = kappa > 0.0199  # the constant-radius part, not the entry
    assert np.max(out.profile.velocity[in_turn]) <= math.sqrt(1.0 / 0.02) + 0.01 < 8.0  # radius 50 m
    assert np.max(out.profile.velocity[in_turn]) > 6.5


@pytest.mark.parametrize("offset, yaw, speed", [(1.2, 0.0, 0.0), (-1.0, 0.35, 4.0), (0.3, -0.1, 12.0)])
def test_an_ego_beside_the_line_gets_a_path_from_where_it_is_back_onto_the_line(track, offset, yaw, speed):
    """An ego off the reference line (a stop in a curve with the steering held left it there) is planned
    for from its own pose: the validator compares the plan with where the ego is, and refused a plan from
    the line for good. Followed, the plan brings it back without overshooting."""
    route, planner = straight_route(track), FallbackPlanner(track, PARAMS)
    ego = EgoState(0.0, Pose2D(30.0, offset, EAST + yaw), speed, 0.0, 0.0, 0.0)
    first = planner.plan(inputs(ego, route)).trajectory
    assert (first.x[0], first.y[0], first.heading[0]) == pytest.approx((30.0, offset, EAST + yaw), abs=1e-6)
    curvature_limit = load_vehicle().limits.validator.curvature[1]
    states, outputs = drive(planner, ego, route, 15.0)
    y = np.array([st.pose.y for st in states])
    assert abs(y[-1]) < 0.02
    # Damped: it crosses the line at most once (heading towards it, it must) and never swings back over it.
    sides = np.sign(y[np.abs(y) > 0.02])
    assert np.count_nonzero(np.diff(sides)) <= (1 if offset * yaw < 0.0 else 0)
    assert all(np.max(np.abs(o.trajectory.curvature)) <= curvature_limit for o in outputs)


def test_follows_the_routes_lane_change_with_a_smooth_blend(track):
    route = track.plan_route(Pose2D(20.0, 3.5, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
    planner = FallbackPlanner(track, PARAMS)
    states, outputs = drive(planner, ego_at(90.0, 3.5, EAST, 12.0), route, 12.0)
    y = np.array([s.pose.y for s in states])
    assert abs(y[0] - 3.5) < 1e-9 and abs(y[-1]) < 0.05  # left lane to right lane
    assert np.all(np.diff(y) <= 1e-4)  # monotonic to within 0.1 mm (the rejoin blend settles in micrometres)
    change = planner.route_tracker.corridor.lane_changes[0]
    assert change.s_end - change.s_start >= max(2 * DIMS.length, PARAMS.lane_change_time * 12.0)
    assert all(np.max(np.abs(o.trajectory.curvature)) < 0.01 for o in outputs)
    assert all(o.state == FallbackState.FOLLOW_ROUTE for o in outputs)


# --------------------------------------------------------------------------- bad inputs


def _assert_safe_stop(out, *, v0: float):
    traj = out.trajectory
    stop = PARAMS.safe_stop
    assert out.state == FallbackState.SAFE_STOP and traj.source == TrajectorySource.SAFE_STOP
    assert len(traj) == 51 and traj.is_finite()
    assert np.all(traj.acceleration >= -stop.deceleration - 1e-9) and np.all(traj.acceleration <= 0.0)
    assert np.max(np.abs(traj.jerk)) <= stop.jerk + 1e-9
    assert np.all(np.diff(traj.velocity) <= 1e-12) and traj.velocity[0] == v0
    assert traj.acceleration[5] <= -0.5  # braking within 0.5 s
    assert traj.velocity[-1] < v0 - 5.0


def _stale(message, age):
    return dataclasses.replace(message, stamp=message.stamp - age)


BAD_INPUTS = {
    "objects missing": lambda i: dataclasses.replace(i, objects=None),
    "objects stale": lambda i: dataclasses.replace(i, objects=_stale(i.objects, 1.5)),
    "objects NaN": lambda i: dataclasses.replace(i, objects=ObjectList(i.now, (car(1, math.nan, 0.0, EAST),))),
    "lights missing": lambda i: dataclasses.replace(i, lights=None),
    "lights stale": lambda i: dataclasses.replace(i, lights=_stale(i.lights, 1.5)),
    "objects from the future": lambda i: dataclasses.replace(i, objects=_stale(i.objects, -1.05 * PARAMS.future_tolerance)),
    "lights from the future": lambda i: dataclasses.replace(i, lights=_stale(i.lights, -1.05 * PARAMS.future_tolerance)),
    "route missing": lambda i: dataclasses.replace(i, route=None),
    "route empty": lambda i: dataclasses.replace(i, route=dataclasses.replace(i.route, lanelet_ids=())),
    "route NaN": lambda i: dataclasses.replace(i, route=dataclasses.replace(i.route, goal=Pose2D(math.nan, 0, 0))),
    "route elsewhere": lambda i: dataclasses.replace(i, route=dataclasses.replace(i.route, lanelet_ids=(1014,))),
}


@pytest.mark.parametrize("kind", BAD_INPUTS)
def test_each_bad_or_stale_input_gives_a_safe_stop_along_the_last_path(track, kind):
    route, planner = straight_route(track), FallbackPlanner(track, PARAMS)
    ego = ego_at(50.0, 0.0, EAST, 12.0)
    assert planner.plan(inputs(ego, route)).state == FallbackState.FOLLOW_ROUTE
    ego = dataclasses.replace(ego, pose=Pose2D(51.2, 0.0, EAST), stamp=0.1)
    out = planner.plan(BAD_INPUTS[kind](inputs(ego, route)))
    _assert_safe_stop(out, v0=12.0)
    assert kind.split()[0] in out.reason
    np.testing.assert_allclose(out.trajectory.y, 0.0, atol=1e-6)  # along the lane, not off it
    assert out.trajectory.x[0] == pytest.approx(51.2)


def test_an_input_just_inside_its_timeout_is_not_stale(track):
    ego = ego_at(50.0, 0.0, EAST, 12.0, stamp=5.0)
    fresh = inputs(ego, straight_route(track))
    aged = dataclasses.replace(fresh, objects=_stale(fresh.objects, 0.9), lights=_stale(fresh.lights, 0.9))
    assert FallbackPlanner(track, PARAMS).plan(aged).state == FallbackState.FOLLOW_ROUTE
    ahead = dataclasses.replace(fresh, objects=_stale(fresh.objects, -0.95 * PARAMS.future_tolerance),
                                lights=_stale(fresh.lights, -0.95 * PARAMS.future_tolerance))
    assert FallbackPlanner(track, PARAMS).plan(ahead).state == FallbackState.FOLLOW_ROUTE  # clock lag tolerated


def test_an_ego_state_from_the_future_gives_no_trajectory_with_the_reason(track):
    ego = ego_at(50.0, 0.0, EAST, 12.0, stamp=5.0 + 1.05 * PARAMS.future_tolerance)
    out = FallbackPlanner(track, PARAMS).plan(inputs(ego, straight_route(track), now=5.0))
    assert out.trajectory is None and out.state == FallbackState.NO_PUBLISH
    assert "ego state stamped" in out.reason and "in the future" in out.reason


def test_without_any_path_the_safe_stop_runs_straight_ahead(urban):
    heading = 0.3
    ego = EgoState(0.0, Pose2D(10.0, 20.0, heading), 10.0, 0.5, 0.0, 0.0)
    out = FallbackPlanner(urban, PARAMS).plan(PlanningInput(0.0, ego, None, None, None))
    _assert_safe_stop(out, v0=10.0)
    traj = out.trajectory
    np.testing.assert_allclose(np.arctan2(traj.y[1:] - 20.0, traj.x[1:] - 10.0), heading, atol=1e-9)
    np.testing.assert_allclose(traj.curvature, 0.0)


@pytest.mark.parametrize("ego, why", [
    (None, "no ego"),
    (ego_at(math.nan, 0.0, EAST, 5.0), "NaN"),
    (ego_at(50.0, 0.0, EAST, 5.0, stamp=-1.0), "stale"),
])
def test_missing_invalid_or_stale_ego_publishes_nothing(track, ego, why):
    out = FallbackPlanner(track, PARAMS).plan(PlanningInput(0.0, ego, ObjectList(0.0), lights(None),
                                                            straight_route(track)))
    assert out.state == FallbackState.NO_PUBLISH and out.trajectory is None and why in out.reason


# --------------------------------------------------------------------------- parameters


def test_the_shipped_parameters_load_and_a_bad_value_is_named(tmp_path):
    assert load_fallback_params(default_params_file()) == FallbackParams()
    bad = tmp_path / "params.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    safety_fallback:\n      stop_line_margin: 3.5\n")
    with pytest.raises(ParameterError, match="safety_fallback.stop_line_margin"):
        load_fallback_params(bad)
