"""Shipping a model: the ``hplan data build`` option its card gives (the encoder the model records,
``release.encoder_option``), its weights with another file's settings that have no weights
(``release.with_network_settings``), and reports of the shipped file only (``release.publish``)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from planning_common.scene_encoder import DEFAULT_CONFIG, load_encoder_params
from planning_learning.release import encoder_option
from tests.fixtures.planner_models.make_models import model_folder


def test_the_card_names_the_encoder_file_the_model_records_and_refuses_one_no_file_holds(tmp_path):
    route_stops = DEFAULT_CONFIG.with_name("scene_encoder_route_stops.yaml")
    default = model_folder(tmp_path / "default", onnx=False) / "model.safetensors"
    stops = model_folder(tmp_path / "stops", encoder=load_encoder_params(route_stops), onnx=False)
    foreign = model_folder(tmp_path / "foreign", encoder=dataclasses.replace(load_encoder_params(), radius=55.0),
                           onnx=False)
    assert encoder_option(default) == ""
    assert encoder_option(stops / "model.safetensors") == f" --encoder planning_common/config/{route_stops.name}"
    with pytest.raises(ValueError, match="none of .*config's files"):
        encoder_option(foreign / "model.safetensors")


def _light_rule_model(tmp_path):
    """A model of the light-rule network (run s's configuration, untrained) on the route-stops encoder."""
    import torch

    from behavior_planner_node.model_file import save_model
    from behavior_planner_node.network import DEFAULT_CONFIG as NETWORK_CONFIG, PlannerNetwork, load_network_config

    torch.manual_seed(0)
    network = PlannerNetwork(load_network_config(NETWORK_CONFIG.with_name("network_light_rule_standing.yaml")),
                             load_encoder_params(DEFAULT_CONFIG.with_name("scene_encoder_route_stops.yaml")))
    path = tmp_path / "run" / "model.safetensors"
    save_model(path, network, name="run", version="step-1", extra={"train_config": "{}"})
    return path


def test_the_weights_ship_with_another_files_settings_without_weights_and_say_so(tmp_path):
    import torch

    from behavior_planner_node.model_file import file_sha256, load_model
    from behavior_planner_node.network import DEFAULT_CONFIG as NETWORK_CONFIG
    from planning_learning.release import with_network_settings

    weights = _light_rule_model(tmp_path)
    out = tmp_path / "shipped.safetensors"
    sha = with_network_settings(weights, NETWORK_CONFIG.with_name("network_light_rule_hold_gap.yaml"), out)
    run, shipped = load_model(weights), load_model(out)
    assert sha == file_sha256(out) != file_sha256(weights)
    assert shipped.network.config.stop_target.hold_gap == 4.0 and run.network.config.stop_target.hold_gap == 0.0
    assert all(torch.equal(a, b) for a, b in zip(run.network.state_dict().values(),
                                                 shipped.network.state_dict().values()))
    assert shipped.metadata["weights_sha256"] == file_sha256(weights) and shipped.metadata["train_config"] == "{}"
    assert json.loads(shipped.metadata["network_settings"])["changed"] == {"stop_target.hold_gap": [0.0, 4.0]}
    assert shipped.network.scene == run.network.scene and shipped.name == run.name
    # a file whose settings with weights differ would give the weights another meaning: refused, named
    with pytest.raises(ValueError, match=r"in settings with weights \(.*stop_target.enabled"):
        with_network_settings(weights, NETWORK_CONFIG, tmp_path / "other.safetensors")
    # the shipped file given new settings again: the record stays the run's, every change from its settings
    again = tmp_path / "again.safetensors"
    with_network_settings(out, NETWORK_CONFIG.with_name("network_light_rule_yellow.yaml"), again)
    chained = load_model(again)
    assert chained.metadata["weights_sha256"] == file_sha256(weights)
    assert chained.version == "step-1+network_light_rule_yellow"
    assert json.loads(chained.metadata["network_settings"])["changed"] == {
        "stop_target.hold_gap": [0.0, 4.0], "stop_target.yellow_braking": [2.0, 4.0],
        "stop_target.yellow_jerk": [0.0, 2.0]}
    back = tmp_path / "back.safetensors"  # back to the run's own settings: nothing changed from the run
    with_network_settings(again, NETWORK_CONFIG.with_name("network_light_rule_standing.yaml"), back)
    assert json.loads(load_model(back).metadata["network_settings"])["changed"] == {}


def test_publish_refuses_reports_of_another_model_file(tmp_path):
    from behavior_planner_node.model_file import file_sha256
    from behavior_planner_node.network import DEFAULT_CONFIG as NETWORK_CONFIG
    from planning_learning.release import publish

    weights = _light_rule_model(tmp_path)
    report = {"provenance": {"model_sha256": file_sha256(weights)}}
    # with the hold gap the shipped file is another one: the run's own report is not of it
    with pytest.raises(ValueError, match="evaluations of another model file than the shipped one .*: run's"):
        publish(weights.parent, tmp_path / "models" / "x", {"run's": report}, tmp_path / "scratch",
                network=NETWORK_CONFIG.with_name("network_light_rule_hold_gap.yaml"))
    # another model's report is shown only as a comparison, under a title of its own
    with pytest.raises(ValueError, match="a comparison has an evaluation's title: run's"):
        publish(weights.parent, tmp_path / "models" / "y", {"run's": report}, tmp_path / "scratch",
                comparisons={"run's": {"provenance": {"model_sha256": "0" * 64}}})
