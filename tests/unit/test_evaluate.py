"""Open-loop evaluation: every method on the same samples, metrics that see what they claim
(exact constant-velocity ADE, an oriented-box collision, a red light run), the table and the
JSON layout, a corrupted recording named and skipped, and the counterfactual edits."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from behavior_planner_node.model_file import save_model
from behavior_planner_node.network import NetworkConfig, PlannerNetwork
from planning_common.scene import LightState
from planning_common.scene_encoder import MAP_ATTRIBUTES, load_encoder_params
from planning_learning.counterfactual import red_light_edits, stopped_vehicle_edits
from planning_learning.evaluate import METHODS, METRICS, evaluate, markdown_table
from tests.fixtures.driving_logs.make_logs import lap_log, red_light_run_log, stopped_lead_log


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval_logs")
    lap_log(root / "lap", "lap", speed=10.0, duration=20.0)
    stopped_lead_log(root / "stop", "stop")
    red_light_run_log(root / "red", "red")
    return root


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    torch.manual_seed(0)
    network = PlannerNetwork(NetworkConfig(d_model=32, heads=2, encoder_layers=1, feedforward=64),
                             load_encoder_params())
    path = tmp_path_factory.mktemp("model") / "model.safetensors"
    save_model(path, network, name="unit", version="0")
    return path


def test_every_method_is_measured_on_the_same_samples_with_metrics_that_see_what_they_claim(logs, model):
    lap = evaluate(model, [logs / "lap"], split=None, stride=1.0, domain_depth=3, echo=lambda _: None)
    entry = lap["domains"]["sim/test_track/unit"]
    assert entry["samples"] == 10  # t = 2 .. 11 s of a log ending at 19.9 s (2 s history, 8 s future)
    assert set(entry) >= set(METHODS) and all(set(entry[m]) == set(METRICS) for m in METHODS)
    cv = entry["constant_velocity"]  # a straight drive at constant speed is constant velocity exactly
    assert cv["pos_ade_8s"] < 1e-3 and cv["vel_ade_8s"] < 1e-3 and cv["collision_rate_8s"] == 0.0
    assert entry["route_following"]["pos_ade_8s"] < 0.5  # the straight's centerline, near the recorded path
    assert cv["off_corridor_rate"] == 0.0

    stop = evaluate(None, [logs / "stop"], split=None, stride=1.0, domain_depth=3, echo=lambda _: None)
    cv = stop["domains"]["sim/test_track/unit"]["constant_velocity"]
    # at 10 m/s the car standing 60 m ahead is reached within 8 s but not within 4 s of the first sample
    assert 0.0 < cv["collision_rate_8s"] <= 1.0 and cv["collision_rate_4s"] < cv["collision_rate_8s"]
    assert "planner" not in stop["domains"]["sim/test_track/unit"]  # no model: the baselines only

    red = evaluate(None, [logs / "red"], split=None, stride=1.0, domain_depth=3, echo=lambda _: None)
    methods = red["domains"]["sim/urban/unit"]
    # samples at t = 2 .. 8 s; the front bumper reaches the stop line (x = 84 m) at 6.02 s: from the
    # five samples before it constant velocity runs the red light, from the two after it is past
    assert methods["constant_velocity"]["red_light_crossings"] == 5
    # the fallback stops where it still can (24 m and more ahead at 10 m/s); closer, it commits
    assert methods["fallback_open_loop"]["red_light_crossings"] <= 3


def test_a_red_light_run_is_judged_by_the_lights_state_when_the_bumper_reaches_the_line(tmp_path):
    # the bumper reaches J10's line at 6.02 s; the predictions' steps are 0.5 s apart, so the step
    # after the line comes up to 0.5 s late: a light turning red at 6.3 s has been passed in green
    for green_until, crossings in ((6.3, 0), (5.9, 5)):
        red_light_run_log(tmp_path / str(green_until), "red", green_until=green_until)
        methods = evaluate(None, [tmp_path / str(green_until)], split=None, stride=1.0, domain_depth=3,
                           echo=lambda _: None)["domains"]["sim/urban/unit"]
        assert methods["constant_velocity"]["red_light_crossings"] == crossings, green_until
        assert methods["logged"]["red_light_crossings"] == crossings, green_until


def test_frames_are_encoded_as_the_model_was_trained_to_read_them(logs, tmp_path):
    from planning_common.scene_encoder import ROUTE_RULES_CONFIG
    from planning_learning.evaluate import predict_network
    from planning_learning.samples import FilterReport, LogSampler

    torch.manual_seed(0)
    route_rules = load_encoder_params(ROUTE_RULES_CONFIG)
    network = PlannerNetwork(NetworkConfig(d_model=32, heads=2, encoder_layers=1, feedforward=64), route_rules)
    path = tmp_path / "model.safetensors"
    save_model(path, network, name="route-rules", version="0")
    report = evaluate(path, [logs / "red"], split=None, stride=1.0, domain_depth=3, echo=lambda _: None)
    assert report["provenance"]["scene_encoder"]["route_rules"] is True
    network.eval()
    ade = {}
    for name, encoder in (("route_rules", route_rules), ("shipped", load_encoder_params())):
        rows = list(LogSampler(logs / "red", stride=1.0, pseudo_ego=False, encoder=encoder).samples(FilterReport()))
        samples = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
        predicted = predict_network(network, samples)
        ade[name] = float(np.linalg.norm(predicted.xy - samples["future"][..., 0:2], axis=-1).mean())
    assert report["domains"]["sim/urban/unit"]["planner"]["pos_ade_8s"] == pytest.approx(ade["route_rules"], rel=1e-5)
    assert ade["shipped"] != pytest.approx(ade["route_rules"], rel=1e-5)  # the marked stop line is read


def test_the_report_has_the_json_layout_provenance_and_a_table(logs, model):
    report = evaluate(model, [logs], split=None, stride=2.0, echo=lambda _: None)
    assert set(report["domains"]) == {"sim/test_track", "sim/urban"}
    json.dumps(report)
    p = report["provenance"]
    assert p["model_name"] == "unit" and len(p["model_sha256"]) == 64 and len(p["data_hash"]) == 64
    assert p["git_commit"] and {entry["uid"] for entry in p["logs"]} == {"sim/test_track/unit/lap",
                                                                          "sim/test_track/unit/stop",
                                                                          "sim/urban/unit/red"}
    table = markdown_table(report)
    assert table.count("| sim/urban |") == len(METHODS) + 1 and "| logged |" in table  # the recorded future too


def test_a_corrupted_recording_is_named_and_the_rest_evaluated(logs, tmp_path):
    import shutil

    shutil.copytree(logs / "lap", tmp_path / "lap")
    bad = tmp_path / "broken"
    shutil.copytree(logs / "stop", bad)
    (bad / "log.json").write_text("{ not json")
    report = evaluate(None, [tmp_path], split=None, stride=2.0, echo=lambda _: None)
    assert report["domains"]["sim/test_track"]["samples"] > 0
    assert [s["source"] for s in report["provenance"]["skipped"]] == [str(bad)]


def test_counterfactual_edits_turn_a_green_route_light_red_and_put_a_car_on_the_route(logs, tmp_path):
    from planning_learning.samples import FilterReport, LogSampler

    lap_log(tmp_path / "empty", "empty", speed=10.0, duration=20.0, lead=False)
    rows = list(LogSampler(tmp_path / "empty", stride=1.0, pseudo_ego=False).samples(FilterReport()))
    samples = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
    edits = stopped_vehicle_edits(samples)
    assert edits and all(e.scene["agent_mask"].sum() == samples["agent_mask"][e.sample].sum() + 1 for e in edits)
    car = edits[0].scene["agents"][edits[0].scene["agent_mask"]][-1, -1]
    assert car[0] == pytest.approx(50.0, abs=2.0) and abs(car[1]) < 1.0 and car[4] == 0.0  # standing, on the route
    assert red_light_edits(samples) == []  # no lights on the test track's straight: nothing to turn red

    red_light_run_log(tmp_path / "green", "green", state=int(LightState.GREEN))
    rows = list(LogSampler(tmp_path / "green", stride=1.0, pseudo_ego=False).samples(FilterReport()))
    samples = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
    edits = red_light_edits(samples)
    # the J10 line (x = 84 m) from t = 2, 3, 4 s: 44, 34, 24 m ahead at 10 m/s (5 s: 14 m, too close for 3 m/s^2)
    assert [float(samples["time"][e.sample]) for e in edits] == [2.0, 3.0, 4.0]
    green, red = MAP_ATTRIBUTES.index("light_green"), MAP_ATTRIBUTES.index("light_red")
    for edit in edits:
        changed = np.flatnonzero(np.any(edit.scene["map_attributes"] != samples["map_attributes"][edit.sample], axis=1))
        assert len(changed) == 1 and edit.scene["map_attributes"][changed[0], red] == 1.0
        assert edit.scene["map_attributes"][changed[0], green] == 0.0
        assert edit.line_normal[0] == pytest.approx(1.0, abs=1e-3)  # driving east, along x
    # the same line seen from its far side (the route's lanes there run back towards the ego, as a
    # route around a block meets a lanelet it drives later the other way): no edit, no stop possible
    route = (samples["map_attributes"][..., MAP_ATTRIBUTES.index("kind_centerline")] > 0.5) \
        & (samples["map_attributes"][..., MAP_ATTRIBUTES.index("on_route")] > 0.5)
    reversed_route = {**samples, "map_points": samples["map_points"].copy()}
    reversed_route["map_points"][..., 2:4] *= np.where(route, -1.0, 1.0)[..., None, None]
    assert red_light_edits(reversed_route) == []


def test_frames_whose_route_line_ahead_says_stop_are_no_test_frames(tmp_path):
    """The expert drove on (its light turned green before it got there, or it slows for an
    all-way stop it reaches after the horizon): a frame whose own rules say stop is no paired
    frame for 'does not stop', in either test."""
    from planning_learning.samples import FilterReport, LogSampler

    red_light_run_log(tmp_path / "green", "green", state=int(LightState.GREEN))
    rows = list(LogSampler(tmp_path / "green", stride=1.0, pseudo_ego=False).samples(FilterReport()))
    samples = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
    line = (samples["map_attributes"][..., MAP_ATTRIBUTES.index("kind_stop_line")] > 0.5) \
        & (samples["map_attributes"][..., MAP_ATTRIBUTES.index("rule_traffic_light")] > 0.5)
    # the J10 line 44, 34, 24 m ahead at t = 2, 3, 4 s: both tests' frames while it is green
    assert [float(samples["time"][e.sample]) for e in stopped_vehicle_edits(samples)] == [2.0, 3.0, 4.0]
    assert [float(samples["time"][e.sample]) for e in red_light_edits(samples)] == [2.0, 3.0, 4.0]

    def with_line(shift: float = 0.0, **columns):
        edited = {**samples, "map_attributes": samples["map_attributes"].copy(),
                  "map_points": samples["map_points"].copy()}
        for name, value in columns.items():
            column = MAP_ATTRIBUTES.index(name)
            edited["map_attributes"][..., column] = np.where(line, value, edited["map_attributes"][..., column])
        edited["map_points"][..., 0] += np.where(line, shift, 0.0)[..., None]
        return edited

    for says_stop in (dict(light_green=0.0, light_red=1.0), dict(light_green=0.0, light_yellow=1.0),
                      dict(light_green=0.0, light_red_yellow=1.0),
                      dict(light_green=0.0, rule_traffic_light=0.0, rule_all_way_stop=1.0)):
        assert stopped_vehicle_edits(with_line(**says_stop)) == [], says_stop
        assert red_light_edits(with_line(**says_stop)) == [], says_stop
        # 25 m farther the line is beyond MAX_DISTANCE (55 m) at t = 2, 3 s (69, 59 m): those frames stay
        far = with_line(25.0, **says_stop)
        assert [float(samples["time"][e.sample]) for e in stopped_vehicle_edits(far)] == [2.0, 3.0], says_stop
    # a yield line does not stop the ego: its frames stay
    yielding = with_line(rule_traffic_light=0.0, light_green=0.0, rule_yield=1.0)
    assert [float(samples["time"][e.sample]) for e in stopped_vehicle_edits(yielding)] == [2.0, 3.0, 4.0]


def test_pseudo_ego_windows_are_reported_apart_with_the_recording_car_among_the_others(logs):
    report = evaluate(None, [logs / "lap"], split=None, stride=1.0, agents="all", echo=lambda _: None)
    assert set(report["domains"]) == {"sim/test_track", "sim/test_track (pseudo-ego)"}
    lead = report["domains"]["sim/test_track (pseudo-ego)"]
    assert lead["samples"] == 10  # the car ahead drives the same 20 s at the same speed
    assert lead["constant_velocity"]["pos_ade_8s"] < 1e-3 and lead["constant_velocity"]["collision_rate_8s"] == 0.0
    # its fallback plans from its rear axle and is compared at its centre: on its lane, no collision
    assert lead["fallback_open_loop"]["collision_rate_8s"] == 0.0 and lead["fallback_open_loop"]["pos_ade_4s"] < 3.0
    assert report["provenance"]["agents"] == "all"
