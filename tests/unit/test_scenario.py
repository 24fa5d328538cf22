"""planning_sim.scenario: shipped scenarios validate; malformed files fail naming the field; the CLI."""

from __future__ import annotations

import copy
import re
import shutil

import pytest
import yaml

from hplan_cli.main import main
from planning_common.maps import shipped_map_path
from planning_common.scene import LightState, ObjectClass
from planning_sim.metrics import SuccessCriteria
from planning_sim.scenario import (DEFAULT_DATA_DIR, DEFAULT_SIZES, LaneFollowerBehaviour, PedestrianBehaviour, ProfileAxis,
                                   MissingDataError, ReplayBehaviour, ScenarioError, ScriptedBehaviour, load_scenario,
                                   data_dir, load_shipped_scenario, shipped_scenario_path, shipped_scenarios)
from planning_sim.stacks import stack
from planning_sim.suite import run_suite
from planning_sim.world import World

SHIPPED = ("cut_in", "follow_slower_lead", "karlsruhe_roundabout", "karlsruhe_signalised_junction",
           "karlsruhe_t_junction", "pedestrian_crosswalk", "red_light_end_of_yellow", "red_light_stop_and_go",
           "stopped_vehicle", "test_track_demo", "test_track_lap", "unprotected_left_turn", "urban_lane_following",
           "yield_at_junction")

#: Scenarios on the real Karlsruhe map (``map: {data: ...}``): skipped where ../shared/data is absent.
ON_REAL_MAPS = frozenset(name for name in SHIPPED if name.startswith("karlsruhe_"))

#: Scenarios allowed beyond 60 s of simulated time: a lap of the 1304 m test track, the demo with
#: two 30 km/h turns and the 500 m back straight, and the 300-420 m Karlsruhe routes through a
#: roundabout or a light take longer than that.
LONG_SCENARIOS = {"test_track_lap": 150.0, "test_track_demo": 120.0, "karlsruhe_roundabout": 120.0,
                  "karlsruhe_signalised_junction": 120.0, "karlsruhe_t_junction": 150.0}


def load_shipped_or_skip(name: str):
    try:
        return load_shipped_scenario(name)
    except MissingDataError as error:
        pytest.skip(str(error))

#: A minimal valid scenario on the test track, mutated by the malformed-file tests.
BASE = {
    "name": "base",
    "description": "a minimal scenario",
    "map": "test_track",
    "duration": 10.0,
    "ego": {"start": {"lanelet": 1001, "s": 10.0}, "goal": {"lanelet": 1003, "s": 50.0}},
}


def write(tmp_path, document, name="scenario.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def with_changes(**changes):
    document = copy.deepcopy(BASE)
    document.update(changes)
    return document


def error_of(tmp_path, document) -> str:
    path = write(tmp_path, document)
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: "), message  # the file comes first
    return message[len(f"{path}: "):]


# --------------------------------------------------------------------------- shipped


def test_the_shipped_set_is_complete():
    assert shipped_scenarios() == tuple(sorted(SHIPPED))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scenario_validates_and_builds_a_world(name):
    scenario = load_shipped_or_skip(name)
    assert scenario.name == name
    assert scenario.description and "\n" not in scenario.description
    assert scenario.duration <= LONG_SCENARIOS.get(name, 60.0)
    assert scenario.source == shipped_scenario_path(name)
    world = World(scenario)
    route = world.route()
    assert route.is_valid() and route.lanelet_ids == world.plan.lanelet_ids
    assert world.ego_state().pose.x == pytest.approx(scenario.ego.start.x)
    assert len(world.objects().objects) == sum(1 for a in world._agents if a.body is not None)


def test_shipped_scenarios_use_the_intended_features():
    demo = load_shipped_scenario("test_track_demo")
    assert demo.ego.start.y == pytest.approx(3.5)  # the left lane: the route needs a lane change
    assert World(demo).corridor.lane_changes
    challenger = demo.agents[0].behaviour
    assert isinstance(challenger, LaneFollowerBehaviour) and challenger.lanelet_ids[:3] == (1016, 1019, 1014)
    lap = World(load_shipped_scenario("test_track_lap"))
    assert lap.plan.length == pytest.approx(1304.15, abs=0.1) and lap.plan.lanelet_ids[0] == lap.plan.lanelet_ids[-1]
    red = load_shipped_scenario("red_light_stop_and_go").traffic_lights[0]
    assert (red.state_at(0.0), red.state_at(16.0), red.state_at(20.0)) == (LightState.RED, LightState.RED_YELLOW,
                                                                           LightState.GREEN)
    cut_in = load_shipped_scenario("cut_in").agents[0].behaviour
    assert isinstance(cut_in, ScriptedBehaviour) and cut_in.points is not None
    walker = load_shipped_scenario("pedestrian_crosswalk").agents[0]
    assert walker.object_class == ObjectClass.PEDESTRIAN and walker.behaviour.crosswalk_id == 1077


# --------------------------------------------------------------------------- the schema in detail


def test_defaults_and_resolved_fields(tmp_path):
    document = with_changes(
        agents=[
            {"id": 3, "type": "truck", "size": {"length": 12.0},
             "initial": {"lanelet": 1003, "s": 20.0, "velocity": 5.0},
             "behaviour": {"kind": "lane_follower", "route": [1003, 1005], "driver": {"v0": 10.0, "T": 1.2}}},
            {"id": 4, "type": "car",
             "behaviour": {"kind": "scripted", "path": {"points": [[0, 3.5], [100, 3.5]]},
                           "speed_profile": [{"s": 0, "v": 5}, {"s": 50, "v": 0}], "trigger": {"time": 2.5}}},
            {"id": 5, "type": "bicycle",
             "behaviour": {"kind": "replay", "track": [[0, 1, 2, 0, 3], [1, 4, 2, 0, 3]]}},
            {"id": 6, "type": "pedestrian",
             "behaviour": {"kind": "pedestrian", "from": [150, -5], "to": [150, 5],
                           "trigger": {"ego_within": 30, "appear": True}}},
        ],
        faults=[{"at": 1.0, "kind": "delay", "topic": "/env/objects", "delay": 0.2, "until": 3.0},
                {"at": 5.0, "kind": "nan_objects"}])
    scenario = load_scenario(write(tmp_path, document))
    assert scenario.seed == 0 and scenario.traffic_light_default == LightState.GREEN
    assert scenario.success == SuccessCriteria()
    assert scenario.ego.velocity == 0.0 and scenario.ego.goal_tolerance == 2.0
    assert scenario.ego.start.x == pytest.approx(10.0) and scenario.ego.start.heading == pytest.approx(0.0, abs=1e-6)
    truck, car, bicycle, walker = scenario.agents
    assert truck.size.length == 12.0 and truck.size.width == DEFAULT_SIZES[ObjectClass.TRUCK].width
    assert truck.behaviour.start_s == pytest.approx(20.0) and truck.behaviour.velocity == 5.0
    assert truck.behaviour.driver.T == 1.2 and truck.behaviour.driver.b == 2.0  # default
    assert car.behaviour.axis == ProfileAxis.DISTANCE and car.behaviour.trigger.time == 2.5
    assert isinstance(bicycle.behaviour, ReplayBehaviour) and bicycle.behaviour.samples[1].x == 4.0
    assert isinstance(walker.behaviour, PedestrianBehaviour) and walker.behaviour.trigger.appear
    assert walker.behaviour.speed == 1.4
    delay, nan = scenario.faults
    assert delay.active(1.0) and delay.active(2.99) and not delay.active(3.0) and not delay.active(0.5)
    assert nan.active(100.0) and nan.topic is None


def test_a_lane_follower_route_can_be_planned_to_a_goal(tmp_path):
    document = with_changes(agents=[{
        "id": 1, "type": "car", "initial": {"lanelet": 1012, "s": 10.0},
        "behaviour": {"kind": "lane_follower", "route": {"goal": {"lanelet": 1015, "s": 20.0}}}}])
    follower = load_scenario(write(tmp_path, document)).agents[0].behaviour
    assert follower.lanelet_ids == (1012, 1013, 1014, 1015)


def test_a_replay_track_can_come_from_a_csv_file(tmp_path):
    (tmp_path / "track.csv").write_text("# a recorded car\nt,x,y,heading,v\n0,10,0,0,5\n1.5,17.5,0,0,5\n")
    document = with_changes(agents=[{"id": 1, "type": "car", "behaviour": {"kind": "replay", "track": "track.csv"}}])
    samples = load_scenario(write(tmp_path, document)).agents[0].behaviour.samples
    assert [(p.t, p.x) for p in samples] == [(0.0, 10.0), (1.5, 17.5)]


def test_a_map_can_be_a_file_beside_the_scenario(tmp_path):
    (tmp_path / "maps").mkdir()
    shutil.copy(shipped_map_path("test_track"), tmp_path / "maps" / "track.osm")
    scenario = load_scenario(write(tmp_path, with_changes(map={"file": "maps/track.osm", "origin": [49.0, 8.4]})))
    assert scenario.map.path == tmp_path / "maps" / "track.osm" and scenario.map.name is None
    assert World(scenario).route().map_id == "track"  # a file's map id is its stem
    assert error_of(tmp_path, with_changes(map={"file": "maps/none.osm"})).startswith("map.file: no map file at ")


def test_a_map_can_come_from_the_data_folder(tmp_path, monkeypatch):
    data = tmp_path / "data"
    (data / "maps").mkdir(parents=True)
    shutil.copy(shipped_map_path("test_track"), data / "maps" / "track.osm")
    monkeypatch.setenv("HPLAN_DATA_DIR", str(data))
    assert data_dir() == data.resolve()
    scenario = load_scenario(write(tmp_path, with_changes(map={"data": "maps/track.osm", "origin": [49.0, 8.4]})))
    assert scenario.map.path == data / "maps" / "track.osm"
    assert World(scenario).route().map_id == "track"
    # Absent data is its own error (a suite skips the scenario with it), naming where it looked.
    path = write(tmp_path, with_changes(map={"data": "maps/absent.osm"}))
    with pytest.raises(MissingDataError, match=rf"{path}: map.data: no map file at {data}/maps/absent.osm: "
                                               r"the data folder \(HPLAN_DATA_DIR"):
        load_scenario(path)
    assert error_of(tmp_path, with_changes(map={"data": "maps/track.osm", "file": "x.osm"})) == \
        "map: expected a shipped map name, {file: ...} or {data: ...}"
    monkeypatch.delenv("HPLAN_DATA_DIR")
    assert data_dir() == DEFAULT_DATA_DIR


def test_the_suite_skips_a_scenario_whose_data_is_absent(tmp_path, monkeypatch):
    monkeypatch.setenv("HPLAN_DATA_DIR", str(tmp_path / "nowhere"))
    [run] = run_suite([stack("fallback")], scenarios=["karlsruhe_roundabout"])["runs"]
    assert run["results"] == [] and run["errors"] == []
    [skipped] = run["skipped"]
    assert skipped["scenario"] == "karlsruhe_roundabout"
    assert "map.data: no map file at" in skipped["reason"] and str(tmp_path / "nowhere") in skipped["reason"]



def test_the_suite_takes_scenario_files_and_folders_searched_recursively(tmp_path):
    from planning_sim.suite import scenario_files

    (tmp_path / "a" / "b").mkdir(parents=True)
    for name in ("a/b/scenario.yaml", "a/one.yaml", "single.yaml"):
        (tmp_path / name).write_text("name: x\n")
    (tmp_path / "a" / "b" / "notes.csv").write_text("t\n")
    assert scenario_files([tmp_path / "a", tmp_path / "single.yaml", tmp_path / "a" / "one.yaml"]) == [
        tmp_path / "a/b/scenario.yaml", tmp_path / "a/one.yaml", tmp_path / "single.yaml"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no scenario files"):
        scenario_files([tmp_path / "empty"])
    with pytest.raises(ValueError, match="no such file"):
        scenario_files([tmp_path / "absent"])
    # a file that is no scenario is skipped with the loader's reason, and the rest goes on
    [run] = run_suite([stack("fallback")], scenarios=[tmp_path / "single.yaml"])["runs"]
    assert run["results"] == [] and str(tmp_path / "single.yaml") in run["skipped"][0]["reason"]

# --------------------------------------------------------------------------- malformed files


def agent(behaviour, **fields):
    return {"id": 1, "type": "car", **fields, "behaviour": behaviour}


SCRIPTED = {"kind": "scripted", "path": {"lanelets": [1001, 1003]}, "speed_profile": [{"t": 0, "v": 5}]}


@pytest.mark.parametrize("document, expected", [
    # missing fields
    ({k: v for k, v in BASE.items() if k != "duration"}, "duration: required field is missing"),
    (with_changes(ego={"start": BASE["ego"]["start"]}), "ego.goal: required field is missing"),
    (with_changes(agents=[agent({"kind": "scripted", "path": {"lanelets": [1001]}})]),
     "agents[0].behaviour.speed_profile: required field is missing"),
    (with_changes(agents=[{"id": 1, "behaviour": SCRIPTED}]), "agents[0].type: required field is missing"),
    # wrong types and values
    (with_changes(duration="long"), "duration: expected a number, got 'long'"),
    (with_changes(duration=-1.0), "duration: must be positive, got -1"),
    (with_changes(seed=1.5), "seed: expected an integer, got 1.5"),
    (with_changes(agents=[agent({**SCRIPTED, "speed_profile": [{"t": 0, "v": 5}, {"t": 1, "v": "fast"}]})]),
     "agents[0].behaviour.speed_profile[1].v: expected a number, got 'fast'"),
    (with_changes(agents=[agent({**SCRIPTED, "speed_profile": [{"t": 0, "v": 5}, {"s": 1, "v": 5}]})]),
     "agents[0].behaviour.speed_profile[1]: every knot of a profile uses one axis"),
    (with_changes(agents=[agent({**SCRIPTED, "speed_profile": [{"t": 2, "v": 5}, {"t": 1, "v": 5}]})]),
     "agents[0].behaviour.speed_profile[1].t: 1 does not follow 2 (must increase)"),
    (with_changes(agents=[agent(SCRIPTED, type="spaceship")]), "agents[0].type: expected one of unknown, car, truck"),
    (with_changes(agents=[agent({**SCRIPTED, "kind": "teleport"})]), "agents[0].behaviour.kind: expected one of "),
    (with_changes(agents=[agent({"kind": "replay", "track": [[0, 1, 2, 0, 3], [1, 4, 2, 0]]})]),
     "agents[0].behaviour.track[1]: expected [t, x, y, heading, v]"),
    (with_changes(agents=[agent({"kind": "replay", "track": [[0, 1, 2, 0, 3], [1, 4, 2, 0, 3]]},
                                initial={"x": 1, "y": 2})]),
     "agents[0].initial: a replay agent starts at the start of its track; remove initial"),
    (with_changes(ego={**BASE["ego"], "speed": 3.0}), "ego.speed: unknown field; known here: start, goal,"),
    (with_changes(ego={**BASE["ego"], "start": {"x": 10.0, "y": 0.0}}),
     "ego.start.heading: required field is missing (or give lanelet and s)"),
    (with_changes(ego={**BASE["ego"], "start": {"lanelet": 1001, "s": 500.0}}),
     "ego.start.s: 500 is outside [0, 100]"),
    # unknown ids
    (with_changes(ego={**BASE["ego"], "goal": {"lanelet": 4242}}),
     "ego.goal.lanelet: no lanelet 4242 in map 'test_track'"),
    (with_changes(agents=[agent({**SCRIPTED, "path": {"lanelets": [1001, 9999]}})]),
     "agents[0].behaviour.path.lanelets[1]: no lanelet 9999 in map 'test_track'"),
    (with_changes(traffic_lights=[{"id": 5999, "phases": [{"state": "RED", "duration": 5}]}]),
     "traffic_lights[0].id: no regulatory element 5999 in map 'test_track'"),
    (with_changes(traffic_lights=[{"id": 5001, "phases": [{"state": "RED", "duration": 5}]}]),
     "traffic_lights[0].id: regulatory element 5001 is a right_of_way, not a traffic light"),
    (with_changes(map="mars"), "map: no shipped map 'mars'"),
    # semantic checks
    (with_changes(ego={**BASE["ego"], "goal": {"lanelet": 1018, "s": 10.0}}),
     "ego.goal: goal pose (250.00 m, 84.00 m, -90 deg) (lanelet 1018) is unreachable from start pose"),
    (with_changes(ego={**BASE["ego"], "start": {"x": 50.0, "y": 40.0, "heading": 0.0}}),
     "ego.start: start pose (50.00 m, 40.00 m, 0 deg) on map 'test_track' is off the map"),
    (with_changes(agents=[agent(SCRIPTED), agent(SCRIPTED)]),
     "agents[1]: duplicate agent id 1 (also at agents[0])"),
    (with_changes(agents=[agent({**SCRIPTED, "path": {"lanelets": [1001, 1005]}})]),
     "agents[0].behaviour.path.lanelets: lanelets 1001 -> 1005 in map 'test_track' are neither successors"),
    (with_changes(agents=[agent(SCRIPTED, initial={"x": 50.0, "y": 30.0})]),
     "agents[0].initial: (50.0, 30.0) is not on the agent's path: 30.0 m beside it"),
    (with_changes(traffic_lights=[]), None),  # an empty list is fine
    (with_changes(faults=[{"at": 1.0, "kind": "delay", "delay": 0.5}]),
     "faults[0].topic: required field is missing (a delay fault needs topic and delay)"),
    (with_changes(faults=[{"at": 3.0, "kind": "empty_route", "until": 2.0}]),
     "faults[0].until: must be after at = 3 s, got 2"),
    (with_changes(success={"require_goal": "yes"}), "success.require_goal: expected true or false, got 'yes'"),
])
def test_malformed_files_name_the_bad_field(tmp_path, document, expected):
    if expected is None:
        load_scenario(write(tmp_path, document))
        return
    assert error_of(tmp_path, document).startswith(expected)


@pytest.mark.parametrize("duration", [0, -2.0])
def test_light_phases_need_positive_durations(tmp_path, duration):
    urban = {**BASE, "map": "urban", "ego": {"start": {"lanelet": 1003, "s": 10.0}, "goal": {"lanelet": 1005, "s": 40.0}}}
    urban["traffic_lights"] = [{"id": 5004, "phases": [{"state": "GREEN", "duration": 5}, {"state": "RED",
                                                                                            "duration": duration}]}]
    assert error_of(tmp_path, urban) == f"traffic_lights[0].phases[1].duration: must be positive, got {duration:g}"


def test_a_crosswalk_must_be_a_crosswalk(tmp_path):
    urban = {**BASE, "map": "urban", "ego": {"start": {"lanelet": 1003, "s": 10.0}, "goal": {"lanelet": 1005, "s": 40.0}},
             "agents": [agent({"kind": "pedestrian", "crosswalk": 1003}, type="pedestrian")]}
    assert error_of(tmp_path, urban) == "agents[0].behaviour.crosswalk: lanelet 1003 is a road lanelet, not a crosswalk"


def test_a_bad_csv_track_names_the_file_and_line(tmp_path):
    (tmp_path / "track.csv").write_text("0,10,0,0,5\n1,oops,0,0,5\n")
    document = with_changes(agents=[agent({"kind": "replay", "track": "track.csv"})])
    assert error_of(tmp_path, document).startswith("agents[0].behaviour.track (track.csv line 2): expected five numbers")


def test_yaml_that_does_not_parse_is_reported(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(ScenarioError, match=re.escape(f"{path}: not valid YAML")):
        load_scenario(path)


# --------------------------------------------------------------------------- hplan scenario


def test_check_prints_ok_for_each_valid_file(capsys):
    paths = [str(shipped_scenario_path(n)) for n in ("cut_in", "stopped_vehicle")]
    assert main(["scenario", "check", *paths]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("OK") for line in lines)


def test_check_prints_the_error_and_exits_1_when_any_file_is_invalid(tmp_path, capsys):
    bad = write(tmp_path, with_changes(duration="long"))
    assert main(["scenario", "check", str(shipped_scenario_path("cut_in")), str(bad)]) == 1
    captured = capsys.readouterr()
    assert f"INVALID {bad}: duration: expected a number, got 'long'" in captured.out
    assert captured.err.strip() == "hplan: error: 1 of 2 scenario file(s) invalid"


@pytest.mark.parametrize("argv", [["scenario", "check"], ["scenario", "check", "/no/such/file.yaml"]])
def test_check_without_a_usable_file_is_a_usage_error(argv, capsys):
    assert main(argv) == 2
    assert "error:" in capsys.readouterr().err


def test_list_shows_every_shipped_scenario_with_its_description(capsys):
    assert main(["scenario", "list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(SHIPPED)
    assert all(load_shipped_scenario(line.split()[0]).description in line for line in lines)

