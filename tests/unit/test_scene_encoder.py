"""The scene encoder: ego-centric, fixed-size, masked, and the same whatever frame the world is in."""

from __future__ import annotations

import math

import lanelet2
import numpy as np
import pytest
from lanelet2.core import AttributeMap, Lanelet, LineString3d, Point3d, createMapFromLanelets

from planning_common.maps.hdmap import HDMap
from planning_common.maps.regulatory import TrafficLightRule
from planning_common.scene import LightState, ObjectClass, Pose2D
from planning_common.scene_encoder import (
    AGENT_FEATURES, MAP_ATTRIBUTES, ROUTE_RULES_CONFIG, AgentHistory, SceneEncoder, SceneInput, load_encoder_params,
)
from planning_learning.lane_graph import LaneGraph, LaneSegment, write_lanelet2
from planning_sim.scenario import load_shipped_scenario

PARAMS = load_encoder_params()
H = PARAMS.history_steps
A = {name: k for k, name in enumerate(MAP_ATTRIBUTES)}


def history(agent_id: int, x: float, y: float, heading: float, speed: float, *, object_class=ObjectClass.CAR,
            missing: tuple[int, ...] = ()) -> AgentHistory:
    """Constant-velocity samples ending at (x, y) now."""
    t = (np.arange(H) - (H - 1)) * PARAMS.history_step
    vx, vy = speed * math.cos(heading), speed * math.sin(heading)
    states = np.column_stack((x + vx * t, y + vy * t, np.full(H, heading), np.full(H, vx), np.full(H, vy)))
    valid = np.ones(H, dtype=bool)
    valid[list(missing)] = False
    return AgentHistory(agent_id, object_class, 4.5, 1.8, states, valid)


def _moved(h: AgentHistory, dx: float, dy: float, angle: float) -> AgentHistory:
    c, s = math.cos(angle), math.sin(angle)
    st = h.states.copy()
    st[:, 0], st[:, 1] = c * h.states[:, 0] - s * h.states[:, 1] + dx, s * h.states[:, 0] + c * h.states[:, 1] + dy
    st[:, 2] = h.states[:, 2] + angle
    st[:, 3], st[:, 4] = c * h.states[:, 3] - s * h.states[:, 4], s * h.states[:, 3] + c * h.states[:, 4]
    return AgentHistory(h.id, h.object_class, h.length, h.width, st, h.valid)


def _road(dx: float = 0.0, dy: float = 0.0, angle: float = 0.0) -> LaneGraph:
    """A curved two-lane road with a successor, moved rigidly by (dx, dy, angle)."""
    c, s = math.cos(angle), math.sin(angle)
    move = lambda xy: np.column_stack((c * xy[:, 0] - s * xy[:, 1] + dx, s * xy[:, 0] + c * xy[:, 1] + dy))
    u = np.linspace(0.0, 1.0, 12)
    graph = LaneGraph()
    for key, offset, first in (("a", 0.0, True), ("b", 0.0, False), ("c", 3.5, True)):
        xs = 60.0 * u + (0.0 if first else 60.0)
        centre = np.column_stack((xs, 0.002 * xs ** 2 + offset))
        normal = np.column_stack((-0.004 * xs, np.ones_like(xs)))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        graph.lanes[key] = LaneSegment(key, move(centre + 1.75 * normal), move(centre - 1.75 * normal))
    graph.lanes["a"].successors, graph.lanes["b"].predecessors = ("b",), ("a",)
    graph.lanes["a"].left_neighbour, graph.lanes["c"].right_neighbour = "c", "a"
    graph.lanes["a"].left_mark = graph.lanes["c"].right_mark = "DASHED_WHITE"
    return graph


def test_moving_and_rotating_the_whole_world_leaves_the_encoding_unchanged(tmp_path):
    dx, dy, angle = 310.0, -95.0, 2.2
    write_lanelet2(_road(), tmp_path / "here.osm")
    write_lanelet2(_road(dx, dy, angle), tmp_path / "there.osm")
    scenes = []
    for name, move in (("here", (0.0, 0.0, 0.0)), ("there", (dx, dy, angle))):
        hdmap = HDMap.load(tmp_path / f"{name}.osm")
        ego = _moved(history(0, 20.0, 0.8, 0.08, 8.0), *move)
        agents = [_moved(history(5, 45.0, 4.9, 0.15, 6.0, missing=(0, 1)), *move),
                  _moved(history(7, 10.0, -0.5, 0.0, 0.0, object_class=ObjectClass.PEDESTRIAN), *move)]
        route = [hdmap.match(Pose2D(*_moved(history(0, 20.0, 0.8, 0.08, 8.0), *move).states[-1, :3]))[0].lanelet_id]
        goal = Pose2D(*_moved(history(0, 100.0, 20.0, 0.4, 0.0), *move).states[-1, :3])
        scenes.append(SceneEncoder(hdmap, PARAMS).encode(SceneInput(ego, agents, {}, route, goal)))
    here, there = (s.arrays() for s in scenes)
    for key in here:
        if key in ("map_lanelet_id",):
            continue
        assert np.allclose(here[key], there[key], atol=2e-3), key
    assert here["agent_mask"].sum() == 3 and not np.isnan(here["agents"]).any()


def test_the_ego_is_the_origin_facing_x_and_others_are_in_its_frame(tmp_path):
    write_lanelet2(_road(), tmp_path / "road.osm")
    encoder = SceneEncoder(HDMap.load(tmp_path / "road.osm"), PARAMS)
    ego = history(0, 20.0, 0.0, math.pi / 2, 5.0)  # facing +y
    ahead = history(3, 20.0, 10.0, math.pi / 2, 2.0)  # 10 m ahead, slower
    scene = encoder.encode(SceneInput(ego, [ahead]))
    f = {name: k for k, name in enumerate(AGENT_FEATURES)}
    now = scene.agents[:, -1]
    assert now[0, [f["x"], f["y"], f["cos_heading"], f["sin_heading"], f["vx"]]] == pytest.approx([0, 0, 1, 0, 5],
                                                                                                abs=1e-5)
    assert now[1, [f["x"], f["y"], f["vx"], f["vy"]]] == pytest.approx([10.0, 0.0, 2.0, 0.0], abs=1e-5)
    assert scene.agents[1, 0, f["x"]] == pytest.approx(10.0 - 2.0 * 2.0, abs=1e-5)  # 2 s ago at 2 m/s
    assert list(scene.agent_ids[:2]) == [0, 3] and scene.agent_is_ego[0] and not scene.agent_is_ego[1]


def _before_the_red_light(distance: float):
    """The urban map, the red-light scenario, its route, its light, and the pose ``distance`` m
    before that light's stop line on the route."""
    hdmap = HDMap.load_shipped("urban")
    scenario = load_shipped_scenario("red_light_stop_and_go")
    plan = hdmap.plan_route(scenario.ego.start, scenario.ego.goal)
    light = next(r for r in hdmap.regulatory_elements(TrafficLightRule) if set(r.lanelet_ids) & set(plan.lanelet_ids))
    lanelet = next(i for i in plan.lanelet_ids if light.stops(i))
    corridor = hdmap.corridor(plan)
    line_s = float(corridor.frenet(light.stop_line_for(lanelet).mean(axis=0)).s[0])
    at = corridor.at(line_s - distance)
    return hdmap, scenario, plan, light, Pose2D(float(at.x[0]), float(at.y[0]), float(at.heading[0]))


def test_light_states_and_the_route_land_on_their_tokens():
    hdmap, scenario, plan, light, start = _before_the_red_light(20.0)
    lights = {r.id: LightState.GREEN for r in hdmap.regulatory_elements(TrafficLightRule)}
    lights[light.id] = LightState.RED
    params = load_encoder_params()
    encoder = SceneEncoder(hdmap, params)
    scene = encoder.encode(SceneInput(history(0, start.x, start.y, start.heading, 5.0), (), lights,
                                      plan.lanelet_ids, scenario.ego.goal))
    attrs, ids, mask = scene.map_attributes, scene.map_lanelet_id, scene.map_mask
    red_rows = np.flatnonzero(attrs[:, A["light_red"]] == 1.0)
    assert len(red_rows) >= 1 and all(ids[k] in light.lanelet_ids for k in red_rows)
    lit = attrs[:, A["rule_traffic_light"]] == 1.0
    assert np.all(attrs[lit & ~np.isin(ids, light.lanelet_ids), A["light_green"]] == 1.0)
    centre = mask & (attrs[:, A["kind_centerline"]] == 1.0)
    on_route = attrs[:, A["on_route"]] == 1.0
    assert np.array_equal(on_route[centre], np.isin(ids[centre], plan.lanelet_ids))
    assert np.all(attrs[~centre, A["on_route"]] == 0.0)
    order = {lanelet_id: k for k, lanelet_id in enumerate(plan.lanelet_ids)}
    route_rows = np.flatnonzero(centre & on_route)
    here = order[next(m.lanelet_id for m in hdmap.match(start) if m.lanelet_id in order)]
    assert all(attrs[k, A["route_order"]] == pytest.approx((order[ids[k]] - here) * params.route_order_scale,
                                                           abs=1e-6) for k in route_rows)
    assert len({ids[k] for k in route_rows}) >= 2  # the route ahead, not only the ego's lanelet
    assert scene.goal[4] == 1.0


def test_with_route_rules_the_routes_stop_lines_are_on_the_route_and_the_neighbours_are_not():
    import dataclasses

    hdmap, scenario, plan, light, start = _before_the_red_light(20.0)
    lights = {r.id: LightState.GREEN for r in hdmap.regulatory_elements(TrafficLightRule)}
    scene_input = SceneInput(history(0, start.x, start.y, start.heading, 5.0), (), lights, plan.lanelet_ids,
                             scenario.ego.goal)
    plain = SceneEncoder(hdmap, load_encoder_params()).encode(scene_input)
    params = dataclasses.replace(load_encoder_params(), route_rules=True)
    assert params == load_encoder_params(ROUTE_RULES_CONFIG)
    marked = SceneEncoder(hdmap, params).encode(scene_input)
    attrs, ids, mask = marked.map_attributes, marked.map_lanelet_id, marked.map_mask
    lines = mask & (attrs[:, A["kind_stop_line"]] == 1.0)
    routes = np.isin(ids, plan.lanelet_ids)
    assert (lines & routes).any() and (lines & ~routes).any()  # the route's line and its neighbours'
    assert np.all(attrs[lines & routes, A["on_route"]] == 1.0) and np.all(attrs[lines & ~routes, A["on_route"]] == 0.0)
    order = {lanelet_id: k for k, lanelet_id in enumerate(plan.lanelet_ids)}
    here = order[next(m.lanelet_id for m in hdmap.match(start) if m.lanelet_id in order)]
    assert all(attrs[k, A["route_order"]] == pytest.approx((order[ids[k]] - here) * params.route_order_scale, abs=1e-6)
               for k in np.flatnonzero(lines & routes))
    assert np.all(plain.map_attributes[lines, A["on_route"]] == 0.0)  # the shipped encoder: centerlines only
    unchanged = ~lines  # every other attribute and row is the shipped encoding's
    assert np.array_equal(plain.map_attributes[unchanged], attrs[unchanged])
    assert np.array_equal(plain.map_points, marked.map_points) and np.array_equal(plain.agents, marked.agents)


def test_empty_slots_are_zero_and_masked_never_nan(tmp_path):
    write_lanelet2(_road(), tmp_path / "road.osm")
    encoder = SceneEncoder(HDMap.load(tmp_path / "road.osm"), PARAMS)
    far_away = history(9, 5000.0, 5000.0, 0.0, 3.0)  # beyond the radius: left out
    scene = encoder.encode(SceneInput(history(0, 500.0, 500.0, 0.0, 0.0), [far_away]))  # nothing of the map near
    for name, array in scene.arrays().items():
        assert np.all(np.isfinite(array)), name
    assert scene.agent_mask.sum() == 1 and not scene.map_mask.any()
    assert np.all(scene.agents[1:] == 0.0) and np.all(scene.map_points == 0.0) and np.all(scene.goal == 0.0)
    gap = encoder.encode(SceneInput(history(0, 20.0, 0.0, 0.0, 5.0), [history(4, 30.0, 0.0, 0.0, 5.0, missing=(0, 1, 2))]))
    assert np.all(gap.agents[1, :3] == 0.0) and np.all(gap.agents[1, 3:, -1] == 1.0)  # missing samples zero, invalid


def test_non_finite_input_is_refused(tmp_path):
    write_lanelet2(_road(), tmp_path / "road.osm")
    encoder = SceneEncoder(HDMap.load(tmp_path / "road.osm"), PARAMS)
    bad = history(0, 20.0, 0.0, 0.0, 5.0)
    bad.states[-1, 0] = math.nan
    with pytest.raises(ValueError, match="not finite"):
        encoder.encode(SceneInput(bad))
    other = history(2, 25.0, 0.0, 0.0, 5.0)
    other.states[-1, 3] = math.inf
    with pytest.raises(ValueError, match="agent 2"):
        encoder.encode(SceneInput(history(0, 20.0, 0.0, 0.0, 5.0), [other]))


def test_a_junction_just_passed_does_not_crowd_out_the_stop_line_ahead():
    """Leaving J9 eastbound, 44 m before J10's stop line: the pieces of J9 behind count twice as
    far, so the line ahead is among the 64 polylines (nearest-first alone left it out)."""
    import dataclasses

    hdmap, scenario, plan, light, start = _before_the_red_light(44.0)
    ego = history(0, start.x, start.y, start.heading, 10.0)
    for weight, seen in ((1.0, False), (PARAMS.behind_weight, True)):
        encoder = SceneEncoder(hdmap, dataclasses.replace(PARAMS, behind_weight=weight))
        scene = encoder.encode(SceneInput(ego, (), {light.id: LightState.GREEN}, plan.lanelet_ids, scenario.ego.goal))
        lines = scene.map_mask & (scene.map_attributes[:, A["rule_traffic_light"]] == 1.0) \
            & np.isin(scene.map_lanelet_id, light.lanelet_ids) & (scene.map_points[:, :, 0].mean(axis=1) > 0)
        assert bool(lines.any()) is seen, weight
        assert scene.map_mask.sum() == PARAMS.max_polylines  # a full scene: the choice matters


def test_route_stop_radius_keeps_the_routes_line_ahead_beyond_the_radius_in_the_first_row():
    """90 m before the light on the route: beyond the 60 m radius, so left out, unless
    ``route_stop_radius`` keeps the route's line -- first among the rows, and only the route's."""
    import dataclasses

    hdmap, scenario, plan, light, start = _before_the_red_light(90.0)
    ego = history(0, start.x, start.y, start.heading, 10.0)
    scene_input = SceneInput(ego, (), {light.id: LightState.RED}, plan.lanelet_ids, scenario.ego.goal)
    rules = dataclasses.replace(PARAMS, route_rules=True)
    for params, seen in ((rules, False), (dataclasses.replace(rules, route_stop_radius=120.0), True),
                         (dataclasses.replace(PARAMS, route_stop_radius=120.0), False)):  # it needs route_rules
        scene = SceneEncoder(hdmap, params).encode(scene_input)
        red = scene.map_mask & (scene.map_attributes[:, A["light_red"]] == 1.0)
        assert bool(red.any()) is seen, params
        if seen:
            assert np.flatnonzero(red).tolist() == [0]  # the route's line only, in the first row
            assert scene.map_attributes[0, A["on_route"]] == 1.0 and scene.map_lanelet_id[0] in plan.lanelet_ids
            assert float(np.hypot(scene.map_points[0, :, 0], scene.map_points[0, :, 1]).min()) > PARAMS.radius
            plain = SceneEncoder(hdmap, rules).encode(scene_input)  # the other rows: the plain encoding's first
            assert np.array_equal(scene.map_points[1:], plain.map_points[:-1])
            assert np.array_equal(scene.map_attributes[1:], plain.map_attributes[:-1])


def _two_way_street() -> tuple[HDMap, int, int, int]:
    """A one-way lanelet east from x = 0 to 50, then a two-way one stored westwards from x = 100 to 50
    (so the route east drives it against its stored direction), and a two-way one far away."""
    def point(x: float, y: float) -> Point3d:
        return Point3d(lanelet2.core.getId(), x, y, 0.0)

    def line(points) -> LineString3d:
        return LineString3d(lanelet2.core.getId(), points, AttributeMap({"type": "line_thin", "subtype": "dashed"}))

    def lanelet(left, right, one_way: str) -> Lanelet:
        return Lanelet(lanelet2.core.getId(), line(left), line(right),
                       AttributeMap({"type": "lanelet", "subtype": "road", "one_way": one_way}))

    north, south = point(50.0, 1.75), point(50.0, -1.75)
    one_way = lanelet([point(0.0, 1.75), north], [point(0.0, -1.75), south], "yes")
    # stored westwards: its left bound is the south side
    two_way = lanelet([point(100.0, -1.75), south], [point(100.0, 1.75), north], "no")
    far = lanelet([point(500.0, -1.75), point(450.0, -1.75)], [point(500.0, 1.75), point(450.0, 1.75)], "no")
    hdmap = HDMap(createMapFromLanelets([one_way, two_way, far]), "two_way_street")
    return hdmap, one_way.id, two_way.id, far.id


def test_a_two_way_route_lanelet_driven_against_its_stored_direction_points_the_way_the_route_drives():
    hdmap, one_way, two_way, far = _two_way_street()
    encoder = SceneEncoder(hdmap, PARAMS)
    ego = history(0, 40.0, 0.0, 0.0, 8.0)  # eastbound, 10 m before the two-way lanelet

    def directions(route) -> dict[int, np.ndarray]:
        scene = encoder.encode(SceneInput(ego, (), {}, route)).arrays()
        rows = scene["map_mask"] & (scene["map_attributes"][:, A["kind_centerline"]] == 1.0)
        return {int(i): scene["map_points"][rows & (scene["map_lanelet_id"] == i)][..., 2] for i in (one_way, two_way)}

    driven = directions((one_way, two_way))
    assert np.all(driven[one_way] > 0.99) and np.all(driven[two_way] > 0.99)  # both eastwards, along the route
    stored = directions(())  # no route: the stored direction, westwards
    assert np.all(stored[one_way] > 0.99) and np.all(stored[two_way] < -0.99)
    assert np.all(directions((one_way,))[two_way] < -0.99)  # not the route's: as stored
    with pytest.raises(ValueError, match="driving direction through its two-way lanelets"):
        encoder.encode(SceneInput(ego, (), {}, (one_way, far)))  # not connected: no telling which way
