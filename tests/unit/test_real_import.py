"""Real logs become normalised logs, Lanelet2 maps and scenarios (``hplan data import``).

The restricted unpickler, the log store and the lane-graph conversion are tested on small
crafted inputs; the importers on the shared real files (skipped with the reason where
``../shared/data`` is absent), imported once per module.
"""

from __future__ import annotations

import math
import os
import pickle
import shutil

import numpy as np
import pytest

from planning_common.maps.hdmap import HDMap
from planning_common.scene import ObjectClass
from planning_learning.coverage import route_coverage
from planning_learning.driving_log import DrivingLog, LogFormatError, Track, load_log, save_log
from planning_learning.lane_graph import LaneGraph, LaneSegment, write_lanelet2
from planning_learning.real_import import COVERAGE_TARGET, discover, import_all
from planning_learning.safe_pickle import UnsafePickleError, load_restricted
from planning_sim.scenario import load_scenario

REAL = "real"


class _RunsACommand:
    """What a tampered data file would hold: unpickling it calls os.system."""

    def __reduce__(self):
        return os.system, ("echo tampered > /dev/null",)


# --------------------------------------------------------------------------- restricted unpickler


def test_plain_data_and_numpy_arrays_load(tmp_path):
    data = {"ts": np.arange(3) * 0.1, "ids": ["a", "b"], "nested": {"valid": np.ones((2, 1), bool)},
            "tags": {1, 2}, "pair": (1.5, None)}
    path = tmp_path / "plain.pkl"
    path.write_bytes(pickle.dumps(data, protocol=4))
    loaded = load_restricted(path)
    assert np.array_equal(loaded["ts"], data["ts"]) and loaded["tags"] == {1, 2} and loaded["pair"] == (1.5, None)
    assert loaded["nested"]["valid"].dtype == bool


@pytest.mark.parametrize("payload", [_RunsACommand(), {"map": [_RunsACommand()]}, pickle.loads])
def test_a_pickle_that_names_anything_else_is_refused_with_the_file_and_the_name(tmp_path, payload):
    path = tmp_path / "tampered.pkl"
    path.write_bytes(pickle.dumps(payload, protocol=4))
    with pytest.raises(UnsafePickleError) as refused:
        load_restricted(path)
    assert str(path) in str(refused.value)
    assert ("posix.system" in str(refused.value) or "os.system" in str(refused.value)
            or "_pickle.loads" in str(refused.value))


def test_a_truncated_pickle_is_a_clear_error(tmp_path):
    path = tmp_path / "cut.pkl"
    path.write_bytes(pickle.dumps({"a": np.zeros(100)}, protocol=4)[:60])
    with pytest.raises(ValueError, match="not a readable pickle"):
        load_restricted(path)


# --------------------------------------------------------------------------- the log store


def _track(track_id: str, n: int = 5, object_class=ObjectClass.CAR) -> Track:
    t = np.arange(n) * 0.1
    return Track(track_id, object_class, 4.5, 1.8, 1.5, t, 2.0 * t, np.zeros(n), np.zeros(n), np.full(n, 2.0),
                 np.zeros(n))


def test_a_saved_log_loads_back_exactly(tmp_path):
    log = DrivingLog("av2/sensor_logs", "abc", "av2_sensor", "/src/abc", _track("ego"),
                     (_track("p1", 3, ObjectClass.PEDESTRIAN), _track("c2", 7)), origin_offset=(10.5, -3.0),
                     city="PIT", notes=("a note",))
    back = load_log(save_log(log, tmp_path / "log"))
    assert (back.uid, back.city, back.notes, back.origin_offset) == ("av2/sensor_logs/abc", "PIT", ("a note",),
                                                                    (10.5, -3.0))
    for a, b in zip((log.ego, *log.agents), (back.ego, *back.agents)):
        assert (a.id, a.object_class, a.length) == (b.id, b.object_class, b.length)
        assert all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("t", "x", "y", "heading", "vx", "vy"))


def test_a_damaged_log_is_a_clear_error(tmp_path):
    folder = save_log(DrivingLog("d", "x", "scenarionet", "/s", _track("ego"), ()), tmp_path / "log")
    data = (folder / "log.npz").read_bytes()
    (folder / "log.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(LogFormatError, match="unreadable log"):
        load_log(folder)


def test_a_track_whose_time_does_not_increase_is_refused():
    with pytest.raises(LogFormatError, match="do not increase"):
        Track("a", ObjectClass.CAR, 4, 2, 1.5, np.array([0.0, 0.1, 0.1]), *(np.zeros(3),) * 5)


# --------------------------------------------------------------------------- lane graph -> Lanelet2


def _straight_lane(key: str, x0: float, x1: float, y: float, **kw) -> LaneSegment:
    xs = np.linspace(x0, x1, 6)
    return LaneSegment(key, np.column_stack((xs, np.full(6, y + 1.75))), np.column_stack((xs, np.full(6, y - 1.75))),
                       **kw)


def _two_by_two(successors: bool = True, neighbours: bool = True) -> LaneGraph:
    """Two lanes side by side, each followed by another; the second pair starts 0.3 m off."""
    graph = LaneGraph()
    graph.lanes["a"] = _straight_lane("a", 0, 50, 0, left_mark="DASHED_WHITE",
                                      successors=("b",) if successors else (),
                                      left_neighbour="c" if neighbours else None)
    graph.lanes["b"] = _straight_lane("b", 50.3, 100, 0, predecessors=("a",))
    graph.lanes["c"] = _straight_lane("c", 0, 50, 3.5, right_mark="DASHED_WHITE",
                                      right_neighbour="a" if neighbours else None)
    return graph


def test_declared_successors_and_neighbours_become_lanelet2_topology(tmp_path):
    ids = write_lanelet2(_two_by_two(), tmp_path / "map.osm").lanelets
    hdmap = HDMap.load(tmp_path / "map.osm")
    assert hdmap.routing_errors() == []
    layer, graph = hdmap.lanelet_map.laneletLayer, hdmap.routing_graph
    assert [int(ll.id) for ll in graph.following(layer[ids["a"]])] == [ids["b"]]
    assert graph.left(layer[ids["a"]]) is not None and int(graph.left(layer[ids["a"]]).id) == ids["c"]
    assert layer[ids["a"]].leftBound.id == layer[ids["c"]].rightBound.id  # one shared line string
    assert hdmap.lane(ids["a"]).speed_limit == pytest.approx(50 / 3.6)  # no limit in the source: the default


def test_coverage_follows_the_topology_and_a_broken_map_covers_only_a_part(tmp_path):
    n = 90
    t = np.arange(n) * 0.1
    x = np.linspace(2.0, 95.0, n)
    y = np.where(x < 30.0, 3.5, np.where(x < 40.0, 3.5 - 3.5 * (x - 30.0) / 10.0, 0.0))  # c -> a -> b
    ego = Track("ego", ObjectClass.CAR, 4.5, 1.8, 1.5, t, x, y, np.arctan2(np.gradient(y), np.gradient(x)),
                np.gradient(x, t), np.gradient(y, t))
    write_lanelet2(_two_by_two(), tmp_path / "good.osm")
    write_lanelet2(_two_by_two(successors=False), tmp_path / "broken.osm")
    good = route_coverage(HDMap.load(tmp_path / "good.osm"), ego)
    assert good.share == 1.0 and good.breaks == ()
    broken = route_coverage(HDMap.load(tmp_path / "broken.osm"), ego)
    assert broken.share < 0.6 and broken.breaks and "not reachable" in broken.breaks[0][1]


def test_a_map_id_file_beside_the_map_names_it(tmp_path):
    write_lanelet2(_two_by_two(), tmp_path / "map.osm")
    assert HDMap.load(tmp_path / "map.osm").map_id == "map"
    (tmp_path / "map.map_id").write_text("av2/sensor_logs/abc\n")
    assert HDMap.load(tmp_path / "map.osm").map_id == "av2/sensor_logs/abc"


# --------------------------------------------------------------------------- traffic lights (ScenarioNet)


def _scenarionet_with_a_light(states: list) -> dict:
    """A crafted ScenarioNet scenario: the ego drives 40 m along lane 1 into lane 2; a light on lane 1
    (stop point 55 m along it) with the per-frame ``states``; a second one on a lane the map lacks."""
    ts = np.arange(len(states)) * 0.1
    x = 5.0 + 8.0 * ts
    ego = {"type": "VEHICLE", "metadata": {"type": "vehicle.car"},
           "state": {"position": np.column_stack((x, np.zeros_like(x), np.zeros_like(x))),
                     "heading": np.zeros_like(x), "velocity": np.column_stack((np.full_like(x, 8.0), np.zeros_like(x))),
                     "valid": np.ones_like(x, dtype=bool), "length": np.full_like(x, 4.5),
                     "width": np.full_like(x, 1.8), "height": np.full_like(x, 1.5)}}

    def lane(x0: float, x1: float) -> dict:
        xs = np.linspace(x0, x1, 12)
        return {"type": "LANE_SURFACE_STREET", "polyline": np.column_stack((xs, np.zeros_like(xs), np.zeros_like(xs)))}

    return {"metadata": {"ts": ts, "sdc_id": "ego", "scenario_id": "crafted-light"},
            "tracks": {"ego": ego}, "map_features": {"1": lane(0.0, 60.0), "2": lane(60.0, 260.0)},
            "dynamic_map_states": {
                "7": {"type": "TRAFFIC_LIGHT", "lane": "1", "stop_point": np.array([55.0, 0.4, 0.0]),
                      "state": {"object_state": states}},
                "8": {"type": "TRAFFIC_LIGHT", "lane": "99", "stop_point": np.array([10.0, 0.0, 0.0]),
                      "state": {"object_state": ["LANE_STATE_GO"] * len(states)}}}}


def test_a_scenarionet_light_becomes_a_regulatory_element_its_states_and_a_replayed_program(tmp_path):
    from planning_common.maps.regulatory import TrafficLightRule
    from planning_common.scene import LightState
    from planning_sim.world import World

    states = [None] * 5 + ["LANE_STATE_GO"] * 15 + ["LANE_STATE_CAUTION"] * 10 + ["TRAFFIC_LIGHT_RED"] * 15 \
        + ["LANE_STATE_SOMETHING_NEW"] * 5
    src = tmp_path / "src" / "waymo_like"
    src.mkdir(parents=True)
    with (src / "crafted.pkl").open("wb") as stream:
        pickle.dump(_scenarionet_with_a_light(states), stream)
    report = import_all(tmp_path / "src", tmp_path / "out", echo=lambda _: None)
    (entry,) = report["logs"]
    assert entry["lights"] == 1 and entry["lights_off_map"] == 1  # lane 99 is not in the map
    assert entry["unknown_light_states"] == ["LANE_STATE_SOMETHING_NEW"]

    folder = tmp_path / "out" / "waymo_like" / "crafted-light"
    hdmap = HDMap.load(folder / "map.osm")
    (rule,) = hdmap.regulatory_elements(TrafficLightRule)
    lane_1 = next(ll for ll in hdmap.lanelet_ids() if hdmap.lane(ll).length < 70.0)
    line = hdmap.stop_line(rule.id, lane_1)
    assert line is not None  # stops lane 1, across it, where the stop point lies along it (recentred by -5 m)
    np.testing.assert_allclose(line[:, 0], 50.0, atol=1e-6)
    assert abs(line[0, 1] - line[1, 1]) == pytest.approx(3.5)

    log = load_log(folder)
    assert [series.id for series in log.lights] == [str(rule.id)]
    assert log.lights_at(0.2) == {rule.id: LightState.UNKNOWN}
    assert log.lights_at(1.0) == {rule.id: LightState.GREEN}
    assert log.lights_at(2.55) == {rule.id: LightState.YELLOW}
    assert log.lights_at(3.5) == {rule.id: LightState.RED}
    assert log.lights_at(4.6) == {rule.id: LightState.UNKNOWN}  # a name the table does not know

    world = World(load_scenario(folder / "scenario.yaml"))  # replayed: unknown stretches hold the known state
    seen = {}
    while world.time < 4.9:
        seen[round(world.time, 2)] = {light.regulatory_element_id: light.state
                                      for light in world.traffic_lights().lights}[rule.id]
        world.step()
    assert seen[0.0] == seen[1.9] == LightState.GREEN
    assert seen[2.0] == seen[2.9] == LightState.YELLOW
    assert seen[3.0] == seen[4.8] == LightState.RED


def test_a_scenarionet_light_without_a_stop_point_is_a_clear_error(tmp_path):
    scenario = _scenarionet_with_a_light(["LANE_STATE_GO"] * 20)
    scenario["dynamic_map_states"]["7"]["stop_point"] = np.array([np.nan])
    src = tmp_path / "src"
    src.mkdir()
    with (src / "bad.pkl").open("wb") as stream:
        pickle.dump(scenario, stream)
    report = import_all(src, tmp_path / "out", echo=lambda _: None)
    assert report["imported"] == 0
    assert "traffic light 7 has no usable stop_point" in report["skipped_sources"][0]["reason"]


# --------------------------------------------------------------------------- the shared real files


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    from tests.conftest import SHARED_DATA

    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent (it is not shipped with the project)")
    out = tmp_path_factory.mktemp("imported")
    return import_all(SHARED_DATA / REAL, out, echo=lambda _: None), out


def test_every_shared_log_is_found_with_its_domain(shared_data):
    found = discover(shared_data / REAL)
    domains = sorted({s.domain for s in found})
    assert domains == ["av2/forecasting", "av2/sensor_logs", "nuscenes_mini"]
    assert len(found) == 12


def test_every_shared_log_imports_with_the_route_coverage_the_issue_asks(imported):
    report, _ = imported
    assert report["imported"] == 12 and report["skipped"] == 0
    by_domain = {}
    for entry in report["logs"]:
        by_domain.setdefault(entry["uid"].rsplit("/", 1)[0], []).append(entry["coverage"]["share"])
        assert entry["routing_errors"] == []
        below = entry["coverage"]["share"] < COVERAGE_TARGET
        assert below == (entry["uid"] in report["below_coverage_target"])
        assert not below or entry["coverage"]["breaks"]  # a log below target names where its route breaks
    assert all(share >= COVERAGE_TARGET for d in ("av2/sensor_logs", "av2/forecasting") for share in by_domain[d])
    assert sum(share >= COVERAGE_TARGET for share in by_domain["nuscenes_mini"]) >= 5


def test_imported_maps_have_unique_ids_and_scenarios_that_load(imported):
    report, _ = imported
    ids = set()
    for entry in report["logs"]:
        scenario = load_scenario(entry["scenario"])
        hdmap = HDMap.load(scenario.map.path)
        assert hdmap.map_id == entry["uid"]
        ids.add(hdmap.map_id)
        assert scenario.duration == pytest.approx(entry["duration"], abs=0.01)
        assert len(scenario.agents) == entry["agents"]
        assert all(a.behaviour.__class__.__name__ == "ReplayBehaviour" for a in scenario.agents)
    assert len(ids) == 12


def test_the_ego_is_at_the_rear_axle_with_a_sane_box_and_consistent_motion(imported):
    report, out = imported
    checked = 0
    for entry in report["logs"]:
        log = load_log(entry["folder"])
        ego = log.ego
        assert ego.x[0] == 0.0 and ego.y[0] == 0.0  # re-centred at its first position
        assert 3.5 < ego.length < 5.5 and 1.5 < ego.width < 2.2, entry["uid"]  # nuScenes' swapped box put right
        moving = ego.speed[:-1] > 2.0
        if np.count_nonzero(moving) < 10:
            continue  # an ego that hardly moves: its heading is not its direction of motion
        checked += 1
        direction = np.arctan2(np.diff(ego.y), np.diff(ego.x))[moving]
        error = np.abs((direction - ego.heading[:-1][moving] + math.pi) % (2 * math.pi) - math.pi)
        assert np.median(error) < 0.05, entry["uid"]  # the heading is the direction it drives
    assert checked >= 10
    assert any("swapped" in note for e in report["logs"] if e["format"] == "scenarionet" for note in e["notes"])


def test_the_goal_lies_beyond_where_the_recording_ends(imported):
    report, _ = imported
    for entry in report["logs"]:
        scenario = load_scenario(entry["scenario"])
        log = load_log(entry["folder"])
        end = np.array([log.ego.x[-1], log.ego.y[-1]])
        goal = np.array([scenario.ego.goal.x, scenario.ego.goal.y])
        driven = float(np.sum(np.hypot(np.diff(log.ego.x), np.diff(log.ego.y))))
        route = HDMap.load(scenario.map.path).plan_route(scenario.ego.start, scenario.ego.goal)
        # never where the human stopped: well past it along the lanes, or at the end of the map
        assert route.length > driven + 20.0 or np.linalg.norm(goal - end) > 20.0, entry["uid"]


def test_unreadable_sources_are_skipped_with_the_file_and_the_reason(shared_data, tmp_path):
    src = tmp_path / "src"
    sensor = next((shared_data / REAL / "av2" / "sensor_logs").iterdir())
    forecasting = next((shared_data / REAL / "av2" / "forecasting").iterdir())
    scene = sorted((shared_data / REAL / "nuscenes_mini").glob("*.pkl"))[-1]
    shutil.copytree(sensor, src / "av2" / "sensor_logs" / sensor.name)
    shutil.copytree(forecasting, src / "av2" / "forecasting" / forecasting.name)
    (src / "nuscenes_mini").mkdir(parents=True)
    shutil.copy(scene, src / "nuscenes_mini" / scene.name)
    feather = src / "av2" / "sensor_logs" / sensor.name / "city_SE3_egovehicle.feather"
    feather.write_bytes(feather.read_bytes()[:5000])  # truncated
    parquet = next((src / "av2" / "forecasting" / forecasting.name).glob("scenario_*.parquet"))
    parquet.write_bytes(parquet.read_bytes()[:3000])
    (src / "nuscenes_mini" / "sd_tampered.pkl").write_bytes(pickle.dumps({"metadata": _RunsACommand()}))
    report = import_all(src, tmp_path / "out", echo=lambda _: None)
    reasons = {entry["source"]: entry["reason"] for entry in report["skipped_sources"]}
    assert report["imported"] == 1 and len(reasons) == 3  # the good pickle still imports
    assert any(str(feather) in r and "unreadable" in r for r in reasons.values())
    assert any(str(parquet) in r and "unreadable" in r for r in reasons.values())
    assert any("sd_tampered.pkl" in r and "refuses to load" in r for r in reasons.values())


def test_an_imported_log_becomes_an_environment_model_bag(imported, tmp_path):
    from rclpy.serialization import deserialize_message

    from planning_common.recording.reader import BagReader
    from planning_common.ros.conversions import ego_state_from_msg, object_list_from_msg, route_from_msg
    from planning_common.ros.qos import message_class
    from planning_learning.to_bag import write_env_bag

    report, _ = imported
    entry = next(e for e in report["logs"] if e["format"] == "av2_forecasting")
    log = load_log(entry["folder"])
    bag = write_env_bag(entry["folder"], tmp_path / "env")
    with BagReader(bag) as reader:
        messages = list(reader.messages())
    by_topic = {}
    for m in messages:
        by_topic.setdefault(m.topic, []).append(deserialize_message(m.data, message_class(m.msg_type)))
    frames = len(log.ego.t)
    assert {t: len(v) for t, v in by_topic.items()} == {"/env/route": 1, "/clock": frames, "/env/ego_state": frames,
                                                        "/env/objects": frames, "/env/traffic_lights": frames}
    first = ego_state_from_msg(by_topic["/env/ego_state"][0])
    assert (first.pose.x, first.pose.y, first.velocity) == pytest.approx((0.0, 0.0, float(log.ego.speed[0])), abs=1e-6)
    route = route_from_msg(by_topic["/env/route"][0])
    assert route.map_id == entry["uid"] and route.lanelet_ids
    seen = {o.id for msg in by_topic["/env/objects"] for o in object_list_from_msg(msg).objects}
    assert seen == set(range(1, len(log.agents) + 1))  # every agent, under its scenario id
    # and the bag imports back as the same drive on the same map (hplan data import of a bag)
    again = import_all(bag, tmp_path / "again", echo=lambda _: None)
    back = load_log(again["logs"][0]["folder"])
    assert again["logs"][0]["map_id"] == entry["uid"] and again["logs"][0]["coverage"]["share"] >= COVERAGE_TARGET
    assert np.allclose(back.ego.x, log.ego.x, atol=1e-6) and np.allclose(back.ego.y, log.ego.y, atol=1e-6)
    assert len(back.agents) == len(seen)
