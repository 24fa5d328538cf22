"""Core types <-> planning_msgs: every conversion round-trips, NaN and absurd values included."""

from __future__ import annotations

import math

import numpy as np
import pytest
import planning_msgs.msg as pm

from planning_common.explanation import ObjectPrediction, PlannerExplanation
from planning_common.ros import conversions as cv
from planning_common.scene import (EgoState, LightState, ObjectClass, ObjectList, Pose2D, PredictedPath, Route,
                                   TrackedObject, TrafficLight, TrafficLightStates)
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource


def _trajectory(values: np.ndarray) -> Trajectory:
    return Trajectory.from_points(values, stamp=12.5, source=TrajectorySource.SUPERVISED, sequence_number=7,
                                  initialized_from_vehicle_state=True)


def test_trajectory_round_trip_keeps_every_field():
    values = np.arange(5 * len(POINT_FIELDS), dtype=float).reshape(5, -1) * 0.37 - 3.0
    original = _trajectory(values)
    msg = cv.trajectory_to_msg(original)
    assert msg.points[2].time_from_start == values[2, 0] and msg.points[2].steering_rate == values[2, -1]
    assert msg.source == 2 and msg.header.stamp.sec == 12 and msg.header.stamp.nanosec == 500_000_000
    assert cv.trajectory_from_msg(msg) == original


def test_trajectory_carries_nan_and_absurd_values():
    values = np.full((3, len(POINT_FIELDS)), math.nan)
    values[1] = 1e300
    values[2] = -math.inf
    back = cv.trajectory_from_msg(cv.trajectory_to_msg(_trajectory(values)))
    assert back == _trajectory(values) and not back.is_finite()


def test_empty_trajectory_round_trips():
    empty = _trajectory(np.zeros((0, len(POINT_FIELDS))))
    assert len(cv.trajectory_from_msg(cv.trajectory_to_msg(empty))) == 0


def test_unknown_source_is_refused():
    msg = cv.trajectory_to_msg(_trajectory(np.zeros((1, len(POINT_FIELDS)))))
    msg.source = 99
    with pytest.raises(ValueError):
        cv.trajectory_from_msg(msg)


def test_ego_state_round_trip():
    state = EgoState(stamp=3.25, pose=Pose2D(10.0, -4.0, 3.0), velocity=13.9, acceleration=-1.5, yaw_rate=0.2,
                     steering_angle=-0.05)
    back = cv.ego_state_from_msg(cv.ego_state_to_msg(state))
    assert back.stamp == state.stamp and back.velocity == state.velocity and back.pose.x == 10.0
    assert back.pose.heading == pytest.approx(3.0, abs=1e-12)


def test_object_list_round_trip_with_predictions():
    path = PredictedPath(probability=0.7, time_step=0.5, poses=np.array([[0.0, 1.0, 0.1], [2.0, 3.0, -0.2]]))
    obj = TrackedObject(id=2**40, object_class=ObjectClass.PEDESTRIAN, pose=Pose2D(1.0, 2.0, -1.0), velocity=(0.5, -0.25),
                        acceleration=(0.0, 0.125), length=0.6, width=0.6, height=1.8, existence_probability=0.9,
                        predicted_paths=(path,))
    objects = ObjectList(stamp=100.0, objects=(obj,))
    back = cv.object_list_from_msg(cv.object_list_to_msg(objects))
    assert back.stamp == 100.0 and len(back.objects) == 1
    got = back.objects[0]
    assert (got.id, got.object_class, got.velocity, got.acceleration) == (obj.id, obj.object_class, obj.velocity, obj.acceleration)
    assert (got.length, got.width, got.height, got.existence_probability) == (0.6, 0.6, 1.8, 0.9)
    np.testing.assert_allclose(got.predicted_paths[0].poses, path.poses, atol=1e-12)
    assert got.predicted_paths[0].time_step == 0.5


def test_nan_object_is_carried_not_filtered():
    obj = TrackedObject(id=1, object_class=ObjectClass.CAR, pose=Pose2D(math.nan, 0.0, 0.0), velocity=(math.inf, 0.0),
                        acceleration=(0.0, 0.0), length=4.5, width=1.8, height=1.5, existence_probability=1.0)
    back = cv.object_list_from_msg(cv.object_list_to_msg(ObjectList(stamp=1.0, objects=(obj,)))).objects[0]
    assert math.isnan(back.pose.x) and back.velocity[0] == math.inf and not back.is_finite()


@pytest.mark.parametrize("heading", [math.nan, math.inf, -math.inf])
def test_a_non_finite_heading_round_trips_as_nan(heading):
    """Total conversions: non-finite in, non-finite out (the quaternion of a NaN heading is NaN), and the core
    that receives it decides what to do -- the conversion must not raise."""
    back = cv.ego_state_from_msg(cv.ego_state_to_msg(EgoState(1.0, Pose2D(2.0, 3.0, heading), 4.0, 0.0, 0.0, 0.0)))
    assert math.isnan(back.pose.heading) and back.pose.x == 2.0 and not back.is_finite()


def test_a_zero_quaternion_gives_a_nan_heading():
    msg = cv.pose_to_msg(Pose2D(1.0, 2.0, 0.0))
    msg.orientation.z = msg.orientation.w = 0.0
    pose = cv.pose_from_msg(msg)
    assert (pose.x, pose.y) == (1.0, 2.0) and math.isnan(pose.heading)


def test_lights_and_route_round_trip():
    lights = TrafficLightStates(stamp=5.0, lights=(TrafficLight(1001, LightState.RED_YELLOW), TrafficLight(-3, LightState.OFF)))
    assert cv.traffic_lights_from_msg(cv.traffic_lights_to_msg(lights)) == lights
    route = Route(stamp=0.0, map_id="test_track", lanelet_ids=(5, 3, 9), goal=Pose2D(1.0, 2.0, 0.0))
    assert cv.route_from_msg(cv.route_to_msg(route)) == route


@pytest.mark.parametrize("seconds, sec, nanosec", [(0.0, 0, 0), (1.5, 1, 500_000_000), (1.999999999, 1, 999_999_999),
                                                   (1_765_000_000.123456, 1_765_000_000, 123_456_001)])
def test_time_conversion(seconds, sec, nanosec):
    stamp = cv.seconds_to_time(seconds)
    assert stamp.sec == sec and abs(stamp.nanosec - nanosec) <= 1000  # float64 carries ~0.2 us at epoch scale
    assert cv.time_to_seconds(stamp) == pytest.approx(seconds, abs=1e-6)


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_time_conversion_refuses_unrepresentable_times(bad):
    with pytest.raises(ValueError, match="finite and non-negative"):
        cv.seconds_to_time(bad)


def _report(**changes):
    from planning_common.supervision import Initialization, SupervisionReport

    values = dict(stamp=12.5, reference_sequence_number=41, reference_source=TrajectorySource.LEARNED_REFERENCE,
                  output_sequence_number=2**40, success=True,
                  solver_status="Solve_Succeeded", iterations=17, solve_time=0.0123, realtime_budget_exceeded=True,
                  initialization=Initialization.PREVIOUS_PLAN,
                  max_violation={"corridor": 1e-7, "obstacles": math.nan, "steering": 0.25},
                  max_slack={"corridor": 0.003, "obstacles": 0.0, "steering": 0.0}, reason="")
    values.update(changes)
    return SupervisionReport(**values)


def test_supervision_report_round_trip_keeps_every_field_and_the_group_order():
    from planning_common.supervision import Initialization

    original = _report()
    msg = cv.supervision_report_to_msg(original)
    assert msg.header.stamp.sec == 12 and msg.header.stamp.nanosec == 500_000_000
    assert list(msg.constraint_groups) == ["corridor", "obstacles", "steering"]
    assert list(msg.max_slack) == [0.003, 0.0, 0.0] and msg.max_violation[2] == 0.25
    assert msg.initialization == msg.INIT_FROM_PREVIOUS_PLAN and msg.output_sequence_number == 2**40
    assert msg.reference_source == pm.Trajectory.SOURCE_LEARNED_REFERENCE
    back = cv.supervision_report_from_msg(msg)
    assert back.initialization is Initialization.PREVIOUS_PLAN
    assert back.reference_source is TrajectorySource.LEARNED_REFERENCE
    assert list(back.max_violation) == list(original.max_violation) and math.isnan(back.max_violation["obstacles"])
    nan_free = {"max_violation": {**original.max_violation, "obstacles": 0.0}}
    assert cv.supervision_report_from_msg(cv.supervision_report_to_msg(_report(**nan_free))) == _report(**nan_free)


def test_failed_supervision_report_round_trips():
    from planning_common.supervision import Initialization

    failed = _report(success=False, output_sequence_number=0, solver_status="Maximum_Iterations_Exceeded",
                     initialization=Initialization.VEHICLE_STATE, reason="reference contains NaN",
                     max_violation={}, max_slack={})
    msg = cv.supervision_report_to_msg(failed)
    assert msg.initialization == msg.INIT_FROM_VEHICLE_STATE and not msg.success and not msg.constraint_groups
    assert cv.supervision_report_from_msg(msg) == failed


def test_supervision_status_with_unusable_fields_is_refused():
    msg = cv.supervision_report_to_msg(_report())
    msg.max_slack = [0.0]
    with pytest.raises(ValueError, match="parallel"):
        cv.supervision_report_from_msg(msg)
    msg = cv.supervision_report_to_msg(_report())
    msg.initialization = 7
    with pytest.raises(ValueError):
        cv.supervision_report_from_msg(msg)
    msg = cv.supervision_report_to_msg(_report())
    msg.reference_source = 99
    with pytest.raises(ValueError):
        cv.supervision_report_from_msg(msg)
    with pytest.raises(ValueError, match="max_slack groups"):
        cv.supervision_report_to_msg(_report(max_slack={"corridor": 0.0}))


def test_planner_explanation_round_trip_keeps_every_field():
    path = PredictedPath(probability=1.0, time_step=0.5, poses=np.array([[1.0, 2.0, 0.1], [1.5, 2.0, 0.1]]))
    explanation = PlannerExplanation(
        stamp=12.5, reference_sequence_number=7, agent_ids=[3, 9], agent_attention=[0.25, 0.5],
        map_element_ids=[1001, 2002, 3003], map_element_attention=[0.1, 0.0, 0.05],
        object_predictions=(ObjectPrediction(3, (path,)), ObjectPrediction(9, ())),
        grounding_time_step=0.5, lateral_offset_to_route=[0.1, -0.2], distance_to_corridor=[1.5, math.nan])
    msg = cv.explanation_to_msg(explanation)
    assert msg.header.frame_id == "map" and list(msg.agent_ids) == [3, 9]
    back = cv.explanation_from_msg(msg)
    # the heading travels as a quaternion: equal to rounding, everything else exactly
    np.testing.assert_allclose(back.object_predictions[0].predicted_paths[0].poses, path.poses, atol=1e-12)
    assert back.object_predictions[1] == ObjectPrediction(9, ())
    exact = {**back.__dict__, "object_predictions": explanation.object_predictions}
    assert PlannerExplanation(**exact) == explanation
    assert PlannerExplanation(**{**exact, "reference_sequence_number": 8}) != explanation


def test_planner_explanation_refuses_unpaired_ids_and_weights():
    with pytest.raises(ValueError, match="agent_ids and agent_attention"):
        PlannerExplanation(stamp=0.0, reference_sequence_number=0, agent_ids=[1, 2], agent_attention=[0.5],
                           map_element_ids=[], map_element_attention=[], object_predictions=(),
                           grounding_time_step=0.5, lateral_offset_to_route=[], distance_to_corridor=[])
