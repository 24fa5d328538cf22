"""The safety fallback's pure core: a centerline planner with a safe stop (no ROS).

Each cycle (:meth:`FallbackPlanner.plan`) turns the latest inputs into one of

* ``FOLLOW_ROUTE``: a 5 s trajectory along the route corridor's reference line
  (the lane centerlines, with the corridor's lane-change blend), at the
  highest speed the map, the speed cap, the curvature and every stop allow;
* ``STANDSTILL``: the same plan when it holds the vehicle at rest (a red light,
  an object ahead, the goal);
* ``SAFE_STOP``: a stop at bounded deceleration and jerk along the last known
  path (the corridor, else the last planned path, else straight ahead) when
  objects or lights are missing, stale or invalid, or the route is missing,
  invalid or does not hold the vehicle;
* ``NO_PUBLISH``: no trajectory at all when the ego state is missing, stale or
  invalid -- without a pose nothing can be anchored, and the controller's own
  controlled stop on a stale trajectory takes over.

Velocity planning (all along the path's arc length ``s``, m)
    The reference speed is ``min(speed limit, speed_cap, sqrt(a_lat / |kappa|))``,
    lowered so that every later limit is met braking at ``comfort_deceleration``.
    Each stop -- red light, yield line with traffic, all-way stop, object ahead,
    goal -- adds a braking profile ``sqrt(2 b (s_stop - s))`` that reaches 0 exactly
    where the rear axle must stand, with ``b`` the comfortable deceleration or,
    when that no longer suffices, the deceleration needed (up to
    ``max_deceleration``). A forward pass bounds the rise at ``max_acceleration``.
    Objects whose boxes (now, or predicted while the swept ego box gets there) overlap
    that box along the path add a stop behind them.

Output motion
    The profile's corners (braking onset, standstill) are jerk steps, which the
    validator and controller refuse, so the 0.1 s output follows the profile with
    bounded jerk (``max_jerk``), reading its acceleration half a ramp ahead and
    never passing the planned standstill point.

Conventions: ``map`` frame, m, s, rad, m/s; the ego pose and the trajectory are
the rear-axle centre; the front bumper is ``rear_axle_to_front_bumper`` ahead.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from planning_common.geometry import cumulative_arc_length, polyline_curvature, polyline_heading, project_point, \
    wrap_angle
from planning_common.braking import stopping_distance
from planning_common.freshness import future_tolerance_parameter, stamp_problem
from planning_common.object_motion import object_extent, object_pose_hypotheses
from planning_common.plausibility import implausible_ego
from planning_common.maps import Corridor, HDMap, LineObservation, StopKind, StopLineRule, StopLineRuleParams, \
    StopPoint
from planning_common.maps.route_tracker import CornerCutting, RouteTracker
from planning_common.planning import Health, PlanningInput
from planning_common.params import load_parameters, parameter
from planning_common.scene import EgoState, Route, TrackedObject
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import VehicleParams, load_vehicle

#: Speeds below this (m/s) count as standing still.
STANDSTILL_SPEED = 0.05

#: Light states that let the route through; every other state (red, red-yellow,
#: yellow, unknown, off) is treated as red, as the issue asks.


def default_params_file() -> Path:
    """The ``params.yaml`` shipped with the package."""
    return Path(__file__).resolve().parent / "config" / "params.yaml"


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class ObjectRules:
    """When an object's box conflicts with the swept ego box, and how the speed cap recovers."""

    stop_gap: float = parameter(4.0, unit="m", low=0.5, high=20.0,
                                description="front bumper to the object box when stopped behind it")
    longitudinal_margin: float = parameter(1.0, unit="m", low=0.0, high=10.0,
                                           description="added ahead and behind the swept ego box")
    lateral_margin: float = parameter(0.5, unit="m", low=0.0, high=3.0,
                                      description="added to each side of the swept ego box")
    time_margin: float = parameter(1.0, unit="s", low=0.0, high=5.0,
                                   description="half-width of the time window at prediction time 0")
    time_margin_growth: float = parameter(0.2, unit="-", low=0.0, high=2.0,
                                          description="window half-width added per s of prediction time")
    prediction_time: float = parameter(5.0, unit="s", low=0.0, high=10.0, description="predicted poses checked")
    sample_step: float = parameter(0.1, unit="s", low=0.02, high=0.5,
                                   description="time between the object boxes checked: at 15 m/s a box moves "
                                               "1.5 m per 0.1 s, so consecutive boxes overlap")
    min_probability: float = parameter(0.1, unit="-", low=0.0, high=1.0,
                                       description="predicted paths and objects less likely than this are ignored")
    follow_speed: float = parameter(0.5, unit="m/s", low=0.0, high=5.0,
                                    description="a vehicle ahead faster than this along the path is followed: the "
                                                "stop behind it may move ahead while held")
    release_cycles: int = parameter(5, unit="cycles", low=1, high=100,
                                    description="conflict-free cycles before an object stop is released")
    release_acceleration: float = parameter(0.5, unit="m/s^2", low=0.1, high=2.0,
                                            description="rate of rise of the speed cap after a release")


@dataclass(frozen=True)
class RightOfWayRules:
    """Yield lines and all-way stops (stop points of kind YIELD / ALL_WAY_STOP)."""

    conflict_distance: float = parameter(25.0, unit="m", low=1.0, high=100.0,
                                         description="an object predicted this close to the junction is conflicting")
    junction_offset: float = parameter(8.0, unit="m", low=0.0, high=50.0,
                                       description="junction centre taken this far beyond the stop line")
    conflict_time: float = parameter(6.0, unit="s", low=0.0, high=15.0,
                                     description="predicted poses within this time count")
    all_way_dwell: float = parameter(1.0, unit="s", low=0.0, high=10.0,
                                     description="standstill at an all-way stop before going")
    arrival_distance: float = parameter(1.5, unit="m", low=0.1, high=5.0,
                                        description="front bumper this close to the line counts as arrived")


@dataclass(frozen=True)
class SafeStopParams:
    deceleration: float = parameter(2.0, unit="m/s^2", low=0.5, high=4.5, description="safe-stop braking")
    jerk: float = parameter(2.0, unit="m/s^3", low=0.5, high=4.0, description="safe-stop braking onset rate")


@dataclass(frozen=True)
class FallbackParams:
    """Every tunable of the fallback; see ``config/params.yaml`` for the shipped values."""

    horizon: float = parameter(5.0, unit="s", low=1.0, high=10.0, description="output trajectory duration")
    time_step: float = parameter(0.1, unit="s", low=0.01, high=0.5, description="output point spacing in time")
    path_step: float = parameter(0.5, unit="m", low=0.1, high=2.0, description="velocity-profile grid spacing")
    plan_time: float = parameter(5.0, unit="s", low=1.0, high=20.0,
                                 description="path planned ahead per m/s of speed (with the stopping distance + margin)")
    plan_margin: float = parameter(20.0, unit="m", low=0.0, high=200.0,
                                   description="path planned beyond the comfortable stopping distance")
    speed_cap: float = parameter(20.0, unit="m/s", low=0.5, high=40.0, description="speed cap below the map limits")
    limit_preview: float = parameter(0.0, unit="s", low=0.0, high=5.0,
                                     description="a lower posted limit holds from this long before its start, at its speed")
    lateral_acceleration: float = parameter(2.0, unit="m/s^2", low=0.5, high=5.0,
                                            description="curve speed: v <= sqrt(a_lat / |curvature|)")
    lateral_jerk: float = parameter(3.5, unit="m/s^3", low=0.5, high=5.0,
                                    description="where the curvature changes: v <= (j_lat / |dcurvature/ds|)^(1/3)")
    steering_rate: float = parameter(0.5, unit="rad/s", low=0.1, high=0.75,
                                     description="where the curvature changes: the steering rate it takes at v")
    curve_deceleration: float = parameter(2.0, unit="m/s^2", low=0.3, high=4.5,
                                          description="braking for a curve the vehicle comes up to too fast")
    max_acceleration: float = parameter(1.0, unit="m/s^2", low=0.1, high=2.0, description="planned acceleration")
    comfort_deceleration: float = parameter(1.0, unit="m/s^2", low=0.3, high=3.0,
                                            description="planned braking for limits, lights and stops")
    max_jerk: float = parameter(2.0, unit="m/s^3", low=0.5, high=3.0,
                                description="longitudinal jerk bound of the output (inside the validator's)")
    tracking_time: float = parameter(0.5, unit="s", low=0.1, high=5.0,
                                     description="time constant of the output's correction towards the profile")
    max_deceleration: float = parameter(4.0, unit="m/s^2", low=1.0, high=4.5,
                                        description="hardest planned braking")
    stop_line_margin: float = parameter(0.15, unit="m", low=0.0, high=3.0,
                                        description="front bumper stops this far before a stop line (the "
                                                    "stack: its measured stopping error; a human: 1-2 m)")
    # The corridor's lane-change rule (planning_common.maps.route_tracker); the supervision has the same
    # parameter, and the two must agree (a test checks the shipped files).
    lane_change_time: float = parameter(6.0, unit="s", low=1.0, high=15.0,
                                        description="lane-change blend length per m/s of the route's top speed limit")
    # The output starts where the ego is and rejoins the reference line: planned from the line alone, an ego
    # that had drifted off it (an emergency stop in a curve, with the steering held) got trajectories the
    # validator refused for their distance from it, for good.
    rejoin_time: float = parameter(3.0, unit="s", low=0.5, high=10.0,
                                   description="the ego's offset from the reference line is blended out over this per m/s ...")
    rejoin_length: float = parameter(8.0, unit="m", low=1.0, high=50.0,
                                     description="... or over at least this")
    rejoin_curvature: float = parameter(0.05, unit="1/m", low=0.005, high=0.2,
                                        description="... lengthened until the blend adds at most this curvature")
    max_lateral_offset: float = parameter(4.0, unit="m", low=0.5, high=20.0,
                                          description="ego farther than this from the reference is off the route")
    input_timeout: float = parameter(1.0, unit="s", low=0.05, high=10.0,
                                     description="objects and lights older than this are stale")
    ego_timeout: float = parameter(0.5, unit="s", low=0.02, high=5.0, description="ego state older than this is stale")
    future_tolerance: float = future_tolerance_parameter()
    objects: ObjectRules = field(default_factory=ObjectRules)
    right_of_way: RightOfWayRules = field(default_factory=RightOfWayRules)
    safe_stop: SafeStopParams = field(default_factory=SafeStopParams)
    stop_lines: StopLineRuleParams = field(default_factory=StopLineRuleParams)
    # Off for the fallback, which keeps to the lane's line; the expert driver (planning_sim.expert) turns it on.
    corner_cutting: CornerCutting = field(default_factory=CornerCutting)


@dataclass(frozen=True)
class FallbackParamsFile:
    safety_fallback: FallbackParams


def load_fallback_params(path: str | Path | None = None) -> FallbackParams:
    """Load and validate a fallback parameter file (default: the shipped one)."""
    return load_parameters(FallbackParamsFile, path or default_params_file()).safety_fallback


# --------------------------------------------------------------------------- inputs and outputs


class FallbackState(str, enum.Enum):
    FOLLOW_ROUTE = "follow_route"
    STANDSTILL = "standstill"
    SAFE_STOP = "safe_stop"
    NO_PUBLISH = "no_publish"


@dataclass(frozen=True)
class VelocityProfile:
    """The planned speed along the path, beyond the output horizon."""

    s: np.ndarray  # m, corridor arc length of the rear axle
    velocity: np.ndarray  # m/s
    standstill_s: float | None  # m, where the rear axle comes to rest; None when it does not within the plan


@dataclass(frozen=True)
class FallbackOutput:
    """One cycle's result (a ``planning_common.planning.PlannerOutput``)."""

    trajectory: Trajectory | None  # None exactly when state is NO_PUBLISH
    state: FallbackState
    reason: str
    profile: VelocityProfile | None = None  # FOLLOW_ROUTE / STANDSTILL only

    @property
    def health(self) -> Health:
        return _HEALTH[self.state]

    def diagnostic_values(self) -> dict[str, str]:
        sequence = self.trajectory.sequence_number if self.trajectory is not None else -1
        return {"state": self.state.value, "reason": self.reason, "sequence_number": str(sequence)}


_HEALTH = {FallbackState.FOLLOW_ROUTE: Health.OK, FallbackState.STANDSTILL: Health.OK,
           FallbackState.SAFE_STOP: Health.WARN, FallbackState.NO_PUBLISH: Health.ERROR}


# --------------------------------------------------------------------------- paths


class _Path(NamedTuple):
    """A path from the trajectory's first point (``s = 0``), continued straight past its end."""

    s: np.ndarray  # m, ascending from 0
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray  # rad, unwrapped
    curvature: np.ndarray  # 1/m

    def at(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading, curvature) at arc lengths ``q`` (m); straight along the end heading beyond it."""
        end = self.s[-1]
        beyond = np.maximum(q - end, 0.0)
        inside = np.minimum(q, end)
        heading = np.interp(inside, self.s, self.heading)
        x = np.interp(inside, self.s, self.x) + beyond * math.cos(self.heading[-1])
        y = np.interp(inside, self.s, self.y) + beyond * math.sin(self.heading[-1])
        curvature = np.where(q > end, 0.0, np.interp(inside, self.s, self.curvature))
        return x, y, heading, curvature

    @classmethod
    def straight(cls, ego: EgoState) -> _Path:
        p = ego.pose
        return cls(np.array([0.0, 1.0]), np.array([p.x, p.x + math.cos(p.heading)]),
                   np.array([p.y, p.y + math.sin(p.heading)]), np.full(2, p.heading), np.zeros(2))

    @classmethod
    def from_polyline(cls, points: np.ndarray, ego: EgoState) -> _Path | None:
        """The part of a polyline ahead of the ego's foot point; None when too short to carry a heading."""
        keep = np.ones(len(points), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6
        points = points[keep]
        if len(points) < 2:
            return None
        foot = project_point((ego.pose.x, ego.pose.y), points).s
        s = cumulative_arc_length(points) - foot
        ahead = s > 0.0
        if np.count_nonzero(ahead) < 1:
            return None
        heading = np.unwrap(polyline_heading(points))
        curvature = polyline_curvature(points)
        x0, y0 = (np.interp(0.0, s, points[:, i]) for i in (0, 1))
        return cls(np.concatenate(([0.0], s[ahead])), np.concatenate(([x0], points[ahead, 0])),
                   np.concatenate(([y0], points[ahead, 1])),
                   np.concatenate(([np.interp(0.0, s, heading)], heading[ahead])),
                   np.concatenate(([np.interp(0.0, s, curvature)], curvature[ahead])))


# --------------------------------------------------------------------------- velocity profile


@dataclass(frozen=True)
class _Stop:
    """A place where the rear axle must stand, and why."""

    s: float  # m, corridor arc length of the rear axle at standstill
    deceleration: float  # m/s^2, planned braking towards it
    reason: str


def _braking_deceleration(v: float, distance: float, comfortable: float, hardest: float) -> float:
    """The comfortable deceleration (m/s^2), or what stopping within ``distance`` (m) from ``v``
    (m/s) needs, up to ``hardest``."""
    if distance <= 0.0:
        return hardest
    return min(max(comfortable, v * v / (2.0 * distance)), hardest)


def _limit_envelope(s: np.ndarray, limit: np.ndarray, deceleration: float) -> np.ndarray:
    """``limit`` lowered so that each later limit is met braking at ``deceleration``:
    ``v(s)^2 = min over s' >= s of limit(s')^2 + 2 b (s' - s)``, a reversed running minimum."""
    reach = limit * limit + 2.0 * deceleration * s
    return np.sqrt(np.maximum(np.minimum.accumulate(reach[::-1])[::-1] - 2.0 * deceleration * s, 0.0))


def _rise_limit(s: np.ndarray, v: np.ndarray, acceleration: float) -> np.ndarray:
    """``v`` with every rise bounded by ``acceleration``: the forward twin of the envelope."""
    reach = v * v - 2.0 * acceleration * s
    return np.sqrt(np.maximum(np.minimum.accumulate(reach) + 2.0 * acceleration * s, 0.0))


def _segment_times(s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Time (s) at each grid point, constant acceleration per segment; inf from the first standstill on."""
    mean = v[:-1] + v[1:]
    with np.errstate(divide="ignore"):
        dt = np.where(mean > 1e-9, 2.0 * np.diff(s) / np.where(mean > 1e-9, mean, 1.0), np.inf)
    return np.concatenate(([0.0], np.cumsum(dt)))


class _Rollout(NamedTuple):
    along: np.ndarray  # m, distance driven from the first point
    velocity: np.ndarray  # m/s
    acceleration: np.ndarray  # m/s^2, applied from each point on


def _rollout(v0: float, a0: float, desired, *, steps: int, dt: float, jerk: float, low: float, high: float,
             s_max: float = math.inf) -> _Rollout:
    """Integrate the longitudinal motion for ``steps`` steps of ``dt`` (s) with the acceleration
    ``desired(s, v)`` (m/s^2 at distance s m, speed v m/s) limited to ``[low, high]`` and its
    rate to ``jerk`` (m/s^3), from speed ``v0`` and acceleration ``a0``. Constant acceleration
    per step; the motion stops at speed 0 (no reversing) and at ``s_max`` (m)."""
    along, velocity, accel = np.empty(steps + 1), np.empty(steps + 1), np.empty(steps + 1)
    s, v, a = 0.0, v0, min(max(a0, low), high)
    for k in range(steps + 1):
        hardest = max(a - jerk * dt, low)
        a = min(max(desired(s, v), hardest), a + jerk * dt, high)
        if math.isfinite(s_max) and a > hardest:
            # Would a step at this acceleration leave more than braking built up at ``jerk`` to ``low``
            # can stop within? Then brake harder now: the guard below is for a lag, not for the plan.
            v1 = v + a * dt
            if v1 > 0.0 and s + v * dt + 0.5 * a * dt * dt + stopping_distance(v1, a, -low, jerk) > s_max:
                a = hardest
        along[k], velocity[k], accel[k] = s, v, a
        if v + a * dt <= 0.0:  # comes to rest within the step and stays there
            s, v = s + (v * v / (-2.0 * a) if a < 0.0 else 0.0), 0.0
        else:
            s, v = s + v * dt + 0.5 * a * dt * dt, v + a * dt
        if s >= s_max:  # the guard that keeps a tracking lag from ever carrying it past a stop
            s, v = s_max, 0.0
    return _Rollout(along, velocity, accel)


# --------------------------------------------------------------------------- objects


def _object_samples(obj: TrackedObject, stamp: float, now: float, rules: ObjectRules) -> list[tuple[np.ndarray, np.ndarray]]:
    """Box-centre poses (``(M, 3)``) and their times (s from ``now``, the first 0) of each motion
    hypothesis of an object (``planning_common.object_motion``: its likely predicted paths, else
    constant velocity -- the model supervision and the validator use), every ``sample_step`` over
    ``prediction_time``. Dense on purpose: consecutive boxes overlap, so the region an object sweeps
    across the path does not depend on where the prediction's own samples happen to fall."""
    times = np.arange(round(rules.prediction_time / rules.sample_step) + 1) * rules.sample_step
    hypotheses = object_pose_hypotheses(obj, stamp, now + times, min_probability=rules.min_probability)
    return [(poses, times) for poses in hypotheses]


def _previewed_limits(grid: np.ndarray, limits: np.ndarray, preview: float) -> np.ndarray:
    """The posted ``limits`` (m/s) over ``grid`` (m), each lower one holding from ``preview`` s (at its
    own speed) before its start. The profile comes down to a lower limit by its start, but the output
    follows with bounded jerk: out of a curve's slow entry, accelerating up to where the lower limit
    starts, it overshoots the limit there (by 0.7 m/s, 8 %, measured at a test-track curve entry)."""
    if preview <= 0.0:
        return limits
    previewed = limits.copy()
    for k in np.flatnonzero(np.diff(limits) < 0.0) + 1:
        ahead = (grid >= grid[k] - preview * limits[k]) & (grid < grid[k])
        previewed[ahead] = np.minimum(previewed[ahead], limits[k])
    return previewed


def _box_corners(poses: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corners (``(4M, 2)``) of boxes at box-centre poses (``(M, 3)``)."""
    local = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * (length / 2.0, width / 2.0)
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    x = poses[:, 0:1] + c * local[:, 0] - s * local[:, 1]
    y = poses[:, 1:2] + s * local[:, 0] + c * local[:, 1]
    return np.column_stack((x.ravel(), y.ravel()))


# --------------------------------------------------------------------------- the planner

#: Blend lengths tried, as multiples of the shortest, where the shortest turns tighter than the vehicle can.
BLEND_STRETCH = (1.25, 1.5, 2.0, 2.5, 3.0)


class FallbackPlanner:
    """The fallback's state across cycles: route corridor, last path, object hold, all-way stops."""

    def __init__(self, hdmap: HDMap, params: FallbackParams | None = None, vehicle: VehicleParams | None = None) -> None:
        self.hdmap = hdmap
        self.params = params or FallbackParams()
        self.vehicle = vehicle or load_vehicle()
        dims = self.vehicle.dimensions
        self._front = dims.rear_axle_to_front_bumper
        self._rear = dims.rear_axle_to_rear_bumper
        self._half_width = dims.width / 2.0
        self._wheelbase = dims.wheelbase
        self._max_curvature = min(abs(v) for v in self.vehicle.limits.ocp.curvature)  # 1/m: what it plans in
        self.route_tracker = RouteTracker(hdmap, self.vehicle, self.params.lane_change_time,
                                          self.params.corner_cutting)
        self._last_path: np.ndarray | None = None  # (K, 2), the last planned path, for a safe stop
        self._sequence = 0
        # (rear-axle target s m, reason) of the last object stop, held until release_cycles clear cycles.
        self._object_hold: tuple[float, str] | None = None
        self._hardest_stop = 0.0  # m, this cycle's shortest stop the output can follow (see _follow)
        self._clear_cycles = 0
        self._speed_cap = self.params.speed_cap  # m/s, lowered by an object stop, rising after its release
        self._cap_release: tuple[float, float] | None = None  # (time s, speed m/s) of the last release
        self._all_way: dict[int, float] = {}  # element id -> time (s) the ego stood at its line
        self._stop_lines = StopLineRule(self.params.stop_lines)  # which non-green lines the ego committed to
        self._all_way_released: set[int] = set()

    # ------------------------------------------------------------------- cycle

    def plan(self, inputs: PlanningInput) -> FallbackOutput:
        """One cycle: the trajectory to publish (or none), the state and its reason."""
        output = FallbackOutput(*self._plan(inputs))
        if output.trajectory is not None and not output.trajectory.is_finite():
            # Never hand on what no one can follow; the controller's own controlled stop takes over.
            return FallbackOutput(None, FallbackState.NO_PUBLISH, f"planned a non-finite trajectory ({output.reason})")
        return output

    def _plan(self, inputs: PlanningInput):
        p = self.params
        ego = inputs.ego
        if ego is None:
            return None, FallbackState.NO_PUBLISH, "no ego state received", None
        if not ego.is_finite():
            return None, FallbackState.NO_PUBLISH, "ego state holds NaN or infinity", None
        problem = implausible_ego(ego)  # a measurement fault, not a car: no plan is anchored on it
        if problem:
            return None, FallbackState.NO_PUBLISH, problem, None
        problem = stamp_problem("ego state", inputs.now, ego.stamp, p.ego_timeout, p.future_tolerance)
        if problem:
            return None, FallbackState.NO_PUBLISH, problem, None

        cache, s_ego, problem = None, None, self._route_problem(inputs.route)
        if problem is None:
            cache, problem = self._corridor_for(inputs.route)
        if cache is not None:
            s_ego, problem = self._locate(cache.corridor, ego)
            cache = cache if s_ego is not None else None
        # The corridor found above still guides the safe stop when only perception is at fault.
        problem = problem or self._perception_problem(inputs)
        if problem is not None:
            return self._safe_stop(ego, cache, s_ego, problem), FallbackState.SAFE_STOP, problem, None
        return self._follow(inputs, cache, s_ego)

    @staticmethod
    def _route_problem(route: Route | None) -> str | None:
        """Why the latched route cannot be used; None if it can. A route never goes stale."""
        if route is None:
            return "route missing"
        if not route.is_valid():
            return "route invalid (empty or NaN goal)"
        return None

    def _perception_problem(self, inputs: PlanningInput) -> str | None:
        """Why the objects or lights cannot be used (missing, stale, NaN); None if they can."""
        timeout = self.params.input_timeout
        for name, message in (("objects", inputs.objects), ("traffic lights", inputs.lights)):
            if message is None:
                return f"{name} missing"
            problem = stamp_problem(name, inputs.now, message.stamp, timeout, self.params.future_tolerance)
            if problem:
                return problem
        if not all(obj.is_finite() for obj in inputs.objects.objects):
            return "objects hold NaN or infinity"
        return None

    def _corridor_for(self, route: Route) -> tuple[RouteTracker | None, str | None]:
        """The route's corridor and goal (``planning_common.maps.RouteTracker``, built once per route)."""
        new, problem = self.route_tracker.update(route)
        if new:
            self._all_way.clear()
            self._all_way_released.clear()
        return (None, problem) if problem else (self.route_tracker, None)

    def _locate(self, corridor: Corridor, ego: EgoState) -> tuple[float | None, str | None]:
        """The ego's arc length on the corridor, or why it is not on it."""
        at = self.route_tracker.locate(ego)
        if abs(at.lateral) > self.params.max_lateral_offset or not (-1.0 <= at.s <= corridor.length):
            self.route_tracker.accept(None)
            return None, f"route does not hold the ego ({at.lateral:.1f} m beside, s = {at.s:.1f} m)"
        self.route_tracker.accept(at)
        return at.s, None

    # ------------------------------------------------------------------- route following

    def _follow(self, inputs: PlanningInput, cache: RouteTracker, s0: float):
        p, ego = self.params, inputs.ego
        corridor = cache.corridor
        v0 = max(ego.velocity, 0.0)
        length = max(p.plan_time * v0 + 0.5 * p.max_acceleration * p.horizon ** 2,
                     v0 * v0 / (2.0 * p.comfort_deceleration) + p.plan_margin)
        s_end = min(s0 + length, corridor.length)
        # The shortest stop the output can follow: braking builds up at max_jerk from the current
        # acceleration. v^2 / (2 max_deceleration) alone was short by metres (3.9 m/s, braking from
        # -0.2 m/s^2: 1.9 m against 4.8 m), and the output, cut to rest at such a stop, jumped from
        # 3.6 m/s to 0 -- a trajectory the validator refused, for a pedestrian the ego had to stop for.
        self._hardest_stop = stopping_distance(v0, ego.acceleration, p.max_deceleration, p.max_jerk)

        stops = [self._stop_ahead(cache.goal_s, s0, v0, "goal")] + self._rule_stops(inputs, corridor, s0, s_end, v0)
        stops += self._impassable_stops(corridor, s0, s_end, v0)
        grid, profile, limit, turn = self._grid(corridor, s0, s_end, stops)
        nominal = self._profile(grid, limit, turn, v0, stops)
        object_stop = self._object_conflict(inputs, corridor, grid, nominal, s0)
        if object_stop is not None:
            stops = stops + [object_stop]
            grid, profile, limit, turn = self._grid(corridor, s0, s_end, stops)
        velocity = self._profile(grid, np.minimum(limit, self._speed_cap), turn, v0, stops)

        rest = np.flatnonzero(~np.isfinite(_segment_times(grid, velocity)))
        standstill_s = float(grid[rest[0] - 1]) if len(rest) else (float(grid[-1]) if velocity[-1] <= 1e-9 else None)
        motion = self._track(grid - s0, velocity, v0, ego.acceleration,
                             math.inf if standstill_s is None else standstill_s - s0)
        speed = motion.velocity
        path = self._rejoin(corridor, s0, grid - s0, profile, ego, v0)
        self._last_path = np.column_stack((path.x, path.y))
        trajectory = self._trajectory(ego, path, motion, TrajectorySource.FALLBACK)
        binding = min((st for st in stops if st.s <= s_end), key=lambda st: st.s, default=None)
        if float(np.max(speed)) <= STANDSTILL_SPEED:
            state, reason = FallbackState.STANDSTILL, f"standing: {binding.reason if binding else 'end of route'}"
        elif binding is not None and standstill_s is not None:
            state, reason = FallbackState.FOLLOW_ROUTE, f"stopping in {standstill_s - s0:.1f} m: {binding.reason}"
        else:
            state, reason = FallbackState.FOLLOW_ROUTE, "following the route"
        return trajectory, state, reason, VelocityProfile(grid, velocity, standstill_s)

    def _rejoin(self, corridor: Corridor, s0: float, along: np.ndarray, profile, ego: EgoState, v0: float) -> _Path:
        """The reference line from the ego's foot point (``along`` m ahead of it), offset by the ego's
        lateral and heading error there and blended back onto the line: the path starts at the ego's pose
        and heading, and where the ego is on the line it is the line itself.

        The offset d(s) is the quartic with the ego's offset and slope at s = 0 and zero offset, slope and
        curvature at the blend's end. Re-planned every cycle from where the ego then is, its curvature at
        the start, d''(0) = -12 d / L^2 - 6 d' / L, is a damped law (damping 0.87, no overshoot to speak
        of). A quintic with d''(0) = 0 instead gives a closed loop that hardly steers at all: the ego
        drives only the first 0.1 s of each plan, where that blend has not begun to turn."""
        p = self.params
        heading = np.unwrap(profile.heading)
        at = corridor.frenet((ego.pose.x, ego.pose.y), s_range=(s0 - 1.0, s0 + 1.0))
        d0 = float(np.atleast_1d(at.lateral)[0])
        slope0 = math.tan(float(wrap_angle(ego.pose.heading - heading[0]))) * (1.0 - float(profile.curvature[0]) * d0)
        if abs(d0) < 1e-9 and abs(slope0) < 1e-9:
            return _Path(along, profile.x, profile.y, heading, profile.curvature)
        length = self._blend_length(max(p.rejoin_length, p.rejoin_time * v0), d0, slope0, p.rejoin_curvature)
        path = self._blend(profile, heading, along, d0, slope0, length)
        # Where the line itself turns tightly (a roundabout), the line plus the blend can turn tighter than
        # the vehicle steers (seen: 0.2135 1/m from an ego parked 0.29 m inside a 0.18 1/m turn, heading 9
        # degrees out of it, which the validator refuses: the fallback was unusable there). A longer blend
        # adds less curvature at the start but carries the offset into what follows (the next turn the
        # other way), so a few longer ones are tried and the gentlest is kept, the first within the limit.
        worst = float(np.max(np.abs(path.curvature)))
        for factor in BLEND_STRETCH if worst > self._max_curvature else ():
            longer = self._blend(profile, heading, along, d0, slope0, factor * length)
            tightest = float(np.max(np.abs(longer.curvature)))
            if tightest < worst:
                path, worst = longer, tightest
            if worst <= self._max_curvature:
                break
        return path

    @staticmethod
    def _blend_length(shortest: float, d0: float, slope0: float, added_curvature: float) -> float:
        """The blend's length (m): at least ``shortest``, longer until the curvature it adds (largest at
        the start) is within ``added_curvature`` (1/m)."""
        return max(shortest, 3.0 * abs(slope0) / added_curvature
                   + math.sqrt(9.0 * slope0 ** 2 / added_curvature ** 2 + 12.0 * abs(d0) / added_curvature))

    @staticmethod
    def _blend(profile, heading: np.ndarray, along: np.ndarray, d0: float, slope0: float, length: float) -> _Path:
        """The reference line offset by the quartic d(s) of ``_rejoin`` over ``length`` m."""
        a1 = slope0 * length
        a2, a3, a4 = -3.0 * a1 - 6.0 * d0, 3.0 * a1 + 8.0 * d0, -3.0 * d0 - a1
        u = np.minimum(along / length, 1.0)
        d = d0 + u * (a1 + u * (a2 + u * (a3 + u * a4)))
        d1 = (a1 + u * (2.0 * a2 + u * (3.0 * a3 + u * 4.0 * a4))) / length
        d2 = (2.0 * a2 + u * (6.0 * a3 + u * 12.0 * a4)) / length ** 2
        normal = heading + math.pi / 2.0
        scale = 1.0 - profile.curvature * d  # the offset line's arc length per m of the reference's
        return _Path(along, profile.x + d * np.cos(normal), profile.y + d * np.sin(normal),
                     heading + np.arctan2(d1, scale), profile.curvature / np.maximum(scale, 0.1) + d2)

    def _grid(self, corridor: Corridor, s0: float, s_end: float, stops: list[_Stop]):
        """The profile grid from ``s0`` to ``s_end`` (m) with every stop on it -- a stop between grid
        points would come to rest only at the next one, past it -- the corridor there, the speed
        limit (map, cap, curvature and its rate) and the turning part of it alone."""
        p = self.params
        grid = np.unique(np.concatenate((np.arange(s0, s_end, p.path_step), [s_end],
                                         [st.s for st in stops if s0 < st.s < s_end])))
        grid = grid[np.concatenate(([True], np.diff(grid) > 1e-6))]
        profile = corridor.at(grid)
        curve = np.sqrt(p.lateral_acceleration / np.maximum(np.abs(profile.curvature), 1e-9))
        # Where the curvature changes, the lateral jerk (v^3 dk/ds) and the steering rate
        # (L v dk/ds / (1 + (L k)^2)) grow with speed: a real map's line enters a curve within metres.
        rate = np.maximum(np.interp(grid, corridor.s, corridor.curvature_rate), 1e-9)
        wheelbase_curvature = self._wheelbase * profile.curvature
        steering = p.steering_rate * (1.0 + wheelbase_curvature ** 2) / (self._wheelbase * rate)
        turn = np.minimum(curve, np.minimum(np.cbrt(p.lateral_jerk / rate), steering))
        posted = _previewed_limits(grid, profile.speed_limit, p.limit_preview)
        return grid, profile, np.minimum(np.minimum(posted, p.speed_cap), turn), turn

    def _profile(self, grid: np.ndarray, limit: np.ndarray, turn: np.ndarray, v0: float,
                 stops: list[_Stop]) -> np.ndarray:
        """The speed profile (m/s) over ``grid`` under ``limit`` (of which ``turn`` is the turning part)."""
        p = self.params
        v = _limit_envelope(grid, limit, p.comfort_deceleration)
        # Above the limit already (a new cap): come down comfortably rather than at once. A turn is
        # not a cap: the lateral limits bind there, so one coming up too fast (the vehicle lagging its
        # plan) is braked for at up to curve_deceleration.
        travelled = grid - grid[0]
        late = np.sqrt(np.maximum(v0 * v0 - 2.0 * p.comfort_deceleration * travelled, 0.0))
        turning = np.maximum(_limit_envelope(grid, turn, p.curve_deceleration),
                             np.sqrt(np.maximum(v0 * v0 - 2.0 * p.curve_deceleration * travelled, 0.0)))
        v = np.maximum(v, np.minimum(late, turning))
        for stop in stops:
            v = np.minimum(v, np.sqrt(2.0 * stop.deceleration * np.maximum(stop.s - grid, 0.0)))
        # Every stop is reachable from v0 and the limits bend down from v0, so this only
        # keeps the forward pass from starting above the current speed.
        v[0] = min(v[0], v0)
        return _rise_limit(grid, v, p.max_acceleration)

    def _track(self, s: np.ndarray, v: np.ndarray, v0: float, a0: float, s_max: float) -> _Rollout:
        """The output motion: the profile ``v(s)`` (m/s over m from the ego) followed with bounded
        jerk, its own acceleration ``v dv/ds`` plus a correction of the speed error over
        ``tracking_time`` -- the profile's corners (braking onset, standstill) have jerk steps
        the validator and the controller would refuse."""
        p = self.params
        squared = v * v
        slope = np.diff(squared) / (2.0 * np.diff(s))  # m/s^2, constant per segment

        # A corner of the profile is taken as a jerk-limited ramp centred on it, so the speed after
        # the ramp matches the profile: the acceleration is read half a ramp time ahead (the speed
        # error where the vehicle is). The ramp into braking starts from the profile's acceleration
        # where the vehicle is: accelerating into a stop (1.5 m/s^2 to -2 m/s^2 at 2.8 m/s^3 takes
        # 1.25 s) it must start earlier than from cruising, or it overshoots and brakes harder later.
        def lead(segment: int) -> float:  # s
            return (max(float(slope[segment]), 0.0) + p.comfort_deceleration) / (2.0 * p.max_jerk)

        def segment_at(at: float) -> int:
            return min(max(int(np.searchsorted(s, at, side="right")) - 1, 0), len(slope) - 1)

        def desired(at: float, speed: float) -> float:
            ahead = at + speed * lead(segment_at(at))
            if ahead >= s_max:
                # The last metres: the constant deceleration that ends exactly at the standstill point
                # (a correction towards a zero profile would only creep up on it exponentially).
                return -speed * speed / (2.0 * max(s_max - at, 1e-6))
            segment = segment_at(ahead)
            # v^2 is linear in s along a segment of constant acceleration; v itself is not.
            return float(slope[segment]) + (math.sqrt(float(np.interp(at, s, squared))) - speed) / p.tracking_time

        return _rollout(v0, a0, desired, steps=round(p.horizon / p.time_step), dt=p.time_step, jerk=p.max_jerk,
                        low=-p.max_deceleration, high=p.max_acceleration, s_max=s_max)

    # ------------------------------------------------------------------- stops

    def _stop_ahead(self, target_s: float, s0: float, v0: float, reason: str) -> _Stop:
        """A stop of the rear axle at ``target_s`` (m), or as close behind it as braking at
        ``max_deceleration`` allows -- for what cannot be driven through (objects, the goal)."""
        p = self.params
        distance = max(target_s - s0, self._hardest_stop)
        return _Stop(s0 + distance, _braking_deceleration(v0, distance, p.comfort_deceleration, p.max_deceleration),
                     reason)

    def _stop_at_line(self, line_s: float, s0: float, v0: float, reason: str, *, must_stop: bool = False) -> _Stop | None:
        """The stop that puts the front bumper ``stop_line_margin`` before a line at ``line_s`` (m),
        or as close after it as braking at max deceleration allows. Without ``must_stop`` (yield
        lines, all-way stops) None when the line is passed or cannot be reached at rest; with it (a
        light the ego may not pass, see ``planning_common.maps.stop_lines``) always a stop -- a
        vehicle over its line stays there."""
        p = self.params
        to_line = line_s - (s0 + self._front)  # m, front bumper to the line
        if not must_stop and (to_line < 0.0 or self._hardest_stop > to_line):
            return None
        distance = max(to_line - p.stop_line_margin, self._hardest_stop)
        return _Stop(s0 + distance, _braking_deceleration(v0, distance, p.comfort_deceleration, p.max_deceleration),
                     reason)

    def _impassable_stops(self, corridor: Corridor, s0: float, s_end: float, v0: float) -> list[_Stop]:
        """A stop with the front bumper before a stretch the vehicle cannot turn through even on the
        smoothed line (``Corridor.impassable``): better to stand before it than to crawl into it."""
        stops = []
        for start, end in corridor.impassable:
            if end < s0 - self._rear or start > s_end + self._front:
                continue
            stops.append(self._stop_at_line(start, s0, v0, f"no drivable path within the lane at s = {start:.1f} m",
                                            must_stop=True))
        return stops

    def _rule_stops(self, inputs: PlanningInput, corridor: Corridor, s0: float, s_end: float, v0: float) -> list[_Stop]:
        """Stops for the regulatory elements ahead: lights not green, yield lines with conflicting
        traffic, all-way stops until the ego has stood at the line and the junction is clear."""
        stops = []
        points = corridor.stops_between(s0, s_end)
        lines = {point: LineObservation((point.regulatory_element_id, point.lanelet_id), point.s - (s0 + self._front),
                                        v0, inputs.lights.state_of(point.regulatory_element_id), inputs.ego.acceleration)
                 for point in points if point.kind == StopKind.TRAFFIC_LIGHT}
        self._stop_lines.observe(lines.values())
        for point in points:
            element = point.regulatory_element_id
            if point.kind == StopKind.TRAFFIC_LIGHT:
                line = lines[point]
                if self._stop_lines.may_pass(line):
                    continue
                stops.append(self._stop_at_line(point.s, s0, v0, f"traffic light {element} is {line.state.name}",
                                                must_stop=True))
                continue
            traffic = self._junction_traffic(inputs, corridor, point, s0)
            if point.kind == StopKind.YIELD and traffic is None:
                continue
            if point.kind == StopKind.ALL_WAY_STOP and self._all_way_may_go(inputs, point, s0, v0, traffic):
                continue
            reason = f"{point.kind.value} {element}" + (f", object {traffic} near" if traffic is not None else "")
            stop = self._stop_at_line(point.s, s0, v0, reason)
            if stop is not None:
                stops.append(stop)
        return stops

    def _junction_traffic(self, inputs: PlanningInput, corridor: Corridor, point: StopPoint, s0: float) -> int | None:
        """The id of an object that is, or is predicted within ``conflict_time`` to be, near the
        junction behind a stop line, other than traffic ahead on the ego's own path; else None."""
        rules, ow = self.params.right_of_way, self.params.objects
        centre = corridor.at(point.s + rules.junction_offset)
        cx, cy = float(centre.x[0]), float(centre.y[0])
        horizon = dataclasses.replace(ow, prediction_time=rules.conflict_time)
        for obj in inputs.objects.objects:
            if obj.existence_probability < ow.min_probability:
                continue
            samples = _object_samples(obj, inputs.objects.stamp, inputs.now, horizon)
            if not samples or min(float(np.min(np.hypot(poses[:, 0] - cx, poses[:, 1] - cy)))
                                  for poses, _ in samples) > rules.conflict_distance:
                continue
            # A vehicle ahead in the ego's own lane is followed, not yielded to.
            here = corridor.frenet((obj.pose.x, obj.pose.y), s_range=(s0, point.s + 2 * rules.junction_offset))
            heading_gap = abs(wrap_angle(obj.pose.heading - float(corridor.at(here.s[0]).heading[0])))
            if abs(here.lateral[0]) < self._half_width + ow.lateral_margin and heading_gap < math.pi / 4:
                continue
            return obj.id
        return None

    def _all_way_may_go(self, inputs: PlanningInput, point: StopPoint, s0: float, v0: float,
                        traffic: int | None) -> bool:
        """At an all-way stop: go once the ego has stood at the line for ``all_way_dwell`` with no
        traffic near; once released the element stays released for the rest of the route."""
        rules, element = self.params.right_of_way, point.regulatory_element_id
        if element in self._all_way_released:
            return True
        at_line = point.s - (s0 + self._front) <= rules.arrival_distance and v0 <= STANDSTILL_SPEED
        if not at_line:
            self._all_way.pop(element, None)
            return False
        since = self._all_way.setdefault(element, inputs.now)
        if inputs.now - since >= rules.all_way_dwell and traffic is None:
            self._all_way_released.add(element)
            return True
        return False

    def _object_conflict(self, inputs: PlanningInput, corridor: Corridor, grid: np.ndarray, nominal: np.ndarray,
                         s0: float) -> _Stop | None:
        """The stop behind the nearest object whose box -- now, or predicted while the swept ego
        box is there within a widening time window -- overlaps the swept ego box along the path.

        A found stop is held until ``release_cycles`` conflict-free cycles pass; then the speed cap
        rises from the current speed at ``release_acceleration``. While held, the stop moves ahead
        only behind a vehicle that drives along the path (following it). For any other conflict
        (crossing, oncoming, standing) it can only move closer: which predicted boxes fall inside
        the time window changes from cycle to cycle as the ego slows, and a stop that followed them
        jumped by metres (a crossing car at 13 m/s moved it 4.4 m ahead and back every 0.5 s; the
        ego, braking for the near target, stopped 1.6 m short of the far one)."""
        p, rules = self.params, self.params.objects
        v0 = max(inputs.ego.velocity, 0.0)
        t_nominal = _segment_times(grid, nominal)
        reach_t = t_nominal[np.isfinite(t_nominal)]
        reach_s = grid[: len(reach_t)]
        half = self._half_width + rules.lateral_margin
        nearest: tuple[float, int, bool] | None = None  # (object box s m, id, followed)
        for obj in inputs.objects.objects:
            for poses, times in _object_samples(obj, inputs.objects.stamp, inputs.now, rules):
                found = self._conflict_with(corridor, obj, poses, times, reach_t, reach_s, half, grid, s0)
                if found is not None and (nearest is None or found[0] < nearest[0]):
                    nearest = (found[0], obj.id, found[1])

        if nearest is not None:
            target = nearest[0] - rules.stop_gap - self._front
            if self._object_hold is not None and not nearest[2]:
                target = min(target, self._object_hold[0])
            self._object_hold = (target, f"object {nearest[1]} ahead")
            self._clear_cycles = 0
            self._cap_release, self._speed_cap = None, p.speed_cap
            return self._stop_ahead(self._object_hold[0], s0, v0, self._object_hold[1])
        if self._object_hold is not None:
            self._clear_cycles += 1
            if self._clear_cycles < rules.release_cycles:
                target, reason = self._object_hold
                return self._stop_ahead(target, s0, v0, f"{reason} (held, clear for {self._clear_cycles} cycles)")
            self._object_hold = None
            self._cap_release = (inputs.now, v0)  # released: the cap rises from the current speed, not at once
        if self._cap_release is not None:
            since, start = self._cap_release
            self._speed_cap = start + rules.release_acceleration * max(inputs.now - since, 0.0)
            if self._speed_cap >= p.speed_cap:
                self._cap_release, self._speed_cap = None, p.speed_cap
        return None

    def _conflict_with(self, corridor: Corridor, obj: TrackedObject, poses: np.ndarray, times: np.ndarray,
                       reach_t: np.ndarray, reach_s: np.ndarray, half: float, grid: np.ndarray,
                       s0: float) -> tuple[float, bool] | None:
        """For one motion hypothesis of an object: the path arc length (m) of the near end of its
        first conflicting box and whether it is a vehicle ahead driving along the path (followed,
        not waited for); None when it does not conflict (see ``_object_conflict``)."""
        p, rules = self.params, self.params.objects
        corners = _box_corners(poses, *object_extent(obj))
        frenet = corridor.frenet(corners, s_range=(grid[0] - 10.0, grid[-1] + 10.0))
        s_lo = frenet.s.reshape(-1, 4).min(axis=1) - rules.longitudinal_margin
        s_hi = frenet.s.reshape(-1, 4).max(axis=1) + rules.longitudinal_margin
        lat = frenet.lateral.reshape(-1, 4)
        on_path = (lat.min(axis=1) <= half) & (lat.max(axis=1) >= -half)
        if on_path[0] and s_hi[0] <= s0 + self._front:
            return None  # behind in the ego's own lane: its business to keep clear, braking would not help
        ahead = (s_hi > s0 + self._front) & (s_lo < grid[-1] + self._front)
        # The swept ego box within the time window around each sample (nominal timing).
        window = rules.time_margin + rules.time_margin_growth * times
        ego_lo = np.interp(times - window, reach_t, reach_s, right=np.inf) - self._rear
        ego_hi = np.interp(times + window, reach_t, reach_s) + self._front
        in_time = (times == 0.0) | ((s_lo <= ego_hi) & (s_hi >= ego_lo))
        conflict = on_path & ahead & in_time
        if not np.any(conflict):
            return None
        s_obj = float(np.min(s_lo[conflict])) + rules.longitudinal_margin
        if not conflict[0]:
            return s_obj, False
        # A vehicle ahead moving along the path may brake too: keep its stopping distance free.
        heading = float(corridor.at(s_obj).heading[0])
        along = max(obj.velocity[0] * math.cos(heading) + obj.velocity[1] * math.sin(heading), 0.0)
        s_obj = max(s_obj, float(s_lo[0]) + rules.longitudinal_margin + along * along / (2 * p.max_deceleration))
        return s_obj, along > rules.follow_speed

    # ------------------------------------------------------------------- safe stop

    def _safe_stop(self, ego: EgoState, cache: RouteTracker | None, s_ego: float | None, reason: str) -> Trajectory:
        """A stop at bounded deceleration and jerk along the corridor when it still holds the ego,
        else along the last planned path, else straight ahead."""
        p, stop = self.params, self.params.safe_stop
        # Braking starts from the current acceleration, never from a positive one (that would
        # delay it), and once at rest the brake is released towards 0 at the same jerk.
        motion = _rollout(max(ego.velocity, 0.0), min(ego.acceleration, 0.0),
                          lambda s, v: -stop.deceleration if v > 0.0 else 0.0, steps=round(p.horizon / p.time_step),
                          dt=p.time_step, jerk=stop.jerk, low=-stop.deceleration, high=0.0)
        path = None
        if cache is not None and s_ego is not None:
            grid = np.arange(s_ego, min(s_ego + motion.along[-1] + 1.0, cache.corridor.length), p.path_step)
            if len(grid) >= 2:
                prof = cache.corridor.at(grid)
                path = _Path(grid - s_ego, prof.x, prof.y, np.unwrap(prof.heading), prof.curvature)
        if path is None and self._last_path is not None:
            path = _Path.from_polyline(self._last_path, ego)
        if path is None:
            path = _Path.straight(ego)
        return self._trajectory(ego, path, motion, TrajectorySource.SAFE_STOP)

    # ------------------------------------------------------------------- output

    def _trajectory(self, ego: EgoState, path: _Path, motion: _Rollout, source: TrajectorySource) -> Trajectory:
        """The full-state trajectory of a motion along a path; steering from the curvature,
        jerk and steering rate by forward differences."""
        dt = self.params.time_step
        along, speed, accel = motion
        x, y, heading, curvature = path.at(along)
        steering = np.arctan(self._wheelbase * curvature)
        self._sequence += 1
        return Trajectory(
            stamp=ego.stamp, source=source, sequence_number=self._sequence, initialized_from_vehicle_state=False,
            t=np.arange(len(along)) * dt, x=x, y=y, heading=wrap_angle(heading), velocity=speed,
            acceleration=accel, curvature=curvature, steering_angle=steering, s=along - along[0],
            jerk=np.append(np.diff(accel) / dt, 0.0), steering_rate=np.append(np.diff(steering) / dt, 0.0))


__all__ = [
    "PlanningInput", "FallbackOutput", "FallbackParams", "FallbackPlanner", "FallbackState", "ObjectRules",
    "RightOfWayRules", "SafeStopParams", "STANDSTILL_SPEED", "VelocityProfile", "default_params_file",
    "load_fallback_params",
]
