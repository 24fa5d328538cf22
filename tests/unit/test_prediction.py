"""planning_common.prediction on the shipped test track: lane following, branches, map-free models."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from planning_common.geometry import interpolate_polyline, project_point
from planning_common.maps import HDMap, shipped_maps_dir
from planning_common.params import ParameterError, load_parameters
from planning_common.prediction import PredictionParams, predict_objects, predict_paths
from planning_common.scene import ObjectClass, ObjectList, Pose2D, TrackedObject

PARAMS = PredictionParams()  # 8 s at 0.5 s
TIMES = np.arange(17) * 0.5


@pytest.fixture(scope="module")
def track() -> HDMap:
    return HDMap.load_shipped("test_track")


@pytest.fixture(scope="module")
def ids() -> dict:
    return yaml.safe_load((shipped_maps_dir() / "maps.yaml").read_text())["test_track"]["ids"]


def on_lane(hdmap: HDMap, lanelet_id: int, s: float, speed: float, *, lateral: float = 0.0,
            object_class=ObjectClass.CAR, acceleration: float = 0.0, object_id: int = 1) -> TrackedObject:
    """An object at arc length ``s`` (m) of a lane, ``lateral`` (m) left of its centerline, moving along it."""
    centerline = hdmap.lane(lanelet_id).centerline
    on_centerline = interpolate_polyline(centerline, s)
    heading = project_point(on_centerline, centerline).heading
    x, y = on_centerline + lateral * np.array([-math.sin(heading), math.cos(heading)])
    direction = np.array([math.cos(heading), math.sin(heading)])
    return TrackedObject(object_id, object_class, Pose2D(float(x), float(y), heading), tuple(speed * direction),
                         tuple(acceleration * direction), 4.5, 1.8, 1.5, 0.9)


def free(x: float, y: float, heading: float, velocity, object_class=ObjectClass.CAR, object_id: int = 2):
    return TrackedObject(object_id, object_class, Pose2D(x, y, heading), velocity, (0.0, 0.0), 4.5, 1.8, 1.5, 0.9)


def distance_to_lanes(hdmap: HDMap, lanelet_ids, point) -> float:
    """Distance (m) from a point to the nearest of some lanes' centerlines, counting only
    lanes the point lies alongside (foot point within the lane's length)."""
    distances = [math.inf]
    for lanelet_id in lanelet_ids:
        lane = hdmap.lane(lanelet_id)
        foot = project_point(point, lane.centerline)
        if -1e-6 <= foot.s <= lane.length + 1e-6:
            distances.append(abs(foot.lateral))
    return min(distances)


# --------------------------------------------------------------------------- lane following


def test_object_on_a_straight_lane_predicts_along_its_centerline(track, ids):
    right_lane = ids["straight_right_lane"]
    obj = on_lane(track, right_lane[1], 20.0, 10.0)
    (path,) = predict_paths(obj, track, PARAMS)
    assert path.probability == 1.0 and path.time_step == 0.5
    assert path.poses.shape == (17, 3)
    np.testing.assert_array_equal(path.poses[0], (obj.pose.x, obj.pose.y, obj.pose.heading))
    for pose in path.poses:
        assert distance_to_lanes(track, right_lane, pose[:2]) <= 0.1
    # 10 m/s: 5 m between poses, 80 m in all, heading along the lane.
    steps = np.linalg.norm(np.diff(path.poses[:, :2], axis=0), axis=1)
    np.testing.assert_allclose(steps, 5.0, atol=1e-6)
    np.testing.assert_allclose(path.poses[:, 2], obj.pose.heading, atol=1e-6)  # map points are projected lat/lon


def test_lateral_offset_converges_to_the_centerline(track, ids):
    lane_id = ids["straight_right_lane"][0]
    obj = on_lane(track, lane_id, 10.0, 10.0, lateral=0.4)
    (path,) = predict_paths(obj, track, dataclasses.replace(PARAMS, lateral_convergence_time=2.0))
    offsets = [project_point(p[:2], track.lane(lane_id).centerline).lateral for p in path.poses[:5]]
    np.testing.assert_allclose(offsets, [0.4, 0.3, 0.2, 0.1, 0.0], atol=1e-9)


def test_branch_gives_one_path_per_successor_with_probabilities_summing_to_one(track, ids):
    approach = ids["crossing_approach"]
    successors = set(track.successors(approach))
    assert successors == {ids["crossing_junction"], ids["crossing_right_turn"]}
    obj = on_lane(track, approach, track.lane(approach).length - 10.0, 8.0)
    paths = predict_paths(obj, track, PARAMS)
    assert len(paths) == 2
    assert sum(p.probability for p in paths) == pytest.approx(1.0)
    assert [p.probability for p in paths] == pytest.approx([0.5, 0.5])  # uniform at the branch
    ends = [p.poses[-1, :2] for p in paths]
    assert np.linalg.norm(ends[0] - ends[1]) > 20.0  # straight on vs. turned right
    # One path stays on each branch all the way: junction + exit, or the right turn + the loop.
    branches = ([approach, ids["crossing_junction"], ids["crossing_exit"]],
                [approach, ids["crossing_right_turn"], ids["back_straight_exit"]])
    followed = []
    for p in paths:
        assert p.poses.shape == (17, 3)
        fits = [max(distance_to_lanes(track, lanes, pose[:2]) for pose in p.poses) for lanes in branches]
        followed.append(int(np.argmin(fits)))
        assert min(fits) <= 0.1
    assert sorted(followed) == [0, 1]


def test_inside_the_junction_the_heading_decides_between_overlapping_lanelets(track, ids):
    # 2 m into the junction box heading straight south: the straight lanelet fits, the turn barely.
    junction = ids["crossing_junction"]
    obj = on_lane(track, junction, 2.0, 8.0)
    paths = predict_paths(obj, track, PARAMS)
    assert len(paths) == 2
    assert paths[0].probability > 0.8 and sum(p.probability for p in paths) == pytest.approx(1.0)
    assert distance_to_lanes(track, [junction, ids["crossing_exit"]], paths[0].poses[8, :2]) < 0.1


def test_probability_splits_again_at_every_further_branch():
    # Urban grid: 14 m/s from 5 m before junction J00's connectors covers 112 m, which takes the straight
    # and the left-turn branches on into the next junctions; the right turn runs into the
    # 50 m stub at the map edge and branches no more.
    urban = HDMap.load_shipped("urban")
    approach = yaml.safe_load((shipped_maps_dir() / "maps.yaml").read_text())["urban"]["ids"]["junctions"]["J00"]
    lanelet_id = approach["incoming"]["W"][0]
    obj = on_lane(urban, lanelet_id, urban.lane(lanelet_id).length - 5.0, 14.0)
    paths = predict_paths(obj, urban, dataclasses.replace(PARAMS, max_paths=16))
    assert [p.probability for p in paths] == pytest.approx([1 / 3] + [1 / 9] * 6)
    assert sum(p.probability for p in paths) == pytest.approx(1.0)
    # Keeping 3 renormalises the survivors: the unsplit branch keeps 3 times the weight of each other one.
    kept = predict_paths(obj, urban, PARAMS)
    assert [p.probability for p in kept] == pytest.approx([0.6, 0.2, 0.2])
    np.testing.assert_array_equal(kept[0].poses, paths[0].poses)


def test_an_object_at_a_lanelet_join_gets_one_path_not_two(track, ids):
    first, second = ids["straight_right_lane"][:2]
    for before_join in (0.0, 0.3, -0.3):  # on the join, still on the first lanelet, just onto the second
        obj = on_lane(track, first, track.lane(first).length - 1.0, 10.0)
        obj = dataclasses.replace(obj, pose=dataclasses.replace(obj.pose, x=obj.pose.x + 1.0 - before_join))
        assert len(track.match(obj.pose)) == 2  # both lanelets match: the case under test
        (path,) = predict_paths(obj, track, PARAMS)
        np.testing.assert_allclose(np.diff(path.poses[:, 0]), 5.0, atol=1e-6)


def test_max_paths_keeps_the_most_probable(track, ids):
    approach = ids["crossing_approach"]
    obj = on_lane(track, approach, track.lane(approach).length - 10.0, 8.0)
    (path,) = predict_paths(obj, track, dataclasses.replace(PARAMS, max_paths=1))
    assert path.probability == 1.0


def test_decelerating_object_stops_and_stays(track, ids):
    lane_id = ids["straight_right_lane"][2]
    obj = on_lane(track, lane_id, 10.0, 8.0, acceleration=-5.0)  # stops after 1.6 s and 6.4 m
    (path,) = predict_paths(obj, track, PARAMS)
    travelled = np.linalg.norm(path.poses[:, :2] - path.poses[0, :2], axis=1)
    assert np.all(np.diff(travelled) >= -1e-12)
    assert travelled[-1] == pytest.approx(6.4, abs=1e-6)


def test_reversing_vehicle_gets_constant_velocity(track, ids):
    obj = on_lane(track, ids["straight_right_lane"][1], 50.0, 3.0)
    reversing = dataclasses.replace(obj, velocity=(-obj.velocity[0], -obj.velocity[1]))
    (path,) = predict_paths(reversing, track, PARAMS)
    np.testing.assert_allclose(path.poses[:, 0], obj.pose.x - 3.0 * TIMES, atol=1e-9)


# --------------------------------------------------------------------------- map-free models


def test_off_map_object_moves_in_a_straight_line_at_constant_velocity(track):
    obj = free(100.0, 50.0, 0.3, (4.0, 1.5))  # inside the loop, where no lane is
    assert track.match(obj.pose) == ()
    (path,) = predict_paths(obj, track, PARAMS)
    assert path.probability == 1.0 and path.poses.shape == (17, 3)
    np.testing.assert_allclose(path.poses[:, 0], 100.0 + 4.0 * TIMES, atol=1e-12)
    np.testing.assert_allclose(path.poses[:, 1], 50.0 + 1.5 * TIMES, atol=1e-12)
    np.testing.assert_allclose(path.poses[:, 2], 0.3)


def test_pedestrian_on_the_road_walks_straight(track, ids):
    on_road = on_lane(track, ids["straight_right_lane"][1], 50.0, 1.4, object_class=ObjectClass.PEDESTRIAN)
    crossing = dataclasses.replace(on_road, velocity=(0.0, 1.4), pose=dataclasses.replace(on_road.pose,
                                                                                          heading=math.pi / 2))
    for obj in (on_road, crossing):
        (path,) = predict_paths(obj, track, PARAMS)
        np.testing.assert_allclose(path.poses[:, :2], TIMES[:, None] * obj.velocity + (obj.pose.x, obj.pose.y),
                                   atol=1e-12)


def test_no_map_means_constant_velocity(track, ids):
    obj = on_lane(track, ids["east_turn"], 20.0, 10.0)
    (path,) = predict_paths(obj, None, PARAMS)
    np.testing.assert_allclose(path.poses[-1, :2], np.array(obj.velocity) * 8.0 + (obj.pose.x, obj.pose.y))
    (on_map,) = predict_paths(obj, track, PARAMS)
    assert np.linalg.norm(on_map.poses[-1, :2] - path.poses[-1, :2]) > 10.0  # the map bends it round the turn


@pytest.mark.parametrize("object_class, speed", [(ObjectClass.CAR, 0.05), (ObjectClass.STATIC, 3.0)])
def test_stopped_or_static_object_stays_put(track, ids, object_class, speed):
    obj = on_lane(track, ids["straight_right_lane"][0], 30.0, speed, object_class=object_class)
    (path,) = predict_paths(obj, track, PARAMS)
    assert path.poses.shape == (17, 3)
    np.testing.assert_array_equal(path.poses, np.tile((obj.pose.x, obj.pose.y, obj.pose.heading), (17, 1)))


# --------------------------------------------------------------------------- object lists and parameters


def test_object_list_is_predicted_and_nan_objects_pass_through_unchanged(track, ids):
    good = on_lane(track, ids["straight_right_lane"][1], 20.0, 10.0, object_id=1)
    broken = dataclasses.replace(free(100.0, 50.0, 0.0, (1.0, 0.0), object_id=2), velocity=(math.nan, 0.0))
    walker = free(100.0, 60.0, 0.0, (1.0, 0.0), ObjectClass.PEDESTRIAN, object_id=3)
    objects = ObjectList(stamp=12.5, objects=(good, broken, walker))
    predicted = predict_objects(objects, track, PARAMS)
    assert predicted.stamp == 12.5 and [o.id for o in predicted.objects] == [1, 2, 3]
    assert predicted.objects[1] is broken
    assert len(predicted.objects[0].predicted_paths) == 1 and len(predicted.objects[2].predicted_paths) == 1
    assert objects.objects[0].predicted_paths == ()  # input untouched
    with pytest.raises(ValueError, match="NaN"):
        predict_paths(broken, track, PARAMS)
    # Predicting again replaces old paths rather than adding to them.
    again = predict_objects(predicted, track, PARAMS)
    assert again.objects[0].predicted_paths == predicted.objects[0].predicted_paths


@pytest.mark.parametrize("horizon, step, count", [(8.0, 0.5, 17), (5.0, 0.1, 51), (0.0, 0.5, 1)])
def test_pose_count_covers_the_horizon(track, horizon, step, count):
    params = PredictionParams(horizon=horizon, time_step=step)
    assert params.count == count
    (path,) = predict_paths(free(100.0, 50.0, 0.0, (2.0, 0.0)), track, params)
    assert path.poses.shape == (count, 3) and path.time_step == step
    assert path.poses[-1, 0] == pytest.approx(100.0 + 2.0 * horizon)


def test_horizon_must_be_a_whole_number_of_steps():
    with pytest.raises(ValueError, match="whole number"):
        PredictionParams(horizon=8.0, time_step=0.3)
    with pytest.raises(ParameterError, match="horizon"):
        load_parameters(PredictionParams, {"horizon": 8.2})
