"""The one interface every planner of the stack implements (no rclpy).

Modelled on nuplan-devkit's ``AbstractPlanner``: a planner is handed one frozen
:class:`PlanningInput` per cycle -- the latest message of each input, converted,
or None where none arrived or it could not be used -- and returns an output that
satisfies :class:`PlannerOutput`: a trajectory or none, the reason, a health level,
and the values for ``/diagnostics``. What a planner publishes beside its trajectory
(the supervision's status, the learned planner's explanation) travels in its own
output type, which the node's adapter publishes.

:func:`timed_plan` is the one place a cycle is run: it times the call and turns an
exception into an ERROR output, so no planner can stop its node.
``planning_common.ros.planner_node.PlannerNode`` is the one ROS adapter around it.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from planning_common.scene import EgoState, ObjectList, Route, TrafficLightStates
from planning_common.trajectory import Trajectory


class Health(enum.IntEnum):
    """How a cycle went; the values are those of ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1  # a degraded but defined reaction (a safe stop, a failed supervision)
    ERROR = 2  # nothing usable was produced


@dataclass(frozen=True)
class PlanningInput:
    """What one planner cycle sees."""

    now: float  # s, the node clock
    ego: EgoState | None = None
    objects: ObjectList | None = None
    lights: TrafficLightStates | None = None
    route: Route | None = None  # latched: valid until replaced
    reference: Trajectory | None = None  # for planners that refine one (supervision)
    lockstep: bool = False  # the node runs in lock-step simulation (wall-time budgets do not apply)
    #: Inputs that arrived but could not be converted ("objects message unusable (ValueError: ...)");
    #: the planner sees None in their place.
    problems: tuple[str, ...] = ()


@runtime_checkable
class PlannerOutput(Protocol):
    """What a planner returns from one cycle; each planner has its own frozen type for it."""

    @property
    def trajectory(self) -> Trajectory | None: ...

    @property
    def reason(self) -> str: ...

    @property
    def health(self) -> Health: ...

    def diagnostic_values(self) -> Mapping[str, str]:
        """Key-value pairs for ``/diagnostics``, in a stable order (the adapter adds the timing)."""
        ...


@runtime_checkable
class Planner(Protocol):
    def plan(self, inputs: PlanningInput) -> PlannerOutput: ...


@dataclass(frozen=True)
class FailedCycle:
    """The output of a cycle whose planner raised: nothing to publish, ERROR."""

    reason: str
    trajectory: None = None

    @property
    def health(self) -> Health:
        return Health.ERROR

    def diagnostic_values(self) -> Mapping[str, str]:
        return {"reason": self.reason}


@dataclass(frozen=True)
class TimedOutput:
    output: PlannerOutput
    compute_time: float  # s, wall time of the planner's call
    error: BaseException | None = None  # what the planner raised, if it did


def timed_plan(planner: Planner, inputs: PlanningInput) -> TimedOutput:
    """Run one cycle of ``planner``, timed; an exception becomes a :class:`FailedCycle`."""
    started = time.perf_counter()
    try:
        output = planner.plan(inputs)
    except Exception as error:  # noqa: BLE001 -- a planner must not stop its node
        return TimedOutput(FailedCycle(f"internal error: {error!r}"), time.perf_counter() - started, error)
    return TimedOutput(output, time.perf_counter() - started)
