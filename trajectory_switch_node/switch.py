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
sequence number, the supervised plan is not used. The rules (geofence, competence, progress) are
about the learned planner: they judge a supervised plan whose status names a learned reference
(or names none), not one supervised from the fallback's reference.

When the supervised trajectory is not used, the fallback is validated with
the same checks. If it fails too, nothing is published (the controller then
performs its own controlled stop): an old trajectory is never re-stamped.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace
from typing import Protocol, Sequence

import numpy as np

from planning_common.freshness import future_tolerance_parameter, stamp_problem
from planning_common.geometry import cumulative_arc_length, points_in_polygon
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
    """A pluggable veto on the supervised trajectory; rules run in list order. An ``advisory`` rule's veto
    prefers the fallback but does not distrust the supervised plan: when the fallback is unusable the
    supervised plan is driven rather than nothing."""

    name: str
    advisory: bool

    def veto(self, trajectory: Trajectory, inputs: SwitchInputs) -> str:
        """Why the supervised ``trajectory`` must not be used; "" to allow it."""


@dataclass(frozen=True)
class GeofenceRule:
    """The learned planner is competent only inside a polygon (map frame, m): every point must lie in it."""

    polygon: np.ndarray  # (M, 2), M >= 3
    name: str = "geofence"
    advisory: bool = False  # outside its competence the learned plan is not trusted at all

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
    advisory: bool = False

    def veto(self, trajectory: Trajectory, inputs: SwitchInputs) -> str:
        ego_speed = abs(inputs.ego.velocity) if inputs.ego is not None else 0.0
        speed = max(float(np.abs(trajectory.velocity).max()), ego_speed)
        return f"speed {speed:.2f} m/s above the competence limit {self.max_speed:.2f}" if speed > self.max_speed else ""


class ProgressRule:
    """A learned planner that holds the ego back: for ``stall_time`` s the ego has been no faster than
    ``crawl_speed`` on supervised plans that fall short of the fallback's, while the fallback plan would
    drive on. The fallback is the deterministic planner that yields and stops by rule, so its wish to go
    says the way is free; the learned plan then makes less progress than the planner it exists to beat,
    for no reason it could state. Seen on the shipped model: at the real-map T-junction and roundabout each
    cycle's plan waited 1.6 s and then set off, so it never came to rest in its horizon and the ego stood
    for the rest of the run; after a red light turned green, and behind a slower lead, the supervised plans
    crawled at 1-2 m/s (after the red light the learned reference leaves the route's corridor, and the
    supervision slows down to keep inside it) before the reference itself stopped, where the fallback would
    set off at 1 m/s^2.

    "Falls short": over the next ``window`` s the supervised plan travels at least ``min_gain`` m less
    than the fallback's, and at most ``max_share`` of its distance. Once the veto fires it holds, whatever
    the ego's speed, as long as the supervised plan still falls short: releasing it as soon as the ego
    rolls would hand the plan back to the planner that just stopped it, and the ego would stop and go. It
    releases when the supervised plan keeps up (a plan a little slower than the fallback's does); the
    switch's hysteresis then returns to it. Stateful: one instance per switch. A pause in the evaluations
    (the supervised plan missing or refused, or one from the fallback's reference, which no rule judges)
    restarts the count towards ``stall_time``; a veto that has fired survives it, since the fallback drove
    meanwhile and the learned plan has not shown that it keeps up. Advisory: a plan that keeps the ego slow
    is safe, so with the fallback unusable (its plan from where the ego stands may fail validation) the
    supervised plan is driven rather than nothing."""

    name = "progress"
    advisory = True

    def __init__(self, stall_time: float, window: float, min_gain: float, max_share: float,
                 crawl_speed: float, max_gap: float = 0.5) -> None:
        self.stall_time = stall_time  # s
        self.window = window  # s
        self.min_gain = min_gain  # m
        self.max_share = max_share  # -
        self.crawl_speed = crawl_speed  # m/s
        self.max_gap = max_gap  # s: evaluations further apart than this do not continue one another
        self.holding_since: float | None = None  # s: since when the ego is held back on plans that fall short
        self.latched = False
        self.last_evaluation: float | None = None

    def veto(self, trajectory: Trajectory, inputs: SwitchInputs) -> str:
        if self.last_evaluation is not None and inputs.now - self.last_evaluation > self.max_gap:
            self.holding_since = None
        self.last_evaluation = inputs.now
        held = inputs.ego is not None and abs(inputs.ego.velocity) <= self.crawl_speed  # NaN: not held
        if not (self.latched or held):  # driving, no stall to judge: the common cycle compares nothing
            self.holding_since = None
            return ""
        shortfall = self._shortfall(trajectory, inputs)
        if shortfall is None:
            self.holding_since, self.latched = None, False
            return ""
        if self.latched:
            return f"since the learned plans held the ego back, they still fall short: {shortfall}"
        if self.holding_since is None:
            self.holding_since = inputs.now
        duration = inputs.now - self.holding_since
        if duration < self.stall_time:
            return ""
        self.latched = True
        return (f"the learned plans have held the ego at or below {self.crawl_speed:.1f} m/s for "
                f"{duration:.1f} s: {shortfall}")

    def _shortfall(self, trajectory: Trajectory, inputs: SwitchInputs) -> str | None:
        """How the supervised plan falls short of the fallback's, in words; None when it does not (or there
        is no fallback to compare with)."""
        if inputs.fallback is None or len(inputs.fallback) < 2 or len(trajectory) < 2:
            return None
        if not (inputs.fallback.is_finite() and math.isfinite(inputs.fallback.stamp)):
            return None  # a broken fallback is no yardstick (and is refused when it is needed)
        supervised, fallback = self._distance(trajectory, inputs.now), self._distance(inputs.fallback, inputs.now)
        if fallback - supervised < self.min_gain or supervised > self.max_share * fallback:
            return None
        return f"it travels {supervised:.1f} m in the next {self.window:.1f} s, the fallback {fallback:.1f} m"

    def _distance(self, trajectory: Trajectory, now: float) -> float:
        """Path length (m) a plan covers from ``now`` to ``now + window`` (held at its ends)."""
        arc = cumulative_arc_length(np.column_stack((trajectory.x, trajectory.y)))
        start = now - trajectory.stamp
        covered = np.interp([start, start + self.window], trajectory.t, arc)
        return float(covered[1] - covered[0])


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
class ProgressParams:
    enable: bool = parameter(True, unit="-",
                             description="apply the progress rule (a learned plan that holds the ego back)")
    stall_time: float = parameter(3.0, unit="s", low=0.1, high=60.0,
                                  description="the ego held back this long on supervised plans that fall short of "
                                              "the fallback's vetoes them")
    window: float = parameter(3.0, unit="s", low=0.5, high=10.0,
                              description="the plans' distances are compared over this much of their future")
    min_gain: float = parameter(3.0, unit="m", low=0.1, high=100.0,
                                description="a supervised plan falls short when it travels at least this much less "
                                            "than the fallback's over the window ...")
    max_share: float = parameter(0.75, unit="-", low=0.0, high=1.0,
                                 description="... and at most this share of the fallback's distance")
    crawl_speed: float = parameter(3.0, unit="m/s", low=0.0, high=10.0,
                                   description="the ego at most this fast is held back (a stall or a crawl)")


@dataclass(frozen=True)
class RuleParams:
    """The shipped rules, applied in this order: geofence, competence, progress."""

    geofence: GeofenceParams = field(default_factory=GeofenceParams)
    competence: CompetenceParams = field(default_factory=CompetenceParams)
    progress: ProgressParams = field(default_factory=ProgressParams)


def build_rules(params: RuleParams) -> list[SwitchRule]:
    """The enabled rules of a parameter set, in evaluation order."""
    rules: list[SwitchRule] = []
    if params.geofence.enable:
        if len(params.geofence.polygon) % 2:
            raise ValueError("rules.geofence.polygon needs an even number of values (x, y pairs)")
        rules.append(GeofenceRule(np.array(params.geofence.polygon)))
    if params.competence.enable:
        rules.append(CompetenceRule(params.competence.max_speed))
    if params.progress.enable:
        progress = params.progress
        rules.append(ProgressRule(progress.stall_time, progress.window, progress.min_gain, progress.max_share,
                                  progress.crawl_speed))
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
        self._advisory_veto = False  # this cycle's veto came from an advisory rule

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
        self._advisory_veto = False  # set by the rule that vetoes, if any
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
                self._advisory_veto = rule.advisory
                return Reason.RULE, f"rule {rule.name}: {veto}"
        return None, ""

    def _select_supervised(self, inputs: SwitchInputs, result: ValidationResult | None, reason: str) -> Decision:
        self.on_supervised = True
        self.failure_cycles = 0
        self.previous = inputs.supervised
        lost = self._fallback_lost(inputs)
        if lost:  # nothing to fall back on if the supervised plan fails next: say so, keep driving
            return Decision(inputs.supervised, Reason.SUPERVISED_OK, f"{reason}; {lost}", Level.WARN, result)
        return Decision(inputs.supervised, Reason.SUPERVISED_OK, reason, Level.OK, result)

    def _fallback_lost(self, inputs: SwitchInputs) -> str:
        """Why there is no fallback to switch to (none received, or older than the validator's age limit);
        "" while there is one. Only its age is judged here: it is validated when it is needed."""
        if inputs.fallback is None:
            return "fallback lost: no fallback trajectory received"
        age = inputs.now - inputs.fallback.stamp
        limit = self.validator.params.age.max_age
        if not inputs.fallback.is_finite():
            return "fallback lost: the latest fallback trajectory holds NaN or infinity"
        return f"fallback lost: the latest fallback trajectory is {age:.2f} s old (limit {limit:.2f} s)" \
            if not age <= limit else ""  # a NaN stamp is no fresh fallback either

    def _select_fallback(self, inputs: SwitchInputs, context: ValidationContext, reason_code: Reason, reason: str,
                         supervised_result: ValidationResult | None) -> Decision:
        fallback = inputs.fallback
        fallback_result = self.validator.validate(fallback, context) if fallback is not None else None
        if fallback is None or not fallback_result.valid:
            if reason_code == Reason.HYSTERESIS or self._advisory_veto:
                # The supervised plan passed every check this cycle; driving it
                # beats publishing nothing because the fallback is unusable.
                why = "before the hysteresis elapsed" if reason_code == Reason.HYSTERESIS else f"despite {reason}"
                return self._select_supervised(inputs, supervised_result,
                                               f"fallback unusable; validated supervised trajectory used {why}")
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
    "CompetenceParams", "CompetenceRule", "Decision", "GeofenceParams", "GeofenceRule", "Level", "ProgressParams",
    "ProgressRule", "Reason", "RuleParams", "SupervisionVerdict", "SwitchInputs", "SwitchParams", "SwitchRule", "TrajectorySwitch",
    "build_rules", "points_in_polygon",
]
