"""The trajectory supervision as a ROS 2 node: :class:`trajectory_supervision_node.core.TrajectorySupervisor` at 10 Hz.

Run: ``python -m trajectory_supervision_node.node --ros-args -p map:=urban [-p params_file:=FILE]
[-p vehicle_file:=FILE] [-p period:=0.1] [-p use_sim_time:=true] [-p lockstep:=true]``
plus the remappings of ``planning_common.interfaces.ros_remap_args("trajectory_supervision")``.

ROS parameters (the supervision's own are in ``config/params.yaml``, validated at start):

* ``map`` (required): a shipped map name (``urban``, ``test_track``) or a Lanelet2 ``.osm`` path;
* ``params_file`` / ``vehicle_file``: "" for the shipped files;
* ``period`` (s, (0, 1]): the cycle, on the node clock, so ``use_sim_time`` drives it;
* ``lockstep``: answer the simulator's lock-step protocol after every cycle, and let the core
  cap the solve by iterations and a generous wall time instead of the real-time budget.

The node is the stack's one planner adapter (``planning_common.ros.planner_node``): each message
is converted to its core type on arrival and the latest of each input kept (a message that cannot
be converted is kept as rejected: the core sees no input, the status and ``/diagnostics`` say why).
Each cycle the core judges the inputs against the node clock and solves; the node publishes the
supervised trajectory on ``~/output/trajectory`` only on success, and on every cycle the
``planning_msgs/SupervisionStatus`` on ``~/output/status``, the markers on ``~/output/markers`` and
a status on ``/diagnostics``. An exception in the core becomes a failed status; the node never
dies of an input.
"""

from __future__ import annotations

import sys

from rclpy.time import Time

from planning_common.planning import PlanningInput
from planning_common.supervision import reference_source
from planning_common.ros.conversions import supervision_report_to_msg
from planning_common.ros.planner_node import EGO_STATE_INPUT, OBJECTS_INPUT, REFERENCE_INPUT, ROUTE_INPUT, PlannerNode
from planning_common.ros.runner import PlannerNodeSettings, run_node
from trajectory_supervision_node.checker import CONSTRAINT_GROUPS
from trajectory_supervision_node.core import (Initialization, SupervisionReport, SupervisionResult,
                                              TrajectorySupervisor)
from trajectory_supervision_node.markers import supervision_markers
from trajectory_supervision_node.params import load_supervision_params

NODE_KEY = "trajectory_supervision"


class TrajectorySupervisionNode(PlannerNode):
    """The supervision core behind the shared planner adapter (see the module docstring)."""

    NODE_KEY = NODE_KEY
    HARDWARE_ID = "trajectory_supervision_node"
    INPUTS = (REFERENCE_INPUT, EGO_STATE_INPUT, OBJECTS_INPUT, ROUTE_INPUT)
    TRIGGERS = ("reference",)  # on the car: supervise each reference as it comes, not on the next tick

    def build_planner(self, settings: PlannerNodeSettings) -> TrajectorySupervisor:
        params, vehicle, hdmap = self.load_files(settings, load_supervision_params)
        return TrajectorySupervisor(hdmap, params, vehicle)

    @property
    def supervisor(self) -> TrajectorySupervisor:
        return self.planner

    def create_publishers(self) -> None:
        self.status_publisher = self.create_port_publisher("~/output/status")
        self.markers_publisher = self.create_port_publisher("~/output/markers")

    def publish_beside(self, output: SupervisionResult, inputs: PlanningInput, now_msg: Time) -> None:
        ego = inputs.ego
        text_at = (ego.pose.x, ego.pose.y) if ego is not None and ego.is_finite() else None
        self.markers_publisher.publish(supervision_markers(output, now_msg.to_msg(), text_position=text_at))
        # Last: a report that cannot be represented (e.g. a negative stamp) fails the cycle's diagnostics.
        self.status_publisher.publish(supervision_report_to_msg(output.report))

    def failed_output(self, inputs: PlanningInput, reason: str) -> SupervisionResult:
        """A failed report, so the status still answers the cycle: nothing to publish but the status."""
        zeros = {group: 0.0 for group in CONSTRAINT_GROUPS}
        reference = inputs.reference
        report = SupervisionReport(stamp=max(inputs.now, 0.0),
                                   reference_sequence_number=reference.sequence_number if reference is not None else 0,
                                   reference_source=reference_source(reference),
                                   output_sequence_number=0, success=False, solver_status="internal_error",
                                   iterations=0, solve_time=0.0, realtime_budget_exceeded=False,
                                   initialization=Initialization.VEHICLE_STATE, max_violation=zeros,
                                   max_slack=dict(zeros), reason=reason)
        return SupervisionResult(None, report, None, 0.0, None, None)


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = TrajectorySupervisionNode


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
