"""Corner cutting within the lane (the expert driver's line) and what came with it: the smoother's
least-squares curvature mode, the corridor's own-lane band, the route tracker's start on a loop, and
the fallback's preview of lower posted limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from planning_common.geometry import cumulative_arc_length, polyline_curvature
from planning_common.maps.route_tracker import CornerCutting, RouteTracker, corner_cutting_limits, line_limits, \
    route_corridor
from planning_common.maps.smoothing import LineLimits, curvature_rate, smooth_line
from planning_common.vehicle import load_vehicle
from planning_sim.scenario import load_shipped_scenario
from planning_sim.world import World
from safety_fallback_node.core import _previewed_limits

CUTTING = CornerCutting(enabled=True)


def left_turn(radius: float = 15.0, leg: float = 40.0, spacing: float = 1.0) -> np.ndarray:
    """A straight, a 90-degree left arc of ``radius`` m, a straight: a junction turn's centerline."""
    approach = np.column_stack((np.arange(-leg, 0.0, spacing), np.zeros(int(leg / spacing))))
    angles = np.arange(0.0, math.pi / 2, spacing / radius)
    arc = np.column_stack((radius * np.sin(angles), radius * (1.0 - np.cos(angles))))
    exit_ = np.column_stack((np.full(int(leg / spacing) + 1, radius), radius + np.arange(0.0, leg + spacing, spacing)))
    return np.vstack((approach, arc, exit_))


def test_a_cut_line_turns_less_and_more_gently_towards_the_inside_within_its_band():
    line = left_turn()
    vehicle = load_vehicle()
    limits = corner_cutting_limits(vehicle, CUTTING)
    half_lane = 1.75
    smoothed = smooth_line(line, np.full(len(line), half_lane), np.full(len(line), -half_lane), limits)
    band = min(half_lane - limits.clearance, CUTTING.max_offset)

    before, after = np.abs(polyline_curvature(line)), np.abs(polyline_curvature(smoothed.points))
    # The turning is spread over the approach and the exit: the curvature no longer steps from 0 to 1/15 m
    # within a metre. Within a 3.5 m lane (0.33 m to each side of a 1.85 m car, after the margin) the apex
    # keeps about the arc's curvature: a few per cent above it, the price of the gentle entry.
    assert after.max() < 1.05 * before.max()
    # Entered and left gently: no curvature step (the raw arc's is a jump of 1/15 m within one vertex).
    assert np.abs(curvature_rate(smoothed.points)).max() < 0.25 * np.abs(curvature_rate(line)).max()
    assert np.abs(curvature_rate(smoothed.points)).max() < limits.max_curvature_rate
    # Within the band, and towards the inside (left) at the apex.
    assert 0.5 * band < smoothed.max_offset <= band + 1e-6
    apex = smoothed.points[np.argmin(np.abs(smoothed.source_s - (40.0 + 15.0 * math.pi / 4)))]
    centre = np.array([0.0, 15.0])
    assert np.linalg.norm(apex - centre) < 15.0 - 0.5 * band  # nearer the arc's centre than the lane's line
    # No segment shorter than min_segment where windows begin and end (their edges fall between vertices).
    assert np.diff(cumulative_arc_length(smoothed.points)).min() >= limits.min_segment - 1e-9
    # The legs' far ends are the input's own vertices.
    far = (smoothed.source_s < 40.0 - limits.window - 1.0) | (smoothed.source_s > 63.6 + limits.window + 1.0)
    original = {round(s, 9): point for s, point in zip(cumulative_arc_length(line), line)}
    assert far.sum() > 20
    for s, point in zip(smoothed.source_s[far], smoothed.points[far]):
        assert np.array_equal(point, original[round(float(s), 9)])


def test_without_cutting_the_same_turn_keeps_to_its_line_and_the_limits_are_checked():
    line = left_turn()
    limits = line_limits(load_vehicle())  # 1/15 m is drivable; only its curvature step is eased, by cm
    smoothed = smooth_line(line, np.full(len(line), 1.75), np.full(len(line), -1.75), limits)
    assert smoothed.max_offset < 0.05
    assert np.abs(polyline_curvature(smoothed.points)).max() > 1.0 / 15.0  # no wider than drawn
    assert corner_cutting_limits(load_vehicle(), CornerCutting(enabled=False)) is None
    with pytest.raises(ValueError, match="cut_curvature 0.2 is not below max_curvature 0.19"):
        dataclasses.replace(limits, max_curvature=0.19, cut_curvature=0.2)
    with pytest.raises(ValueError, match="min_segment must be finite and >= 0"):
        dataclasses.replace(limits, min_segment=-0.1)
    with pytest.raises(ValueError, match="max_offset must be positive"):
        LineLimits(0.1, 0.2, 0.05, 1.0, max_offset=0.0)


def test_a_route_corridor_cuts_within_its_own_lane_and_a_loop_starts_at_its_start():
    """The test track's lap is a loop whose first and last lanelet are the same lane: the cut line
    moves the start a few cm, and the ego must still be found at the route's start, not at its end."""
    world = World(load_shipped_scenario("test_track_lap"))
    vehicle = world.vehicle
    plain = route_corridor(world.hdmap, world.route(), vehicle)
    cut = route_corridor(world.hdmap, world.route(), vehicle, cutting=CUTTING)
    limits = corner_cutting_limits(vehicle, CUTTING)
    frenet = plain.frenet(cut.reference)
    assert 0.2 < np.abs(frenet.lateral).max() <= CUTTING.max_offset + 1e-6
    # Each side keeps half the car plus the margin to its lane's edge (the corridor here is one lane).
    assert np.all(frenet.left_bound - frenet.lateral >= limits.clearance - 1e-6)
    assert np.all(frenet.lateral - frenet.right_bound >= limits.clearance - 1e-6)
    # Curves entered over tens of metres: the raw line's curvature steps are gone.
    assert cut.curvature_rate.max() < 0.8 * plain.curvature_rate.max()
    assert abs(cut.length - plain.length) < 0.01 * plain.length

    tracker = RouteTracker(world.hdmap, vehicle, cutting=CUTTING)
    assert tracker.update(world.route()) == (True, None)
    first = world.hdmap.lane(world.route().lanelet_ids[0]).length
    start = tracker.locate(world.ego_state())
    assert start.s <= first, f"the ego at the start was located at s = {start.s:.1f} m of {cut.length:.1f} m"
    assert tracker.goal_s - start.s > 0.9 * cut.length - first


def test_a_lower_posted_limit_is_previewed_at_its_own_speed():
    grid = np.arange(0.0, 60.0, 0.5)
    limits = np.where(grid < 40.0, 13.9, 8.3)
    assert np.array_equal(_previewed_limits(grid, limits, 0.0), limits)
    previewed = _previewed_limits(grid, limits, 1.5)
    ahead = (grid >= 40.0 - 1.5 * 8.3) & (grid < 40.0)
    assert np.all(previewed[ahead] == 8.3) and np.all(previewed[grid < 40.0 - 1.5 * 8.3] == 13.9)
    assert np.array_equal(previewed[grid >= 40.0], limits[grid >= 40.0])
    # A rising limit is not previewed: the higher one starts where it is posted.
    rising = np.where(grid < 40.0, 8.3, 13.9)
    assert np.array_equal(_previewed_limits(grid, rising, 1.5), rising)
