"""The learned planner node's cycle, timed: message conversion in, scene building, inference and
message conversion out, on the dense urban scene, with the PyTorch and the ONNX Runtime backends
side by side on the same weights and the same inputs.

Each cycle is what ``behavior_planner_node`` does per timer tick: the latest ego state, object
list (59 agents), lights and route messages become core types (``planning_common.ros.conversions``),
the core extends its history and builds the scene, the network runs, and the reference and its
explanation become messages. The inputs move on by 0.1 s per cycle (the agents at their speeds),
so the history is a live one, and their motion starts over every ``MOTION_WINDOW``: left to drive on,
the agents leave the encoder's radius (after 10 s, 8 of the 31 whose motion the network predicts
remained: measured), and most cycles would time a sparse scene. The model is the shipped one
(``behavior_planner_node.core.SHIPPED_MODEL``), another folder, or -- where none is given or shipped -- a freshly
initialised network of the shipped configuration (the time depends on the shape, not on the weights).
Reports; asserts nothing.
"""

from __future__ import annotations

import dataclasses
import gc
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

#: ms, the issue's target for the node cycle's p99 on one thread with the shipped backend
TARGET_P99_MS = 15.0
#: s of motion after which the scene's agents and ego start over from their first poses (stamps go on)
MOTION_WINDOW = 2.0


def _inputs(cycles: int):
    """Per cycle the four input messages of the dense urban scene, 0.1 s apart."""
    from planning_bench.scene import dense_urban_scene
    from planning_common.ros.conversions import (ego_state_to_msg, object_list_to_msg, route_to_msg,
                                                 traffic_lights_to_msg)
    from planning_common.scene import (EgoState, ObjectList, Pose2D, Route, TrackedObject, TrafficLight,
                                       TrafficLightStates)

    encoder, scene = dense_urban_scene()
    route = route_to_msg(Route(0.0, encoder.hdmap.map_id, tuple(scene.route_lanelet_ids), scene.goal))
    messages = []
    for k in range(cycles):
        t = 100.0 + 0.1 * k
        moved = (0.1 * k) % MOTION_WINDOW  # s of motion since the scene last started over

        def pose(history, moved=moved):
            x, y, heading, vx, vy = history.states[-1]
            return Pose2D(x + vx * moved, y + vy * moved, heading), (vx, vy)

        ego_pose, (vx, vy) = pose(scene.ego)
        ego = EgoState(t, ego_pose, float(np.hypot(vx, vy)), 0.0, 0.0, 0.0)
        objects = ObjectList(t, tuple(TrackedObject(a.id, a.object_class, pose(a)[0], pose(a)[1], (0.0, 0.0),
                                                    a.length, a.width, 1.5, 1.0) for a in scene.agents))
        lights = TrafficLightStates(t, tuple(TrafficLight(i, s) for i, s in scene.lights.items()))
        messages.append((t, ego_state_to_msg(ego), object_list_to_msg(objects), traffic_lights_to_msg(lights), route))
    return encoder.hdmap, messages


def _model_folder(model: str | None, scratch: Path) -> tuple[Path, str]:
    import torch

    from behavior_planner_node.core import SHIPPED_MODEL
    from behavior_planner_node.model_file import save_model
    from behavior_planner_node.network import PlannerNetwork, load_network_config
    from planning_common.scene_encoder import load_encoder_params
    from planning_learning.export import export_onnx

    if model is not None:
        return Path(model), "given"
    if (SHIPPED_MODEL / "model.onnx").is_file():
        return SHIPPED_MODEL, "shipped"
    torch.manual_seed(0)
    save_model(scratch / "model.safetensors", PlannerNetwork(load_network_config(), load_encoder_params()),
               name="untrained", version="0")
    export_onnx(scratch / "model.safetensors", scratch / "model.onnx")
    return scratch, "untrained (no shipped model)"


def _summary(ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}


def bench_planner(model: str | None, cycles: int, threads: int, echo: Callable[[str], None] = print) -> dict:
    from behavior_planner_node.core import BehaviorPlanner, BehaviorPlannerParams
    from behavior_planner_node.inference import open_backend
    from planning_common.planning import PlanningInput
    from planning_common.ros.conversions import (ego_state_from_msg, explanation_to_msg, object_list_from_msg,
                                                 route_from_msg, traffic_lights_from_msg, trajectory_to_msg)
    from planning_common.vehicle import load_vehicle

    warm_up = 20
    hdmap, messages = _inputs(cycles + warm_up)
    vehicle = load_vehicle()
    figures = {}
    with tempfile.TemporaryDirectory(prefix="hplan-bench-planner-") as scratch:
        folder, which = _model_folder(model, Path(scratch))
        for backend in ("torch", "onnxruntime"):
            params = BehaviorPlannerParams(model=str(folder), backend=backend, threads=threads)
            inference = open_backend(folder, backend, None, "cpu", threads)  # encoded as the model records
            planner = BehaviorPlanner(hdmap, params, vehicle, inference, inference.info.encoder)
            gc.freeze()  # as the node does after loading
            rows = []
            for k, (t, ego, objects, lights, route) in enumerate(messages):
                started = time.perf_counter()
                inputs = PlanningInput(now=t, ego=ego_state_from_msg(ego), objects=object_list_from_msg(objects),
                                       lights=traffic_lights_from_msg(lights), route=route_from_msg(route))
                converted = time.perf_counter()
                output = planner.plan(inputs)
                planned = time.perf_counter()
                if output.trajectory is None:
                    raise RuntimeError(f"the benchmark scene gave no reference: {output.reason}")
                trajectory_to_msg(output.trajectory), explanation_to_msg(output.explanation)
                done = time.perf_counter()
                if k >= warm_up:
                    rows.append((done - started, converted - started, output.scene_time, output.inference_time,
                                 done - planned))
            figures[backend] = np.array(rows) * 1e3
            info = inference.info
    echo(f"behaviour planner node cycle, dense urban scene ({len(messages[0][2].objects)} objects), model {info.name} "
         f"{info.version} ({which}), {threads} thread(s), {cycles} cycles after {warm_up} warm-up:")
    echo(f"  {'backend':12s} {'cycle median':>12s} {'p95':>8s} {'p99':>8s} | {'msgs in':>8s} {'scene':>8s} "
         f"{'network':>8s} {'msgs out':>8s}  (medians, ms)")
    result = {}
    for backend, ms in figures.items():
        cycle = _summary(ms[:, 0])
        parts = {name: float(np.median(ms[:, k])) for k, name in
                 enumerate(("input_conversion", "scene", "inference", "output_conversion"), start=1)}
        result[backend] = {**cycle, **{f"{name}_median_ms": value for name, value in parts.items()}}
        echo(f"  {backend:12s} {cycle['median_ms']:12.2f} {cycle['p95_ms']:8.2f} {cycle['p99_ms']:8.2f} | "
             + " ".join(f"{value:8.2f}" for value in parts.values()))
    ratio = result["torch"]["p99_ms"] / result["onnxruntime"]["p99_ms"]
    shipped = BehaviorPlannerParams().backend
    echo(f"  p99 torch / onnxruntime: {ratio:.2f}x; the shipped backend ({shipped}) p99 "
         f"{result[shipped]['p99_ms']:.2f} ms against the {TARGET_P99_MS:.0f} ms target")
    return {"threads": threads, "cycles": cycles, "model": dataclasses.asdict(info) | {"path": str(info.path),
                                                                                    "encoder": None},
            "backends": result}


__all__ = ["TARGET_P99_MS", "bench_planner"]
