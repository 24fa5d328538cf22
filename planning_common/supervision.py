"""What the trajectory supervision reports about each cycle (no ROS, no CasADi).

Here, below the nodes, because both sides of ``planning_msgs/SupervisionStatus`` use it: the
supervision node fills it, the switch and the tools read it, and the message conversions in
``planning_common.ros.conversions`` must not import a node package.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from planning_common.trajectory import TrajectorySource


class Initialization(enum.IntEnum):
    """Where the OCP's initial state came from (values of SupervisionStatus.INIT_*)."""

    PREVIOUS_PLAN = 0
    VEHICLE_STATE = 1


@dataclass(frozen=True)
class SupervisionReport:
    stamp: float  # s
    reference_sequence_number: int
    reference_source: TrajectorySource  # of the reference answered; UNKNOWN when none arrived
    output_sequence_number: int  # 0 on failure
    success: bool
    solver_status: str
    iterations: int
    solve_time: float  # s, wall clock inside the solver
    realtime_budget_exceeded: bool
    initialization: Initialization
    max_violation: dict[str, float]  # constraint group -> max violation on the output (checker units)
    max_slack: dict[str, float]  # same keys; 0 for hard groups
    reason: str  # "" on success


def reference_source(reference) -> TrajectorySource:
    """The source of the reference a report answers (a ``Trajectory`` or None): UNKNOWN without one."""
    return TrajectorySource.UNKNOWN if reference is None else TrajectorySource(reference.source)
