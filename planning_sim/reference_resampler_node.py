"""The learned-unsupervised ablation's relay (simulation only): the learned reference, resampled
from its 0.5 s steps to the switch's 0.1 s, onto the switch's supervised input -- no OCP between.

The switch's validator checks the point spacing a supervised trajectory needs, which 0.5 s steps
fail above 10 m/s; this relay makes the learned reference pass that check unchanged otherwise
(same stamp, source and sequence number: the switch and the metrics still see the planner's own
plan). It runs in the stack's lock-step after the planner and before the switch, through the
planners' one adapter, and the switch takes its output only with
``switch.require_supervision_status:=false``, which the switch refuses outside the simulator.

Run: ``python -m planning_sim.reference_resampler_node --ros-args -p map:=NAME`` (the map is
the shared planner parameter; the relay does not read it) plus the interface table's remappings.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass

from planning_common.freshness import stamp_problem
from planning_common.planning import Health, PlanningInput
from planning_common.resampling import resample_time
from planning_common.ros.planner_node import REFERENCE_INPUT, PlannerNode
from planning_common.ros.runner import PlannerNodeSettings, run_node
from planning_common.trajectory import Trajectory

NODE_KEY = "reference_resampler"
TIME_STEP = 0.1  # s, the switch's and the supervision's point spacing
MAX_AGE = 0.5  # s, an older reference is not relayed
FUTURE_TOLERANCE = 0.1  # s


@dataclass(frozen=True)
class Relayed:
    trajectory: Trajectory | None
    reason: str

    @property
    def health(self) -> Health:
        return Health.OK if self.trajectory is not None else Health.ERROR

    def diagnostic_values(self) -> Mapping[str, str]:
        return {"reason": self.reason}


class ReferenceResampler:
    """The relay's core: the latest reference at ``TIME_STEP``, or nothing and why."""

    def plan(self, inputs: PlanningInput) -> Relayed:
        reference = inputs.reference
        if reference is None:
            return Relayed(None, "; ".join(["no reference", *inputs.problems]))
        problem = stamp_problem("reference", inputs.now, reference.stamp, MAX_AGE, FUTURE_TOLERANCE)
        if problem:
            return Relayed(None, problem)
        try:
            return Relayed(resample_time(reference, TIME_STEP, float(reference.t[-1] - reference.t[0])),
                           "learned reference resampled")
        except ValueError as error:  # fewer than two points, non-finite values, times not increasing
            return Relayed(None, f"reference not resampled: {error}")


class ReferenceResamplerNode(PlannerNode):
    NODE_KEY = NODE_KEY
    HARDWARE_ID = "reference_resampler (simulation)"
    INPUTS = (REFERENCE_INPUT,)

    def build_planner(self, settings: PlannerNodeSettings) -> ReferenceResampler:
        return ReferenceResampler()


#: What ``run_node`` builds on the node; the simulator's in-process engine builds the same (``planning_sim.inprocess``).
ADAPTER = ReferenceResamplerNode


def main(argv: list[str] | None = None) -> int:
    return run_node(NODE_KEY, ADAPTER, argv)


if __name__ == "__main__":
    sys.exit(main())
