"""The validator's right-of-way check at a yield line (trajectory_switch_node.validator.RightOfWayCheck).

The test track's back straight: the westbound route 1012 -> 1013 -> 1014 yields at x = 256 m
(right-of-way element 5001) to the southbound road 1016 -> 1017, whose entry into the junction is the
end of lanelet 1016 at (250, 106). The simulator's metric counts a crossing of that line while a car
on 1016 is within 2 s of the entry (``planning_sim.world``); the check must refuse such a plan before
it is driven, and only such a plan."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning_common.maps import HDMap, RouteStopLines
from planning_common.resampling import from_kinematic_rollout, straight_line_trajectory
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, Route, TrackedObject
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle import load_vehicle
from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext, ValidatorParams

VEHICLE = load_vehicle()
STAMP = 50.0  # s
LINE_X = 256.0  # m, the yield line of 5001 on the route (westbound: x decreases along it)
ENTRY = (250.0, 106.0)  # m, where lanelet 1016 (southbound) enters the junction
CAR_SPEED = 8.3  # m/s
CAR_LENGTH = 4.5  # m


@pytest.fixture(scope="module")
def view() -> RouteStopLines:
    hdmap = HDMap.load_shipped("test_track")
    route = Route(stamp=0.0, map_id=hdmap.map_id, lanelet_ids=(1012, 1013, 1014), goal=Pose2D(40.0, 100.0, math.pi))
    return RouteStopLines(hdmap, route, VEHICLE.dimensions.rear_axle_to_front_bumper)


def front_x(rear_axle_x: float) -> float:
    return rear_axle_x - VEHICLE.dimensions.rear_axle_to_front_bumper


def ego_at(x: float, velocity: float) -> EgoState:
    return EgoState(STAMP, Pose2D(x, 100.0, math.pi), velocity, 0.0, 0.0, 0.0)


def westbound(x: float, velocity: float):
    """8 s at constant ``velocity`` from rear-axle x, 0.1 s steps."""
    return straight_line_trajectory(x, 100.0, math.pi, velocity, 0.1, 80, stamp=STAMP,
                                    source=TrajectorySource.SUPERVISED)


def priority_car(seconds_to_entry: float, *, object_id: int = 3) -> TrackedObject:
    """A car on 1016 driving south at CAR_SPEED, its front bumper ``seconds_to_entry`` s from the entry."""
    centre_y = ENTRY[1] + seconds_to_entry * CAR_SPEED + 0.5 * CAR_LENGTH
    return TrackedObject(object_id, ObjectClass.CAR, Pose2D(ENTRY[0], centre_y, -math.pi / 2), (0.0, -CAR_SPEED),
                         (0.0, 0.0), CAR_LENGTH, 1.8, 1.5, 1.0)


def check(view, trajectory, ego, objects, *, object_stamp: float = STAMP, params: ValidatorParams = ValidatorParams()):
    context = ValidationContext(now=STAMP, ego=ego, objects=ObjectList(object_stamp, tuple(objects)), stop_lines=view)
    result = TrajectoryValidator(params, VEHICLE.limits.validator, VEHICLE.dimensions).validate(trajectory, context)
    return next(r for r in result.results if r.name == "right_of_way")


def test_the_route_knows_its_yield_line_and_the_approach_with_priority(view):
    (junction,) = view.yields
    assert junction.stop.regulatory_element_id == 5001
    assert 1016 in junction.approaches
    assert junction.time_to_entry(frozenset({1016}), (ENTRY[0], ENTRY[1] + 10.0), 4.0, 2.0) == pytest.approx(4.0)
    assert junction.time_to_entry(frozenset({1017}), ENTRY, 4.0, 2.0) is None  # in the junction: no longer approaching


@pytest.mark.parametrize("gap_at_crossing, passes", [(0.0, False), (2.0, False), (-1.0, False),
                                                     (3.5, True), (8.0, True), (-3.0, True)])
def test_a_plan_that_crosses_the_yield_line_needs_the_gap(view, gap_at_crossing, passes):
    """The ego 16 m before the line at 8 m/s (it can still stop) crosses it after 2 s; the car with priority
    reaches the entry ``gap_at_crossing`` s after that moment (negative: before it, so it is through)."""
    x = LINE_X + 16.0 + VEHICLE.dimensions.rear_axle_to_front_bumper
    crossing_time = 2.0
    result = check(view, westbound(x, 8.0), ego_at(x, 8.0), [priority_car(crossing_time + gap_at_crossing)])
    assert result.passed is passes, result.message
    if not passes:
        assert "yield line of element 5001" in result.message and "object 3" in result.message


def test_a_plan_that_stops_before_the_line_passes_whatever_comes(view):
    x = LINE_X + 16.0 + VEHICLE.dimensions.rear_axle_to_front_bumper
    decelerations = np.full(80, -2.5)
    stopping = from_kinematic_rollout(x, 100.0, math.pi, 8.0, decelerations, np.zeros(80), 0.1, 1.0, STAMP,
                                      TrajectorySource.SUPERVISED)
    assert front_x(float(stopping.x[-1])) > LINE_X  # 12.8 m of braking: it stays behind the line
    assert check(view, stopping, ego_at(x, 8.0), [priority_car(2.0)]).passed


def test_an_ego_that_can_no_longer_stop_before_the_line_is_not_refused(view):
    """5 m before the line at 12 m/s: braking as the stop-line rule allows ends past the line; refusing the
    plan would not give the car with priority its gap, only take the ego's plan away."""
    x = LINE_X + 5.0 + VEHICLE.dimensions.rear_axle_to_front_bumper
    assert check(view, westbound(x, 12.0), ego_at(x, 12.0), [priority_car(0.5)]).passed


def test_a_crossing_cannot_be_confirmed_without_a_usable_object_list(view):
    x = LINE_X + 16.0 + VEHICLE.dimensions.rear_axle_to_front_bumper
    stale = check(view, westbound(x, 8.0), ego_at(x, 8.0), [priority_car(8.0)], object_stamp=STAMP - 5.0)
    assert not stale.passed and "cannot check the right of way" in stale.message
    # Far from any yield line, nothing depends on the objects here.
    far = LINE_X + 200.0
    assert check(view, westbound(far, 8.0), ego_at(far, 8.0), [], object_stamp=STAMP - 5.0).passed


def test_a_car_on_a_road_without_priority_is_not_yielded_to(view):
    """The same car, but on the ego's own route ahead (lanelet 1013): followed by other checks, not yielded to."""
    x = LINE_X + 16.0 + VEHICLE.dimensions.rear_axle_to_front_bumper
    ahead = TrackedObject(4, ObjectClass.CAR, Pose2D(LINE_X - 30.0, 100.0, math.pi), (-CAR_SPEED, 0.0), (0.0, 0.0),
                          CAR_LENGTH, 1.8, 1.5, 1.0)
    assert check(view, westbound(x, 8.0), ego_at(x, 8.0), [ahead]).passed
