"""Trajectory validator: the checks every candidate passes before the switch may select it.

Pure numpy, no ROS. Every check has an ``enable`` and an ``is_critical`` flag:
a failed critical check makes the candidate invalid, a failed non-critical
one is only reported. Dynamic thresholds come from the vehicle's
``limits.validator`` set (``planning_common/config/vehicle.yaml``, nested
between the OCP and the controller, so whatever the OCP plans passes and
whatever passes the controller can follow); the others come from the node's
parameter file.

Structural checks (finite values, point count, monotone time) run first; when
one of them fails, the checks that need a well-formed trajectory are skipped
rather than run on garbage, and the result is invalid anyway.

Units: SI throughout -- s, m, rad, m/s, m/s^2, m/s^3, 1/m, rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from planning_common.freshness import future_tolerance_parameter, stamp_problem
from planning_common.geometry import angle_difference, boxes_overlap, to_local, vehicle_box, OrientedBox
from planning_common.object_motion import object_extent, object_pose_hypotheses
from planning_common.params import parameter
from planning_common.resampling import state_at
from planning_common.braking import stopping_distance
from planning_common.maps.junctions import lanelets_near
from planning_common.maps.stop_lines import RouteStopLines, StopLineRule, StopLineRuleParams
from planning_common.scene import EgoState, ObjectList, Pose2D, TrafficLightStates
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import Dimensions, Limits

# --------------------------------------------------------------------------- parameters


def _enable() -> bool:
    return parameter(True, unit="-", description="run this check")


def _critical(default: bool = True) -> bool:
    return parameter(default, unit="-", description="a failure makes the candidate invalid (else only reported)")


@dataclass(frozen=True)
class FlagsOnly:
    """A check without a threshold of its own (or with thresholds from the vehicle limits)."""

    enable: bool = _enable()
    is_critical: bool = _critical()


@dataclass(frozen=True)
class MinPointsCheck:
    enable: bool = _enable()
    is_critical: bool = _critical()
    min_points: int = parameter(3, unit="-", low=2, high=10000, description="fewest points a trajectory may have")


@dataclass(frozen=True)
class MonotoneTimeCheck:
    enable: bool = _enable()
    is_critical: bool = _critical()
    min_time_step: float = parameter(0.01, unit="s", low=1e-6, high=1.0,
                                     description="smallest step between consecutive point times")


@dataclass(frozen=True)
class PointSpacingCheck:
    enable: bool = _enable()
    is_critical: bool = _critical()
    max_spacing: float = parameter(5.0, unit="m", low=0.01, high=100.0,
                                   description="largest distance between consecutive points")


@dataclass(frozen=True)
class RelativeAngleCheck:
    """The turn between consecutive segments (as Autoware's planning_validator): a kink no vehicle drives."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    max_relative_angle: float = parameter(0.5, unit="rad", low=0.01, high=math.pi,
                                          description="largest heading change between consecutive segments")
    min_segment_length: float = parameter(0.05, unit="m", low=1e-4, high=5.0,
                                          description="shorter segments (a vehicle at rest) have no direction")


@dataclass(frozen=True)
class GeometryCheck:
    """The stored heading and curvature against the geometry of the points: the controller tracks the stored
    fields, so fields that disagree with the path would steer the vehicle off it."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    max_heading_error: float = parameter(0.1, unit="rad", low=1e-3, high=math.pi,
                                         description="stored heading against the segment's direction")
    max_curvature_error: float = parameter(0.05, unit="1/m", low=1e-4, high=10.0,
                                           description="stored curvature against the turn between segments")
    min_segment_length: float = parameter(0.1, unit="m", low=1e-4, high=5.0,
                                          description="shorter segments are too short to measure a direction")
    baseline: float = parameter(2.0, unit="m", low=0.1, high=20.0,
                                description="chord length the path's curvature is measured over")


@dataclass(frozen=True)
class LateralCheck:
    """Lateral acceleration v^2 kappa against the vehicle limits, and its rate."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    max_lateral_jerk: float = parameter(5.0, unit="m/s^3", low=0.1, high=100.0,
                                        description="largest |d(v^2 kappa)/dt| between consecutive points")


@dataclass(frozen=True)
class EgoDeviationCheck:
    """Deviation of the ego pose from the trajectory's state at the ego stamp, in that state's frame."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    max_lateral: float = parameter(1.0, unit="m", low=0.01, high=20.0, description="largest lateral deviation")
    max_longitudinal: float = parameter(2.0, unit="m", low=0.01, high=50.0,
                                        description="largest longitudinal deviation")
    max_yaw: float = parameter(0.35, unit="rad", low=0.01, high=math.pi, description="largest heading deviation")


@dataclass(frozen=True)
class VelocityDeviationCheck:
    """The planned speed at the ego stamp against the measured speed (a plan from another speed asks for a jump)."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    max_deviation: float = parameter(2.5, unit="m/s", low=0.01, high=50.0,
                                     description="largest |planned - measured speed| at the ego stamp")


@dataclass(frozen=True)
class ForwardLengthCheck:
    """The path ahead of the ego must hold a stop from the current speed; a trajectory ending at rest is exempt
    (it is the stop)."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    deceleration: float = parameter(5.0, unit="m/s^2", low=0.5, high=15.0,
                                    description="braking the stopping distance is computed at")
    time_margin: float = parameter(1.0, unit="s", low=0.0, high=10.0,
                                   description="plus this many seconds at the current speed")
    standstill_velocity: float = parameter(0.05, unit="m/s", low=0.0, high=1.0,
                                           description="a last point at most this fast is at rest")


@dataclass(frozen=True)
class AgeCheck:
    enable: bool = _enable()
    is_critical: bool = _critical()
    max_age: float = parameter(0.25, unit="s", low=0.01, high=10.0,
                               description="largest age (node clock - trajectory stamp)")
    # Also applies to the object list and the lights the collision and stop-line checks rely on.
    future_tolerance: float = future_tolerance_parameter()


@dataclass(frozen=True)
class ShiftCheck:
    """Position shift against the previously selected trajectory at equal absolute times.

    Non-critical by default: a switch between planners legitimately shifts the
    plan, and rejecting the fallback for it would leave nothing to drive.
    """

    enable: bool = _enable()
    is_critical: bool = _critical(False)
    max_shift: float = parameter(1.0, unit="m", low=0.01, high=50.0,
                                 description="largest position difference at equal absolute times")
    horizon: float = parameter(2.0, unit="s", low=0.1, high=20.0, description="compared time span from now")


@dataclass(frozen=True)
class CollisionCheck:
    enable: bool = _enable()
    is_critical: bool = _critical()
    horizon: float = parameter(3.0, unit="s", low=0.1, high=10.0,
                               description="checked span from the trajectory's first point")
    time_step: float = parameter(0.1, unit="s", low=0.01, high=1.0, description="sampling step of the ego box")
    margin: float = parameter(0.2, unit="m", low=0.0, high=5.0,
                              description="ego box inflation on every side")
    max_object_age: float = parameter(1.0, unit="s", low=0.01, high=10.0,
                                      description="an older object list cannot confirm the trajectory free")
    min_probability: float = parameter(0.1, unit="-", low=0.0, high=1.0,
                                       description="predicted paths and objects less likely than this are ignored")


@dataclass(frozen=True)
class StopLineCheck:
    """The stop lines of lights that are not green (``planning_common.maps.stop_lines``): a candidate may
    carry the front bumper past such a line by at most ``max_overshoot`` beyond the farther of the line and
    where the rule's hardest braking would stop it, unless the ego committed to the line."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    max_overshoot: float = parameter(0.05, unit="m", low=0.0, high=5.0,
                                     description="front bumper past that point at most this far")
    max_light_age: float = parameter(1.0, unit="s", low=0.01, high=10.0,
                                     description="older traffic lights cannot confirm a line may be passed")
    # Slightly more lenient than the planner's rule (4 m/s^2 at 2 m/s^3): the validator must accept every
    # commitment the planner makes, also from an ego state a few milliseconds apart.
    rule: StopLineRuleParams = field(default_factory=lambda: StopLineRuleParams(max_deceleration=3.8))


@dataclass(frozen=True)
class RightOfWayCheck:
    """The yield lines of the route (``planning_common.maps.junctions``): a candidate may carry the front
    bumper past such a line only if no vehicle with priority -- on a lanelet the line gives way to, or
    upstream of one -- reaches the junction entry within ``gap`` s of that moment (its arrival at its
    current speed, from the object list; one that will have entered more than ``clear_time`` s before is
    through). The simulator's right-of-way metric counts the same thing with a 2 s gap. Exempt, as at
    a stop line: an ego that can no longer stop before the line, braking as the stop-line rule allows."""

    enable: bool = _enable()
    is_critical: bool = _critical()
    gap: float = parameter(2.5, unit="s", low=0.0, high=10.0,
                           description="a priority vehicle this soon at the junction entry when the front bumper "
                                       "crosses the yield line makes the candidate invalid")
    clear_time: float = parameter(2.0, unit="s", low=0.0, high=10.0,
                                  description="a priority vehicle that entered this long before the crossing is through")
    max_overshoot: float = parameter(0.05, unit="m", low=0.0, high=5.0,
                                     description="front bumper past the yield line at most this far without a gap")
    min_probability: float = parameter(0.1, unit="-", low=0.0, high=1.0,
                                       description="objects less likely than this are ignored")


@dataclass(frozen=True)
class ValidatorParams:
    finite: FlagsOnly = field(default_factory=FlagsOnly)
    min_points: MinPointsCheck = field(default_factory=MinPointsCheck)
    monotone_time: MonotoneTimeCheck = field(default_factory=MonotoneTimeCheck)
    point_spacing: PointSpacingCheck = field(default_factory=PointSpacingCheck)
    relative_angle: RelativeAngleCheck = field(default_factory=RelativeAngleCheck)
    geometry: GeometryCheck = field(default_factory=GeometryCheck)
    curvature: FlagsOnly = field(default_factory=FlagsOnly)
    lateral: LateralCheck = field(default_factory=LateralCheck)
    longitudinal: FlagsOnly = field(default_factory=FlagsOnly)
    steering: FlagsOnly = field(default_factory=FlagsOnly)
    ego_deviation: EgoDeviationCheck = field(default_factory=EgoDeviationCheck)
    velocity_deviation: VelocityDeviationCheck = field(default_factory=VelocityDeviationCheck)
    forward_length: ForwardLengthCheck = field(default_factory=ForwardLengthCheck)
    age: AgeCheck = field(default_factory=AgeCheck)
    shift: ShiftCheck = field(default_factory=ShiftCheck)
    collision: CollisionCheck = field(default_factory=CollisionCheck)
    stop_line: StopLineCheck = field(default_factory=StopLineCheck)
    right_of_way: RightOfWayCheck = field(default_factory=RightOfWayCheck)


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class CheckResult:
    name: str  # the check's key in ValidatorParams
    passed: bool
    critical: bool
    message: str = ""  # what failed, with value and threshold; empty on success


@dataclass(frozen=True)
class ValidationResult:
    results: tuple[CheckResult, ...]

    @property
    def valid(self) -> bool:
        """No critical check failed."""
        return not self.critical_failures

    @property
    def failures(self) -> tuple[CheckResult, ...]:
        return tuple(r for r in self.results if not r.passed)

    @property
    def critical_failures(self) -> tuple[CheckResult, ...]:
        return tuple(r for r in self.failures if r.critical)

    def failed(self, name: str) -> bool:
        """Whether check ``name`` ran and failed."""
        return any(r.name == name for r in self.failures)

    def summary(self) -> str:
        """One line naming every failure; "ok" when none."""
        return "; ".join(f"{r.name}: {r.message}" for r in self.failures) or "ok"


@dataclass(frozen=True)
class ValidationContext:
    """What a candidate is judged against."""

    now: float  # s, node clock
    ego: EgoState | None = None
    objects: ObjectList | None = None
    previous: Trajectory | None = None  # the trajectory selected last cycle
    lights: TrafficLightStates | None = None
    stop_lines: RouteStopLines | None = None  # the route's light stop and yield lines; None: no route (nothing to check)


# --------------------------------------------------------------------------- checks
#
# Each check returns "" when it passes and a message naming value and
# threshold when it fails.


def _outside(name: str, values: np.ndarray, interval: tuple[float, float], unit: str) -> str:
    """Message for the worst value outside [low, high]; "" when all are inside."""
    low, high = interval
    if values.size == 0:
        return ""
    worst_low, worst_high = float(values.min()), float(values.max())
    if worst_high > high:
        return f"{name} {worst_high:.4g} {unit} above {high:.4g}"
    if worst_low < low:
        return f"{name} {worst_low:.4g} {unit} below {low:.4g}"
    return ""


def _above(name: str, value: float, limit: float, unit: str) -> str:
    return f"{name} {value:.4g} {unit} above {limit:.4g}" if value > limit else ""


def _first(*messages: str) -> str:
    return next((m for m in messages if m), "")


def _malformation(traj: Trajectory) -> str:
    """Why the dependent checks cannot run on ``traj``; "" when they can."""
    if not (traj.is_finite() and math.isfinite(traj.stamp)):
        return "not finite"
    if len(traj) < 2:
        return "fewer than two points"
    if np.any(np.diff(traj.t) <= 0.0):
        return "point times not strictly increasing"
    return ""


#: Most chords the geometry check measures curvature over.
_MAX_KNOTS = 10_000


def _first_crossing(reach: np.ndarray, t: np.ndarray, line_s: float, overshoot: float) -> float | None:
    """When (s, the trajectory's time) the front bumper at arc lengths ``reach`` first passes ``line_s`` by more
    than ``overshoot``, interpolated at the line; None when it never does."""
    past = np.flatnonzero(reach > line_s + overshoot)
    if past.size == 0:
        return None
    i = int(past[0])
    if i == 0 or reach[i] <= reach[i - 1]:
        return float(t[i])
    u = min(max((line_s - reach[i - 1]) / (reach[i] - reach[i - 1]), 0.0), 1.0)
    return float(t[i - 1] + u * (t[i] - t[i - 1]))


def _segments(traj: Trajectory, min_length: float) -> tuple[np.ndarray, np.ndarray]:
    """The segments between consecutive points at least ``min_length`` (m) long: the index of each one's
    first point and its direction (rad). Shorter ones (a vehicle at rest, creeping) have no direction worth
    measuring."""
    dx, dy = np.diff(traj.x), np.diff(traj.y)
    index = np.flatnonzero(np.hypot(dx, dy) >= min_length)
    return index, np.arctan2(dy[index], dx[index])


def _rates(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Finite-difference rates between consecutive points (unit of values per s)."""
    return np.diff(values) / np.diff(t)


class TrajectoryValidator:
    """Runs the configured checks on one candidate trajectory."""

    def __init__(self, params: ValidatorParams, limits: Limits, dimensions: Dimensions) -> None:
        self.params = params
        self.limits = limits
        self.dimensions = dimensions
        # Structural checks gate the others; their order is the order of reporting.
        self._structural: tuple[tuple[str, Callable[[Trajectory, ValidationContext], str]], ...] = (
            ("finite", self._check_finite),
            ("min_points", self._check_min_points),
            ("monotone_time", self._check_monotone_time),
        )
        self._dependent: tuple[tuple[str, Callable[[Trajectory, ValidationContext], str]], ...] = (
            ("point_spacing", self._check_point_spacing),
            ("relative_angle", self._check_relative_angle),
            ("geometry", self._check_geometry),
            ("curvature", self._check_curvature),
            ("lateral", self._check_lateral),
            ("longitudinal", self._check_longitudinal),
            ("steering", self._check_steering),
            ("ego_deviation", self._check_ego_deviation),
            ("velocity_deviation", self._check_velocity_deviation),
            ("forward_length", self._check_forward_length),
            ("age", self._check_age),
            ("shift", self._check_shift),
            ("collision", self._check_collision),
            ("stop_line", self._check_stop_line),
            ("right_of_way", self._check_right_of_way),
        )
        # The validator's own memory of which non-green lines the ego committed to, fed once per
        # cycle (per context time) from the ego state and lights it is given.
        self._stop_lines = StopLineRule(params.stop_line.rule)
        self._observed: tuple[float, float, list] | None = None  # (context time, ego front s, observations)
        # Per context time: which lanelets each object is on (both candidates of a cycle see the same objects).
        self._object_lanelets: tuple[tuple[float, float], dict[int, frozenset[int]]] | None = None

    def validate(self, trajectory: Trajectory, context: ValidationContext) -> ValidationResult:
        results = [self._run(name, check, trajectory, context) for name, check in self._structural]
        results = [r for r in results if r is not None]
        problem = _malformation(trajectory)
        if problem:
            # The other checks need a well-formed trajectory. Even with the
            # structural checks disabled, a malformed one never passes.
            if all(r.passed for r in results):
                results.append(CheckResult("well_formed", False, True, problem))
            return ValidationResult(tuple(results))
        results += [self._run(name, check, trajectory, context) for name, check in self._dependent]
        return ValidationResult(tuple(r for r in results if r is not None))

    def _run(self, name: str, check: Callable[[Trajectory, ValidationContext], str], trajectory: Trajectory,
             context: ValidationContext) -> CheckResult | None:
        flags = getattr(self.params, name)
        if not flags.enable:
            return None
        try:
            message = check(trajectory, context)
        except Exception as error:  # noqa: BLE001 -- a check that cannot run cannot confirm the candidate
            message = f"check could not run: {type(error).__name__}: {error}"
        return CheckResult(name, not message, flags.is_critical, message)

    # -- structural

    def _check_finite(self, traj: Trajectory, context: ValidationContext) -> str:
        return "" if traj.is_finite() and math.isfinite(traj.stamp) else "NaN or infinity in the trajectory"

    def _check_min_points(self, traj: Trajectory, context: ValidationContext) -> str:
        need = self.params.min_points.min_points
        return f"{len(traj)} points, need {need}" if len(traj) < need else ""

    def _check_monotone_time(self, traj: Trajectory, context: ValidationContext) -> str:
        if len(traj) < 2:
            return "fewer than two points have no time steps"
        step = float(np.diff(traj.t).min())
        limit = self.params.monotone_time.min_time_step
        return f"time step {step:.4g} s below {limit:.4g}" if step < limit else ""

    # -- shape and dynamics (stored per-point values: the controller tracks exactly these)

    def _check_point_spacing(self, traj: Trajectory, context: ValidationContext) -> str:
        spacing = float(np.hypot(np.diff(traj.x), np.diff(traj.y)).max())
        return _above("point spacing", spacing, self.params.point_spacing.max_spacing, "m")

    def _check_relative_angle(self, traj: Trajectory, context: ValidationContext) -> str:
        p = self.params.relative_angle
        _, direction = _segments(traj, p.min_segment_length)
        if len(direction) < 2:
            return ""
        turn = float(np.max(np.abs(angle_difference(direction[1:], direction[:-1]))))
        return _above("relative angle between segments", turn, p.max_relative_angle, "rad")

    def _check_geometry(self, traj: Trajectory, context: ValidationContext) -> str:
        p = self.params.geometry
        index, direction = _segments(traj, p.min_segment_length)
        if len(index) == 0:
            return ""
        # A segment's direction is the stored heading halfway along it (exact on arcs, second order otherwise).
        halfway = traj.heading[index] + 0.5 * angle_difference(traj.heading[index + 1], traj.heading[index])
        heading_error = float(np.max(np.abs(angle_difference(halfway, direction))))
        # Curvature over chords ``baseline`` long: a path built as a polyline turns only at its vertices, so
        # short segments would see its curvature all at once at one vertex and none between.
        along = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(traj.x), np.diff(traj.y)))))
        if not math.isfinite(along[-1]):
            return "path length overflows"
        # (Longer chords on an absurdly long path: a point 1e12 m away must not ask for 1e11 knots.)
        baseline = max(p.baseline, float(along[-1]) / _MAX_KNOTS)
        knots = np.arange(0.0, along[-1] + 1e-9, baseline)
        curvature_error = 0.0
        if len(knots) >= 3:
            x, y = np.interp(knots, along, traj.x), np.interp(knots, along, traj.y)
            chords = np.arctan2(np.diff(y), np.diff(x))
            measured = angle_difference(chords[1:], chords[:-1]) / baseline
            # Against the stored curvature averaged between the two chords' midpoints.
            fine = np.linspace(0.0, 1.0, 21)
            windows = knots[:-2, None] + baseline * (0.5 + fine[None, :])
            stored = np.interp(windows, along, traj.curvature).mean(axis=1)
            curvature_error = float(np.max(np.abs(measured - stored)))
        return _first(_above("heading error against the path", heading_error, p.max_heading_error, "rad"),
                      _above("curvature error against the path", curvature_error, p.max_curvature_error, "1/m"))

    def _check_curvature(self, traj: Trajectory, context: ValidationContext) -> str:
        return _outside("curvature", traj.curvature, self.limits.curvature, "1/m")

    def _check_lateral(self, traj: Trajectory, context: ValidationContext) -> str:
        lateral = traj.velocity ** 2 * traj.curvature
        jerk = float(np.abs(_rates(lateral, traj.t)).max())
        return _first(_outside("lateral acceleration", lateral, self.limits.lateral_acceleration, "m/s^2"),
                      _above("lateral jerk", jerk, self.params.lateral.max_lateral_jerk, "m/s^3"))

    def _check_longitudinal(self, traj: Trajectory, context: ValidationContext) -> str:
        return _first(_outside("velocity", traj.velocity, self.limits.velocity, "m/s"),
                      _outside("acceleration", traj.acceleration, self.limits.acceleration, "m/s^2"),
                      _outside("jerk", traj.jerk, self.limits.jerk, "m/s^3"))

    def _check_steering(self, traj: Trajectory, context: ValidationContext) -> str:
        return _first(_outside("steering angle", traj.steering_angle, self.limits.steering_angle, "rad"),
                      _outside("steering rate", traj.steering_rate, self.limits.steering_rate, "rad/s"))

    # -- consistency with the world

    def _check_ego_deviation(self, traj: Trajectory, context: ValidationContext) -> str:
        ego = context.ego
        if ego is None or not ego.is_finite():
            return "no valid ego state to compare with"
        # The planned state for the moment the ego state was measured; holding
        # the end points outside the trajectory keeps a stopped plan comparable.
        state = state_at(traj, ego.stamp - traj.stamp, extrapolate=True)
        planned = Pose2D(state["x"], state["y"], state["heading"])
        longitudinal, lateral = to_local(np.array([ego.pose.x, ego.pose.y]), planned)
        yaw = abs(float(angle_difference(ego.pose.heading, planned.heading)))
        p = self.params.ego_deviation
        return _first(_above("lateral deviation", abs(float(lateral)), p.max_lateral, "m"),
                      _above("longitudinal deviation", abs(float(longitudinal)), p.max_longitudinal, "m"),
                      _above("yaw deviation", yaw, p.max_yaw, "rad"))

    def _check_velocity_deviation(self, traj: Trajectory, context: ValidationContext) -> str:
        ego = context.ego
        if ego is None or not ego.is_finite():
            return "no valid ego state to compare with"
        planned = state_at(traj, ego.stamp - traj.stamp, extrapolate=True)["velocity"]
        return _above("speed deviation from the ego", abs(planned - ego.velocity),
                      self.params.velocity_deviation.max_deviation, "m/s")

    def _check_forward_length(self, traj: Trajectory, context: ValidationContext) -> str:
        ego, p = context.ego, self.params.forward_length
        if abs(float(traj.velocity[-1])) <= p.standstill_velocity:
            return ""  # it ends at rest: it is the stop
        if ego is None or not ego.is_finite():
            return "no valid ego state to measure the length ahead from"
        speed = max(ego.velocity, 0.0)
        needed = speed * speed / (2.0 * p.deceleration) + speed * p.time_margin
        ahead = float(traj.s[-1] - state_at(traj, ego.stamp - traj.stamp, extrapolate=True)["s"])
        return (f"length ahead {ahead:.4g} m below {needed:.4g} m (stopping at {p.deceleration:.3g} m/s^2 "
                f"from {speed:.3g} m/s plus {p.time_margin:.3g} s)") if ahead < needed else ""

    def _check_age(self, traj: Trajectory, context: ValidationContext) -> str:
        p = self.params.age
        return stamp_problem("trajectory", context.now, traj.stamp, p.max_age, p.future_tolerance)

    def _check_shift(self, traj: Trajectory, context: ValidationContext) -> str:
        previous = context.previous
        if previous is None or len(previous) < 2 or not previous.is_finite():
            return ""  # nothing selected before: no shift to speak of
        p = self.params.shift
        times = traj.stamp + traj.t  # absolute, s
        window = (times >= context.now) & (times <= context.now + p.horizon)
        window &= (times >= previous.stamp + previous.t[0]) & (times <= previous.stamp + previous.t[-1])
        if not np.any(window):
            return ""  # no common time span to compare
        shift = 0.0
        for time, x, y in zip(times[window], traj.x[window], traj.y[window]):
            other = state_at(previous, float(time - previous.stamp), extrapolate=False)
            shift = max(shift, math.hypot(x - other["x"], y - other["y"]))
        return _above("shift from the previous trajectory", shift, p.max_shift, "m")

    def _check_collision(self, traj: Trajectory, context: ValidationContext) -> str:
        objects = context.objects
        p = self.params.collision
        unusable = self._unusable_objects(objects, context.now)
        if unusable:
            # A plan cannot be confirmed free without objects, except the fallback's safe stop: it is the
            # designed answer to exactly that fault (brake along the lane), and refusing it would leave the
            # controller's stop with its steering held, which no object list makes safer either.
            return "" if traj.source == TrajectorySource.SAFE_STOP else unusable
        d = self.dimensions
        end = min(traj.t[-1], traj.t[0] + p.horizon)
        times = np.arange(traj.t[0], end + 1e-9, p.time_step)
        # Every likely predicted path, else constant velocity (planning_common.object_motion, as the planners).
        hypotheses = [(obj, np.stack(found)) for obj in objects.objects
                      if (found := object_pose_hypotheses(obj, objects.stamp, traj.stamp + times,
                                                          min_probability=p.min_probability))]
        for step, t in enumerate(times):
            state = state_at(traj, float(t), extrapolate=False)
            ego_box = vehicle_box(Pose2D(state["x"], state["y"], state["heading"]),
                                  d.rear_axle_to_front_bumper + p.margin, d.rear_axle_to_rear_bumper + p.margin,
                                  d.width + 2.0 * p.margin)
            for obj, poses in hypotheses:
                for x, y, heading in poses[:, step]:
                    box = OrientedBox(float(x), float(y), float(heading), *object_extent(obj))
                    # Boxes farther apart than their half-diagonals cannot touch: skip the exact test.
                    reach = 0.5 * (math.hypot(ego_box.length, ego_box.width) + math.hypot(box.length, box.width))
                    if math.hypot(box.x - ego_box.x, box.y - ego_box.y) > reach:
                        continue
                    if boxes_overlap(ego_box, box):
                        return f"collision with object {obj.id} at t = {t:.2f} s"
        return ""

    def _unusable_objects(self, objects: ObjectList | None, now: float) -> str:
        """Why ``objects`` cannot confirm a trajectory free (missing, stale, from the future, NaN); "" if usable."""
        if objects is None:
            return "no object list to check against"
        problem = stamp_problem("object list", now, objects.stamp, self.params.collision.max_object_age,
                                self.params.age.future_tolerance)
        if problem:
            return problem
        if not all(obj.is_finite() for obj in objects.objects):
            return "object list holds NaN or infinity"
        return ""

    def _check_stop_line(self, traj: Trajectory, context: ValidationContext) -> str:
        view, lights, ego = context.stop_lines, context.lights, context.ego
        if view is None or not view.lines:
            return ""  # no route, or no light on it: no line to pass
        p = self.params.stop_line
        if lights is None:
            return "no traffic lights to check the route's stop lines against"
        problem = stamp_problem("traffic lights", context.now, lights.stamp, p.max_light_age,
                                self.params.age.future_tolerance)
        if problem:
            return f"{problem}: cannot check the route's stop lines"
        if ego is None or not ego.is_finite():
            return "no valid ego state to locate the stop lines from"
        if self._observed is None or self._observed[0] != context.now:
            front, lines = view.observe(ego.pose.x, ego.pose.y, ego.pose.heading, ego.velocity, ego.acceleration,
                                        lights)
            self._stop_lines.observe(lines)
            self._observed = (context.now, front, lines)
        _, front, lines = self._observed
        reach = float(np.max(view.front_s(traj.x, traj.y, traj.heading)))
        # Braking as hard as the rule allows cannot do better than this; a plan that does is not rejected.
        braking = stopping_distance(ego.velocity, ego.acceleration, p.rule.max_deceleration, p.rule.jerk)
        for line in lines:
            if self._stop_lines.may_pass(line):
                continue
            line_s = front + line.front_distance
            past = reach - max(line_s, front + braking)
            if past > p.max_overshoot:
                return (f"front bumper {reach - line_s:.3g} m past the stop line of light {line.key[0]} "
                        f"({line.state.name}), {past:.3g} m beyond the hardest stop, limit {p.max_overshoot:.3g}")
        return ""

    def _check_right_of_way(self, traj: Trajectory, context: ValidationContext) -> str:
        view, ego, objects = context.stop_lines, context.ego, context.objects
        if view is None or not view.yields:
            return ""  # no route, or no yield line on it
        p = self.params.right_of_way
        if ego is None or not ego.is_finite():
            return "no valid ego state to locate the yield lines from"
        # Also narrows the search of the candidate's points to near the ego (a route without lights is
        # located nowhere else).
        front = view.locate(ego.pose.x, ego.pose.y, ego.pose.heading)
        braking = stopping_distance(ego.velocity, ego.acceleration, self.params.stop_line.rule.max_deceleration,
                                    self.params.stop_line.rule.jerk)
        # Lines still ahead that the ego can stop before: the ones it has not committed to.
        lines = [j for j in view.yields if front + braking <= j.stop.s + p.max_overshoot]
        if not lines:
            return ""
        reach = view.front_s(traj.x, traj.y, traj.heading)
        crossings = [(j, crossing) for j in lines if (crossing := _first_crossing(reach, traj.t, j.stop.s,
                                                                                  p.max_overshoot)) is not None]
        if not crossings:
            return ""  # the candidate stops before every such line
        unusable = self._unusable_objects(objects, context.now)
        if unusable:
            return f"{unusable}: cannot check the right of way at the yield line ahead"
        on_lanelets = self._lanelets_of_objects(objects, view, context.now)
        for junction, t_cross in crossings:
            delay = traj.stamp + t_cross - objects.stamp  # s from the object list to the crossing
            for obj in objects.objects:
                if obj.existence_probability < p.min_probability:
                    continue
                length, _ = object_extent(obj)
                arrival = junction.time_to_entry(on_lanelets[obj.id], (obj.pose.x, obj.pose.y), length,
                                                 math.hypot(*obj.velocity))
                if arrival is None:
                    continue
                at_crossing = arrival - delay
                if -p.clear_time < at_crossing < p.gap:
                    return (f"front bumper crosses the yield line of element {junction.stop.regulatory_element_id} "
                            f"at t = {t_cross:.2f} s with object {obj.id}, which has priority, "
                            f"{at_crossing:.2f} s from the junction entry (gap at least {p.gap:.3g} s)")
        return ""

    def _lanelets_of_objects(self, objects: ObjectList, view: RouteStopLines, now: float) -> dict[int, frozenset[int]]:
        key = (now, objects.stamp)
        if self._object_lanelets is None or self._object_lanelets[0] != key:
            self._object_lanelets = (key, {obj.id: lanelets_near(view.hdmap, obj.pose.x, obj.pose.y,
                                                                 0.5 * object_extent(obj)[1])
                                           for obj in objects.objects})
        return self._object_lanelets[1]


__all__ = [
    "AgeCheck", "CheckResult", "CollisionCheck", "EgoDeviationCheck", "FlagsOnly", "LateralCheck",
    "ForwardLengthCheck", "GeometryCheck", "MinPointsCheck", "MonotoneTimeCheck", "PointSpacingCheck",
    "RelativeAngleCheck", "RightOfWayCheck", "ShiftCheck", "StopLineCheck", "TrajectoryValidator", "ValidationContext", "ValidationResult",
    "ValidatorParams", "VelocityDeviationCheck",
]
