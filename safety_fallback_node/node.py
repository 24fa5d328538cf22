"""The safety fallback as a ROS 2 node: :class:`safety_fallback_node.core.FallbackPlanner` at 10 Hz.

Run: ``python -m safety_fallback_node.node --ros-args -p map:=urban [-p params_file:=FILE]
[-p vehicle_file:=FILE] [-p period:=0.1] [-p use_sim_time:=true] [-p lockstep:=true]``
plus the remappings of ``planning_common.interfaces.ros_remap_args("safety_fallback")``.

ROS parameters (the planner's own are in ``config/params.yaml``, validated at start):

* ``map`` (required): a shipped map name (``urban``, ``test_track``) or a Lanelet2 ``.osm`` path;
* ``params_file`` / ``vehicle_file``: "" for the shipped files;
* ``period`` (s, (0, 1]): the cycle, on the node clock, so ``use_sim_time`` drives it;
* ``lockstep``: answer the simulator's lock-step protocol after every cycle.

The node is the stack's one planner adapter (``planning_common.ros.planner_node``): each cycle
it hands the latest input of each kind to the core (the core judges staleness against the node
clock: objects and lights periodic, the latched route valid until replaced, the ego state needed
for any trajectory), publishes the trajectory on ``~/output/trajectory`` when there is one, and
its state, reason and processing time on ``/diagnostics``. A message that cannot be converted
counts as missing (objects or lights: a safe stop), and says so on ``/diagnostics``.
"""

from __future__ import annotations

import sys

from planning_common.ros.planner_node import (EGO_STATE_INPUT, OBJECTS_INPUT, ROUTE_INPUT, TRAFFIC_LIGHTS_INPUT,
                                              PlannerNode)
from planning_common.ros.runner import PlannerNodeSettings, run_node
from safety_fallback_node.core import FallbackPlanner, load_fallback_params

NODE_KEY = "safety_fallback"


class SafetyFallbackNode(PlannerNode):
    """The fallback core behind the shared planner adapter (see the module docstring)."""

    NODE_KEY = NODE_KEY
    HARDWARE_ID = "safety_fallback_node"
    INPUTS = (EGO_STATE_INPUT, OBJECTS_INPUT, TRAFFIC_LIGHTS_INPUT, ROUTE_INPUT)

    def build_planner(self, settings: PlannerNodeSettings) -> FallbackPlanner:
        params, vehicle, hdmap = self.load_files(settings, load_fallback_params)
        return FallbackPlanner(hdmap, params, vehicle)


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = SafetyFallbackNode


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
