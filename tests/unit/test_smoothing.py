"""planning_common.maps.smoothing and the smoothed route corridor: a real map's kinked centerline is made
drivable within its lane, a drivable line is left alone, and where no drivable line exists it says where."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planning_common.geometry import cumulative_arc_length, polyline_curvature
from planning_common.maps import HDMap
from planning_common.maps.route_tracker import line_limits, route_corridor
from planning_common.maps.smoothing import LineLimits, curvature_rate, smooth_line
from planning_common.planning import PlanningInput
from planning_common.scene import EgoState, ObjectList, Pose2D, TrafficLightStates
from planning_common.vehicle import load_vehicle
from planning_sim.scenario import MissingDataError, load_map, load_shipped_scenario
from planning_sim.world import World
from safety_fallback_node.core import FallbackPlanner, FallbackState, load_fallback_params
from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext, ValidatorParams

LIMITS = LineLimits(max_curvature=0.19, passable_curvature=0.2, max_curvature_rate=0.05, clearance=1.0)
KARLSRUHE_SCENARIOS = ("karlsruhe_roundabout", "karlsruhe_signalised_junction", "karlsruhe_t_junction")


def corner(angle: float, spacing: float = 1.0, leg: float = 40.0) -> np.ndarray:
    """Two straight legs meeting at a corner that turns left by ``angle`` (rad): a hand-drawn junction."""
    count = int(round(leg / spacing))
    first = np.column_stack((np.linspace(-leg, 0.0, count, endpoint=False), np.zeros(count)))
    along = np.linspace(0.0, leg, count + 1)
    second = np.column_stack((along * math.cos(angle), along * math.sin(angle)))
    return np.vstack((first, second))


def test_a_kink_is_smoothed_within_the_lane_to_the_limits():
    line = corner(math.radians(30.0))
    assert np.abs(polyline_curvature(line)).max() > 0.5  # the corner vertex
    left, right = np.full(len(line), 3.0), np.full(len(line), -3.0)
    smoothed = smooth_line(line, left, right, LIMITS)
    curvature = polyline_curvature(smoothed.points)
    assert np.abs(curvature).max() <= 1.01 * LIMITS.max_curvature
    assert np.abs(curvature_rate(smoothed.points)).max() <= 1.01 * LIMITS.max_curvature_rate
    assert smoothed.impassable == ()
    # Within the lane minus the clearance: the corner is cut towards its inside, by less than 2 m.
    assert 0.0 < smoothed.max_offset <= 3.0 - LIMITS.clearance
    # Only a window around the corner moves; the legs' far ends keep their vertices exactly.
    far = np.abs(smoothed.source_s - 40.0) > LIMITS.window + 1.0
    original = {round(s, 9): point for s, point in zip(cumulative_arc_length(line), line)}
    assert far.sum() > 20
    for s, point in zip(smoothed.source_s[far], smoothed.points[far]):
        assert np.array_equal(point, original[round(float(s), 9)])


def test_a_drivable_line_comes_back_untouched():
    radius = 20.0  # 0.05 1/m, sampled every 0.5 m
    angles = np.arange(0.0, math.pi, 0.5 / radius)
    line = np.column_stack((radius * np.sin(angles), radius * (1.0 - np.cos(angles))))
    smoothed = smooth_line(line, np.full(len(line), 2.0), np.full(len(line), -2.0), LIMITS)
    assert smoothed.points is line or np.array_equal(smoothed.points, line)
    assert smoothed.max_offset == 0.0 and smoothed.impassable == ()


def test_a_corner_too_sharp_for_the_lane_is_impassable_where_it_is():
    line = corner(math.radians(90.0))
    narrow = LIMITS.clearance + 0.2  # 0.2 m of room each side: no 5 m radius fits
    smoothed = smooth_line(line, np.full(len(line), narrow), np.full(len(line), -narrow), LIMITS)
    assert smoothed.impassable, "a right-angle corner in a 2.4 m lane cannot be driven at 0.2 1/m"
    start, end = smoothed.impassable[0]
    corner_s = float(np.interp(40.0, smoothed.source_s, cumulative_arc_length(smoothed.points)))
    assert start - 10.0 < corner_s < end + 10.0
    assert smoothed.max_offset <= 0.2 + 1e-6  # it never leaves the lane to get round


def test_kept_vertices_stay_and_the_limits_are_checked():
    line = corner(math.radians(40.0), spacing=0.7)
    keep = np.array([37.3, 40.6])
    smoothed = smooth_line(line, np.full(len(line), 3.0), np.full(len(line), -3.0), LIMITS, keep=keep)
    assert all(np.any(np.isclose(smoothed.source_s, k, atol=1e-12)) for k in keep)
    with pytest.raises(ValueError, match="passable_curvature 0.1 is below max_curvature 0.19"):
        dataclasses.replace(LIMITS, passable_curvature=0.1)
    with pytest.raises(ValueError, match="max_curvature_rate must be positive"):
        dataclasses.replace(LIMITS, max_curvature_rate=float("nan"))


@pytest.mark.parametrize("name", ["urban_lane_following", "test_track_lap", "yield_at_junction"])
def test_the_shipped_maps_routes_are_not_changed(name):
    scenario = load_shipped_scenario(name)
    hdmap, route = load_map(scenario.map), World(scenario).route()
    smoothed = route_corridor(hdmap, route, load_vehicle())
    assert smoothed.smoothing_offset == 0.0 and smoothed.impassable == ()
    plain = hdmap.corridor(route.lanelet_ids, lane_change_length=smoothed.lane_changes[0].s_end
                           - smoothed.lane_changes[0].s_start) if smoothed.lane_changes else hdmap.corridor(
        route.lanelet_ids)
    if not smoothed.lane_changes:
        assert np.array_equal(plain.reference, smoothed.reference)


def _fallback_on(scenario_name: str):
    try:
        scenario = load_shipped_scenario(scenario_name)
    except MissingDataError as error:
        pytest.skip(str(error))
    world = World(scenario)
    planner = FallbackPlanner(load_map(scenario.map), load_fallback_params())
    route = world.route()
    assert planner.route_tracker.update(route) == (True, None)
    return planner, route, world


@pytest.mark.parametrize("name", KARLSRUHE_SCENARIOS)
def test_the_karlsruhe_routes_are_smoothed_into_their_lanes(name):
    planner, route, _ = _fallback_on(name)
    corridor = planner.route_tracker.corridor
    raw = corridor_without_smoothing(planner.hdmap, route)
    limits = line_limits(load_vehicle())
    assert corridor.impassable == ()
    assert np.abs(corridor.curvature).max() <= 1.01 * limits.max_curvature
    # The rate is a soft limit (the fallback slows for what remains): a few per cent above at most.
    assert corridor.curvature_rate.max() <= 1.15 * limits.max_curvature_rate
    # Moved only where the map's own line breaks a limit.
    breaks = np.abs(raw.curvature).max() > 1.01 * limits.max_curvature
    assert (corridor.smoothing_offset > 0.0) == bool(breaks or raw.curvature_rate.max() > 1.01 * limits.max_curvature_rate)
    # The smoothed line keeps the vehicle inside the corridor's edges.
    assert np.all(corridor.left_bound >= limits.clearance - 1e-6)
    assert np.all(corridor.right_bound <= -limits.clearance + 1e-6)
    assert abs(corridor.length - raw.length) < 0.05 * raw.length


def corridor_without_smoothing(hdmap: HDMap, route):
    corridor = route_corridor(hdmap, route, load_vehicle())
    spans = corridor.lane_changes
    options = {} if not spans else {"lane_change_length": spans[0].s_end - spans[0].s_start}
    return hdmap.corridor(route.lanelet_ids, **options)


def _plan(planner: FallbackPlanner, route, ego: EgoState):
    now = ego.stamp
    return planner.plan(PlanningInput(now=now, ego=ego, objects=ObjectList(now, ()), lights=TrafficLightStates(now, ()),
                                      route=route))


def _ego_on(corridor, s: float, velocity: float) -> EgoState:
    at = corridor.at(s)
    return EgoState(stamp=0.0, pose=Pose2D(float(at.x[0]), float(at.y[0]), float(at.heading[0])), velocity=velocity,
                    acceleration=0.0, yaw_rate=0.0, steering_angle=0.0)


def test_the_fallback_slows_where_the_line_turns_quickly():
    planner, route, world = _fallback_on("unprotected_left_turn")
    corridor = planner.route_tracker.corridor
    s_turn = float(corridor.s[np.argmax(corridor.curvature_rate)])
    out = _plan(planner, route, _ego_on(corridor, max(s_turn - 30.0, 1.0), 8.0))
    assert out.state == FallbackState.FOLLOW_ROUTE
    params, wheelbase = planner.params, planner.vehicle.dimensions.wheelbase
    profile = out.profile
    rate = np.interp(profile.s, corridor.s, corridor.curvature_rate)
    curvature = corridor.at(profile.s).curvature
    turning = profile.velocity[rate > 1e-3]
    assert turning.size
    jerk_speed = np.cbrt(params.lateral_jerk / rate[rate > 1e-3])
    steer_speed = params.steering_rate * (1 + (wheelbase * curvature[rate > 1e-3]) ** 2) / (wheelbase * rate[rate > 1e-3])
    assert np.all(turning <= np.minimum(jerk_speed, steer_speed) + 1e-6)


def test_the_fallback_stops_before_a_stretch_it_cannot_turn_through():
    planner, route, _ = _fallback_on("urban_lane_following")
    corridor = planner.route_tracker.corridor
    corridor.impassable = ((120.0, 123.0),)  # as the smoother reports a corner no line in the lane can take
    ego = _ego_on(corridor, 90.0, 8.0)
    out = _plan(planner, route, ego)
    assert "no drivable path within the lane at s = 120.0 m" in out.reason
    front = planner.vehicle.dimensions.rear_axle_to_front_bumper
    assert out.profile.standstill_s is not None
    assert out.profile.standstill_s + front <= 120.0 - planner.params.stop_line_margin + 1e-6


def test_the_fallback_plans_within_the_steering_limit_from_an_ego_parked_inside_a_roundabout_turn():
    """Where the shipped learned planner parked the ego in the Karlsruhe roundabout (recorded: 0.29 m inside
    a 0.18 1/m turn, heading 9 degrees out of it, wheels turned), the fallback's blend back onto the line
    turned at 0.2135 1/m, which the validator refuses: the stack had nothing to hand over to. The blend now
    stretches until the line plus the blend is within what the vehicle steers."""
    planner, route, _ = _fallback_on("karlsruhe_roundabout")
    ego = EgoState(stamp=0.0, pose=Pose2D(1721.447, 1051.043, -0.05497), velocity=0.0, acceleration=0.0,
                   yaw_rate=0.0, steering_angle=-0.302)
    out = _plan(planner, route, ego)
    assert out.state == FallbackState.FOLLOW_ROUTE
    trajectory = out.trajectory
    assert (trajectory.x[0], trajectory.y[0]) == pytest.approx((ego.pose.x, ego.pose.y), abs=0.01)  # from the ego
    vehicle = load_vehicle()
    assert np.max(np.abs(trajectory.curvature)) <= vehicle.limits.validator.curvature[1]
    validator = TrajectoryValidator(ValidatorParams(), vehicle.limits.validator, vehicle.dimensions)
    result = validator.validate(trajectory, ValidationContext(now=0.0, ego=ego, objects=ObjectList(0.0, ())))
    assert result.valid, result.summary()
