"""planning_sim.world and planning_sim.lights: stepping, outputs, red lights, goal, determinism."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import yaml

from planning_common.scene import LightState
from planning_sim.lights import LightProgram, LightSchedule, Phase
from planning_sim.reference_driver import ReferenceDriver
from planning_sim.scenario import load_shipped_scenario, parse_scenario, shipped_scenario_path
from planning_sim.world import DISPLACED_SPEED_SHARE, World, WorldParams, bench_world

RED, RED_YELLOW, YELLOW, GREEN = LightState.RED, LightState.RED_YELLOW, LightState.YELLOW, LightState.GREEN


def shipped_document(name: str) -> dict:
    return yaml.safe_load(shipped_scenario_path(name).read_text())


def world_from(document: dict, **kwargs) -> World:
    return World(parse_scenario(document, base_dir=Path(".")), **kwargs)


def steps(world: World, seconds: float) -> None:
    for _ in range(round(seconds * 1e9 / world.step_ns)):
        world.step()


# --------------------------------------------------------------------------- lights


def test_a_program_cycles_from_its_offset():
    # GREEN 25, YELLOW 3, RED 15, RED_YELLOW 2 (cycle 45 s); offset 28 s puts t = 0 at the start of RED.
    program = LightProgram(5004, (Phase(GREEN, 25.0), Phase(YELLOW, 3.0), Phase(RED, 15.0), Phase(RED_YELLOW, 2.0)),
                           offset=28.0)
    expected = {0.0: RED, 14.98: RED, 15.0: RED_YELLOW, 16.99: RED_YELLOW, 17.0: GREEN, 41.99: GREEN, 42.0: YELLOW,
                45.0: RED, 60.0: RED_YELLOW, 45.0 * 100 + 17.0: GREEN}
    assert {t: program.state_at(t) for t in expected} == expected
    assert program.cycle == 45.0
    assert program.state_at_ns(15_000_000_000 - 1) == RED and program.state_at_ns(15_000_000_000) == RED_YELLOW


def test_a_negative_offset_delays_the_program_and_one_phase_never_changes():
    program = LightProgram(1, (Phase(RED, 10.0), Phase(GREEN, 10.0)), offset=-5.0)
    assert [program.state_at(t) for t in (0.0, 4.9, 5.0, 14.9, 15.0, 25.0)] == [GREEN, GREEN, RED, RED, GREEN, RED]
    steady = LightProgram(2, (Phase(YELLOW, 0.5),))
    assert {steady.state_at(t) for t in (0.0, 0.3, 7.77, 1e4)} == {YELLOW}


def test_a_program_needs_phases_of_positive_duration():
    with pytest.raises(ValueError, match="at least one phase"):
        LightProgram(1, ())
    for duration in (0.0, -1.0, math.inf, 1e-12):  # 1e-12 s rounds to 0 ns
        with pytest.raises(ValueError, match="positive and finite"):
            Phase(GREEN, duration)


def test_unprogrammed_signals_show_the_default_and_unknown_ids_unknown():
    schedule = LightSchedule([7, 3], [LightProgram(3, (Phase(RED, 1.0),))])
    assert (schedule.state(3, 0), schedule.state(7, 0), schedule.state(99, 0)) == (RED, GREEN, LightState.UNKNOWN)
    assert LightSchedule([7], default=LightState.OFF).state(7, 10**12) == LightState.OFF
    states = schedule.states(1_500_000_000)
    assert states.stamp == 1.5 and [(l.regulatory_element_id, l.state) for l in states.lights] == [(3, RED), (7, GREEN)]
    with pytest.raises(ValueError, match="not a traffic light"):
        LightSchedule([7], [LightProgram(3, (Phase(RED, 1.0),))])


def test_the_world_reports_every_signal_of_the_map():
    world = World(load_shipped_scenario("red_light_stop_and_go"))
    lights = world.traffic_lights()
    assert len(lights.lights) == 10 and lights.state_of(5004) == RED and lights.state_of(5005) == GREEN
    steps(world, 17.0)
    assert world.traffic_lights().state_of(5004) == GREEN and world.traffic_lights().stamp == pytest.approx(17.0)


# --------------------------------------------------------------------------- stepping and outputs


def test_time_is_integer_nanoseconds_in_fixed_steps():
    world = World(load_shipped_scenario("stopped_vehicle"), params=WorldParams(step_ns=10_000_000))
    for _ in range(7):
        world.step()
    assert world.time_ns == 70_000_000 and isinstance(world.time_ns, int)
    assert world.ego_state().stamp == pytest.approx(0.07) and world.objects().stamp == pytest.approx(0.07)


def test_objects_are_the_agents_with_predictions_not_the_ego_and_computed_once_per_step():
    world = World(load_shipped_scenario("unprotected_left_turn"))
    objects = world.objects()
    assert [o.id for o in objects.objects] == [1, 2, 3]  # the ego is not among them
    assert all(o.predicted_paths and len(o.predicted_paths[0].poses) == 17 for o in objects.objects)
    assert objects.objects[0].velocity == pytest.approx((-12.0, 0.0), abs=1e-6)  # westbound at 12 m/s
    assert world.objects() is objects
    world.step()
    assert world.objects() is not objects and world.objects().stamp == pytest.approx(0.02)


def test_no_command_brakes_the_ego_to_a_standstill_and_a_command_drives_it():
    document = shipped_document("stopped_vehicle") | {"agents": []}
    idle, driven = world_from(document), world_from(document)
    driven.apply_command(1.0, 0.0)
    steps(idle, 5.0)
    steps(driven, 5.0)
    # From 10 m/s at the plant's 3 m/s^2 no-command braking: 16.7 m, plus up to 2 m of actuator lag (0.2 s).
    assert idle.ego_state().velocity == 0.0
    assert 15.0 + 100.0 / 6.0 < idle.ego_state().pose.x < 15.0 + 100.0 / 6.0 + 2.0
    assert driven.ego_state().velocity > 12.0
    with pytest.raises(ValueError, match="finite"):
        driven.apply_command(math.nan, 0.0)


def test_route_corridor_and_faults():
    document = shipped_document("cut_in") | {"faults": [
        {"at": 1.0, "kind": "stop_ego_state", "until": 2.0},
        {"at": 1.5, "kind": "delay", "topic": "/env/objects", "delay": 0.3}]}
    world = world_from(document)
    route = world.route()
    assert route.lanelet_ids == (1001, 1003, 1005, 1007) and route.map_id == "test_track"
    assert (route.goal.x, route.stamp) == pytest.approx((350.0, 0.0))
    assert world.progress == pytest.approx(10.0)
    assert [f.kind for f in world.active_faults(0.5)] == []
    assert [f.kind for f in world.active_faults(1.6)] == ["stop_ego_state", "delay"]
    assert [(f.kind, f.topic, f.delay) for f in world.active_faults(30.0)] == [("delay", "/env/objects", 0.3)]


def test_a_run_ends_at_its_duration_with_a_json_summary():
    document = shipped_document("stopped_vehicle") | {"duration": 1.0}
    world = world_from(document)
    while not world.finished():
        world.step()
    assert world.time_ns == 1_000_000_000 and world.finish_reason() == "duration"
    summary = json.loads(json.dumps(world.summary(), allow_nan=False))
    assert summary["scenario"] == "stopped_vehicle" and summary["sim_time"] == 1.0
    assert summary["success"] is False and summary["failures"] == ["require_goal: got False, required True"]
    assert summary["metrics"]["steps"] == 51  # the initial state and 50 steps
    assert summary["missed_deadlines"] is None


# --------------------------------------------------------------------------- red lights and the goal


@pytest.mark.parametrize("state, violations", [("RED", 1), ("RED_YELLOW", 1), ("YELLOW", 0), ("GREEN", 0)])
def test_crossing_the_stop_line_of_a_route_light_at_red_is_a_violation(state, violations):
    document = shipped_document("red_light_stop_and_go")
    document["traffic_lights"] = [{"id": 5004, "phases": [{"state": state, "duration": 60.0}]}]
    world = world_from(document)
    world.apply_command(0.0, 0.0)  # 10 m/s straight on: the front bumper crosses x = 84 m after 6 s
    steps(world, 8.0)
    assert world.metrics.summary()["red_light_violations"] == violations
    times = world.metrics.red_light_violation_times
    assert times == ([pytest.approx(6.02, abs=0.021)] if violations else [])


def test_the_reference_driver_completes_the_lap_without_collision():
    world = World(load_shipped_scenario("test_track_lap"))
    driver = ReferenceDriver(world.corridor, world.vehicle)
    while not world.finished():
        if world.time_ns % 100_000_000 == 0:
            objects, lights = world.objects(), world.traffic_lights()
        world.apply_command(*driver.command(world.ego_state(), objects, lights))
        world.step()
    summary = world.summary()
    assert summary["finished"] == "goal" and summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
    assert summary["metrics"]["progress"] == pytest.approx(1304.15, abs=2.0)  # the whole loop
    assert 100.0 < summary["metrics"]["time_to_goal"] < 140.0


def test_bench_world_times_a_run_of_a_named_or_given_scenario():
    assert 0.0 < bench_world("stopped_vehicle") < 10.0
    short = dataclasses.replace(load_shipped_scenario("cut_in"), duration=0.5)
    assert 0.0 < bench_world(short) < 5.0


# --------------------------------------------------------------------------- determinism


def _drive(world: World, count: int) -> tuple[list, list]:
    ego, objects = [], []
    for k in range(count):
        world.apply_command(1.5 * math.sin(k / 37.0), 0.05 * math.sin(k / 53.0) if k % 90 else None)
        world.step()
        ego.append(world.ego_state())
        if k % 5 == 0:
            objects.append(world.objects())
    return ego, objects


def test_two_worlds_given_the_same_commands_are_identical():
    first, second = (World(load_shipped_scenario("unprotected_left_turn")) for _ in range(2))
    ego_a, objects_a = _drive(first, 400)
    ego_b, objects_b = _drive(second, 400)
    assert ego_a == ego_b and objects_a == objects_b  # exact: no tolerance
    assert first.summary() == second.summary()
    third = World(load_shipped_scenario("unprotected_left_turn"))
    third.apply_command(-1.0, 0.0)
    steps(third, 1.0)
    assert third.ego_state() != ego_a[49]  # the comparison can tell runs apart


def test_a_displaced_ego_is_moved_left_turned_and_never_made_faster_than_the_limit():
    world = World(load_shipped_scenario("urban_lane_following"))
    before = world.ego_state()
    limit = float(world.corridor.at(0.0).speed_limit[0])
    world.displace_ego(0.5, 0.1, 0.8)
    moved = world.ego_state()
    left = (-math.sin(before.pose.heading), math.cos(before.pose.heading))
    offset = (moved.pose.x - before.pose.x, moved.pose.y - before.pose.y)
    assert offset[0] * left[0] + offset[1] * left[1] == pytest.approx(0.5)
    assert moved.pose.heading == pytest.approx(before.pose.heading + 0.1)
    assert moved.velocity == pytest.approx(0.8 * before.velocity)
    world.displace_ego(0.0, 0.0, 100.0)  # far above the posted limit: held at it
    assert before.velocity < world.ego_state().velocity <= DISPLACED_SPEED_SHARE * limit + 1e-9


def test_an_ego_pushed_off_the_road_is_a_lane_departure_for_as_long_as_it_is_off():
    world = World(load_shipped_scenario("urban_lane_following"))
    assert world.on_drivable_lanes(world.ego_state()) and world.within_one_lane(world.ego_state())
    world.apply_command(0.0, 0.0)
    steps(world, 0.2)
    world.displace_ego(30.0, 0.0, 1.0)  # 30 m to the left: beyond any lane of the street
    assert not world.on_drivable_lanes(world.ego_state()) and not world.within_one_lane(world.ego_state())
    steps(world, 0.5)
    metrics = world.metrics.summary()
    assert metrics["lane_departures"] == 1
    # the displaced ego is sampled from the next step on; each sample off counts until the next
    assert metrics["lane_departure_time"] == pytest.approx(0.5 - world.step_ns * 1e-9)


def drive_with_reference_driver(world: World) -> dict:
    driver = ReferenceDriver(world.corridor, world.vehicle)
    while not world.finished():
        if world.time_ns % 100_000_000 == 0:
            objects, lights = world.objects(), world.traffic_lights()
        world.apply_command(*driver.command(world.ego_state(), objects, lights))
        world.step()
    return world.summary()["metrics"]


@pytest.mark.parametrize("with_traffic", [True, False])
def test_going_through_a_yield_line_ahead_of_a_car_with_priority_is_a_right_of_way_violation(with_traffic):
    # The stand-in reference driver does not yield: it crosses the line at 16.7 s, just ahead of car 1.
    scenario = load_shipped_scenario("yield_at_junction")
    metrics = drive_with_reference_driver(World(scenario if with_traffic else dataclasses.replace(scenario, agents=())))
    if not with_traffic:
        assert metrics["right_of_way_violations"] == 0 and metrics["right_of_way_violation_events"] == []
        return
    (event,) = metrics["right_of_way_violation_events"]
    assert metrics["right_of_way_violations"] == 1
    assert event["regulatory_element_id"] == 5001 and event["agent_id"] == 1
    assert 0.0 <= event["agent_arrival_s"] < 2.0 and 15.0 < event["time"] < 18.0
