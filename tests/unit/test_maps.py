"""Unit tests for planning_common.maps: loading, lanes, routing, regulatory elements,
corridors and the generated maps, against hand-computed values.

Geometry of the shipped maps (see planning_common/maps/builder.py): the test track's
main straight runs along y = 0 from x = 0 to 500 m with a passing lane at y = 3.5 m,
turns of 50 m radius, the back straight along y = 100 m westwards, and the crossing
road from the north at x = 250 m. The urban grid has junctions at x = 0, 100, 200 m
and y = 0, 100 m; the boulevard (x = 100 m) carries its lanes at x = 100 +- 3.5 m.
"""

import math
import subprocess
import sys
from pathlib import Path

import lanelet2
import numpy as np
import pytest
import yaml
from lanelet2.core import AttributeMap, Lanelet, LineString3d, Point3d, createMapFromLanelets

from planning_common.geometry import polyline_curvature, project_point
from planning_common.maps import (
    SHIPPED_MAPS,
    AllWayStopRule,
    HDMap,
    MapLoadError,
    OffMapError,
    RightOfWayRule,
    StopKind,
    TrafficLightRule,
    UnreachableGoalError,
    orient_path,
    shipped_maps_dir,
)
from planning_common.maps._polyline import midline, project_points
from planning_common.maps.builder import METADATA_FILE, build_all
from planning_common.scene import Pose2D, Route

PROJECT_ROOT = Path(__file__).resolve().parents[2]
KARLSRUHE = PROJECT_ROOT.parent / "shared" / "data" / "maps" / "lanelet2_example" / "mapping_example.osm"

KMH_50 = 50 / 3.6
KMH_30 = 30 / 3.6
HALF = 1.75  # m, half a 3.5 m lane
LOOP = 1000.0 + 2 * math.pi * 50.0  # m, centre line of the test-track loop
EAST, NORTH, WEST, SOUTH = 0.0, math.pi / 2, math.pi, -math.pi / 2

# Ids from maps.yaml, spelled out so that a renumbering fails loudly here.
STRAIGHT_RIGHT = (1001, 1003, 1005, 1007, 1009)
STRAIGHT_LEFT = (1002, 1004, 1006, 1008, 1010)
EAST_TURN, BACK_APPROACH, BACK_JUNCTION, BACK_EXIT, WEST_TURN = 1011, 1012, 1013, 1014, 1015
CROSSING_APPROACH, CROSSING_JUNCTION, CROSSING_EXIT, CROSSING_RIGHT_TURN = 1016, 1017, 1018, 1019
TRACK_RIGHT_OF_WAY = 5001


@pytest.fixture(scope="module")
def fresh_build(tmp_path_factory):
    """The maps built by this checkout's builder, once for the module."""
    out = tmp_path_factory.mktemp("maps")
    return out, build_all(out)


@pytest.fixture(scope="module")
def track():
    return HDMap.load_shipped("test_track")


@pytest.fixture(scope="module")
def urban():
    return HDMap.load_shipped("urban")


@pytest.fixture(scope="module")
def karlsruhe():
    if not KARLSRUHE.is_file():
        pytest.skip(f"Lanelet2 example map not present at {KARLSRUHE} (shared data not checked out)")
    return HDMap.load(KARLSRUHE, origin=(49.0, 8.4))


@pytest.fixture(scope="module")
def urban_ids():
    return yaml.safe_load((shipped_maps_dir() / METADATA_FILE).read_text())["urban"]["ids"]


def centre_pose(hdmap, lanelet_id):
    """A pose in the middle of a lanelet's centerline, facing along it."""
    c = hdmap.lane(lanelet_id).centerline
    i = min(len(c) // 2, len(c) - 2)
    d = c[i + 1] - c[i]
    p = (c[i] + c[i + 1]) / 2
    return Pose2D(float(p[0]), float(p[1]), math.atan2(d[1], d[0]))


# --------------------------------------------------------------------------- polyline helpers


def test_project_points_agrees_with_geometry_project_point():
    polyline = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [20.0, 15.0]])
    rng = np.random.default_rng(3)
    points = rng.uniform(-8.0, 28.0, size=(200, 2))  # many beyond either end
    result = project_points(points, polyline)
    for p, s, lat in zip(points, result.s, result.lateral):
        expected = project_point(p, polyline)
        assert s == pytest.approx(expected.s, abs=1e-9)
        assert lat == pytest.approx(expected.lateral, abs=1e-9)


def test_midline_of_arcs_sampled_differently_is_the_centre_arc():
    inner_angles, outer_angles = np.linspace(0, math.pi / 2, 7), np.linspace(0, math.pi / 2, 23)
    inner = 8.25 * np.column_stack((np.cos(inner_angles), np.sin(inner_angles)))
    outer = 11.75 * np.column_stack((np.cos(outer_angles), np.sin(outer_angles)))
    centre = midline(outer, inner)
    np.testing.assert_allclose(np.hypot(*centre.T), 10.0, atol=0.06)  # chord sag of the 7-point inner arc
    assert len(centre) == 23 + 7 - 3  # a vertex wherever either has one; 0, 1/2 and 1 are shared


# --------------------------------------------------------------------------- shipped maps


def test_generated_maps_are_deterministic_and_committed_up_to_date(fresh_build, tmp_path):
    out, paths = fresh_build
    assert [p.name for p in paths] == ["test_track.osm", "urban.osm", METADATA_FILE]
    again = build_all(tmp_path)
    for first, second in zip(paths, again):
        assert first.read_bytes() == second.read_bytes(), f"{first.name} differs between two builds"
        committed = shipped_maps_dir() / first.name
        assert committed.read_bytes() == first.read_bytes(), (
            f"{committed} is stale: regenerate with `python tools/build_maps.py` (hplan maps build)")


def test_build_script_writes_the_maps(tmp_path):
    result = subprocess.run([sys.executable, str(PROJECT_ROOT / "tools" / "build_maps.py"), "--output", str(tmp_path)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "urban.osm: 120 lanelets, 17 regulatory elements" in result.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == [METADATA_FILE, "test_track.osm", "urban.osm"]


@pytest.mark.parametrize("name, lanelets, regulatory_elements", [("test_track", 19, 1), ("urban", 120, 17)])
def test_shipped_maps_load_with_a_sound_routing_graph(name, lanelets, regulatory_elements):
    assert name in SHIPPED_MAPS
    hdmap = HDMap.load_shipped(name)
    assert hdmap.map_id == name
    assert len(hdmap.lanelet_ids()) == lanelets
    assert len(hdmap.regulatory_elements()) == regulatory_elements
    assert hdmap.routing_errors() == []
    drivable = [hdmap.lane(i) for i in hdmap.lanelet_ids() if hdmap.lane(i).drivable]
    for lane in drivable:
        assert lane.width == pytest.approx(3.5, abs=0.01), lane.attributes["name"]
        # Junction turns are the tightest curves: a 5 m radius is the least a car turns on.
        assert np.max(np.abs(polyline_curvature(lane.centerline))) < 1 / 5.0, lane.attributes["name"]


def test_load_errors_are_clear(tmp_path):
    with pytest.raises(FileNotFoundError, match="no map file"):
        HDMap.load(tmp_path / "missing.osm")
    broken = tmp_path / "broken.osm"
    broken.write_text("<osm version='0.6'><way id='1'><nd ref='99'/></way></osm>")
    with pytest.raises(MapLoadError, match="broken.osm"):
        HDMap.load(broken)


# --------------------------------------------------------------------------- test track: lanes


def test_track_lanes_topology_speed_limits_and_boundaries(track):
    for i, (right, left) in enumerate(zip(STRAIGHT_RIGHT, STRAIGHT_LEFT)):
        lane = track.lane(right)
        assert lane.subtype == "road"
        assert lane.length == pytest.approx(100.0, abs=1e-6)
        np.testing.assert_allclose(lane.centerline[[0, -1]], [[100.0 * i, 0.0], [100.0 * (i + 1), 0.0]], atol=1e-6)
        assert lane.speed_limit == pytest.approx(KMH_50)  # 13.89 m/s
        assert (lane.left.type, lane.left.subtype, lane.left.crossable) == ("line_thin", "dashed", True)
        assert (lane.right.type, lane.right.crossable) == ("road_border", False)
        assert track.left_neighbour(right) == left and track.right_neighbour(left) == right
        assert track.lane(left).left.crossable is False and track.lane(left).right.crossable is True
        # The dashed line is one line string, seen from both sides.
        assert track.lane(left).right.id == lane.left.id
    assert track.successors(STRAIGHT_RIGHT[-1]) == (EAST_TURN,)
    assert track.successors(STRAIGHT_LEFT[-1]) == ()  # the passing lane ends: change back before x = 500 m
    assert track.predecessors(STRAIGHT_RIGHT[0]) == (WEST_TURN,)
    assert track.speed_limit(EAST_TURN) == pytest.approx(KMH_30)
    assert track.lane(EAST_TURN).length == pytest.approx(math.pi * 50.0, rel=1e-4)
    assert sorted(track.successors(CROSSING_APPROACH)) == [CROSSING_JUNCTION, CROSSING_RIGHT_TURN]
    assert sorted(track.predecessors(BACK_EXIT)) == [BACK_JUNCTION, CROSSING_RIGHT_TURN]
    assert track.conflicting(BACK_JUNCTION) == (CROSSING_JUNCTION, CROSSING_RIGHT_TURN)


def test_track_yield_junction_loop_lane_gives_way_to_the_road_from_the_right(track):
    (rule,) = track.regulatory_elements_of(BACK_APPROACH)
    assert isinstance(rule, RightOfWayRule) and rule.id == TRACK_RIGHT_OF_WAY
    assert track.regulatory_elements(RightOfWayRule) == (rule,)
    assert rule.must_yield(BACK_APPROACH) and not rule.has_right_of_way(BACK_APPROACH)
    assert rule.has_right_of_way(CROSSING_APPROACH) and not rule.must_yield(CROSSING_APPROACH)
    assert track.regulatory_elements_of(CROSSING_APPROACH) == (rule,)
    # The yield line closes the loop's approach, 6 m east of the crossing road's axis;
    # westbound, the lane's left is south.
    np.testing.assert_allclose(rule.stop_line, [[256.0, 98.25], [256.0, 101.75]], atol=1e-6)
    np.testing.assert_allclose(track.stop_line(rule.id, BACK_APPROACH), rule.stop_line)
    assert track.stop_line(rule.id, CROSSING_APPROACH) is None  # it never stops


# --------------------------------------------------------------------------- test track: routes and corridor


def test_track_loop_route_all_the_way_round(track):
    start, goal = Pose2D(50.0, 0.0, EAST), Pose2D(30.0, 0.0, EAST)  # the goal is 20 m behind the start
    plan = track.plan_route(start, goal)
    assert plan.lanelet_ids == (*STRAIGHT_RIGHT, EAST_TURN, BACK_APPROACH, BACK_JUNCTION, BACK_EXIT, WEST_TURN,
                                STRAIGHT_RIGHT[0])
    assert plan.length == pytest.approx(LOOP - 20.0, abs=0.05)
    # Lanelet2's route also holds the passing lane, from which the goal can be reached too.
    assert set(STRAIGHT_LEFT) <= plan.route_lanelet_ids
    route = plan.to_route(stamp=12.5)
    assert isinstance(route, Route) and route.is_valid()
    assert (route.map_id, route.lanelet_ids, route.goal) == ("test_track", plan.lanelet_ids, goal)

    corridor = track.corridor(plan)
    assert corridor.length == pytest.approx(LOOP + 100.0, abs=0.05)  # the first lanelet twice
    assert corridor.start_s == pytest.approx(50.0, abs=1e-6)
    assert corridor.goal_s == pytest.approx(LOOP + 30.0, abs=0.05)
    # On the straight the usable passing lane widens the corridor to the left; on the turn
    # the single 3.5 m lane is all there is.
    profile = corridor.at([50.0, 250.0, 600.0, 700.0, LOOP + 50.0])
    np.testing.assert_allclose(profile.left_bound, [3 * HALF, 3 * HALF, HALF, HALF, 3 * HALF], atol=1e-3)
    np.testing.assert_allclose(profile.right_bound, -HALF, atol=1e-3)
    np.testing.assert_allclose(profile.speed_limit, [KMH_50, KMH_50, KMH_30, KMH_50, KMH_50])
    np.testing.assert_array_equal(profile.lanelet_id, [STRAIGHT_RIGHT[0], STRAIGHT_RIGHT[2], EAST_TURN,
                                                       BACK_APPROACH, STRAIGHT_RIGHT[0]])
    assert profile.curvature[2] == pytest.approx(1 / 50.0, rel=1e-3)
    # The only stop is the yield line at x = 256 m on the back straight.
    (stop,) = corridor.stops
    assert (stop.kind, stop.regulatory_element_id, stop.lanelet_id) == (StopKind.YIELD, TRACK_RIGHT_OF_WAY,
                                                                       BACK_APPROACH)
    assert stop.s == pytest.approx(500.0 + math.pi * 50.0 + 244.0, abs=0.05)
    assert corridor.stops_between(0.0, 900.0) == ()


def test_track_frenet_queries_are_vectorised_and_window_aware(track):
    corridor = track.corridor(track.plan_route(Pose2D(50.0, 0.0, EAST), Pose2D(30.0, 0.0, EAST)))
    points = np.array([[50.0, 1.0], [120.0, -1.0], [500.0 + 50.0, 50.0], [250.0, 101.0]])
    f = corridor.frenet(points)
    np.testing.assert_allclose(f.s, [50.0, 120.0, 500.0 + 25.0 * math.pi, 500.0 + 50.0 * math.pi + 250.0],
                               atol=0.01)
    np.testing.assert_allclose(f.lateral, [1.0, -1.0, 0.0, -1.0], atol=0.01)
    np.testing.assert_allclose(f.left_bound, [3 * HALF, 3 * HALF, HALF, HALF], atol=1e-3)
    np.testing.assert_allclose(f.right_bound, -HALF, atol=1e-3)
    for point, s in zip(points, f.s):  # one point at a time gives the same
        assert corridor.frenet(point).s[0] == pytest.approx(s)
    # The loop passes x = 30 m twice; a window picks the second pass.
    assert corridor.frenet([30.0, 0.0]).s[0] == pytest.approx(30.0, abs=1e-6)
    assert corridor.frenet([30.0, 0.0], s_range=(LOOP, LOOP + 100.0)).s[0] == pytest.approx(LOOP + 30.0, abs=0.05)


def test_track_lane_change_is_blended_and_widens_the_corridor(track):
    plan = track.plan_route(Pose2D(20.0, 3.5, EAST), Pose2D(450.0, 0.0, EAST))  # passing lane to right lane
    assert plan.length == pytest.approx(430.0, abs=1e-6)
    corridor = track.corridor(plan)
    (change,) = corridor.lane_changes
    assert change.from_lanelet_id in STRAIGHT_LEFT and change.to_lanelet_id in STRAIGHT_RIGHT
    assert change.s_end - change.s_start == pytest.approx(60.0, abs=0.5)
    s = np.linspace(change.s_start, change.s_end, 61)
    profile = corridor.at(s)
    assert profile.y[0] == pytest.approx(3.5, abs=1e-6) and profile.y[-1] == pytest.approx(0.0, abs=1e-6)
    assert np.all(np.diff(profile.y) <= 1e-9)  # monotone across
    assert np.max(np.abs(profile.curvature)) < 0.01  # smoothstep: 6 * 3.5 m / (4 * 60 m)^2 * 4 = 0.0058 1/m
    # Both lanes are in the corridor throughout; the bounds follow the moving reference line.
    np.testing.assert_allclose(profile.left_bound - profile.right_bound, 7.0, atol=1e-3)
    np.testing.assert_allclose(profile.left_bound, 5.25 - profile.y, atol=0.01)
    assert profile.lanelet_id[0] == change.from_lanelet_id and profile.lanelet_id[-1] == change.to_lanelet_id


def test_track_crossing_road_routes_onto_the_loop_without_stopping(track):
    plan = track.plan_route(Pose2D(250.0, 200.0, SOUTH), Pose2D(100.0, 100.0, WEST))
    assert plan.lanelet_ids == (CROSSING_APPROACH, CROSSING_RIGHT_TURN, BACK_EXIT)
    assert track.corridor(plan).stops == ()  # it has the right of way


def test_route_errors_name_the_problem(track):
    with pytest.raises(OffMapError, match=r"start pose \(50.00 m, 30.00 m, 0 deg\) on map 'test_track' is off the map"):
        track.plan_route(Pose2D(50.0, 30.0, EAST), Pose2D(450.0, 0.0, EAST))
    with pytest.raises(OffMapError, match="goal pose .* is off the map: the nearest drivable lanelet"):
        track.plan_route(Pose2D(50.0, 0.0, EAST), Pose2D(-300.0, 0.0, EAST))
    with pytest.raises(OffMapError, match="faces against every lanelet"):
        track.plan_route(Pose2D(50.0, 0.0, WEST), Pose2D(450.0, 0.0, EAST))  # wrong way on a one-way loop
    # The crossing road's exit is a dead end inside the loop.
    with pytest.raises(UnreachableGoalError, match=r"goal pose .*unreachable from start pose .*lanelet 1018"):
        track.plan_route(Pose2D(250.0, 60.0, SOUTH), Pose2D(450.0, 0.0, EAST))
    with pytest.raises(ValueError, match="neither successors nor lane-change neighbours"):
        track.corridor([STRAIGHT_RIGHT[0], STRAIGHT_RIGHT[2]])
    with pytest.raises(KeyError, match="no lanelet 42"):
        track.lane(42)


# --------------------------------------------------------------------------- urban grid


def test_urban_signalised_junction_has_its_stop_lines_where_built(urban, urban_ids):
    lights = urban_ids["junctions"]["J10"]["traffic_lights"]
    assert len(urban.regulatory_elements(TrafficLightRule)) == 10
    northbound = urban_ids["roads"]["column1 y-50..0"]["forward"][0]  # boulevard, from the south edge
    (rule,) = urban.regulatory_elements_of(northbound)
    assert isinstance(rule, TrafficLightRule) and rule.id == lights["S_main"]
    # 16 m south of the junction centre (100, 0), across the lane at x = 101.75 .. 105.25 m.
    np.testing.assert_allclose(rule.stop_line, [[101.75, -16.0], [105.25, -16.0]], atol=1e-6)
    assert len(rule.signal_ids) == 1
    plan = urban.plan_route(Pose2D(103.5, -40.0, NORTH), Pose2D(103.5, 40.0, NORTH))
    corridor = urban.corridor(plan)
    (stop,) = corridor.stops
    assert (stop.kind, stop.regulatory_element_id) == (StopKind.TRAFFIC_LIGHT, rule.id)
    assert stop.s == pytest.approx(-16.0 - (-50.0), abs=1e-3)
    assert corridor.at(stop.s).x[0] == pytest.approx(103.5, abs=1e-6)


def test_urban_left_turn_pocket_needs_a_lane_change_and_has_its_own_light(urban, urban_ids):
    pocket = urban_ids["left_turn_pockets"]["northbound_into_J11"]
    junction = urban_ids["junctions"]["J11"]
    # From the boulevard's inner block, left at J11 into row 1 westbound.
    plan = urban.plan_route(Pose2D(103.5, 20.0, NORTH), Pose2D(60.0, 101.75, WEST))
    assert pocket in plan.lanelet_ids
    assert junction["connectors"]["from_S_left"][0] in plan.lanelet_ids
    corridor = urban.corridor(plan)
    (change,) = corridor.lane_changes
    assert change.to_lanelet_id == pocket
    assert [s.regulatory_element_id for s in corridor.stops] == [junction["traffic_lights"]["S_left"]]
    assert urban.lane(pocket).right.crossable  # dashed from the through lane
    assert not urban.lane(pocket).left.crossable  # solid towards oncoming traffic
    assert urban.successors(pocket) == (junction["connectors"]["from_S_left"][0],)


def test_urban_unsignalised_junctions(urban, urban_ids):
    j00, j20 = urban_ids["junctions"]["J00"], urban_ids["junctions"]["J20"]
    stop = urban.regulatory_element(j00["all_way_stop"])
    assert isinstance(stop, AllWayStopRule)
    incoming = sorted(i for ids in j00["incoming"].values() for i in ids)
    assert sorted(stop.stop_lines) == incoming and all(stop.stops(i) for i in incoming)
    assert len(stop.sign_ids) == 4
    west = j00["incoming"]["W"][0]  # eastbound into (0, 0): its stop line closes the lanelet at x = -10 m
    np.testing.assert_allclose(urban.stop_line(stop.id, west), [[-10.0, 0.0], [-10.0, -3.5]], atol=1e-6)
    main = sorted(j20["incoming"]["E"] + j20["incoming"]["W"])
    for rule_id, side in zip(j20["right_of_way"], ("N", "S")):
        rule = urban.regulatory_element(rule_id)
        assert isinstance(rule, RightOfWayRule)
        assert sorted(rule.right_of_way_lanelet_ids) == main
        assert rule.yield_lanelet_ids == tuple(j20["incoming"][side])
    # A side street into the main road stops at its yield line; the main road does not.
    plan = urban.plan_route(Pose2D(201.75, -30.0, NORTH), Pose2D(230.0, -1.75, EAST))
    assert [s.kind for s in urban.corridor(plan).stops] == [StopKind.YIELD]
    plan = urban.plan_route(Pose2D(160.0, -1.75, EAST), Pose2D(230.0, -1.75, EAST))
    assert urban.corridor(plan).stops == ()


def test_urban_crosswalks_speed_limits_and_single_lane_bounds(urban, urban_ids):
    crosswalks = urban_ids["crosswalks"]
    assert len(crosswalks) == 8
    for i in crosswalks:
        lane = urban.lane(i)
        assert lane.subtype == "crosswalk" and not lane.drivable
        assert lane.width == pytest.approx(4.0, abs=1e-3)
    main = urban_ids["roads"]["row0 x100..200"]["forward"][0]
    side = urban_ids["roads"]["column2 y0..100"]["forward"][0]
    assert urban.speed_limit(main) == pytest.approx(KMH_50)
    assert urban.speed_limit(side) == pytest.approx(KMH_30)
    # One lane each way: the oncoming lane is no part of the corridor, whatever the line.
    corridor = urban.corridor(urban.plan_route(Pose2D(120.0, -1.75, EAST), Pose2D(180.0, -1.75, EAST)))
    profile = corridor.at(np.linspace(0.0, corridor.length, 9))
    np.testing.assert_allclose(profile.left_bound, HALF, atol=1e-3)
    np.testing.assert_allclose(profile.right_bound, -HALF, atol=1e-3)
    assert urban.lane(main).left.type == "line_thin" and not urban.lane(main).left.crossable  # solid centre line


def test_urban_every_junction_turns_every_way(urban):
    """Every junction has a straight, left and right connector from each approach
    (the pocket approaches split them between two lanes), and routes use them."""
    turns = [urban.lane(i).attributes.get("turn_direction") for i in urban.lanelet_ids()]
    assert turns.count("straight") == 24 and turns.count("left") == 24 and turns.count("right") == 24
    # Across the grid, from the west edge of row 0 to the east edge of row 1: 280 m east
    # and 100 m north, less what a left turn (11.75 m radius) and a right turn (8.25 m)
    # cut off their corners.
    plan = urban.plan_route(Pose2D(-40.0, -1.75, EAST), Pose2D(240.0, 98.25, EAST))
    assert plan.length == pytest.approx(380.0 - (2.0 - math.pi / 2) * (11.75 + 8.25), abs=0.05)
    assert sum(urban.lane(i).attributes.get("turn_direction") in ("left", "right") for i in plan.lanelet_ids) == 2
    # Lanes entering from the map edge have no predecessors: nothing can be routed onto them.
    with pytest.raises(UnreachableGoalError):
        urban.plan_route(Pose2D(-40.0, -1.75, EAST), Pose2D(240.0, 101.75, WEST))


# --------------------------------------------------------------------------- Karlsruhe example map


def test_karlsruhe_example_map(karlsruhe):
    assert len(karlsruhe.lanelet_ids()) == 371
    lights = karlsruhe.regulatory_elements(TrafficLightRule)
    assert len(lights) == 6
    assert all(light.stop_line is not None and light.lanelet_ids for light in lights)
    assert karlsruhe.routing_errors() == []
    plan = karlsruhe.plan_route(centre_pose(karlsruhe, 45014), centre_pose(karlsruhe, 45156))
    assert plan.lanelet_ids[0] == 45014 and plan.lanelet_ids[-1] == 45156
    corridor = karlsruhe.corridor(plan)
    kinds = {stop.regulatory_element_id: stop.kind for stop in corridor.stops}
    # 45014 yields (45230) and has a light (45226), both at the same stop line.
    assert kinds == {45230: StopKind.YIELD, 45226: StopKind.TRAFFIC_LIGHT}
    assert len(corridor.lane_changes) == 1
    assert np.all(corridor.left_bound > 0.5) and np.all(corridor.right_bound < -0.5)
    assert karlsruhe.speed_limit(45014) == pytest.approx(KMH_50)  # urban default


def test_karlsruhe_bidirectional_lanelet_is_driven_inverted(karlsruhe):
    assert not karlsruhe.is_one_way(45554)
    path = orient_path(karlsruhe, [45556, 45554])
    assert [p.inverted for p in path] == [False, True]
    corridor = karlsruhe.corridor([45556, 45554])
    np.testing.assert_allclose(corridor.reference[-1], karlsruhe.lane(45554).centerline[0], atol=1e-9)
    # A pose driving it against its stored direction matches it inverted, and routes so.
    against = karlsruhe.lane(45554, inverted=True)
    assert (against.left.id, against.right.id) == (karlsruhe.lane(45554).right.id, karlsruhe.lane(45554).left.id)
    c = against.centerline
    pose = Pose2D(*((c[0] + c[1]) / 2), math.atan2(c[1, 1] - c[0, 1], c[1, 0] - c[0, 0]))
    (match,) = karlsruhe.match(pose)
    assert (match.lanelet_id, match.inverted) == (45554, True)
    plan = karlsruhe.plan_route(centre_pose(karlsruhe, 45556), pose)
    assert (plan.lanelet_ids, plan.inverted) == ((45556, 45554), (False, True))
    assert [lane.inverted for lane in karlsruhe.lanes(plan.lanelet_ids, plan.inverted)] == [False, True]


def test_boundary_crossability_follows_the_line_type_from_each_side():
    def line(y, subtype):
        return LineString3d(lanelet2.core.getId(), [Point3d(lanelet2.core.getId(), x, y, 0.0) for x in (0.0, 50.0)],
                            AttributeMap({"type": "line_thin", "subtype": subtype}))

    # solid_dashed: solid on the line's left, dashed on its right (seen along the line).
    top, middle, bottom = line(3.5, "solid"), line(0.0, "solid_dashed"), line(-3.5, "solid")
    attributes = AttributeMap({"type": "lanelet", "subtype": "road", "one_way": "yes"})
    upper = Lanelet(lanelet2.core.getId(), top, middle, attributes)
    lower = Lanelet(lanelet2.core.getId(), middle, bottom, attributes)
    hdmap = HDMap(createMapFromLanelets([upper, lower]), "two_lanes")
    assert hdmap.lane(upper.id).right.crossable is False  # it sees the solid half
    assert hdmap.lane(lower.id).left.crossable is True  # it sees the dashed half
    assert hdmap.left_neighbour(lower.id) == upper.id and hdmap.right_neighbour(upper.id) is None
