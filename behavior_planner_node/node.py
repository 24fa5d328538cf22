"""The learned behaviour planner as a ROS 2 node: :class:`behavior_planner_node.core.BehaviorPlanner` at 10 Hz.

Run: ``python -m behavior_planner_node.node --ros-args -p map:=test_track [-p params_file:=FILE]
[-p vehicle_file:=FILE] [-p period:=0.1] [-p use_sim_time:=true] [-p lockstep:=true]``
plus the remappings of ``planning_common.interfaces.ros_remap_args("behavior_planner")``.

ROS parameters: the shared planner parameters (``map`` required, ``params_file``,
``vehicle_file``, ``period``, ``lockstep``) and the core's own from ``config/params.yaml``
(``model``, ``scene_encoder``, ``backend``, ``device``, ``threads``, the input timeouts; ``-p
model:=DIR`` overrides), validated at start. The scene is encoded as the model file records its training encoded it;
``scene_encoder`` (a configuration file) is optional and, where given, must be that configuration.
A missing, truncated or incompatible model file (another scene-encoder configuration than
``scene_encoder``'s, another format version) or a bad encoder file stops the start with one line
naming the file and the mismatch.

The node is the stack's one planner adapter (``planning_common.ros.planner_node``): each cycle
it hands the latest ego state, objects, lights and route to the core, publishes the reference on
``~/output/trajectory`` (``/planning/reference``) and its explanation on ``~/output/explanation``
(``/planning/explanation``) when there is one, and on ``/diagnostics`` the reason, the
scene-building and inference times and the model's name, version and file hash. Stale or
unusable input, a NaN in the scene or a non-finite network output: no reference, the reason on
``/diagnostics`` (the switch then selects the fallback).
"""

from __future__ import annotations

import gc
import sys

from rclpy.time import Time

from behavior_planner_node.core import BehaviorPlanner, LearnedPlannerOutput, load_planner_params
from behavior_planner_node.inference import open_backend
from behavior_planner_node.model_file import ModelFileError
from planning_common.planning import PlanningInput
from planning_common.ros.conversions import explanation_to_msg
from planning_common.ros.planner_node import (EGO_STATE_INPUT, OBJECTS_INPUT, ROUTE_INPUT, TRAFFIC_LIGHTS_INPUT,
                                              PlannerNode)
from planning_common.ros.runner import PlannerNodeSettings, StartupError, run_node
from planning_common.scene_encoder import load_encoder_params

NODE_KEY = "behavior_planner"


class BehaviorPlannerNode(PlannerNode):
    """The learned planner core behind the shared planner adapter (see the module docstring)."""

    NODE_KEY = NODE_KEY
    HARDWARE_ID = "behavior_planner_node"
    INPUTS = (EGO_STATE_INPUT, OBJECTS_INPUT, TRAFFIC_LIGHTS_INPUT, ROUTE_INPUT)

    def build_planner(self, settings: PlannerNodeSettings) -> BehaviorPlanner:
        params, vehicle, hdmap = self.load_files(settings, load_planner_params)
        try:  # a named encoder file is the deployment's expectation, checked against the model's own
            expected = load_encoder_params(params.scene_encoder) if params.scene_encoder else None
        except ValueError as error:  # ParameterError: a missing or malformed file, a value out of range
            raise StartupError(f"scene_encoder: {error}") from None
        try:
            backend = open_backend(params.model_path, params.backend, expected, params.device, params.threads)
        except (ModelFileError, ImportError) as error:
            raise StartupError(f"model: {error}") from None
        info = backend.info
        encoder = info.encoder  # the configuration the model file records: the one it was trained with
        self.node.get_logger().info(f"model {info.name} {info.version} ({info.path}, sha256 {info.sha256[:12]}) "
                                    f"on {backend.name}, {params.threads} thread(s)")
        planner = BehaviorPlanner(hdmap, params, vehicle, backend, encoder)
        # Everything loaded so far (map, encoder, model) lives as long as the process: out of the
        # garbage collector's sight, so that its collections in the 10 Hz cycle stay short.
        gc.freeze()
        return planner

    def create_publishers(self) -> None:
        self.explanation_publisher = self.create_port_publisher("~/output/explanation")

    def publish_beside(self, output: LearnedPlannerOutput, inputs: PlanningInput, now_msg: Time) -> None:
        if getattr(output, "explanation", None) is not None:
            self.explanation_publisher.publish(explanation_to_msg(output.explanation))


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = BehaviorPlannerNode


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
