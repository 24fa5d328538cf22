"""planning_common.planning: the one planner interface -- both planning cores satisfy it, and
timed_plan times every call and turns a planner's exception into an ERROR cycle."""

from __future__ import annotations

import pytest

from planning_common.maps import HDMap
from planning_common.planning import FailedCycle, Health, Planner, PlannerOutput, PlanningInput, timed_plan
from planning_common.scene import EgoState, ObjectList, Pose2D, TrafficLightStates
from safety_fallback_node.core import FallbackPlanner, FallbackState
from planning_common.vehicle import load_vehicle
from trajectory_supervision_node.core import TrajectorySupervisor
from trajectory_supervision_node.params import load_supervision_params


@pytest.fixture(scope="module")
def track() -> HDMap:
    return HDMap.load_shipped("test_track")


def _supervisor(track: HDMap) -> TrajectorySupervisor:
    return TrajectorySupervisor(track, load_supervision_params(), load_vehicle())


def _scene(track: HDMap) -> PlanningInput:
    route = track.plan_route(Pose2D(20.0, 0.0, 0.0), Pose2D(450.0, 0.0, 0.0)).to_route(0.0)
    return PlanningInput(now=0.0, ego=EgoState(0.0, Pose2D(30.0, 0.0, 0.0), 5.0, 0.0, 0.0, 0.0),
                         objects=ObjectList(0.0), lights=TrafficLightStates(0.0), route=route)


def test_both_planning_cores_are_planners_and_their_outputs_planner_outputs(track):
    inputs = _scene(track)
    for planner in (FallbackPlanner(track), _supervisor(track)):
        assert isinstance(planner, Planner)
        timed = timed_plan(planner, inputs)
        assert isinstance(timed.output, PlannerOutput) and timed.error is None and timed.compute_time > 0.0
        assert isinstance(timed.output.reason, str) and isinstance(timed.output.health, Health)
        assert all(isinstance(k, str) and isinstance(v, str) for k, v in timed.output.diagnostic_values().items())
    fallback = timed_plan(FallbackPlanner(track), inputs).output
    assert fallback.trajectory is not None and fallback.state == FallbackState.FOLLOW_ROUTE
    # Without a reference the supervision has nothing to supervise: a WARN with the reason, no trajectory.
    supervised = timed_plan(_supervisor(track), inputs).output
    assert supervised.trajectory is None and supervised.health == Health.WARN and "no reference" in supervised.reason


def test_a_planner_that_raises_gives_an_error_cycle_with_the_reason(track):
    class Exploding:
        def plan(self, inputs: PlanningInput):
            raise ZeroDivisionError("no")

    timed = timed_plan(Exploding(), _scene(track))
    assert isinstance(timed.output, FailedCycle) and isinstance(timed.error, ZeroDivisionError)
    assert timed.output.trajectory is None and timed.output.health == Health.ERROR
    assert "internal error" in timed.output.reason and "ZeroDivisionError" in timed.output.reason


def test_the_input_is_frozen_and_needs_only_the_time():
    inputs = PlanningInput(now=1.0)
    assert inputs.ego is None and inputs.reference is None and not inputs.lockstep and inputs.problems == ()
    with pytest.raises(AttributeError):
        inputs.now = 2.0  # type: ignore[misc]
