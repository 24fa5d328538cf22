"""Selection between the supervised and the fallback trajectory.

Pure Python, no ROS. :class:`TrajectorySwitch` is called once per cycle with
the latest inputs and returns a :class:`Decision`: which trajectory to
publish (or none), the reason code of ``planning_msgs/SwitchDecision`` and the
diagnostic level.

Order of the verdicts on the supervised trajectory, first match wins:
missing -> stale (the validator's age check) -> invalid (any other critical
check) -> SupervisionStatus missing or stale -> status reports failure ->
status answers another sequence number -> a rule vetoes -> hysteresis. A
status is *confirmation*: without one that answers exactly this trajectory's
sequence number, the supervised plan is not used. The rules (geofence, competence) are
about the learned planner: they judge a supervised plan whose status names a learned reference
(or names none), not one supervised from the fallback's reference.

When the supervised trajectory is not used, the fallback is validated with
the same checks. If it fails too, nothing is published (the controller then
performs its own controlled stop): an old trajectory is never re-stamped.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace
from typing import Protocol, Sequence

import numpy as np

from planning_common.freshness import future_tolerance_parameter, stamp_problem
from planning_common.geometry import points_in_polygon
from planning_common.params import parameter
from planning_common.maps.stop_lines import RouteStopLines
from planning_common.scene import EgoState, ObjectList, TrafficLightStates
from planning_common.trajectory import Trajectory, TrajectorySource
from trajectory_switch_node.validator import TrajectoryValidator, ValidationContext, ValidationResult


class Reason(enum.IntEnum):
    """Values equal ``planning_msgs/SwitchDecision.REASON_*``."""

    SUPERVISED_OK = 0
    SUPERVISED_MISSING = 1
    SUPERVISED_STALE = 2
    SUPERVISED_INVALID = 3
    SUPERVISION_FAILED = 4
    STATUS_MISSING = 5
    STATUS_MISMATCH = 6
    HYSTERESIS = 7
    RULE = 8
    FALLBACK_SAFE_STOP = 9
    BOTH_INVALID = 10


class Level(enum.IntEnum):
    """Values equal ``diagnostic_msgs/DiagnosticStatus`` levels."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class SupervisionVerdict:
    """The fields of ``planning_msgs/SupervisionStatus`` the switch needs."""

    stamp: float  # s
    output_sequence_number: int  # sequence number of the supervised trajectory it confirms; 0 on failure
    success: bool
    reason: str = ""
    reference_source: TrajectorySource = TrajectorySource.UNKNOWN  # of the reference that was supervised


@dataclass(frozen=True)
class SwitchInputs:
    """The latest message of every input (None: never received)."""

    now: float  # s, node clock
    supervised: Trajectory | None = None
    status: SupervisionVerdict | None = None
    fallback: Trajectory | None = None
    ego: EgoState | None = None
    objects: ObjectList | None = None
    lights: TrafficLightStates | None = None
    stop_lines: RouteStopLines | None = None  # the latched route's light stop lines on the switch's map


# --------------------------------------------------------------------------- rules


class SwitchRule(Protocol):
    """A pluggable veto on the supervised trajectory; rules run in list order."""

    name: str

    def veto(self, trajectory: Trajectory, inputs: SwitchInputs) -> str:
        """Why the supervised ``trajectory`` must not be used; "" to allow it."""


@dataclass(frozen=True)
class GeofenceRule:
    """The learned planner is competent only inside a polygon (map frame, m): every point must lie in it."""

    polygon: np.ndarray  # (M, 2), M >= 3
    name: str = "geofence"

    def __post_init__(self) -> None:
        polygon = np.asarray(self.polygon, dtype=np.float64).reshape(-1, 2)
        if len(polygon) < 3 or not np.all(np.isfinite(polygon)):
            raise ValueError("a geofence needs at least 3 finite vertices")
        object.__setattr__(self, "polygon", polygon)

    def veto(self, trajectory: Trajectory, inputs: SwitchInputs) -> str:
        inside = points_in_polygon(np.column_stack((trajectory.x, trajectory.y)), self.polygon)
        if np.all(inside):
            return ""
        first = int(np.argmin(inside))
        return f"point {first} ({trajectory.x[first]:.1f}, {trajectory.y[first]:.1f}) m outside the geofence"


@dataclass(frozen=True)
class CompetenceRule:
    """The learned planner is trusted only up to a speed (m/s), for the ego and along its plan."""

    max_speed: float  # m/s
    name: str = "competence"

    def veto(self, trajectory: Trajectory, inputs: SwitchInputs) -> str:
        ego_speed = abs(inputs.ego.velocity) if inputs.ego is not None else 0.0
        speed = max(float(np.abs(trajectory.velocity).max()), ego_speed)
        return f"speed {speed:.2f} m/s above the competence limit {self.max_speed:.2f}" if speed > self.max_speed else ""


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class SwitchParams:
    hysteresis_cycles: int = parameter(5, unit="cycles", low=1, high=1000,
                                       description="consecutive good cycles before returning to the supervised plan")
    status_max_age: float = parameter(0.3, unit="s", low=0.01, high=10.0,
                                      description="an older SupervisionStatus counts as missing")
    future_tolerance: float = future_tolerance_parameter()
    warn_after: int = parameter(1, unit="cycles", low=1, high=1000,
                                description="consecutive cycles without the supervised plan before WARN")
    error_after: int = parameter(20, unit="cycles", low=1, high=10000,
                                 description="consecutive cycles without the supervised plan before ERROR")
    require_supervision_status: bool = parameter(
        True, unit="-", description="a supervised trajectory needs a SupervisionStatus confirming it; false only in "
                                    "simulation (lock-step, simulated time: the node refuses it otherwise), for the "
                                    "learned-unsupervised ablation")

    def __post_init__(self) -> None:
        if self.error_after < self.warn_after:
            raise ValueError(f"error_after ({self.error_after}) must not be below warn_after ({self.warn_after})")


@dataclass(frozen=True)
class GeofenceParams:
    enable: bool = parameter(False, unit="-", description="apply the geofence rule")
    polygon: tuple[float, ...] = parameter((), unit="m", description="flat x0, y0, x1, y1, ... in the map frame")


@dataclass(frozen=True)
class CompetenceParams:
    enable: bool = parameter(False, unit="-", description="apply the planner-competence rule")
    max_speed: float = parameter(20.0, unit="m/s", low=0.0, high=100.0,
                                 description="fastest ego or planned speed the learned planner is trusted with")


@dataclass(frozen=True)
class RuleParams:
    """The shipped rules, applied in this order: geofence, then competence."""

    geofence: GeofenceParams = field(default_factory=GeofenceParams)
    competence: CompetenceParams = field(default_factory=CompetenceParams)


def build_rules(params: RuleParams) -> list[SwitchRule]:
    """The enabled rules of a parameter set, in evaluation order."""
    rules: list[SwitchRule] = []
    if params.geofence.enable:
        if len(params.geofence.polygon) % 2:
            raise ValueError("rules.geofence.polygon needs an even number of values (x, y pairs)")
        rules.append(GeofenceRule(np.array(params.geofence.polygon)))
    if params.competence.enable:
        rules.append(CompetenceRule(params.competence.max_speed))
    return rules


# --------------------------------------------------------------------------- the switch


@dataclass(frozen=True)
class Decision:
    trajectory: Trajectory | None  # what to publish this cycle; None: publish nothing
    reason_code: Reason
    reason: str  # human-readable
    level: Level  # diagnostic level after this cycle
    supervised_result: ValidationResult | None = None  # None when there was no supervised trajectory
    fallback_result: ValidationResult | None = None  # None when the fallback was not needed or missing
    left_supervised: bool = False  # the supervised plan was selected last cycle and is not now (event trigger)

    @property
    def source(self) -> TrajectorySource:
        return self.trajectory.source if self.trajectory is not None else TrajectorySource.UNKNOWN


class TrajectorySwitch:
    """Stateful selection: hysteresis, the previously selected trajectory and the failure counter."""

    def __init__(self, params: SwitchParams, validator: TrajectoryValidator, rules: Sequence[SwitchRule] = ()) -> None:
        self.params = params
        self.validator = validator
        self.rules = list(rules)
        self.good_cycles = 0  # consecutive cycles in which the supervised plan was usable
        # Start as if on the fallback: a just-started supervisor has to prove
        # itself for N cycles like one that has just recovered.
        self.on_supervised = False
        self.failure_cycles = 0  # consecutive cycles without the supervised plan (diagnostics)
        self.previous: Trajectory | None = None
        self.seen_input = False

    def step(self, inputs: SwitchInputs) -> Decision:
        """Decide one cycle."""
        was_on_supervised = self.on_supervised
        decision = self._decide(inputs)
        if was_on_supervised and decision.reason_code != Reason.SUPERVISED_OK:
            decision = replace(decision, left_supervised=True)
        return decision

    def _decide(self, inputs: SwitchInputs) -> Decision:
        self.seen_input = self.seen_input or inputs.supervised is not None or inputs.fallback is not None
        context = ValidationContext(now=inputs.now, ego=inputs.ego, objects=inputs.objects, previous=self.previous,
                                    lights=inputs.lights, stop_lines=inputs.stop_lines)
        supervised_result = (self.validator.validate(inputs.supervised, context)
                             if inputs.supervised is not None else None)
        reason_code, reason = self._judge_supervised(inputs, supervised_result)
        self.good_cycles = self.good_cycles + 1 if reason_code is None else 0
        if reason_code is None:
            if self.on_supervised or self.good_cycles >= self.params.hysteresis_cycles:
                return self._select_supervised(inputs, supervised_result, "supervised trajectory valid and confirmed")
            reason_code = Reason.HYSTERESIS
            reason = f"supervised good for {self.good_cycles} of {self.params.hysteresis_cycles} cycles"
        self.on_supervised = False
        return self._select_fallback(inputs, context, reason_code, reason, supervised_result)

    def _judge_supervised(self, inputs: SwitchInputs, result: ValidationResult | None) -> tuple[Reason | None, str]:
        """Why the supervised trajectory cannot be used this cycle; (None, "") when it can."""
        supervised, status = inputs.supervised, inputs.status
        if supervised is None or result is None:
            return Reason.SUPERVISED_MISSING, "no supervised trajectory received"
        if any(r.name == "age" for r in result.critical_failures):
            return Reason.SUPERVISED_STALE, f"supervised {result.summary()}"
        if not result.valid:
            return Reason.SUPERVISED_INVALID, f"supervised failed validation: {result.summary()}"
        if status is None and not self.params.require_supervision_status:
            return self._rule_veto(supervised, inputs, TrajectorySource.UNKNOWN)  # unsupervised ablation (simulation)
        if status is None:
            return Reason.STATUS_MISSING, "no SupervisionStatus confirms the supervised trajectory"
        problem = stamp_problem("SupervisionStatus", inputs.now, status.stamp, self.params.status_max_age,
                                self.params.future_tolerance)
        if problem:
            return Reason.STATUS_MISSING, f"{problem}: it cannot confirm the supervised trajectory"
        if not status.success:
            return Reason.SUPERVISION_FAILED, f"supervision failed: {status.reason or 'no reason given'}"
        if status.output_sequence_number != supervised.sequence_number:
            return Reason.STATUS_MISMATCH, (f"status confirms sequence number {status.output_sequence_number}, "
                                            f"trajectory has {supervised.sequence_number}")
        return self._rule_veto(supervised, inputs, status.reference_source)

    def _rule_veto(self, supervised, inputs: SwitchInputs, reference_source: TrajectorySource) -> tuple[Reason | None, str]:
        # A reference from a deterministic planner is not the learned planner's: its rules do not judge it.
        # UNKNOWN (an older supervision that does not say) is judged, the cautious choice.
        deterministic = reference_source in (TrajectorySource.FALLBACK, TrajectorySource.SAFE_STOP)
        for rule in () if deterministic else self.rules:
            veto = rule.veto(supervised, inputs)
            if veto:
                return Reason.RULE, f"rule {rule.name}: {veto}"
        return None, ""

    def _select_supervised(self, inputs: SwitchInputs, result: ValidationResult | None, reason: str) -> Decision:
        self.on_supervised = True
        self.failure_cycles = 0
        self.previous = inputs.supervised
        return Decision(inputs.supervised, Reason.SUPERVISED_OK, reason, Level.OK, result)

    def _select_fallback(self, inputs: SwitchInputs, context: ValidationContext, reason_code: Reason, reason: str,
                         supervised_result: ValidationResult | None) -> Decision:
        fallback = inputs.fallback
        fallback_result = self.validator.validate(fallback, context) if fallback is not None else None
        if fallback is None or not fallback_result.valid:
            if reason_code == Reason.HYSTERESIS:
                # The supervised plan passed everything this cycle; driving it
                # beats publishing nothing because the fallback is unusable.
                return self._select_supervised(inputs, supervised_result,
                                               "fallback unusable; validated supervised trajectory used before "
                                               "the hysteresis elapsed")
            self._count_failure(reason_code)
            self.previous = None  # nothing selected: the next candidate is not compared with an old plan
            why = "no fallback received" if fallback is None else f"fallback failed validation: {fallback_result.summary()}"
            # Before any trajectory arrived there is nothing to fail yet: stay OK while the stack starts.
            level = Level.ERROR if self.seen_input else Level.OK
            return Decision(None, Reason.BOTH_INVALID, f"{reason}; {why}", level, supervised_result, fallback_result)
        self._count_failure(reason_code)
        self.previous = fallback
        if fallback.source == TrajectorySource.SAFE_STOP:
            reason_code, reason = Reason.FALLBACK_SAFE_STOP, f"fallback reports a safe stop ({reason})"
        return Decision(fallback, reason_code, reason, self._escalated_level(), supervised_result, fallback_result)

    def _count_failure(self, reason_code: Reason) -> None:
        # Waiting out the hysteresis is the supervised plan recovering, not failing.
        self.failure_cycles = 0 if reason_code == Reason.HYSTERESIS else self.failure_cycles + 1

    def _escalated_level(self) -> Level:
        if self.failure_cycles >= self.params.error_after:
            return Level.ERROR
        return Level.WARN if self.failure_cycles >= self.params.warn_after else Level.OK


__all__ = [
    "CompetenceParams", "CompetenceRule", "Decision", "GeofenceParams", "GeofenceRule", "Level", "Reason",
    "RuleParams", "SupervisionVerdict", "SwitchInputs", "SwitchParams", "SwitchRule", "TrajectorySwitch",
    "build_rules", "points_in_polygon",
]
