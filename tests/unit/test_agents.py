"""planning_sim.agents in small worlds: IDM following, lights, gap acceptance, all-way stops,
pedestrians, scripted and replayed agents, and the path helpers."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planning_common.geometry import boxes_overlap, project_point
from planning_sim.agents import (ALL_WAY_PATIENCE, ARRIVAL_DISTANCE, STANDSTILL_SPEED, ArrivalBook, PathFrame,
                                 speed_envelope)
from planning_sim.scenario import parse_scenario
from planning_sim.world import World

#: Ego poses out of everyone's way: parked (no command: it brakes and holds).
PARKED = {"test_track": {"start": {"lanelet": 1015, "s": 80.0}, "goal": {"lanelet": 1015, "s": 120.0}},
          "urban": {"start": {"lanelet": 1011, "s": 5.0}, "goal": {"lanelet": 1011, "s": 60.0}}}


def world_with(agents, *, map_name="test_track", ego=None, lights=(), duration=120.0) -> World:
    document = {"name": "t", "description": "test", "map": map_name, "duration": duration,
                "ego": ego or PARKED[map_name], "agents": agents, "traffic_lights": list(lights)}
    return World(parse_scenario(document, base_dir=Path(".")))


def follower(agent_id, route, lanelet, s, velocity, **behaviour):
    return {"id": agent_id, "type": "car", "initial": {"lanelet": lanelet, "s": s, "velocity": velocity},
            "behaviour": {"kind": "lane_follower", "route": route, **behaviour}}


def run(world: World, seconds: float, command=(None, None)) -> list[tuple[float, dict]]:
    """(time, {agent id: body}) after every step."""
    world.apply_command(*command)
    history = []
    for _ in range(round(seconds * 1e9 / world.step_ns)):
        world.step()
        history.append((world.time, {b.id: b for b in world.bodies()}))
    return history


def by_time(history):
    """The history keyed by time rounded to the 20 ms step (exact keys for the tests)."""
    return {round(t, 2): bodies for t, bodies in history}


def front_x(body) -> float:
    """x of the front bumper's centre."""
    return body.box.x + math.cos(body.box.heading) * body.box.length / 2.0


# --------------------------------------------------------------------------- IDM


def test_follower_stops_a_safe_gap_behind_a_stopped_leader():
    parked = {"id": 1, "type": "car", "initial": {"lanelet": 1003, "s": 50.0},
              "behaviour": {"kind": "scripted", "path": {"lanelets": [1001, 1003, 1005]},
                            "speed_profile": [{"s": 0.0, "v": 0.0}]}}
    world = world_with([parked, follower(2, [1001, 1003, 1005], 1001, 10.0, 13.9)])
    history = run(world, 30.0)
    gaps = [(b[1].box.x - b[1].box.length / 2) - (b[2].box.x + b[2].box.length / 2) for _, b in history]
    s0 = world.scenario.agents[1].behaviour.driver.s0
    assert min(gaps) > 0.0 and not world.metrics.collisions
    assert gaps[-1] == pytest.approx(s0, abs=0.3)  # IDM's standstill gap
    assert history[-1][1][2].speed == pytest.approx(0.0, abs=1e-6)
    assert history[-1][1][1].box.x == pytest.approx(150.0)  # the leader never moved


def test_follower_keeps_its_time_gap_behind_a_slower_leader():
    slow = {"id": 1, "type": "car", "initial": {"lanelet": 1001, "s": 60.0},
            "behaviour": {"kind": "scripted", "path": {"lanelets": [1001, 1003, 1005, 1007]},
                          "speed_profile": [{"t": 0.0, "v": 8.0}]}}
    world = world_with([slow, follower(2, [1001, 1003, 1005, 1007], 1001, 5.0, 13.9)])
    _, last = run(world, 40.0)[-1]
    driver = world.scenario.agents[1].behaviour.driver
    gap = (last[1].box.x - last[1].box.length / 2) - (last[2].box.x + last[2].box.length / 2)
    assert last[2].speed == pytest.approx(8.0, abs=0.05)
    assert gap == pytest.approx(driver.s0 + 8.0 * driver.T, rel=0.1)  # IDM equilibrium, delta=4 makes it a bit more


@pytest.mark.parametrize("state, start_s, stops", [("RED", 0.0, True), ("RED_YELLOW", 0.0, True),
                                                    ("GREEN", 0.0, False), ("YELLOW", 0.0, True),
                                                    ("YELLOW", 60.0, False)])
def test_follower_obeys_a_light_at_its_stop_line(state, start_s, stops):
    # J10's west stop line is at x = 84 m; lanelet 1003 starts at x = 10 m. At 12 m/s from
    # 74 m away stopping is easy, so yellow stops it; from 14 m away it is not, so it goes.
    lights = [{"id": 5004, "phases": [{"state": state, "duration": 100.0}]}]
    world = world_with([follower(1, [1003, 1065, 1005], 1003, start_s, 12.0)], map_name="urban", lights=lights)
    history = run(world, 20.0)
    fronts = [front_x(b[1]) for _, b in history if 1 in b]
    if stops:
        assert max(fronts) < 84.0
        assert fronts[-1] == pytest.approx(84.0 - 0.5, abs=0.3)  # STOP_MARGIN before the line
        assert history[-1][1][1].speed == pytest.approx(0.0, abs=1e-6)
    else:
        assert max(fronts) > 100.0


def test_follower_slows_for_a_curve_and_the_lower_speed_limit():
    world = world_with([follower(1, [1009, 1011, 1012], 1009, 50.0, 13.9)])
    speeds = {}
    for t, bodies in run(world, 40.0):
        body = bodies[1]
        if body.box.y > 45.0 and body.box.x > 540.0:  # the apex of the 50 m east turn
            speeds[t] = body.speed
    # The turn's 30 km/h limit (IDM approaches a lower desired speed from above: a few mm/s over).
    assert speeds and max(speeds.values()) == pytest.approx(30.0 / 3.6, abs=0.01)


# --------------------------------------------------------------------------- gap acceptance


@pytest.mark.parametrize("with_crossing_car", [True, False])
def test_a_yielding_follower_waits_for_a_car_with_right_of_way_then_goes(with_crossing_car):
    # Agent 1 on the back straight must yield at x = 256 m to the crossing road (right_of_way 5001).
    # Undisturbed it reaches the line after about 4 s; agent 2 on the crossing road reaches the
    # junction after about 6 s: less than the 4 s critical gap after it.
    agents = [follower(1, [1012, 1013, 1014], 1012, 225.0, 3.0)]
    if with_crossing_car:
        agents.append(follower(2, [1016, 1017, 1018], 1016, 90.0, 8.33))
    world = world_with(agents)
    history = run(world, 30.0)
    near_line = [b[1].speed for _, b in history if 1 in b and 256.0 < b[1].box.x < 262.0]
    entered = next(t for t, b in history if 1 in b and b[1].box.x - b[1].box.length / 2 < 256.0)
    assert min(b[1].box.x for _, b in history if 1 in b) < 200.0  # it went on in the end
    if not with_crossing_car:
        assert min(near_line) > 5.0 and entered < 5.0  # nobody to wait for: it does not slow down
        return
    assert min(near_line) == pytest.approx(0.0, abs=1e-6)  # it stopped at the line...
    cleared = next(t for t, b in history if b[2].box.y + b[2].box.length / 2 < 94.0)
    assert entered > cleared - 1.0  # ...and crossed it only once the car was (almost) through the junction
    assert not any(boxes_overlap(b[1].box, b[2].box) for _, b in history if 1 in b and 2 in b)


def test_a_yielding_follower_waits_for_the_ego_too():
    ego = {"start": {"lanelet": 1016, "s": 90.0}, "velocity": 8.33, "goal": {"lanelet": 1018, "s": 30.0}}
    world = world_with([follower(1, [1012, 1013, 1014], 1012, 225.0, 3.0)], ego=ego)
    history = run(world, 25.0, command=(0.0, 0.0))  # the ego drives straight on through the junction
    near_line = [b[1].speed for _, b in history if 1 in b and 256.0 < b[1].box.x < 262.0]
    assert min(near_line) == pytest.approx(0.0, abs=1e-6)
    assert min(b[1].box.x for _, b in history if 1 in b) < 200.0
    assert not world.metrics.collisions


def test_all_way_stop_first_come_first_served():
    # J00: agent 1 from the west arrives first, agent 2 from the south later; both must stop.
    agents = [follower(1, [1001, 1041, 1003], 1001, 5.0, 10.0),
              follower(2, [1017, 1047, 1019], 1017, 0.0, 6.0)]
    world = world_with(agents, map_name="urban")
    history = run(world, 30.0)
    # 1 stops west of x = -10, 2 south of y = -10 (their stop lines), then both cross.
    stood_1 = min(b[1].speed for _, b in history if 1 in b and -16.0 < front_x(b[1]) < -10.0)
    stood_2 = min(b[2].speed for _, b in history if 2 in b and -16.0 < b[2].box.y + 2.25 < -10.0)
    assert stood_1 <= 0.1 and stood_2 <= 0.1
    crossed_1 = next(t for t, b in history if 1 in b and front_x(b[1]) > -10.0)
    crossed_2 = next(t for t, b in history if 2 in b and b[2].box.y + 2.25 > -10.0)
    assert crossed_1 < crossed_2
    assert max(b[1].box.x for _, b in history if 1 in b) > 20.0
    assert max(b[2].box.y for _, b in history if 2 in b) > 20.0
    assert not any(boxes_overlap(b[1].box, b[2].box) for _, b in history if 1 in b and 2 in b)


def test_at_an_all_way_stop_the_ego_standing_first_has_the_turn_until_patience_runs_out():
    # The ego stands at J00's west line from t = 0 (and never goes); agent 1 arrives from the south
    # later, waits for its turn, and goes once it has waited ALL_WAY_PATIENCE with the junction clear.
    ego = {"start": {"lanelet": 1001, "s": 35.5}, "goal": {"lanelet": 1003, "s": 20.0}}
    world = world_with([follower(1, [1017, 1047, 1019], 1017, 0.0, 8.0)], map_name="urban", ego=ego)
    history = run(world, 24.0)
    # Arrived: standing (as ArrivalBook.record sees it) within ARRIVAL_DISTANCE of the line at y = -10 m.
    arrived = next(t for t, b in history if b[1].speed <= STANDSTILL_SPEED
                   and 0.0 <= -10.0 - (b[1].box.y + 2.25) <= ARRIVAL_DISTANCE)
    departed = next(t for t, b in history if t > arrived and b[1].speed > STANDSTILL_SPEED)
    assert departed - arrived == pytest.approx(ALL_WAY_PATIENCE, abs=0.1)  # plus the steps to exceed 0.1 m/s
    assert max(b[1].box.y for _, b in history if 1 in b) > 10.0  # through the junction
    assert world.ego_state().pose.x == pytest.approx(-10.0 - 3.8 - 0.7, abs=0.1)  # the ego never moved
    assert not world.metrics.collisions


# --------------------------------------------------------------------------- pedestrians, scripted, replay


def test_pedestrian_crosses_the_crosswalk_after_its_start_time():
    walker = {"id": 7, "type": "pedestrian",
              "behaviour": {"kind": "pedestrian", "crosswalk": 1077, "speed": 1.4, "trigger": {"time": 1.0}}}
    world = world_with([walker], map_name="urban")
    at = by_time(run(world, 8.0))
    waiting = at[1.0][7]  # the trigger fires at 1 s; it moves from the next step on
    assert (waiting.box.x, waiting.box.y, waiting.speed) == pytest.approx((87.0, 3.5, 0.0))
    halfway = at[1.0 + 3.5 / 1.4][7]  # the 7 m crosswalk runs from y = 3.5 m to -3.5 m
    assert halfway.box.y == pytest.approx(0.0, abs=1e-6) and halfway.speed == pytest.approx(1.4)
    assert halfway.box.heading == pytest.approx(-math.pi / 2)
    assert 7 in at[5.98] and 7 not in at[6.02]  # arrived at the far kerb at 6 s and left


def test_pedestrian_waits_until_the_ego_comes_within_range():
    walker = {"id": 7, "type": "pedestrian",
              "behaviour": {"kind": "pedestrian", "crosswalk": 1077, "trigger": {"ego_within": 45.0}}}
    ego = {"start": {"lanelet": 1003, "s": 10.0}, "velocity": 10.0, "goal": {"lanelet": 1005, "s": 40.0}}
    world = world_with([walker], map_name="urban", ego=ego)
    history = run(world, 4.0, command=(0.0, 0.0))
    started = next(t for t, b in history if b[7].speed > 0.0)
    # The ego's box centre (1.4 m ahead of the rear axle) is 45 m from (87, 3.5) at rear x = 40.9 m.
    assert started == pytest.approx((40.9 - 20.0) / 10.0, abs=0.1)


def test_scripted_time_profile_is_integrated_exactly_and_ends_with_the_path():
    # After its 2 s start delay: v = tau (1 m/s^2) for 10 s, then 10 m/s; the 60 m path ends at tau = 11 s.
    car = {"id": 1, "type": "car",
           "behaviour": {"kind": "scripted", "path": {"points": [[0.0, 3.5], [60.0, 3.5]]},
                         "speed_profile": [{"t": 0.0, "v": 0.0}, {"t": 10.0, "v": 10.0}], "trigger": {"time": 2.0}}}
    world = world_with([car])
    at = by_time(run(world, 14.0))
    assert at[1.0][1].box.x == 0.0 and at[1.0][1].speed == 0.0  # waiting for its start time
    accelerating = at[6.0][1]
    assert accelerating.box.x == pytest.approx(0.5 * 4.0 ** 2, abs=1e-9)
    assert (accelerating.speed, accelerating.acceleration) == pytest.approx((4.0, 1.0))
    cruising = at[12.5][1]
    assert cruising.box.x == pytest.approx(50.0 + 10.0 * 0.5, abs=1e-9) and cruising.acceleration == 0.0
    assert 1 in at[12.98] and 1 not in at[13.02]


def test_scripted_distance_profile_zero_is_a_parked_car():
    car = {"id": 1, "type": "car", "initial": {"x": 30.0, "y": 3.4},
           "behaviour": {"kind": "scripted", "path": {"lanelets": [1002, 1004]}, "speed_profile": [{"s": 0, "v": 0}]}}
    world = world_with([car])
    at = by_time(run(world, 2.0))
    assert (at[2.0][1].box.x, at[2.0][1].speed) == pytest.approx((30.0, 0.0))
    assert at[2.0][1].box.y == pytest.approx(3.5)  # projected onto its path


def test_replay_interpolates_and_is_absent_outside_its_track():
    track = [[1.0, 10.0, 0.0, 0.0, 4.0], [2.0, 14.0, 0.0, 0.5, 6.0], [3.0, 20.0, 0.0, 0.5, 6.0]]
    world = world_with([{"id": 1, "type": "car", "behaviour": {"kind": "replay", "track": track}}])
    assert world.bodies() == ()  # before its first sample
    at = by_time(run(world, 3.5))
    body = at[1.5][1]
    assert (body.box.x, body.box.heading, body.speed, body.acceleration) == pytest.approx((12.0, 0.25, 5.0, 2.0))
    assert 1 in at[3.0] and 1 not in at[3.02]


# --------------------------------------------------------------------------- helpers


def test_path_frame_projects_like_geometry_project_point_within_its_window():
    t = np.linspace(0.0, 3.0, 120)
    points = np.column_stack((30.0 * np.cos(t), 20.0 * np.sin(t) + 5.0 * t))
    frame = PathFrame(points)
    queries = np.random.default_rng(7).uniform(-40.0, 40.0, (40, 2))
    s, lateral = frame.project(queries)
    expected = [project_point(q, points) for q in queries]
    assert s == pytest.approx([p.s for p in expected], abs=1e-9)
    assert lateral == pytest.approx([p.lateral for p in expected], abs=1e-9)
    # A window restricts the search: a point beside the start, searched far along, projects onto
    # the window's (extended) first segment, far from where it really is.
    s_window, _ = frame.project(points[:1] + (0.0, 1.0), 50.0, 60.0)
    assert s_window[0] < 50.0 - 5.0 or s_window[0] > 60.0
    x, y, heading = frame.pose_at(frame.length / 2.0)
    assert project_point((x, y), points).lateral == pytest.approx(0.0, abs=1e-9)


def test_speed_envelope_anticipates_a_lower_limit_ahead():
    envelope = speed_envelope(np.array([0.0, 10.0, 20.0]), np.array([20.0, 20.0, 0.0]), 2.0)
    assert envelope == pytest.approx([math.sqrt(80.0), math.sqrt(40.0), 0.0])


def test_arrival_book_orders_by_arrival_then_id():
    book = ArrivalBook()
    book.record(9, 5, distance_to_line=3.0, speed=0.0, time_ns=100)
    book.record(9, 2, distance_to_line=1.0, speed=0.0, time_ns=100)
    book.record(9, 1, distance_to_line=1.0, speed=2.0, time_ns=50)  # still moving: not arrived
    book.record(9, 4, distance_to_line=9.0, speed=0.0, time_ns=10)  # too far from its line
    assert book.first(9) == 2 and book.arrival(9, 5) == 100 and book.arrival(9, 1) is None
    book.record(9, 2, distance_to_line=-0.1, speed=3.0, time_ns=200)  # crossed: it has left
    assert book.first(9) == 5 and book.first(8) is None
