"""The learned behaviour planner's core (no rclpy): the latest inputs in, an 8 s reference out.

``BehaviorPlanner`` implements ``planning_common.planning.Planner``. Each cycle it

1. refuses what it cannot plan from -- a missing, unusable, stale or future-stamped ego state,
   object list, light list or route, or a non-finite value in any of them -- with no trajectory
   and the reason (ERROR: the switch falls back to the fallback's trajectory);
2. extends its own agent history (``planning_common.scene_history.SceneHistory``: 2 s per
   object id, the ego included; each message once) and builds the scene at the ego state with
   the shared scene encoder;
3. runs the network (``behavior_planner_node.inference``: PyTorch or ONNX Runtime) and refuses
   a non-finite output;
4. returns the reference in the map frame -- the ego state as its first point, then the
   network's ``steps`` points ``step`` s apart (8 s at 0.5 s), stamped with the ego state's
   stamp, source ``LEARNED_REFERENCE`` -- with its derived fields (arc length, acceleration,
   curvature, steering angle, jerk, steering rate by finite differences), and the explanation:
   the ego token's fusion attention per object id and per Lanelet2 id (a lanelet's polylines
   summed), the auxiliary object predictions in the map frame, and the map grounding per step.

Diagnostics carry the scene-building and inference times and the model's name, version and
file hash.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from behavior_planner_node.inference import BACKENDS, InferenceBackend, ModelInfo
from planning_common.explanation import ObjectPrediction, PlannerExplanation
from planning_common.freshness import future_tolerance_parameter, stamp_problem
from planning_common.maps import HDMap
from planning_common.params import ParameterError, load_parameters, parameter
from planning_common.planning import Health, PlanningInput
from planning_common.scene import PredictedPath
from planning_common.scene_encoder import EncodedScene, SceneEncoderParams, encoder_for
from planning_common.scene_history import SceneHistory
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import VehicleParams

#: The model the node loads when ``model`` is empty: trained by this project (its model card says how).
#: Model 3 of the transfer study. The light-rule candidate ``models/transfer-3-light-rule-standing``
#: (run s) is better open loop but failed two closed-loop scenarios, one with a red light run (README,
#: "Run s packaged, not shipped").
SHIPPED_MODEL = Path(__file__).resolve().parents[1] / "models" / "transfer-3-all-sim"
#: m: below this per-step travel the heading of a predicted object path is carried, not re-estimated
_STILL = 0.05


@dataclass(frozen=True)
class BehaviorPlannerParams:
    """Every tunable of the node's core; ``config/params.yaml`` holds the shipped values."""

    model: str = parameter("", unit="-", description="model folder (model.safetensors, model.onnx) or file; "
                                                     "empty: the shipped model")
    scene_encoder: str = parameter("", unit="-",
                                   description="a scene-encoder configuration file the model must have been "
                                               "trained with (checked at start, e.g. planning_common/config/"
                                               "scene_encoder_route_stops.yaml for a light-rule model); empty: the "
                                               "configuration the model file records, unchecked")
    backend: str = parameter("onnxruntime", unit="-", description="torch or onnxruntime")
    device: str = parameter("cpu", unit="-", description="torch device (cpu, cuda, cuda:1); onnxruntime: cpu")
    threads: int = parameter(1, unit="-", low=1, high=64, description="inference threads")
    ego_timeout: float = parameter(0.2, unit="s", low=0.01, high=5.0,
                                   description="an older ego state is stale: no reference")
    input_timeout: float = parameter(0.5, unit="s", low=0.01, high=10.0,
                                     description="objects or lights older than this are stale: no reference")
    future_tolerance: float = future_tolerance_parameter()

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ParameterError(f"backend {self.backend!r}: expected one of {', '.join(BACKENDS)}")

    @property
    def model_path(self) -> Path:
        return Path(self.model) if self.model else SHIPPED_MODEL


@dataclass(frozen=True)
class BehaviorPlannerParamsFile:
    behavior_planner: BehaviorPlannerParams


def default_params_file() -> Path:
    """The ``params.yaml`` shipped with the package."""
    return Path(__file__).resolve().parent / "config" / "params.yaml"


def load_planner_params(path: str | Path | None = None) -> BehaviorPlannerParams:
    """Load and validate the planner parameters (default: the shipped file)."""
    return load_parameters(BehaviorPlannerParamsFile, path or default_params_file()).behavior_planner


@dataclass(frozen=True)
class LearnedPlannerOutput:
    """One cycle: the reference and its explanation, or neither and the reason."""

    trajectory: Trajectory | None
    explanation: PlannerExplanation | None
    reason: str
    model: ModelInfo
    backend: str
    scene_time: float = 0.0  # s, history and scene encoding
    inference_time: float = 0.0  # s, the network
    dropped_samples: int = 0  # history samples refused so far (out of order, repeated, non-finite)

    @property
    def health(self) -> Health:
        return Health.OK if self.trajectory is not None else Health.ERROR

    def diagnostic_values(self) -> Mapping[str, str]:
        return {"reason": self.reason, "backend": self.backend, "model_name": self.model.name,
                "model_version": self.model.version, "model_sha256": self.model.sha256,
                "scene_build_time_ms": f"{self.scene_time * 1e3:.2f}",
                "inference_time_ms": f"{self.inference_time * 1e3:.2f}",
                "history_dropped_samples": str(self.dropped_samples)}


class BehaviorPlanner:
    """The learned planner behind the planner interface (see the module docstring)."""

    def __init__(self, hdmap: HDMap, params: BehaviorPlannerParams, vehicle: VehicleParams,
                 backend: InferenceBackend, encoder: SceneEncoderParams) -> None:
        if backend.info.encoder != encoder:
            raise ValueError(f"{backend.info.path}: trained with another scene-encoder configuration")
        self.params, self.vehicle, self.backend = params, vehicle, backend
        self.encoder = encoder_for(hdmap, encoder)
        self.history = SceneHistory(encoder, vehicle.dimensions)
        self.sequence_number = 0
        self._objects_stamp = -math.inf
        self._step_times = np.arange(backend.info.steps + 1) * backend.info.step

    # ------------------------------------------------------------------ the cycle

    def _refusal(self, inputs: PlanningInput) -> str:
        """Why this cycle cannot plan; "" when it can."""
        p, now = self.params, inputs.now
        missing = [name for name, value in (("ego state", inputs.ego), ("objects", inputs.objects),
                                            ("traffic lights", inputs.lights), ("route", inputs.route))
                   if value is None]
        if missing:
            return "; ".join([f"no {', '.join(missing)}", *inputs.problems])
        problems = [stamp_problem("ego state", now, inputs.ego.stamp, p.ego_timeout, p.future_tolerance),
                    stamp_problem("objects", now, inputs.objects.stamp, p.input_timeout, p.future_tolerance),
                    stamp_problem("traffic lights", now, inputs.lights.stamp, p.input_timeout, p.future_tolerance)]
        ego = inputs.ego
        if not ego.is_finite():  # any field: a NaN anywhere means the state estimate cannot be trusted
            problems.append("non-finite ego state")
        bad = [obj.id for obj in inputs.objects.objects if not obj.is_finite()]  # any field, as for the ego
        if bad:
            problems.append(f"non-finite values in object(s) {', '.join(str(i) for i in bad[:5])}")
        if not inputs.route.is_valid():
            problems.append("route unusable (no lanelets or a non-finite goal)")
        return "; ".join(problem for problem in problems if problem)

    def _update_history(self, inputs: PlanningInput) -> None:
        if self.history.ego is None or inputs.ego.stamp > self.history.ego.stamp:
            self.history.add_ego(inputs.ego)
        if inputs.objects.stamp > self._objects_stamp:
            self._objects_stamp = inputs.objects.stamp
            self.history.add_objects(inputs.objects)
        self.history.set_lights(inputs.lights)
        self.history.set_route(inputs.route)

    def _output(self, reason: str, **values) -> LearnedPlannerOutput:
        return LearnedPlannerOutput(values.pop("trajectory", None), values.pop("explanation", None), reason,
                                    self.backend.info, self.backend.name, dropped_samples=self.history.dropped,
                                    **values)

    def plan(self, inputs: PlanningInput) -> LearnedPlannerOutput:
        refusal = self._refusal(inputs)
        if refusal:
            return self._output(refusal)
        started = time.perf_counter()
        self._update_history(inputs)
        try:
            scene = self.encoder.encode(self.history.scene_input())
        except ValueError as error:
            return self._output(f"scene not built: {error}", scene_time=time.perf_counter() - started)
        built = time.perf_counter()
        outputs = self.backend.run({name: value[None] for name, value in scene.arrays().items()})
        inferred = time.perf_counter()
        timing = {"scene_time": built - started, "inference_time": inferred - built}
        bad = [name for name, value in outputs.items() if not np.all(np.isfinite(value))]
        if bad:
            return self._output(f"non-finite network output ({', '.join(bad)})", **timing)
        self.sequence_number += 1
        trajectory = self._trajectory(outputs)
        return self._output("learned reference", trajectory=trajectory,
                            explanation=self._explanation(scene, outputs, trajectory.stamp), **timing)

    # ------------------------------------------------------------------ outputs

    def _trajectory(self, outputs: Mapping[str, np.ndarray]) -> Trajectory:
        ego = self.history.ego  # the scene's origin (the newest ego state received)
        c, s = math.cos(ego.pose.heading), math.sin(ego.pose.heading)
        local = outputs["positions"][0].astype(np.float64)
        x = np.concatenate(([ego.pose.x], ego.pose.x + c * local[:, 0] - s * local[:, 1]))
        y = np.concatenate(([ego.pose.y], ego.pose.y + s * local[:, 0] + c * local[:, 1]))
        heading = np.unwrap(np.concatenate(([0.0], outputs["heading"][0].astype(np.float64)))) + ego.pose.heading
        velocity = np.concatenate(([max(ego.velocity, 0.0)], outputs["velocity"][0].astype(np.float64)))
        t = self._step_times
        ds = np.hypot(np.diff(x), np.diff(y))
        arc = np.concatenate(([0.0], np.cumsum(ds)))
        interval_curvature = np.where(ds > 1e-3, np.diff(heading) / np.maximum(ds, 1e-3), 0.0)
        curvature = np.concatenate(([interval_curvature[0]], 0.5 * (interval_curvature[:-1] + interval_curvature[1:]),
                                    [interval_curvature[-1]]))
        acceleration = np.gradient(velocity, t)
        steering = np.arctan(self.vehicle.dimensions.wheelbase * curvature)
        points = np.column_stack((t, x, y, heading, velocity, acceleration, curvature, steering, arc,
                                  np.gradient(acceleration, t), np.gradient(steering, t)))
        return Trajectory.from_points(points, stamp=ego.stamp, source=TrajectorySource.LEARNED_REFERENCE,
                                      sequence_number=self.sequence_number, initialized_from_vehicle_state=True)

    def _explanation(self, scene: EncodedScene, outputs: Mapping[str, np.ndarray], stamp: float) -> PlannerExplanation:
        agents, maps = len(scene.agent_mask), len(scene.map_mask)
        attention = outputs["fusion_attention"][0].astype(np.float64)
        others = np.flatnonzero(scene.agent_mask & ~scene.agent_is_ego)
        rows = np.flatnonzero(scene.map_mask & (scene.map_lanelet_id >= 0))
        element_ids, inverse = np.unique(scene.map_lanelet_id[rows], return_inverse=True)
        element_attention = np.zeros(len(element_ids))
        np.add.at(element_attention, inverse, attention[agents:agents + maps][rows])
        pose = self.history.ego.pose  # the scene's origin
        x0, y0, h0 = pose.x, pose.y, pose.heading
        c, s = math.cos(h0), math.sin(h0)
        step = self.backend.info.step
        # Every agent at once (the node's cycle budget): its last position, then the predicted ones, in the map.
        last = scene.agents[others, -1].astype(np.float64)  # (agents, features)
        local = np.concatenate((last[:, None, 0:2], outputs["agent_prediction"][0, others].astype(np.float64)),
                               axis=1)  # (agents, 1 + steps, 2)
        x = x0 + c * local[..., 0] - s * local[..., 1]
        y = y0 + s * local[..., 0] + c * local[..., 1]
        dx, dy = np.diff(x, axis=1), np.diff(y, axis=1)
        # The heading: the last observed one, then the direction of each step; a still step keeps the one before.
        headings = np.concatenate(((h0 + np.arctan2(last[:, 3], last[:, 2]))[:, None], np.arctan2(dy, dx)), axis=1)
        moved = np.concatenate((np.ones((len(others), 1), bool), np.hypot(dx, dy) > _STILL), axis=1)
        held = np.maximum.accumulate(np.where(moved, np.arange(moved.shape[1]), 0), axis=1)
        poses = np.stack((x, y, np.take_along_axis(headings, held, axis=1)), axis=-1)
        predictions = [ObjectPrediction(int(agent_id), (PredictedPath(1.0, step, agent_poses),))
                       for agent_id, agent_poses in zip(scene.agent_ids[others], poses)]
        return PlannerExplanation(
            stamp=stamp, reference_sequence_number=self.sequence_number,
            agent_ids=scene.agent_ids[others], agent_attention=attention[others],
            map_element_ids=element_ids, map_element_attention=element_attention,
            object_predictions=tuple(predictions), grounding_time_step=step,
            lateral_offset_to_route=outputs["route_offset"][0], distance_to_corridor=outputs["corridor_distance"][0])


__all__ = ["BehaviorPlanner", "BehaviorPlannerParams", "LearnedPlannerOutput", "SHIPPED_MODEL", "default_params_file",
           "load_planner_params"]
