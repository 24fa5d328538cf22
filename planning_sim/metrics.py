"""Run metrics of a closed-loop simulation and their evaluation against success criteria.

``RunMetrics.update`` is called once per simulator step with the ego state,
the other agents' boxes, the ego's arc length along its route and the
step's events; ``summary()`` gives the end-of-run numbers and
``evaluate(criteria)`` the verdict.

Definitions (SI units: s, m, m/s, m/s^2, m/s^3):

collision
    An event starts for an agent at the first update where the ego box and
    the agent's box overlap (``geometry.boxes_overlap``, touching counts)
    after an update where they did not -- or where the agent was absent. Three
    overlapping updates in a row are one collision; overlap, separation and
    overlap again are two.
collision classes (nuPlan's; ``CollisionEvent.kind`` and ``at_fault``)
    ``stopped_ego``: the ego stood (below ``MetricsParams.stopped_speed``), not at fault;
    ``stopped_track``: the ego ran into an agent that stood, at fault; otherwise by where the
    contact lies on the ego's body (the mean of the corners of either box inside the other, in
    the ego's frame): ``active_front`` within ``MetricsParams.zone_depth`` of its front bumper,
    at fault; ``active_rear`` within that of its rear bumper, not at fault (hit from behind);
    ``active_lateral`` on its side, at fault only while the ego is not within one lane (changing
    lanes or off its lane: the caller's ``in_lane``). Replayed agents do not react, so only the
    at-fault count says anything about the planner.
minimum distance
    The smallest box-to-box distance (``geometry.box_distance``) to any agent
    over the run; 0 after a collision.
time to collision (TTC), as nuPlan computes it
    Per agent and update: the ego's and the agent's oriented boxes are moved forward at their
    current velocity vectors (headings held; the ego's velocity is ``v`` along its heading) in
    steps of ``MetricsParams.ttc_step`` s up to ``MetricsParams.ttc_horizon`` s; TTC is the
    first step at which they overlap (touching counts), 0 while they overlap now, undefined
    when they do not within the horizon. An oncoming car passing in its own lane never
    overlaps: no TTC. As nuPlan does, no TTC is taken while the ego stands (below
    ``MetricsParams.stopped_speed``: what runs into a standing car is not the ego's doing) nor for
    an agent whose box centre is behind the ego's rear axle (a follower's TTC is its driver's).
    The run's minimum TTC is None when no agent ever had one.
accelerations and jerks
    Longitudinal acceleration is the ego state's; lateral acceleration is
    ``v * yaw_rate``. Jerks are backward finite differences of those over
    consecutive updates. A difference that involves a sample at standstill
    (``speed <= MetricsParams.standstill_speed``) is skipped: the rigid-body
    plant stops instantaneously (a braking car's body acceleration jumps to 0
    in one step), which is no jerk a passenger feels from the planner.
    RMS values are over samples (the simulator steps at a fixed rate).
comfort (nuPlan's limits, ``COMFORT_LIMITS``)
    ``comfort_exceedances`` names every signal whose peak left its bound: longitudinal
    acceleration below -4.05 or above 2.40 m/s^2, |lateral acceleration| above 4.89 m/s^2,
    |longitudinal jerk| above 4.13 m/s^3, |yaw rate| above 0.95 rad/s; ``comfortable`` when none did (None before any update).
progress
    The caller's arc length along the route at the last update minus that at
    the first (m); negative if the ego ended behind where it started.
speed-limit exceedance
    Time (s) with the ego's speed above the posted limit (the caller's ``speed_limit``) by more
    than ``MetricsParams.speed_tolerance`` (5 %), and the number of such episodes.
lane departure
    Time (s) with a corner of the ego's box off every drivable lanelet (the caller's ``off_lanes``),
    and the number of such episodes.
right-of-way violations (the caller's ``add_right_of_way_violation``)
    The ego's front bumper crossed a yield line while a vehicle with priority (on a lanelet given
    way to, or upstream of it) would reach the junction entry at its speed within
    ``MetricsParams.right_of_way_gap`` s; or crossed an all-way-stop line while another vehicle was
    first in the order of arrival. (Traffic lights are the red-light count's.)
red-light violations
    Counted from the caller's per-step flag; ``crossed_stop_line`` is the
    geometric test for it.
standstills (``StandstillLog``)
    Each time the ego comes to rest after driving: the stopping error (ego minus
    the rest point of the final approach's plan, along that plan's heading; > 0
    overran it), the front bumper's gap to the nearest stop line of a light on the
    route, how long it was held without moving and how far it crept before it departed.

``summary()`` is JSON-serialisable: plain floats, ints, bools, strings and
lists; every undefined value (no agents seen, no sample for a jerk, goal not
reached, never closing) is None, never NaN or infinity.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence

import numpy as np

from planning_common.geometry import OrientedBox, box_corners, box_distance, boxes_overlap, to_global, vehicle_box
from planning_common.params import parameter
from planning_common.scene import EgoState, ObjectClass, TrackedObject
from planning_common.vehicle import Dimensions, load_vehicle

#: Closing speeds (m/s) at or below this count as not closing: keeps TTC finite and
#: meaningful, a body closing at 1 mm/s is not approaching in any sense that matters.
_MIN_CLOSING_SPEED = 1e-3


@dataclass(frozen=True)
class AgentBox:
    """Another road user at one update, as the metrics see it."""

    id: int
    object_class: ObjectClass
    box: OrientedBox  # map frame
    velocity: tuple[float, float]  # m/s, map frame (vx, vy)

    @classmethod
    def of(cls, obj: TrackedObject) -> AgentBox:
        """The box of a tracked object (its pose is the box centre)."""
        return cls(obj.id, obj.object_class, OrientedBox(obj.pose.x, obj.pose.y, obj.pose.heading, obj.length,
                                                         obj.width), obj.velocity)


#: nuPlan's comfort bounds: (summary key of the peak, bound, True for a lower bound).
COMFORT_LIMITS: tuple[tuple[str, float, bool], ...] = (
    ("min_longitudinal_acceleration", -4.05, True),  # m/s^2
    ("max_longitudinal_acceleration", 2.40, False),  # m/s^2
    ("max_abs_lateral_acceleration", 4.89, False),  # m/s^2
    ("max_abs_longitudinal_jerk", 4.13, False),  # m/s^3
    ("max_abs_yaw_rate", 0.95, False),  # rad/s
)

#: Collision classes that are the ego's fault (a lateral one only while it is not within one lane).
AT_FAULT_KINDS = ("stopped_track", "active_front")


def lateral_deviation(reference, trajectory) -> np.ndarray:
    """Per point of ``trajectory`` within ``reference``'s time span, its distance (m) to the
    reference's path (the polyline through its points): how far the supervision moved the plan."""
    start, end = reference.stamp + reference.t[0], reference.stamp + reference.t[-1]
    times = trajectory.stamp + trajectory.t
    points = np.column_stack((trajectory.x, trajectory.y))[(times >= start - 1e-9) & (times <= end + 1e-9)]
    path = np.column_stack((reference.x, reference.y))
    if len(points) == 0 or len(path) < 2:
        return np.zeros(0)
    a, b = path[:-1], path[1:]
    d = b - a
    length2 = np.maximum(np.sum(d * d, axis=1), 1e-12)
    u = np.clip(np.einsum("pk,sk->ps", points, d) - np.sum(a * d, axis=1), 0.0, None) / length2
    u = np.minimum(u, 1.0)
    nearest = a[None] + u[..., None] * d[None]
    return np.min(np.linalg.norm(points[:, None] - nearest, axis=-1), axis=1)


@dataclass(frozen=True)
class CollisionEvent:
    time: float  # s, first overlapping update
    agent_id: int
    object_class: ObjectClass
    ego_speed: float  # m/s at that update
    kind: str = "active_front"  # see the module docstring
    at_fault: bool = True


@dataclass(frozen=True)
class MetricsParams:
    standstill_speed: float = parameter(0.01, unit="m/s", low=0.0, high=1.0,
                                        description="at or below this speed a sample takes no part in a jerk")
    stopped_speed: float = parameter(0.05, unit="m/s", low=0.0, high=1.0,
                                     description="below this speed the ego or an agent stands (collision classes)")
    zone_depth: float = parameter(0.6, unit="m", low=0.05, high=2.0,
                                  description="a contact this close to a bumper is a front or rear collision")
    speed_tolerance: float = parameter(0.05, unit="-", low=0.0, high=1.0,
                                       description="speed above the limit by more than this share is an exceedance")
    right_of_way_gap: float = parameter(2.0, unit="s", low=0.1, high=20.0,
                                        description="a vehicle with priority this close to the junction entry when "
                                                    "the ego crosses its yield line is a right-of-way violation")
    ttc_horizon: float = parameter(3.0, unit="s", low=0.1, high=20.0,
                                   description="how far ahead the boxes are projected for the time to collision")
    ttc_step: float = parameter(0.1, unit="s", low=0.01, high=1.0,
                                description="the projection's time step (the TTC's resolution)")


@dataclass(frozen=True)
class SuccessCriteria:
    """What a run must achieve; a ``None`` limit is not checked."""

    require_goal: bool = parameter(True, unit="-", description="the goal must be reached")
    require_no_collision: bool = parameter(True, unit="-", description="no collision with any agent")
    # For replayed, non-reactive agents (imported real logs), which run into an ego that drives
    # differently from the log: require_no_collision is then false, and this true.
    require_no_at_fault_collision: bool = parameter(False, unit="-",
                                                    description="no collision the ego caused (nuPlan's classes)")
    min_progress: float | None = parameter(None, unit="m", low=0.0,
                                           description="route progress the ego must make within the duration")
    require_no_red_light_violation: bool = parameter(True, unit="-", description="no stop line crossed at red")
    max_longitudinal_acceleration: float | None = parameter(None, unit="m/s^2", low=0.0,
                                                            description="bound on |longitudinal acceleration|")
    max_lateral_acceleration: float | None = parameter(None, unit="m/s^2", low=0.0,
                                                       description="bound on |lateral acceleration|")
    max_longitudinal_jerk: float | None = parameter(None, unit="m/s^3", low=0.0,
                                                    description="bound on |longitudinal jerk|")
    max_lateral_jerk: float | None = parameter(None, unit="m/s^3", low=0.0, description="bound on |lateral jerk|")


@dataclass(frozen=True)
class FailedCriterion:
    criterion: str  # the SuccessCriteria field
    value: float | int | bool | None  # what the run achieved
    limit: float | int | bool  # what was required

    def __str__(self) -> str:
        return f"{self.criterion}: got {self.value}, required {self.limit}"


@dataclass(frozen=True)
class Evaluation:
    success: bool
    failures: tuple[FailedCriterion, ...]


def crossed_stop_line(stop_line, previous_point, current_point) -> bool:
    """Whether moving from ``previous_point`` to ``current_point`` (m) crossed ``stop_line``.

    ``stop_line`` is a polyline (m, ``(N, 2)``, N >= 2). A crossing is a move
    from strictly one side of a stop-line segment to the other side or onto
    it, at a point within that segment, in either direction (the plant has no
    reverse, so each pass is counted once whichever way the map orders the
    line). Arriving exactly on the line counts in the step that arrives;
    leaving it afterwards does not count again.
    """
    line = np.asarray(stop_line, dtype=np.float64)
    if line.ndim != 2 or line.shape[1] != 2 or len(line) < 2:
        raise ValueError(f"stop line must have shape (N >= 2, 2), got {line.shape}")
    p0 = np.asarray(previous_point, dtype=np.float64).reshape(2)
    p1 = np.asarray(current_point, dtype=np.float64).reshape(2)
    if not (np.all(np.isfinite(line)) and np.all(np.isfinite(p0)) and np.all(np.isfinite(p1))):
        raise ValueError("stop line or points hold NaN or infinity")
    starts, ends = line[:-1], line[1:]
    d = ends - starts

    def side(p):  # cross(d, p - start): > 0 left of the segment's direction
        rel = p - starts
        return d[:, 0] * rel[:, 1] - d[:, 1] * rel[:, 0]

    s0, s1 = side(p0), side(p1)
    changes = ((s0 < 0.0) & (s1 >= 0.0)) | ((s0 > 0.0) & (s1 <= 0.0))
    # Where along each segment the motion meets its line: the side function is
    # linear along the motion, so it vanishes at fraction s0 / (s0 - s1).
    # A zero-length stop-line segment has side 0 everywhere, so it never 'changes'; the NaN
    # its division gives is masked out by ``changes`` as well.
    with np.errstate(divide="ignore", invalid="ignore"):
        fraction = np.where(changes, s0 / (s0 - s1), 0.0)
        meet = p0 + fraction[:, None] * (p1 - p0)
        along = np.sum((meet - starts) * d, axis=1) / np.sum(d * d, axis=1)
    return bool(np.any(changes & (along >= 0.0) & (along <= 1.0)))


def _contact_x(ego: EgoState, ego_box: OrientedBox, other: OrientedBox) -> float:
    """Where two overlapping boxes touch, along the ego's heading from its rear axle (m): the mean
    of the corners of either box that lie inside the other (their centres' midpoint where none
    does, two boxes crossing like a plus sign)."""
    ego_corners, other_corners = box_corners(ego_box), box_corners(other)
    inside = [c for c in other_corners if _inside(ego_box, c)] + [c for c in ego_corners if _inside(other, c)]
    point = np.mean(inside, axis=0) if inside else 0.5 * (np.array([ego_box.x, ego_box.y])
                                                          + np.array([other.x, other.y]))
    c, s = math.cos(ego.pose.heading), math.sin(ego.pose.heading)
    return float((point[0] - ego.pose.x) * c + (point[1] - ego.pose.y) * s)


def _inside(box: OrientedBox, point) -> bool:
    c, s = math.cos(box.heading), math.sin(box.heading)
    dx, dy = point[0] - box.x, point[1] - box.y
    return abs(dx * c + dy * s) <= box.length / 2.0 + 1e-9 and abs(-dx * s + dy * c) <= box.width / 2.0 + 1e-9


def _half_extent(box: OrientedBox, axes: np.ndarray) -> np.ndarray:
    """Half the box's extent along each unit vector of ``axes`` (``(A, 2)``), m."""
    c, s = math.cos(box.heading), math.sin(box.heading)
    along, across = axes @ np.array([c, s]), axes @ np.array([-s, c])
    return 0.5 * box.length * np.abs(along) + 0.5 * box.width * np.abs(across)


def _projected_ttc(ego: OrientedBox, ego_velocity: np.ndarray, agent: AgentBox, gap: float, horizon: float,
                   step: float) -> float | None:
    """The first of the times 0, step, ..., horizon (s) at which the boxes, each moved at its constant
    velocity, overlap (separating-axis test on their relative offset, all steps at once); None when
    they do not. ``gap`` is their distance now (m), for the cheap rejection of what cannot reach."""
    if gap <= 0.0:
        return 0.0
    relative_velocity = np.asarray(agent.velocity, dtype=np.float64) - ego_velocity
    reach = float(np.hypot(*relative_velocity)) * horizon
    if reach <= _MIN_CLOSING_SPEED * horizon or gap > reach:
        return None  # not closing in any direction, or too far to touch within the horizon
    times = np.arange(int(math.floor(horizon / step + 1e-9)) + 1) * step
    offsets = np.array([agent.box.x - ego.x, agent.box.y - ego.y]) + times[:, None] * relative_velocity  # (K, 2)
    axes = np.array([[math.cos(h), math.sin(h)] for b in (ego, agent.box) for h in (b.heading, b.heading + math.pi / 2)])
    limits = _half_extent(ego, axes) + _half_extent(agent.box, axes)  # (4,)
    overlapping = np.all(np.abs(offsets @ axes.T) <= limits + 1e-9, axis=1)
    first = np.flatnonzero(overlapping)
    return float(times[first[0]]) if len(first) else None


class _Signal:
    """Running max |x| and RMS of one scalar signal."""

    def __init__(self) -> None:
        self.count = 0
        self.sum_squares = 0.0
        self.max_abs = 0.0
        self.low = math.inf
        self.high = -math.inf

    def add(self, value: float) -> None:
        self.count += 1
        self.sum_squares += value * value
        self.max_abs = max(self.max_abs, abs(value))
        self.low = min(self.low, value)
        self.high = max(self.high, value)

    def rms(self) -> float | None:
        return math.sqrt(self.sum_squares / self.count) if self.count else None

    def peak(self) -> float | None:
        return self.max_abs if self.count else None


class _Episodes:
    """Time (s) and count of the episodes in which a per-sample condition held; a sample that holds counts
    until the next sample (zero-order hold)."""

    def __init__(self) -> None:
        self.time = 0.0
        self.episodes = 0
        self._last: float | None = None  # s, time of the previous sample if it held

    def update(self, t: float, holds: bool) -> None:
        if self._last is not None:
            self.time += t - self._last
        elif holds:
            self.episodes += 1
        self._last = t if holds else None


@dataclass(frozen=True)
class Standstill:
    """One time the ego came to rest after driving."""

    time: float  # s, the first update at rest
    x: float  # m, rear axle
    y: float
    planned_error: float | None  # m along the plan's heading, ego minus plan (> 0: overran); None: no plan rested
    stop_line_gap: float | None  # m, front bumper before the nearest route stop line of a light (< 0: past it)
    stop_line: int | None  # that light's regulatory element id
    held: float = 0.0  # s at rest without moving, from the first update at rest
    creep: float = 0.0  # m from the rest position to a later rest before the next departure (speed > moving_speed)


class StandstillLog:
    """Where the ego came to rest against where its plan said (the stopping error), and how it held.

    The plan is the last selected trajectory that was made while the ego still moved (its first point
    faster than ``plan_speed``), if it comes to rest (``Trajectory.rest_path``): what the controller was
    last asked to do before the wheels stopped, not the plans made once it stands, which rest wherever
    it already is. (A plan that moved its rest point between cycles is the planner's doing; the stop-line
    gap and the red-light count judge the planner.) A plan older than ``max_plan_age`` at the standstill
    (the controller's trajectory age limit and a cycle: the switch selected nothing since, and the
    controller stopped on its own) is no plan: that standstill is counted as unplanned. A standstill starts at the first update at or below ``standstill_speed`` after the
    ego drove faster than ``moving_speed``; ``held`` is how long it then stayed at rest, ``creep`` how far it
    moved and came to rest again before the speed exceeded ``moving_speed`` (a departure).
    """

    def __init__(self, plan_speed: float = 0.01, moving_speed: float = 0.5, standstill_speed: float = 0.01,
                 max_plan_age: float = 0.35) -> None:
        self.plan_speed, self.moving_speed, self.standstill_speed = plan_speed, moving_speed, standstill_speed
        self.max_plan_age = max_plan_age
        self.standstills: list[Standstill] = []
        self._rest: tuple[float, float, float, float] | None = None  # (x, y, heading, stamp) of the plan's rest point
        self._moving = False
        self._held: Standstill | None = None  # the standstill not yet departed from
        self._still = False  # it has not moved since it came to rest

    def plan(self, trajectory) -> None:
        """A trajectory was selected (``planning_common.trajectory.Trajectory``)."""
        if len(trajectory) == 0 or not trajectory.is_finite() or trajectory.velocity[0] < self.plan_speed:
            return
        index = trajectory.final_rest_index(self.standstill_speed)
        self._rest = None if index is None else (float(trajectory.x[index]), float(trajectory.y[index]),
                                                 float(trajectory.heading[index]), float(trajectory.stamp))

    def update(self, time: float, ego: EgoState, stop_line: tuple[int, float] | None = None) -> None:
        """One step; ``stop_line`` is (light id, front bumper gap m) of the nearest route light line."""
        speed = ego.velocity
        if self._held is not None:
            if speed > self.moving_speed:
                self._held, self._still = None, False
            else:
                held = self._held
                self._still = self._still and speed <= self.standstill_speed
                # Came to rest again without departing: how far it crept (a departure's first metres do not count).
                moved = math.hypot(ego.pose.x - held.x, ego.pose.y - held.y) if speed <= self.standstill_speed else 0.0
                self.standstills[-1] = self._held = dataclasses.replace(
                    held, held=time - held.time if self._still else held.held, creep=max(held.creep, moved))
                return
        if speed > self.moving_speed:
            self._moving = True
            return
        if not (self._moving and speed <= self.standstill_speed):
            return
        self._moving = False
        error = None
        if self._rest is not None and time - self._rest[3] <= self.max_plan_age:
            x, y, heading, _ = self._rest
            error = (ego.pose.x - x) * math.cos(heading) + (ego.pose.y - y) * math.sin(heading)
        self._held = Standstill(time, ego.pose.x, ego.pose.y, error, None if stop_line is None else stop_line[1],
                                None if stop_line is None else stop_line[0])
        self._still = True
        self.standstills.append(self._held)
        self._rest = None

    def summary(self) -> dict:
        errors = [abs(s.planned_error) for s in self.standstills if s.planned_error is not None]
        return {
            "standstills": [dataclasses.asdict(s) for s in self.standstills],
            "max_abs_stopping_error": max(errors) if errors else None,
            "unplanned_standstills": sum(s.planned_error is None for s in self.standstills),
            "max_creep_at_standstill": max((s.creep for s in self.standstills), default=None),
        }


class RunMetrics:
    """Accumulates the metrics of one run; feed it with ``update`` once per step."""

    def __init__(self, dimensions: Dimensions | None = None, params: MetricsParams | None = None) -> None:
        self.dimensions = dimensions or load_vehicle().dimensions
        self.params = params or MetricsParams()
        self.steps = 0
        self.start_time: float | None = None
        self.time: float | None = None
        self.collisions: list[CollisionEvent] = []
        self._overlapping: set[int] = set()
        self.min_distance: float | None = None
        self.min_distance_agent: int | None = None
        self.min_ttc: float | None = None
        self.min_ttc_agent: int | None = None
        self.start_progress: float | None = None
        self.progress_s: float | None = None  # m, the latest arc length
        self.red_light_violation_times: list[float] = []
        self.right_of_way_violations: list[dict] = []
        self.goal_time: float | None = None
        self._long_acc, self._lat_acc = _Signal(), _Signal()
        self._long_jerk, self._lat_jerk = _Signal(), _Signal()
        self._yaw_rate = _Signal()
        self._previous: tuple[float, float, float, float] | None = None  # time, speed, a_long, a_lat
        self._speeding = _Episodes()  # above the limit by more than the tolerance
        self._off_lanes = _Episodes()  # a corner of the box off every drivable lanelet

    def ego_box(self, ego: EgoState) -> OrientedBox:
        """The ego's body box at its rear-axle pose."""
        d = self.dimensions
        return vehicle_box(ego.pose, d.rear_axle_to_front_bumper, d.rear_axle_to_rear_bumper, d.width)

    def front_bumper(self, ego: EgoState) -> np.ndarray:
        """The centre of the ego's front bumper (m, ``(2,)``), the point ``crossed_stop_line`` follows."""
        return to_global(np.array([self.dimensions.rear_axle_to_front_bumper, 0.0]), ego.pose)

    def update(self, ego: EgoState, agents: Iterable[AgentBox], *, progress: float,
               crossed_red_light: bool = False, goal_reached: bool = False, time: float | None = None,
               speed_limit: float | None = None, in_lane: Callable[[], bool] | None = None,
               off_lanes: bool = False) -> None:
        """Take one simulator step into account.

        ``time`` (s) defaults to ``ego.stamp`` and must increase from update to
        update; ``progress`` is the ego's arc length along its route (m);
        ``crossed_red_light`` says whether its front bumper crossed the stop
        line of a red light in this step; ``goal_reached`` whether it is at the
        goal now (the first such update sets the time to goal). Raises
        ValueError for non-finite input or time not moving forward.
        """
        t = ego.stamp if time is None else time
        if not (ego.is_finite() and math.isfinite(t) and math.isfinite(progress)):
            raise ValueError("metrics update holds NaN or infinity")
        if self.time is not None and t <= self.time:
            raise ValueError(f"metrics time must increase: {t} s after {self.time} s")
        if self.start_time is None:
            self.start_time, self.start_progress = t, progress
        self.time, self.progress_s = t, progress
        self.steps += 1
        self._update_agents(t, ego, agents, in_lane)
        self._update_dynamics(t, ego)
        self._speeding.update(t, speed_limit is not None and math.isfinite(speed_limit)
                              and ego.velocity > speed_limit * (1.0 + self.params.speed_tolerance))
        self._off_lanes.update(t, off_lanes)
        if crossed_red_light:
            self.red_light_violation_times.append(t)
        if goal_reached and self.goal_time is None:
            self.goal_time = t

    def add_right_of_way_violation(self, time: float, rule_id: int, agent_id: int, arrival: float | None) -> None:
        """The ego went ahead of ``agent_id`` at the junction of regulatory element ``rule_id`` at ``time``
        (s); ``arrival``: when the agent would have reached the entry (s; None at an all-way stop)."""
        self.right_of_way_violations.append({"time": float(time), "regulatory_element_id": int(rule_id),
                                             "agent_id": int(agent_id),
                                             "agent_arrival_s": None if arrival is None else float(arrival)})

    def classify(self, ego: EgoState, box: OrientedBox, agent: AgentBox,
                 in_lane: Callable[[], bool] | None) -> tuple[str, bool]:
        """nuPlan's class of a collision with ``agent`` and whether it is the ego's fault."""
        p = self.params
        if abs(ego.velocity) < p.stopped_speed:
            return "stopped_ego", False
        if math.hypot(*agent.velocity) < p.stopped_speed:
            return "stopped_track", True
        x = _contact_x(ego, box, agent.box)
        d = self.dimensions
        if x >= d.rear_axle_to_front_bumper - p.zone_depth:
            return "active_front", True
        if x <= -d.rear_axle_to_rear_bumper + p.zone_depth:
            return "active_rear", False
        return "active_lateral", not (in_lane() if in_lane is not None else True)

    def _update_agents(self, t: float, ego: EgoState, agents: Iterable[AgentBox],
                       in_lane: Callable[[], bool] | None = None) -> None:
        box = self.ego_box(ego)
        heading = np.array([math.cos(ego.pose.heading), math.sin(ego.pose.heading)])
        ego_velocity = ego.velocity * heading
        ego_moving = abs(ego.velocity) >= self.params.stopped_speed
        overlapping = set()
        for agent in agents:
            if boxes_overlap(box, agent.box):
                overlapping.add(agent.id)
                if agent.id not in self._overlapping:
                    kind, at_fault = self.classify(ego, box, agent, in_lane)
                    self.collisions.append(CollisionEvent(t, agent.id, ObjectClass(agent.object_class), ego.velocity,
                                                          kind, at_fault))
                gap = 0.0
            else:
                gap = box_distance(box, agent.box)
            if self.min_distance is None or gap < self.min_distance:
                self.min_distance, self.min_distance_agent = gap, agent.id
            ahead = (agent.box.x - ego.pose.x) * heading[0] + (agent.box.y - ego.pose.y) * heading[1] >= 0.0
            ttc = (_projected_ttc(box, ego_velocity, agent, gap, self.params.ttc_horizon, self.params.ttc_step)
                   if ego_moving and ahead else None)
            if ttc is not None and (self.min_ttc is None or ttc < self.min_ttc):
                self.min_ttc, self.min_ttc_agent = ttc, agent.id
        self._overlapping = overlapping

    def _update_dynamics(self, t: float, ego: EgoState) -> None:
        a_long = ego.acceleration
        a_lat = ego.velocity * ego.yaw_rate
        self._long_acc.add(a_long)
        self._lat_acc.add(a_lat)
        self._yaw_rate.add(ego.yaw_rate)
        if self._previous is not None:
            t0, v0, a_long0, a_lat0 = self._previous
            still = self.params.standstill_speed
            if v0 > still and ego.velocity > still:
                self._long_jerk.add((a_long - a_long0) / (t - t0))
                self._lat_jerk.add((a_lat - a_lat0) / (t - t0))
        self._previous = (t, ego.velocity, a_long, a_lat)

    @property
    def goal_reached(self) -> bool:
        return self.goal_time is not None

    def summary(self) -> dict:
        """The end-of-run numbers, JSON-serialisable (None where undefined)."""

        def num(value: float | None) -> float | None:
            return None if value is None else float(value)

        summary = {
            "steps": self.steps,
            "duration": num(None if self.start_time is None else self.time - self.start_time),
            "collisions": len(self.collisions),
            "at_fault_collisions": sum(e.at_fault for e in self.collisions),
            "not_at_fault_collisions": sum(not e.at_fault for e in self.collisions),
            "collision_events": [{"time": e.time, "agent_id": e.agent_id, "object_class": e.object_class.name,
                                  "ego_speed": e.ego_speed, "kind": e.kind, "at_fault": e.at_fault}
                                 for e in self.collisions],
            "speed_limit_exceedance_time": float(self._speeding.time),
            "speed_limit_exceedances": self._speeding.episodes,
            "lane_departure_time": float(self._off_lanes.time),
            "lane_departures": self._off_lanes.episodes,
            "min_distance": num(self.min_distance),
            "min_distance_agent": self.min_distance_agent,
            "min_ttc": num(self.min_ttc),
            "min_ttc_agent": self.min_ttc_agent,
            "progress": num(None if self.start_progress is None else self.progress_s - self.start_progress),
            "max_abs_longitudinal_acceleration": num(self._long_acc.peak()),
            "min_longitudinal_acceleration": num(self._long_acc.low if self._long_acc.count else None),
            "max_longitudinal_acceleration": num(self._long_acc.high if self._long_acc.count else None),
            "rms_longitudinal_acceleration": num(self._long_acc.rms()),
            "max_abs_lateral_acceleration": num(self._lat_acc.peak()),
            "rms_lateral_acceleration": num(self._lat_acc.rms()),
            "max_abs_longitudinal_jerk": num(self._long_jerk.peak()),
            "rms_longitudinal_jerk": num(self._long_jerk.rms()),
            "max_abs_lateral_jerk": num(self._lat_jerk.peak()),
            "rms_lateral_jerk": num(self._lat_jerk.rms()),
            "max_abs_yaw_rate": num(self._yaw_rate.peak()),
            "red_light_violations": len(self.red_light_violation_times),
            "red_light_violation_times": list(self.red_light_violation_times),
            "right_of_way_violations": len(self.right_of_way_violations),
            "right_of_way_violation_events": list(self.right_of_way_violations),
            "goal_reached": self.goal_reached,
            "time_to_goal": num(None if self.goal_time is None else self.goal_time - self.start_time),
        }
        summary["comfort_exceedances"] = [key for key, bound, lower in COMFORT_LIMITS if summary[key] is not None
                                          and (summary[key] < bound if lower else summary[key] > bound)]
        summary["comfortable"] = None if not self.steps else not summary["comfort_exceedances"]
        return summary

    def evaluate(self, criteria: SuccessCriteria) -> Evaluation:
        """The run against ``criteria``: success, and every failed criterion with its value.

        A comfort bound fails only on a measured value above it; a signal with
        no samples (e.g. no jerk while standing still all run) passes.
        """
        failures = []
        if criteria.require_goal and not self.goal_reached:
            failures.append(FailedCriterion("require_goal", False, True))
        if criteria.require_no_collision and self.collisions:
            failures.append(FailedCriterion("require_no_collision", len(self.collisions), 0))
        at_fault = sum(e.at_fault for e in self.collisions)
        if criteria.require_no_at_fault_collision and at_fault:
            failures.append(FailedCriterion("require_no_at_fault_collision", at_fault, 0))
        progress = None if self.start_progress is None else self.progress_s - self.start_progress
        if criteria.min_progress is not None and (progress is None or progress < criteria.min_progress):
            failures.append(FailedCriterion("min_progress", progress, criteria.min_progress))
        if criteria.require_no_red_light_violation and self.red_light_violation_times:
            failures.append(FailedCriterion("require_no_red_light_violation", len(self.red_light_violation_times), 0))
        bounds: Sequence[tuple[str, _Signal]] = (
            ("max_longitudinal_acceleration", self._long_acc), ("max_lateral_acceleration", self._lat_acc),
            ("max_longitudinal_jerk", self._long_jerk), ("max_lateral_jerk", self._lat_jerk))
        for name, signal in bounds:
            limit, peak = getattr(criteria, name), signal.peak()
            if limit is not None and peak is not None and peak > limit:
                failures.append(FailedCriterion(name, peak, limit))
        return Evaluation(not failures, tuple(failures))


__all__ = [
    "AT_FAULT_KINDS", "AgentBox", "COMFORT_LIMITS", "CollisionEvent", "Evaluation", "FailedCriterion", "MetricsParams", "RunMetrics", "Standstill",
    "StandstillLog", "SuccessCriteria", "crossed_stop_line",
]
