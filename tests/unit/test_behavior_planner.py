"""The learned planner's core on live inputs: an 8 s reference in the map frame stamped with its
ego state, the explanation's ids and frames, both backends alike, and no reference -- with the
reason -- for every bad input: missing, stale, future-stamped, non-finite, a non-finite network
output; a missing, truncated or incompatible model file is named at start."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from behavior_planner_node.core import BehaviorPlanner, BehaviorPlannerParams, load_planner_params
from behavior_planner_node.inference import open_backend
from behavior_planner_node.model_file import ModelFileError
from planning_common.maps import HDMap
from planning_common.params import ParameterError
from planning_common.planning import Health, PlanningInput
from planning_common.scene import (EgoState, ObjectClass, ObjectList, Pose2D, TrackedObject, TrafficLightStates)
from planning_common.scene_encoder import load_encoder_params
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle import load_vehicle
from tests.fixtures.planner_models.make_models import model_folder

EAST = 0.0


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("planner_models")
    return {"good": model_folder(root / "good"), "nan": model_folder(root / "nan", nan_weights=True)}


@pytest.fixture(scope="module")
def track():
    return HDMap.load_shipped("test_track")


def _planner(track, model, backend="onnxruntime") -> BehaviorPlanner:
    params = BehaviorPlannerParams(model=str(model), backend=backend)
    encoder = load_encoder_params()
    return BehaviorPlanner(track, params, load_vehicle(), open_backend(params.model_path, backend, encoder), encoder)


def _car(object_id: int, x: float, y: float, speed: float, stamp_offset: float = 0.0) -> TrackedObject:
    return TrackedObject(id=object_id, object_class=ObjectClass.CAR, pose=Pose2D(x, y, EAST), velocity=(speed, 0.0),
                         acceleration=(0.0, 0.0), length=4.5, width=1.8, height=1.5, existence_probability=1.0)


def _drive(planner: BehaviorPlanner, track, seconds: float = 2.5, **overrides):
    """Feed 10 Hz inputs of a drive east at 8 m/s with a car ahead; the last cycle's output."""
    route = track.plan_route(Pose2D(20.0, 0.0, EAST), Pose2D(450.0, 0.0, EAST)).to_route(0.0)
    output = None
    for k in range(int(round(seconds * 10)) + 1):
        t = 10.0 + 0.1 * k
        inputs = PlanningInput(now=t, ego=EgoState(t, Pose2D(30.0 + 8.0 * (t - 10.0), 0.0, EAST), 8.0, 0.0, 0.0, 0.0),
                               objects=ObjectList(t, (_car(7, 60.0 + 6.0 * (t - 10.0), 0.0, 6.0),)),
                               lights=TrafficLightStates(t), route=route)
        output = planner.plan(dataclasses.replace(inputs, **overrides) if k == int(round(seconds * 10)) else inputs)
    return output


def test_a_live_scene_gives_an_8_s_reference_from_the_ego_state_and_its_explanation(models, track):
    planner = _planner(track, models["good"])
    output = _drive(planner, track)
    assert output.health == Health.OK and output.reason == "learned reference"
    reference = output.trajectory
    assert reference.source == TrajectorySource.LEARNED_REFERENCE and reference.initialized_from_vehicle_state
    np.testing.assert_allclose(reference.t, np.arange(17) * 0.5)
    ego_x = 30.0 + 8.0 * 2.5
    assert reference.stamp == pytest.approx(12.5) and reference.x[0] == pytest.approx(ego_x)
    assert reference.y[0] == 0.0 and reference.velocity[0] == 8.0
    for name in ("x", "y", "heading", "velocity", "acceleration", "curvature", "s", "jerk", "steering_rate"):
        assert np.all(np.isfinite(getattr(reference, name))), name
    assert np.all(np.diff(reference.s) >= 0.0) and reference.s[0] == 0.0
    # the decoder's bounds hold in the map frame too (an untrained network, but a bounded one)
    assert np.all(reference.velocity[1:] <= 20.8 + 1e-6) and np.all(np.abs(reference.curvature) <= 0.2 + 1e-3)
    explanation = output.explanation
    assert explanation.stamp == reference.stamp and explanation.reference_sequence_number == reference.sequence_number
    assert list(explanation.agent_ids) == [7]  # the car, not the ego
    assert np.all((explanation.agent_attention >= 0) & (explanation.agent_attention <= 1))
    assert set(explanation.map_element_ids) <= set(track.lanelet_ids())  # boundaries, stop lines: their lane's
    assert len(explanation.map_element_ids) > 0 and explanation.map_element_attention.sum() <= 1.0 + 1e-6
    (prediction,) = explanation.object_predictions
    path = prediction.predicted_paths[0]
    assert prediction.object_id == 7 and path.time_step == 0.5 and len(path.poses) == 7
    car_x = 60.0 + 6.0 * 2.5  # its first pose is the car now, in the map frame
    assert path.poses[0, 0] == pytest.approx(car_x, abs=1e-3) and path.poses[0, 1] == pytest.approx(0.0, abs=1e-3)
    assert len(explanation.lateral_offset_to_route) == 16 and explanation.grounding_time_step == 0.5
    assert float(output.diagnostic_values()["inference_time_ms"]) > 0.0
    assert output.diagnostic_values()["model_version"] == "0.0.1" and len(output.diagnostic_values()["model_sha256"]) == 64
    # each cycle's reference gets the next sequence number
    assert _drive(planner, track, seconds=0.0).trajectory.sequence_number == reference.sequence_number + 1


def test_a_predicted_path_heads_along_its_steps_and_keeps_its_heading_through_a_still_one(models, track):
    """The explanation's predictions in the map frame: the first pose is the agent now, with its heading; each
    later one heads from the pose before, and one that did not move keeps the heading before it."""
    planner = _planner(track, models["good"])
    output = _drive(planner, track)
    scene = planner.encoder.encode(planner.history.scene_input())
    outputs = planner.backend.run({name: value[None] for name, value in scene.arrays().items()})
    (row,) = np.flatnonzero(scene.agent_mask & ~scene.agent_is_ego)
    now = scene.agents[row, -1, 0:2].astype(np.float64)  # the car, in the ego's frame (heading east, as the map)
    steps = [(1.0, 0.0), (1.0, 0.0), (1.0, 1.0), (1.0, 1.0), (0.0, 1.0), (0.0, 1.0)]  # two still steps
    prediction = np.zeros_like(outputs["agent_prediction"])
    prediction[0, row] = now + np.array(steps)
    explanation = planner._explanation(scene, {**outputs, "agent_prediction": prediction},  # noqa: SLF001
                                       output.trajectory.stamp)
    poses = explanation.object_predictions[0].predicted_paths[0].poses
    ego = planner.history.ego.pose
    np.testing.assert_allclose(poses[1:, 0:2], np.array(steps) + now + (ego.x, ego.y), atol=1e-4)
    np.testing.assert_allclose(poses[:, 2], [EAST, EAST, EAST, math.pi / 2, math.pi / 2, math.pi, math.pi],
                               atol=1e-4)


def test_both_backends_give_the_same_reference(models, track):
    torch_output = _drive(_planner(track, models["good"], "torch"), track)
    onnx_output = _drive(_planner(track, models["good"], "onnxruntime"), track)
    for name in ("x", "y", "heading", "velocity"):
        np.testing.assert_allclose(getattr(torch_output.trajectory, name), getattr(onnx_output.trajectory, name),
                                   atol=1e-4, err_msg=name)
    assert torch_output.backend == "torch" and onnx_output.backend == "onnxruntime"


NAN_CAR = TrackedObject(id=9, object_class=ObjectClass.CAR, pose=Pose2D(math.nan, 0.0, EAST), velocity=(0.0, 0.0),
                        acceleration=(0.0, 0.0), length=4.5, width=1.8, height=1.5, existence_probability=1.0)


@pytest.mark.parametrize("overrides, reason", [
    ({"ego": None}, "no ego state"),
    ({"objects": None, "problems": ("objects message unusable (ValueError: bad class)",)},
     "objects message unusable"),
    ({"route": None}, "no route"),
    ({"now": 13.0}, "ego state stale"),
    ({"objects": ObjectList(11.0)}, "objects stale"),
    ({"lights": TrafficLightStates(13.0)}, "traffic lights stamped"),
    ({"objects": ObjectList(12.5, (NAN_CAR,))}, "non-finite values in object(s) 9"),
    ({"ego": EgoState(12.5, Pose2D(50.0, 0.0, EAST), math.nan, 0.0, 0.0, 0.0)}, "non-finite ego state"),
    ({"ego": EgoState(12.5, Pose2D(50.0, 0.0, EAST), 8.0, math.nan, 0.0, 0.0)}, "non-finite ego state"),
])
def test_bad_input_gives_no_reference_and_says_why(models, track, overrides, reason):
    output = _drive(_planner(track, models["good"]), track, **overrides)
    assert output.trajectory is None and output.explanation is None and output.health == Health.ERROR
    assert reason in output.reason


def test_a_non_finite_network_output_gives_no_reference(models, track):
    output = _drive(_planner(track, models["nan"], "torch"), track)
    assert output.trajectory is None and output.health == Health.ERROR
    assert output.reason.startswith("non-finite network output (positions")


def test_a_missing_truncated_or_incompatible_model_file_is_named(models, tmp_path):
    encoder = load_encoder_params()
    with pytest.raises(ModelFileError, match=f"model file {tmp_path / 'absent'} does not exist"):
        open_backend(tmp_path / "absent", "onnxruntime", encoder)
    (tmp_path / "no_export").mkdir()
    with pytest.raises(ModelFileError, match=f"model file {tmp_path / 'no_export'}/model.onnx does not exist"):
        open_backend(tmp_path / "no_export", "onnxruntime", encoder)
    for name in ("model.safetensors", "model.onnx"):
        truncated = tmp_path / "truncated" / name
        truncated.parent.mkdir(exist_ok=True)
        truncated.write_bytes((models["good"] / name).read_bytes()[:1000])
    with pytest.raises(ModelFileError, match="truncated/model.onnx: not a readable ONNX model"):
        open_backend(tmp_path / "truncated", "onnxruntime", encoder)
    with pytest.raises(ModelFileError, match="truncated/model.safetensors: not a readable safetensors file"):
        open_backend(tmp_path / "truncated", "torch", encoder)
    other = model_folder(tmp_path / "other", encoder=dataclasses.replace(encoder, max_agents=16))
    for backend in ("torch", "onnxruntime"):
        with pytest.raises(ModelFileError, match="another scene-encoder configuration: max_agents 16 \\(model\\) vs 32"):
            open_backend(other, backend, encoder)
    with pytest.raises(ModelFileError, match="unknown backend 'tensorrt'"):
        open_backend(models["good"], "tensorrt", encoder)


def test_the_shipped_parameters_load_and_a_bad_backend_is_refused(tmp_path):
    assert load_planner_params() == BehaviorPlannerParams()
    bad = tmp_path / "params.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    behavior_planner:\n      backend: tensorrt\n")
    with pytest.raises(ParameterError, match="backend 'tensorrt'"):
        load_planner_params(bad)
