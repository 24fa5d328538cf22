"""planning_common.maps.route_tracker: one corridor rule for both planners, built once per route, the
ego searched around its last place, a bad route refused with the reason."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from planning_common.maps import HDMap
from planning_common.maps.route_tracker import RouteTracker, route_corridor
from planning_common.scene import EgoState, Pose2D
from planning_common.vehicle import load_vehicle
from safety_fallback_node.core import default_params_file as fallback_params_file
from trajectory_supervision_node.params import default_params_file as supervision_params_file

VEHICLE = load_vehicle()
EAST = 0.0


@pytest.fixture(scope="module")
def track() -> HDMap:
    return HDMap.load_shipped("test_track")


def ego(x: float, y: float = 0.0) -> EgoState:
    return EgoState(0.0, Pose2D(x, y, EAST), 10.0, 0.0, 0.0, 0.0)


def test_the_lane_change_blends_over_the_one_rule(track):
    route = track.plan_route(Pose2D(20.0, 3.5, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
    top = max(track.speed_limit(i) for i in route.lanelet_ids)
    change = route_corridor(track, route, VEHICLE, lane_change_time=6.0).lane_changes[0]
    assert change.s_end - change.s_start == pytest.approx(max(2 * VEHICLE.dimensions.length, 6.0 * top), rel=0.02)


def test_the_fallback_and_the_supervision_ship_the_same_lane_change_rule():
    fallback = yaml.safe_load(fallback_params_file().read_text())["/**"]["ros__parameters"]["safety_fallback"]
    supervision = yaml.safe_load(supervision_params_file().read_text())["/**"]["ros__parameters"]
    assert fallback["lane_change_time"] == supervision["trajectory_supervision"]["lane_change_time"]


def test_the_corridor_is_built_once_per_route_and_anew_for_another(track):
    tracker = RouteTracker(track, VEHICLE)
    route = track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
    assert tracker.update(route) == (True, None)
    corridor = tracker.corridor
    assert tracker.update(dataclasses.replace(route)) == (False, None) and tracker.corridor is corridor  # by value
    assert tracker.goal_s == pytest.approx(450.0, abs=1.0)  # the corridor starts at x = 0
    other = track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(300.0, 0.0, EAST)).to_route(0.0)
    assert tracker.update(other) == (True, None) and tracker.corridor is not corridor


def test_a_route_for_another_map_or_off_the_map_is_refused_with_the_reason(track):
    tracker = RouteTracker(track, VEHICLE)
    route = track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
    new, problem = tracker.update(dataclasses.replace(route, map_id="urban"))
    assert new and "route for map 'urban'" in problem and tracker.corridor is None
    _, problem = tracker.update(dataclasses.replace(route, lanelet_ids=(999_999,)))
    assert problem.startswith("route not drivable") and tracker.corridor is None


def test_the_ego_is_located_and_its_last_place_kept_until_forgotten(track):
    tracker = RouteTracker(track, VEHICLE)
    tracker.update(track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0))
    at = tracker.locate(ego(100.0, 0.4))
    assert at.s == pytest.approx(100.0, abs=0.5) and at.lateral == pytest.approx(0.4, abs=1e-6)
    assert at.right_bound < 0.0 < at.left_bound
    tracker.accept(at)
    assert tracker.last_s == at.s
    tracker.forget()
    assert tracker.last_s is None and tracker.locate(ego(400.0)).s == pytest.approx(400.0, abs=0.5)
