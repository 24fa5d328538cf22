"""Counterfactual training data: frames whose driver drove on, edited to a red light or a stopped car
ahead, with a target that follows the recorded path and stops before the line or behind the car;
frames that allow no such edit stay exactly as recorded."""

from __future__ import annotations

import numpy as np
import pytest

from planning_common.scene import LightState
from planning_common.scene_encoder import MAP_ATTRIBUTES
from planning_common.vehicle import load_vehicle
from planning_learning.counterfactual import CAR_GAP, COMFORT_BRAKING, GOAL_DROP_DISTANCE, LIGHT_GAP, MAX_DISTANCE, \
    PARKED_CLEARANCE, PARKED_MOST, PARKED_SPACING, augment_counterfactual, augment_parked_cars, drop_far_goals, \
    red_light_edits, stopping_future
from planning_learning.samples import FUTURE_STEP, FilterReport, LogSampler
from tests.fixtures.driving_logs.make_logs import lap_log, red_light_run_log

FRONT = load_vehicle().dimensions.rear_axle_to_front_bumper
RED, GREEN = MAP_ATTRIBUTES.index("light_red"), MAP_ATTRIBUTES.index("light_green")


def _samples(folder) -> dict:
    rows = list(LogSampler(folder, stride=1.0, pseudo_ego=False).samples(FilterReport()))
    return {key: np.stack([r[key] for r in rows]) for key in rows[0]}


def _tip(future: np.ndarray) -> np.ndarray:
    """The front bumper's path (the future is the rear axle's)."""
    return future[:, 0:2] + FRONT * np.column_stack((np.cos(future[:, 2]), np.sin(future[:, 2])))


def test_a_stopping_future_drives_the_recorded_path_as_recorded_until_its_envelope_then_stops_at_the_point():
    times = FUTURE_STEP * np.arange(1, 17)
    straight = np.column_stack((10.0 * times, np.zeros(16), np.zeros(16), np.full(16, 10.0))).astype(np.float32)
    stopped = stopping_future(straight, 10.0, 45.0, COMFORT_BRAKING)  # brakes from 20 m (2 s) on
    assert np.allclose(stopped[:3], straight[:3], atol=1e-3)  # far from the point: as recorded
    assert stopped[-1, 0] == pytest.approx(45.0, abs=0.05) and stopped[-1, 3] == 0.0
    assert np.all(stopped[:, 0] <= straight[:, 0] + 1e-4) and np.all(np.diff(stopped[:, 0]) >= -1e-6)
    braking = -np.diff(np.concatenate(([10.0], stopped[:, 3]))) / FUTURE_STEP
    assert braking.max() <= COMFORT_BRAKING * 1.15  # the envelope's deceleration, not a jump to zero

    # on a curve the stop lies on the recorded path, with the path's heading there
    angle = 0.02 * 10.0 * times  # a 50 m radius at 10 m/s
    curve = np.column_stack((50.0 * np.sin(angle), 50.0 * (1.0 - np.cos(angle)), angle, np.full(16, 10.0)))
    stopped = stopping_future(curve.astype(np.float32), 10.0, 40.0, 3.0)
    assert np.hypot(*stopped[-1, 0:2]) == pytest.approx(2 * 50.0 * np.sin(0.4), abs=0.2)  # chord of 40 m of arc
    assert np.allclose(np.hypot(stopped[:, 0], stopped[:, 1] - 50.0), 50.0, atol=0.2)
    assert stopped[-1, 2] == pytest.approx(0.8, abs=0.02) and stopped[-1, 3] == 0.0


def test_frames_before_a_green_light_are_edited_to_red_with_a_target_that_stops_before_the_line(tmp_path):
    red_light_run_log(tmp_path / "green", "green", state=int(LightState.GREEN))
    samples = _samples(tmp_path / "green")
    edited = augment_counterfactual(samples, np.random.default_rng(0), 1.0, FRONT, kinds=("map_light",))
    tests = {e.sample: e for e in red_light_edits(samples)}  # the evaluation's edit of the same frames
    changed = [k for k in range(len(samples["time"])) if not np.array_equal(edited["future"][k], samples["future"][k])]
    # J10's line (x = 84 m) from t = 2, 3, 4 s: 44, 34, 24 m ahead at 10 m/s; at 5 s (14 m) stopping
    # would take more than 3.5 m/s^2, and from 6 s the line is too close or behind
    assert [float(samples["time"][k]) for k in changed] == [2.0, 3.0, 4.0]
    for k in changed:
        line = tests[k].line_point @ tests[k].line_normal
        assert np.max(_tip(edited["future"][k]) @ tests[k].line_normal) <= line - LIGHT_GAP + 0.05
        assert edited["future"][k][-1, 3] == 0.0
        rows = np.flatnonzero(np.any(edited["map_attributes"][k] != samples["map_attributes"][k], axis=1))
        assert len(rows) == 1 and edited["map_attributes"][k, rows[0], RED] == 1.0
        assert edited["map_attributes"][k, rows[0], GREEN] == 0.0
        assert np.array_equal(edited["agents"][k], samples["agents"][k])  # only the light changed
    for k in set(range(len(samples["time"]))) - set(changed):
        assert all(np.array_equal(edited[key][k], samples[key][k]) for key in samples)


def test_a_stopped_car_is_put_on_the_clear_route_ahead_with_a_target_that_stops_behind_it(tmp_path):
    lap_log(tmp_path / "clear", "clear", speed=10.0, duration=20.0, lead=False)
    samples = _samples(tmp_path / "clear")
    edited = augment_counterfactual(samples, np.random.default_rng(3), 1.0, FRONT, kinds=("stopped_car",))
    assert np.all(edited["agent_mask"].sum(axis=1) == samples["agent_mask"].sum(axis=1) + 1)
    for k in range(len(samples["time"])):
        row = int(np.flatnonzero(edited["agent_mask"][k] & ~samples["agent_mask"][k])[0])
        car = edited["agents"][k, row]
        assert np.all(car[:, 4:6] == 0.0) and np.all(car[:, 0:2] == car[-1, 0:2])  # standing all along
        assert abs(car[-1, 1]) < 0.5 and car[-1, 0] <= MAX_DISTANCE  # on the route, within view
        assert edited["agent_future_valid"][k, row].all() and np.all(edited["agent_future"][k, row] == car[-1, 0:2])
        rear = car[-1, 0] - car[-1, 6] / 2.0
        assert _tip(edited["future"][k])[:, 0].max() <= rear - CAR_GAP + 0.05 and edited["future"][k][-1, 3] == 0.0
    again = augment_counterfactual(samples, np.random.default_rng(3), 1.0, FRONT, kinds=("stopped_car",))
    assert all(np.array_equal(edited[key], again[key]) for key in samples)  # seeded
    untouched = augment_counterfactual(samples, np.random.default_rng(3), 0.0, FRONT)
    assert all(np.array_equal(untouched[key], samples[key]) for key in samples)

    lap_log(tmp_path / "lead", "lead", speed=10.0, duration=20.0, lead=True)  # a car 20 m ahead in the lane
    samples = _samples(tmp_path / "lead")
    edited = augment_counterfactual(samples, np.random.default_rng(3), 1.0, FRONT)
    assert all(np.array_equal(edited[key], samples[key]) for key in samples)  # no room for a clean edit
    with pytest.raises(ValueError, match="unknown counterfactual edits"):
        augment_counterfactual(samples, np.random.default_rng(3), 1.0, FRONT, kinds=("pothole",))


def test_a_drawn_stop_line_across_the_route_stops_the_target_when_red_and_leaves_it_when_green(tmp_path):
    lap_log(tmp_path / "clear", "clear", speed=10.0, duration=20.0, lead=False)
    samples = _samples(tmp_path / "clear")
    edited = augment_counterfactual(samples, np.random.default_rng(5), 1.0, FRONT, kinds=("new_light",))
    line_kind, rule = MAP_ATTRIBUTES.index("kind_stop_line"), MAP_ATTRIBUTES.index("rule_traffic_light")
    colours = []
    for k in range(len(samples["time"])):
        rows = np.flatnonzero(edited["map_mask"][k] & ~samples["map_mask"][k])
        assert len(rows) == 1 and np.array_equal(edited["agents"][k], samples["agents"][k])
        attributes, line = edited["map_attributes"][k, rows[0]], edited["map_points"][k, rows[0]]
        assert attributes[line_kind] == attributes[rule] == 1.0 and attributes[RED] + attributes[GREEN] == 1.0
        assert np.ptp(line[:, 0]) < 1e-4 and np.ptp(line[:, 1]) >= 2.5 and abs(line[:, 1].mean()) < 0.5  # across
        assert np.allclose(np.abs(line[:, 3]), 1.0)  # its points' direction: along the line
        assert edited["map_lanelet_id"][k, rows[0]] in samples["map_lanelet_id"][k][samples["map_mask"][k]]
        if attributes[RED]:
            assert _tip(edited["future"][k])[:, 0].max() <= line[0, 0] - LIGHT_GAP + 0.05
            assert edited["future"][k][-1, 3] == 0.0
        else:
            assert np.array_equal(edited["future"][k], samples["future"][k])
        colours.append("red" if attributes[RED] else "green")
    assert {"red", "green"} <= set(colours)
    # with an encoder that marks the route's stop lines, the drawn line is marked as its lane is
    marked = augment_counterfactual(samples, np.random.default_rng(5), 1.0, FRONT, kinds=("new_light",),
                                    route_rules=True)
    on_route, order = MAP_ATTRIBUTES.index("on_route"), MAP_ATTRIBUTES.index("route_order")
    for k in range(len(samples["time"])):
        row = int(np.flatnonzero(marked["map_mask"][k] & ~samples["map_mask"][k])[0])
        lane = np.flatnonzero(samples["map_mask"][k] & (samples["map_lanelet_id"][k] == marked["map_lanelet_id"][k, row])
                              & (samples["map_attributes"][k][:, MAP_ATTRIBUTES.index("kind_centerline")] > 0.5))
        assert marked["map_attributes"][k, row, on_route] == 1.0
        assert marked["map_attributes"][k, row, order] == samples["map_attributes"][k, lane[0], order]
        plain = edited["map_attributes"][k, row].copy()
        plain[[on_route, order]] = marked["map_attributes"][k, row, [on_route, order]]
        assert np.array_equal(plain, marked["map_attributes"][k, row])  # the same draw, marked


def _corners(agent_now: np.ndarray) -> np.ndarray:
    x, y, c, s, _, _, length, width, _ = agent_now
    half = np.array([[u * length / 2.0, v * width / 2.0] for u in (-1, 1) for v in (-1, 1)])
    return np.array([x, y]) + half @ np.array([[c, s], [-s, c]])


def test_parked_cars_stand_beside_the_road_clear_of_the_path_and_the_target_stays_as_recorded(tmp_path):
    lap_log(tmp_path / "lead", "lead", speed=10.0, duration=20.0, lead=True)
    samples = _samples(tmp_path / "lead")
    edited = augment_parked_cars(samples, np.random.default_rng(7), 1.0, radius=60.0)
    added = edited["agent_mask"].sum(axis=1) - samples["agent_mask"].sum(axis=1)
    assert np.all(added >= 1) and added.max() > 1
    centre, kind, width = (MAP_ATTRIBUTES.index(name) for name in ("kind_centerline", "on_route", "width"))
    ego_half_width = 0.5 * samples["agents"][0, 0, -1, 7]
    for k in range(len(samples["time"])):
        assert np.array_equal(edited["future"][k], samples["future"][k])  # what stands beside does not matter
        kept = samples["agent_mask"][k]
        assert np.array_equal(edited["agents"][k][kept], samples["agents"][k][kept])  # the others untouched
        path = np.vstack((samples["agents"][k, 0, :, 0:2], samples["future"][k, :, 0:2]))
        lanes = edited["map_mask"][k] & (edited["map_attributes"][k, :, centre] > 0.5)
        lane_points = edited["map_points"][k, lanes, :, 0:2]
        route = lanes & (edited["map_attributes"][k, :, kind] > 0.5)
        keep_out = np.vstack((path, edited["map_points"][k, route, :, 0:2].reshape(-1, 2)))
        new_rows = np.flatnonzero(edited["agent_mask"][k] & ~kept)
        now = edited["agents"][k, edited["agent_mask"][k], -1, 0:2]
        for row in new_rows:
            car = edited["agents"][k, row]
            assert np.all(car[:, 4:6] == 0.0) and np.all(car[:, 0:2] == car[-1, 0:2])  # standing all along
            assert np.linalg.norm(car[-1, 0:2]) <= 60.0 and car[-1, 8] == 1.0
            assert np.all(edited["agent_future"][k, row] == car[-1, 0:2]) and edited["agent_future_valid"][k, row].all()
            gap = np.linalg.norm(_corners(car[-1])[:, None, :] - keep_out[None, :, :], axis=-1).min()
            assert gap >= ego_half_width + PARKED_CLEARANCE - 1e-4
            # its centre is outside every lane (a parked car may stand half in one, by the kerb)
            distance = np.linalg.norm(lane_points - car[-1, 0:2], axis=-1)
            assert np.all(distance >= 0.5 * edited["map_attributes"][k, lanes, width][:, None] - 1e-5)
            others = np.linalg.norm(now - car[-1, 0:2], axis=1)
            assert np.sum(others < PARKED_SPACING) == 1  # itself only
    again = augment_parked_cars(samples, np.random.default_rng(7), 1.0, radius=60.0)
    assert all(np.array_equal(edited[key], again[key]) for key in samples)  # seeded
    assert added.max() <= PARKED_MOST
    # a street parked full: up to ``most`` cars, more than the default's 12 where the rows and the kerbs allow
    crowded = augment_parked_cars(samples, np.random.default_rng(7), 1.0, radius=60.0, most=25)
    crowded_added = crowded["agent_mask"].sum(axis=1) - samples["agent_mask"].sum(axis=1)
    assert crowded_added.max() > PARKED_MOST and crowded_added.max() <= 25
    assert np.array_equal(augment_parked_cars(samples, np.random.default_rng(7), 1.0, radius=60.0, most=1)[
        "agent_mask"].sum(axis=1) - samples["agent_mask"].sum(axis=1), np.ones(len(samples["time"])))
    untouched = augment_parked_cars(samples, np.random.default_rng(7), 0.0, radius=60.0)
    assert all(np.array_equal(untouched[key], samples[key]) for key in samples)
    full = {**samples, "agent_mask": np.ones_like(samples["agent_mask"])}
    assert np.array_equal(augment_parked_cars(full, np.random.default_rng(7), 1.0, radius=60.0)["agents"],
                          samples["agents"])  # no free row: nothing overwritten


def test_far_goals_are_dropped_as_real_logs_have_none_and_near_ones_kept(tmp_path):
    lap_log(tmp_path / "clear", "clear", speed=10.0, duration=20.0, lead=False)
    samples = _samples(tmp_path / "clear")
    goal_lanelet = MAP_ATTRIBUTES.index("goal_lanelet")
    goals = np.zeros((len(samples["time"]), 5), dtype=np.float32)
    goals[:, 0], goals[:, 2], goals[:, 4] = np.linspace(20.0, 400.0, len(goals)), 1.0, 1.0
    attributes = samples["map_attributes"].copy()
    attributes[:, 0, goal_lanelet] = 1.0
    batch = {**samples, "goal": goals, "map_attributes": attributes}
    dropped = drop_far_goals(batch, np.random.default_rng(1), 1.0)
    far = goals[:, 0] > GOAL_DROP_DISTANCE
    assert far.any() and (~far).any()
    assert np.all(dropped["goal"][far] == 0.0) and np.all(dropped["map_attributes"][far, :, goal_lanelet] == 0.0)
    assert np.array_equal(dropped["goal"][~far], goals[~far])  # a goal within reach decides where to stop
    assert np.all(dropped["map_attributes"][~far, 0, goal_lanelet] == 1.0)
    assert np.array_equal(dropped["future"], samples["future"]) and np.array_equal(batch["goal"], goals)
    assert np.array_equal(drop_far_goals(batch, np.random.default_rng(1), 0.0)["goal"], goals)
    half = drop_far_goals(batch, np.random.default_rng(1), 0.5)["goal"]
    assert 0 < np.sum(half[far, 4] == 0.0) < far.sum()
