"""The privileged expert and the scenario generator behind the demonstrations."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest
import yaml

from planning_common.params import ParameterError
from planning_learning.generator import FAMILIES, generate
from planning_sim.expert import EXPERT_CONFIG, EXPERT_V1_CONFIG, EXPERT_V1_LINE_GAP_CONFIG, ExpertDriver, drive_episode, \
    load_expert_params
from planning_sim.scenario import load_shipped_scenario, parse_scenario
from planning_sim.world import World
from safety_fallback_node.core import load_fallback_params


def test_the_expert_is_the_fallback_machinery_with_a_human_drivers_parameters(tmp_path):
    expert, fallback = load_expert_params(), load_fallback_params()
    assert expert.max_acceleration > fallback.max_acceleration
    assert expert.lateral_acceleration > fallback.lateral_acceleration
    assert expert.right_of_way.conflict_time < fallback.right_of_way.conflict_time  # accepts gaps
    assert expert.objects.time_margin == fallback.objects.time_margin  # keeps clear of others as the fallback does
    assert expert.horizon == 8.0
    bad = tmp_path / "expert.yaml"
    bad.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"safety_fallback": {"max_accel": 1.5}}}}))
    with pytest.raises(ParameterError, match="max_accel"):
        load_expert_params(bad)
    bad.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"safety_fallback": {"max_acceleration": 9.0}}}}))
    with pytest.raises(ParameterError, match="max_acceleration"):
        load_expert_params(bad)


def test_the_expert_cuts_corners_and_its_frozen_v1_is_the_one_the_shipped_data_came_from():
    from planning_learning.release import EXPERT_RUN

    expert, v1 = load_expert_params(), load_expert_params(EXPERT_V1_CONFIG)
    assert expert.corner_cutting.enabled and expert.limit_preview > 0.0 and expert.plan_time == expert.horizon
    assert not v1.corner_cutting.enabled and v1.limit_preview == 0.0
    # Everything else is the expert of then: the two files differ only in what came after v1.
    assert dataclasses.replace(expert, corner_cutting=v1.corner_cutting, limit_preview=0.0,
                               plan_time=v1.plan_time) == v1
    assert EXPERT_V1_CONFIG.as_posix().endswith(EXPERT_RUN["expert_config"])


def test_the_expert_takes_a_junction_turn_inside_its_lane_and_no_slower_than_on_the_lanes_line():
    scenario = load_shipped_scenario("unprotected_left_turn")
    episodes = {}
    for name, params in (("cut", load_expert_params()), ("v1", load_expert_params(EXPERT_V1_CONFIG))):
        world = World(scenario)
        episodes[name] = (world, drive_episode(world, ExpertDriver(world.hdmap, params, world.vehicle)))
    world, cut = episodes["cut"]
    metrics = cut.summary["metrics"]
    assert cut.valid_share == 1.0, cut.first_failures
    assert metrics["collisions"] == 0 and metrics["lane_departure_time"] == 0.0

    # Towards the turn's inside, off the lane's own line (world.corridor is the map's centerlines).
    def inside(episode) -> np.ndarray:
        frenet = world.corridor.frenet(np.array([(ego.pose.x, ego.pose.y) for ego in episode.ego]))
        curvature = world.corridor.at(frenet.s).curvature
        turning = np.abs(curvature) > 0.02
        assert turning.sum() > 20
        return frenet.lateral[turning] * np.sign(curvature[turning])

    _, v1 = episodes["v1"]
    cut_inside, v1_inside = inside(cut), inside(v1)
    print(f"towards the turn's inside: cut {cut_inside.max():.2f} m, v1 {v1_inside.max():.2f} m")
    assert cut_inside.max() > v1_inside.max() + 0.2
    assert metrics["time_to_goal"] <= v1.summary["metrics"]["time_to_goal"]


def test_the_expert_drives_a_red_light_scenario_validly_and_faster_than_the_fallback():
    scenario = load_shipped_scenario("red_light_stop_and_go")
    expert = drive_episode(World(scenario))
    world = World(scenario)
    slow = drive_episode(world, ExpertDriver(world.hdmap, load_fallback_params()))  # the same loop, the fallback
    for episode in (expert, slow):
        metrics = episode.summary["metrics"]
        assert metrics["collisions"] == 0 and metrics["red_light_violations"] == 0
        assert metrics["speed_limit_exceedance_time"] == 0.0
        assert episode.valid_share == 1.0, episode.first_failures
    assert expert.summary["metrics"]["time_to_goal"] < slow.summary["metrics"]["time_to_goal"]
    assert len(expert.ego) == expert.cycles and all(p is not None for p in expert.plans)


def test_the_line_gap_expert_stands_a_metre_before_a_red_line_where_v1_stands_15_cm_before_it():
    from planning_common.maps.corridor import StopKind

    scenario = load_shipped_scenario("red_light_stop_and_go")
    gaps, params = {}, {}
    for name, path in (("v1", EXPERT_V1_CONFIG), ("line_gap", EXPERT_V1_LINE_GAP_CONFIG)):
        world = World(scenario)
        params[name] = load_expert_params(path)
        episode = drive_episode(world, ExpertDriver(world.hdmap, params[name], world.vehicle))
        metrics = episode.summary["metrics"]
        assert metrics["red_light_violations"] == 0 and metrics["collisions"] == 0
        assert episode.valid_share == 1.0, episode.first_failures
        line = min(stop.s for stop in world.corridor.stops if stop.kind is StopKind.TRAFFIC_LIGHT)
        front = world.corridor.frenet(np.array([(e.pose.x, e.pose.y) for e in episode.ego])).s \
            + world.vehicle.dimensions.rear_axle_to_front_bumper
        standing = np.array([e.velocity for e in episode.ego]) < 0.05
        waiting = standing & (front < line) & (front > line - 10.0)
        assert waiting.sum() > 20  # it waits at the red light
        gaps[name] = float(line - front[waiting].max())
    print(f"front bumper before the line when standing: {gaps}")
    assert gaps["v1"] < 0.3 and 0.9 <= gaps["line_gap"] <= 1.2
    # the one difference
    assert dataclasses.replace(params["line_gap"], stop_line_margin=params["v1"].stop_line_margin) == params["v1"]


def test_a_seed_gives_the_same_scenario_and_every_family_parses():
    assert generate(11) == generate(11)
    assert generate(11)[0] != generate(12)[0]
    for k, family in enumerate(FAMILIES):
        document, drawn = generate(100 + k, family=family)
        assert drawn == family
        scenario = parse_scenario(document, base_dir=Path("."))
        assert scenario.duration > 0.0 and scenario.name == f"gen_{family}_{100 + k}"
        if family in ("traffic", "mixed"):
            assert any(a.behaviour.__class__.__name__ == "LaneFollowerBehaviour" for a in scenario.agents)


@pytest.mark.long
def test_the_experts_lap_is_within_five_percent_of_the_least_the_limits_allow_and_beats_the_fallback():
    from planning_sim.expert import minimum_time_to_goal

    scenario = load_shipped_scenario("test_track_lap")
    least = minimum_time_to_goal(World(scenario))
    expert = drive_episode(World(scenario))
    world = World(scenario)
    fallback = drive_episode(world, ExpertDriver(world.hdmap, load_fallback_params()))
    lap, slow = expert.summary["metrics"]["time_to_goal"], fallback.summary["metrics"]["time_to_goal"]
    print(f"test_track_lap: least {least:.1f} s, expert {lap:.1f} s, fallback {slow:.1f} s")
    assert least < lap <= 1.05 * least and lap < slow
    assert expert.valid_share == 1.0 and expert.summary["metrics"]["speed_limit_exceedance_time"] == 0.0


def test_an_episode_whose_map_has_no_route_long_enough_fails_alone_with_the_reason(tmp_path):
    """A map too small for a generated drive (an imported scene's fragment) fails its episode; the run
    goes on and reports it (it used to end the whole run with the worker's exception)."""
    import numpy as np

    from planning_learning.expert_data import generate_episodes
    from planning_learning.lane_graph import LaneGraph, LaneSegment, write_lanelet2

    xs = np.linspace(0.0, 60.0, 7)
    graph = LaneGraph()
    graph.lanes["only"] = LaneSegment("only", np.column_stack((xs, np.full(7, 1.75))), np.column_stack((xs, np.full(7, -1.75))))
    write_lanelet2(graph, tmp_path / "small" / "map.osm")
    report = generate_episodes(2, 5, tmp_path / "out", workers=1, maps=(str(tmp_path / "small" / "map.osm"),))
    assert report["episodes"] == 2 and [f["seed"] for f in report["failed"]] == [5, 6]
    assert all("no route of 150 m found" in f["error"] for f in report["failed"])
    assert report["valid_share"] is None and report["expert_cycles"] == 0
    assert report["expert_config"] == str(EXPERT_CONFIG)  # which expert drove, for the data's provenance
    assert report["expert_config_sha256"] == hashlib.sha256(EXPERT_CONFIG.read_bytes()).hexdigest()

    from click.testing import CliRunner

    from hplan_cli.main import cli

    result = CliRunner().invoke(cli, ["data", "expert", "--count", "1", "--seed", "5", "--workers", "1",
                                      "--map", str(tmp_path / "small"), "--out", str(tmp_path / "cli")])
    assert result.exit_code == 1, result.output
    assert "failed: seed 5: generating the scenario" in result.output and "no episode was driven" in result.output

    bad = tmp_path / "bad_expert.yaml"
    bad.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"safety_fallback": {"corner_cutting": {"cut": True}}}}}))
    result = CliRunner().invoke(cli, ["data", "expert", "--count", "1", "--seed", "5", "--workers", "1",
                                      "--expert-config", str(bad), "--out", str(tmp_path / "bad")])
    assert result.exit_code == 2 and "--expert-config" in result.output and "corner_cutting.cut" in result.output, \
        result.output
    assert not (tmp_path / "bad").exists()  # refused before any episode
