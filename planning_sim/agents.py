"""The other road users of a scenario: replayed, scripted, IDM lane followers and pedestrians.

Every step the World builds one :class:`TrafficView` (every body -- the ego
included -- at the current time, the light states, the all-way-stop arrival
order) and advances every agent from that same view, so agents move
simultaneously and the result does not depend on their order. An agent's
pose is its box centre (map frame); speeds are along its heading (m/s).

Replay (``ReplayBehaviour``)
    Linear interpolation between samples; absent before the first and after
    the last sample.

Scripted (``ScriptedBehaviour``)
    Follows its path exactly at the profile's speed: a time profile is
    integrated exactly (the distance is the integral of the piecewise-linear
    speed), a distance profile with a midpoint step. Gone at the path's end.

Lane follower (``LaneFollowerBehaviour``)
    The Intelligent Driver Model along its route's reference line::

        a = a_max [1 - (v / v0)^delta - (s*(v, dv) / gap)^2]
        s* = s0 + max(0, v T + v dv / (2 sqrt(a_max b)))

    clipped to ``[-max_deceleration, a_max]``, with the interaction term of
    the most constraining of:

    * bodies ahead on its path: any other body (the ego included) whose box
      centre projects onto the path ahead within ``lookahead`` m and whose box
      overlaps the agent's own swept width (plus ``LATERAL_MARGIN``); the gap is
      along the path, box to box, and the leader's speed is its speed along
      the path (negative when it comes towards the agent);
    * the stop line of a traffic light on its route (the corridor's stops)
      while the light is RED or RED_YELLOW and stopping takes at most
      ``max_deceleration``, or YELLOW and stopping takes at most ``b``;
      otherwise it goes and stays committed to that line;
    * a yield line (its lanelet must yield under a right-of-way element)
      unless the gap is acceptable: every body on a right-of-way approach
      lanelet (or its predecessors within ``APPROACH_LOOKBACK`` m) reaches
      the junction entry no sooner than ``critical_gap`` s after the agent
      reaches its line (``time = distance / max(speed, 0.1 m/s)``), and no
      body is on a lanelet that conflicts with the agent's next lanelet (in
      the junction); with right of way it simply goes;
    * an all-way stop line: it stops, joins the arrival order (the
      ``ArrivalBook``; the ego joins it too when it stands at its line) and
      goes when it is first in that order and the junction is clear -- or
      when the junction is clear and it has waited ``ALL_WAY_PATIENCE`` s
      (which breaks a deadlock with a driver that does not take its turn).

    A stop line is modelled as a standing obstacle placed so that IDM's
    standstill gap ``s0`` leaves the front bumper ``STOP_MARGIN`` m before
    the line. ``v0`` is the desired speed; by default the speed limit, and
    always capped for curves at ``sqrt(lateral_acceleration / |curvature|)``;
    lower limits ahead are anticipated by braking at ``b`` (``speed_envelope``).
    Once the agent has committed to a line (gap accepted within stopping
    distance, light passed at yellow) it no longer reconsiders.

Pedestrian (``PedestrianBehaviour``)
    Walks its straight line at constant speed once triggered; gone on arrival.

Triggers (``scenario.Trigger``) hold an agent at its initial position (speed
0, or absent with ``appear``) until they fire; a fired trigger stays fired.
"""

from __future__ import annotations

import abc
import bisect
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable, Sequence

import numpy as np

from planning_common.geometry import OrientedBox, wrap_angle
from planning_common.maps import StopKind, StopPoint
from planning_common.maps.junctions import APPROACH_LOOKBACK, Junction, junction_at, lanelets_near
from planning_common.maps.path_frame import PathFrame
from planning_common.scene import LightState, ObjectClass, TrackedObject
from planning_sim.lights import NS_PER_S, STOP_STATES, LightSchedule, seconds_to_ns
from planning_sim.scenario import (AgentSpec, DriverParams, LaneFollowerBehaviour, PedestrianBehaviour, ProfileAxis,
                                   ReplayBehaviour, ScriptedBehaviour, Trigger)

if TYPE_CHECKING:
    from planning_common.maps import HDMap

#: The ego's id among the bodies of a TrafficView (agent ids are >= 0).
EGO_ID = -1

#: Default distance (m) ahead along its path within which a lane follower reacts to bodies and stops.
LOOKAHEAD = 120.0

#: Extra width (m) beside a lane follower's own box within which a body counts as in its way.
LATERAL_MARGIN = 0.3

#: Where a lane follower's front bumper comes to rest before a stop line (m).
STOP_MARGIN = 0.5

#: Speed (m/s) at or below which a vehicle counts as standing (all-way-stop arrivals).
STANDSTILL_SPEED = 0.1

#: How far before its all-way stop line (m, front bumper) a standing vehicle has arrived there.
ARRIVAL_DISTANCE = 5.0

#: Within this distance (m) of its resting point before a stop line a standing lane follower holds there.
HOLD_DISTANCE = 0.3

#: How long (s) a lane follower waits at a clear all-way stop for a vehicle ahead in the order.
ALL_WAY_PATIENCE = 5.0


# --------------------------------------------------------------------------- bodies and paths


@dataclass(frozen=True)
class Body:
    """A road user at one instant, as the others (and the metrics) see it."""

    id: int  # EGO_ID for the ego
    object_class: ObjectClass
    box: OrientedBox  # map frame, centred on the body
    height: float  # m
    speed: float  # m/s along box.heading
    acceleration: float  # m/s^2 along box.heading

    @property
    def velocity(self) -> tuple[float, float]:
        """Map-frame velocity (m/s)."""
        return self.speed * math.cos(self.box.heading), self.speed * math.sin(self.box.heading)

    def tracked_object(self) -> TrackedObject:
        """The ground-truth ``TrackedObject`` (no predictions; acceleration along the heading)."""
        c, s = math.cos(self.box.heading), math.sin(self.box.heading)
        return TrackedObject(id=self.id, object_class=self.object_class, pose=self.box.pose, velocity=self.velocity,
                             acceleration=(self.acceleration * c, self.acceleration * s), length=self.box.length,
                             width=self.box.width, height=self.height, existence_probability=1.0)


def speed_envelope(s: np.ndarray, limit: np.ndarray, deceleration: float) -> np.ndarray:
    """The highest speed (m/s) at each arc length ``s`` (m, ascending) from which every
    later ``limit`` (m/s) can be met braking at ``deceleration`` (m/s^2): ``limit``
    lowered to ``min over s' >= s of sqrt(limit(s')^2 + 2 deceleration (s' - s))``."""
    envelope = np.array(limit, dtype=np.float64)
    for i in range(len(envelope) - 2, -1, -1):  # a backward pass: each point needs only its successor
        reachable = math.sqrt(envelope[i + 1] ** 2 + 2.0 * deceleration * (s[i + 1] - s[i]))
        if reachable < envelope[i]:
            envelope[i] = reachable
    return envelope


def _advance(s: float, v: float, a: float, dt: float) -> tuple[float, float]:
    """Distance and speed after ``dt`` s at constant ``a``; a braking body stops and stays (no reverse)."""
    v1 = v + a * dt
    if v1 < 0.0:
        return s + v * v / (-2.0 * a), 0.0
    return s + 0.5 * (v + v1) * dt, v1


class _Piecewise:
    """A piecewise-linear function through knots, held constant beyond the first and last."""

    def __init__(self, xs: Sequence[float], ys: Sequence[float]) -> None:
        self.xs, self.ys = list(xs), list(ys)
        # Integral from 0 up to each knot; before the first knot the first value holds.
        self._integral = [self.ys[0] * self.xs[0]]
        for i in range(len(self.xs) - 1):
            self._integral.append(self._integral[-1] + 0.5 * (self.ys[i] + self.ys[i + 1]) * (self.xs[i + 1] - self.xs[i]))

    def _piece(self, x: float) -> int:
        return bisect.bisect_right(self.xs, x) - 1  # -1 before the first knot

    def value(self, x: float) -> float:
        i = self._piece(x)
        if i < 0:
            return self.ys[0]
        if i >= len(self.xs) - 1:
            return self.ys[-1]
        return self.ys[i] + self.slope(x) * (x - self.xs[i])

    def slope(self, x: float) -> float:
        i = self._piece(x)
        if i < 0 or i >= len(self.xs) - 1:
            return 0.0
        return (self.ys[i + 1] - self.ys[i]) / (self.xs[i + 1] - self.xs[i])

    def integral(self, x: float) -> float:
        """The integral from 0 to ``x`` (x >= 0), exact for the piecewise-linear function."""
        i = self._piece(x)
        if i < 0:
            return self.ys[0] * x
        dx = x - self.xs[i]
        return self._integral[i] + self.value(self.xs[i]) * dx + 0.5 * self.slope(x) * dx * dx


# --------------------------------------------------------------------------- the shared view


class ArrivalBook:
    """Arrival order at all-way stops: per regulatory element, who stands at a line since when."""

    def __init__(self) -> None:
        self._waiting: dict[int, dict[int, int]] = {}  # rule id -> vehicle id -> arrival time (ns)

    def arrive(self, rule_id: int, vehicle_id: int, time_ns: int) -> None:
        self._waiting.setdefault(rule_id, {}).setdefault(vehicle_id, time_ns)

    def leave(self, rule_id: int, vehicle_id: int) -> None:
        self._waiting.get(rule_id, {}).pop(vehicle_id, None)

    def arrival(self, rule_id: int, vehicle_id: int) -> int | None:
        """When the vehicle arrived (ns), or None when it is not waiting there."""
        return self._waiting.get(rule_id, {}).get(vehicle_id)

    def first(self, rule_id: int) -> int | None:
        """The vehicle whose turn it is: the earliest arrival, ties by id (deterministic)."""
        waiting = self._waiting.get(rule_id)
        return min(waiting, key=lambda v: (waiting[v], v)) if waiting else None

    def record(self, rule_id: int, vehicle_id: int, distance_to_line: float, speed: float, time_ns: int) -> None:
        """Keep a vehicle's entry current from where its front bumper is: past the line
        (``distance_to_line < 0``, m) it has left; standing within ``ARRIVAL_DISTANCE`` it arrives."""
        if distance_to_line < 0.0:
            self.leave(rule_id, vehicle_id)
        elif distance_to_line <= ARRIVAL_DISTANCE and speed <= STANDSTILL_SPEED:
            self.arrive(rule_id, vehicle_id, time_ns)


class TrafficView:
    """Everything an agent may look at during one step (all at ``time_ns``)."""

    def __init__(self, time_ns: int, bodies: Sequence[Body], lights: LightSchedule, hdmap: HDMap,
                 arrivals: ArrivalBook) -> None:
        self.time_ns = time_ns
        self.bodies = tuple(bodies)
        self.ego = next((b for b in self.bodies if b.id == EGO_ID), None)
        self.hdmap = hdmap
        self.arrivals = arrivals
        self._lights = lights
        self._lanelets: dict[int, frozenset[int]] = {}
        centres = [(b.box.x, b.box.y) for b in self.bodies]
        self.centres = np.array(centres, dtype=np.float64).reshape(-1, 2)

    @property
    def time(self) -> float:
        return self.time_ns / NS_PER_S

    def light(self, regulatory_element_id: int) -> LightState:
        return self._lights.state(regulatory_element_id, self.time_ns)

    def lanelets_of(self, body: Body) -> frozenset[int]:
        """Lanelets within half the body's width of its centre (so it is at least partly on them)."""
        found = self._lanelets.get(body.id)
        if found is None:
            found = self._lanelets[body.id] = lanelets_near(self.hdmap, body.box.x, body.box.y, body.box.width / 2.0)
        return found


class _TriggerState:
    """Whether an agent's trigger has fired, and when."""

    def __init__(self, trigger: Trigger | None, home: tuple[float, float]) -> None:
        self.trigger = trigger
        self.fired_ns: int | None = 0 if trigger is None else None
        self._time_ns = None if trigger is None or trigger.time is None else seconds_to_ns(trigger.time)
        self._point = home if trigger is None or trigger.point is None else trigger.point

    @property
    def fired(self) -> bool:
        return self.fired_ns is not None

    @property
    def hidden(self) -> bool:
        return not self.fired and self.trigger is not None and self.trigger.appear

    def update(self, view: TrafficView) -> bool:
        if self.fired_ns is None:
            if self._time_ns is not None:
                fire = view.time_ns >= self._time_ns
            else:
                ego = view.ego
                fire = ego is not None and math.hypot(ego.box.x - self._point[0],
                                                      ego.box.y - self._point[1]) <= self.trigger.ego_within
            if fire:
                self.fired_ns = view.time_ns
        return self.fired


# --------------------------------------------------------------------------- agents


class Agent(abc.ABC):
    """One simulated road user. ``body`` is its state now (None while absent or gone);
    ``advance`` moves it one step on from a view of the current time."""

    def __init__(self, spec: AgentSpec) -> None:
        self.spec = spec
        self.id = spec.id
        self.object_class = spec.object_class
        self.body: Body | None = None

    def _make_body(self, x: float, y: float, heading: float, speed: float, acceleration: float) -> Body:
        size = self.spec.size
        return Body(self.id, self.object_class, OrientedBox(x, y, heading, size.length, size.width), size.height,
                    speed, acceleration)

    @abc.abstractmethod
    def advance(self, view: TrafficView, dt_ns: int) -> None:
        """Move on to ``view.time_ns + dt_ns`` from the state at ``view.time_ns``."""

    def record_arrivals(self, book: ArrivalBook, time_ns: int) -> None:
        """Update the all-way-stop arrival order with this agent (only lane followers stop there)."""


class ReplayAgent(Agent):
    def __init__(self, spec: AgentSpec) -> None:
        super().__init__(spec)
        behaviour: ReplayBehaviour = spec.behaviour
        samples = behaviour.samples
        self._t_ns = [seconds_to_ns(p.t) for p in samples]
        self._t = np.array([p.t for p in samples])
        self._x = np.array([p.x for p in samples])
        self._y = np.array([p.y for p in samples])
        self._heading = np.unwrap([p.heading for p in samples])
        self._v = np.array([p.v for p in samples])
        self.body = self._at(0)

    def _at(self, time_ns: int) -> Body | None:
        if time_ns < self._t_ns[0] or time_ns > self._t_ns[-1]:
            return None
        t = time_ns / NS_PER_S
        i = min(bisect.bisect_right(self._t_ns, time_ns) - 1, len(self._t_ns) - 2)
        acceleration = (self._v[i + 1] - self._v[i]) / (self._t[i + 1] - self._t[i])
        return self._make_body(float(np.interp(t, self._t, self._x)), float(np.interp(t, self._t, self._y)),
                               wrap_angle(float(np.interp(t, self._t, self._heading))),
                               float(np.interp(t, self._t, self._v)), float(acceleration))

    def advance(self, view: TrafficView, dt_ns: int) -> None:
        self.body = self._at(view.time_ns + dt_ns)


class _PathAgent(Agent):
    """An agent moving along a PathFrame: arc length ``s`` of its centre, speed ``v``."""

    def __init__(self, spec: AgentSpec, frame: PathFrame, start_s: float, trigger: Trigger | None,
                 initial_speed: float) -> None:
        super().__init__(spec)
        self.frame = frame
        self.s = start_s
        self.v = initial_speed if trigger is None else 0.0
        self.a = 0.0
        self.gone = False
        self.trigger = _TriggerState(trigger, frame.pose_at(start_s)[:2])
        self._place()

    def _place(self) -> None:
        if self.gone or self.s > self.frame.length:
            self.gone, self.body = True, None  # left the scene at the end of its path
        elif self.trigger.hidden:
            self.body = None
        else:
            self.body = self._make_body(*self.frame.pose_at(self.s), self.v, self.a)

    def advance(self, view: TrafficView, dt_ns: int) -> None:
        if self.gone:
            return
        if self.trigger.update(view):
            self._move(view, dt_ns)
        self._place()

    @abc.abstractmethod
    def _move(self, view: TrafficView, dt_ns: int) -> None:
        """Advance ``s``, ``v`` and ``a`` by one step once triggered."""


class ScriptedAgent(_PathAgent):
    def __init__(self, spec: AgentSpec, hdmap: HDMap) -> None:
        behaviour: ScriptedBehaviour = spec.behaviour
        reference = (hdmap.corridor(behaviour.lanelet_ids).reference if behaviour.lanelet_ids is not None
                     else np.array(behaviour.points, dtype=np.float64))
        self.axis = behaviour.axis
        self.profile = _Piecewise([k.at for k in behaviour.profile], [k.v for k in behaviour.profile])
        frame = PathFrame(reference)
        initial = self.profile.value(0.0 if self.axis == ProfileAxis.TIME else behaviour.start_s)
        self._s_at_trigger = behaviour.start_s
        super().__init__(spec, frame, behaviour.start_s, behaviour.trigger, initial)

    def _move(self, view: TrafficView, dt_ns: int) -> None:
        dt = dt_ns / NS_PER_S
        if self.axis == ProfileAxis.TIME:
            tau = (view.time_ns + dt_ns - self.trigger.fired_ns) / NS_PER_S
            self.s = self._s_at_trigger + self.profile.integral(tau)
            self.v, self.a = self.profile.value(tau), self.profile.slope(tau)
        else:
            # Midpoint step of ds/dt = v(s); a = dv/dt = v dv/ds.
            mid = self.s + 0.5 * dt * self.profile.value(self.s)
            self.s += dt * self.profile.value(mid)
            self.v = self.profile.value(self.s)
            self.a = self.v * self.profile.slope(self.s)


class PedestrianAgent(_PathAgent):
    def __init__(self, spec: AgentSpec) -> None:
        behaviour: PedestrianBehaviour = spec.behaviour
        self.walking_speed = behaviour.speed
        super().__init__(spec, PathFrame([behaviour.start, behaviour.end]), 0.0, behaviour.trigger, behaviour.speed)

    def _move(self, view: TrafficView, dt_ns: int) -> None:
        self.v = self.walking_speed
        self.s += self.v * dt_ns / NS_PER_S


def priority_arrivals(junction: Junction, view: TrafficView, own_id: int) -> list[tuple[int, float]]:
    """``(body id, seconds)`` for every other body on one of ``junction``'s right-of-way approaches: when it
    reaches the junction entry at its speed (``Junction.time_to_entry``); empty before an all-way stop."""
    arrivals = []
    for index, body in enumerate(view.bodies):
        if body.id == own_id:
            continue
        seconds = junction.time_to_entry(view.lanelets_of(body), view.centres[index], body.box.length, body.speed)
        if seconds is not None:
            arrivals.append((body.id, seconds))
    return arrivals


def junction_occupied(junction: Junction, view: TrafficView, own_id: int) -> bool:
    """Whether another body is on a lanelet that conflicts with the movement behind ``junction``'s line."""
    return any(b.id != own_id and view.lanelets_of(b) & junction.conflicts for b in view.bodies)


class LaneFollower(_PathAgent):
    def __init__(self, spec: AgentSpec, hdmap: HDMap, *, lookahead: float = LOOKAHEAD) -> None:
        behaviour: LaneFollowerBehaviour = spec.behaviour
        self.driver: DriverParams = behaviour.driver
        self.lookahead = lookahead
        self.corridor = hdmap.corridor(behaviour.lanelet_ids)
        frame = PathFrame(self.corridor.reference)
        profile = self.corridor.at(frame.s)
        limit = profile.speed_limit if self.driver.v0 is None else np.full(len(frame.s), self.driver.v0)
        curve = np.sqrt(self.driver.lateral_acceleration / np.maximum(np.abs(profile.curvature), 1e-9))
        self._envelope = speed_envelope(frame.s, np.minimum(limit, curve), self.driver.b)
        self._stops = self.corridor.stops
        self._junctions = {i: junction_at(hdmap, self.corridor.lanelet_ids, stop) for i, stop in enumerate(self._stops)
                           if stop.kind in (StopKind.YIELD, StopKind.ALL_WAY_STOP)}
        self._committed: set[int] = set()  # stops it has decided to pass
        self._started = behaviour.trigger is None
        self._initial_speed = behaviour.velocity
        super().__init__(spec, frame, behaviour.start_s, behaviour.trigger, behaviour.velocity)

    @property
    def front_s(self) -> float:
        """Arc length (m) of the front bumper along the route."""
        return self.s + 0.5 * self.spec.size.length

    # ------------------------------------------------------------ set-up

    # ------------------------------------------------------------ motion

    def _move(self, view: TrafficView, dt_ns: int) -> None:
        if not self._started:
            self.v, self._started = self._initial_speed, True
        dt = dt_ns / NS_PER_S
        a, rest = self._acceleration(view)
        if rest is not None and rest <= HOLD_DISTANCE and self.v <= STANDSTILL_SPEED:
            # IDM only approaches its resting point asymptotically (creeping, a few mm/s either
            # side of it); a driver who has reached a stop line holds the brake instead.
            self.a, self.v = -self.v / dt, 0.0
            return
        self.s, v1 = _advance(self.s, self.v, a, dt)
        self.a, self.v = (v1 - self.v) / dt, v1

    def _acceleration(self, view: TrafficView) -> tuple[float, float | None]:
        """IDM acceleration (m/s^2), and, when a stop line is what limits it, the distance (m)
        from the front bumper to where it comes to rest there."""
        d = self.driver
        v = self.v
        v0 = float(np.interp(self.s, self.frame.s, self._envelope))
        if v0 > 1e-6:
            free = 1.0 - (v / v0) ** d.delta
        else:
            free = 0.0 if v == 0.0 else -math.inf  # told to stand: brake as hard as allowed
        obstacles = list(self._leaders(view))
        line = self._stop_distance(view)
        if line is not None:
            # A standing obstacle s0 beyond the resting point of the front bumper.
            obstacles.append((line + d.s0, 0.0))
        interaction, limiting = 0.0, None
        for index, (gap, leader_speed) in enumerate(obstacles):
            desired = d.s0 + max(0.0, v * d.T + v * (v - leader_speed) / (2.0 * math.sqrt(d.a * d.b)))
            term = (desired / max(gap, 1e-3)) ** 2
            if term > interaction:
                interaction, limiting = term, index
        a = min(max(d.a * (free - interaction), -d.max_deceleration), d.a)
        return a, line if line is not None and limiting == len(obstacles) - 1 else None

    def _leaders(self, view: TrafficView) -> Iterable[tuple[float, float]]:
        x, y, _ = self.frame.pose_at(self.s)
        reach = self.lookahead + 0.5 * self.spec.size.length
        # Nothing farther away than the look-ahead can be ahead on the path within it.
        others = [i for i, b in enumerate(view.bodies)
                  if b.id != self.id and abs(b.box.x - x) <= reach and abs(b.box.y - y) <= reach]
        if not others:
            return
        s_other, lateral = self.frame.project(view.centres[others], self.s, self.s + self.lookahead)
        path_heading = self.frame.heading_at(s_other)
        own = self.spec.size
        for j, index in enumerate(others):
            if not self.s < s_other[j] <= self.s + self.lookahead:
                continue
            body = view.bodies[index]
            dh = body.box.heading - path_heading[j]
            c, s = abs(math.cos(dh)), abs(math.sin(dh))
            across = 0.5 * (body.box.length * s + body.box.width * c)  # half its extent across the path
            if abs(lateral[j]) > across + 0.5 * own.width + LATERAL_MARGIN:
                continue
            along = 0.5 * (body.box.length * c + body.box.width * s)
            yield s_other[j] - along - self.front_s, body.speed * math.cos(dh)

    # ------------------------------------------------------------ stop lines

    def _stop_distance(self, view: TrafficView) -> float | None:
        """Distance (m) from the front bumper to where it must come to rest, for the nearest
        stop line ahead that it must stop at; None when none."""
        front = self.front_s
        for index, stop in enumerate(self._stops):
            if stop.s <= front or index in self._committed:
                continue
            if stop.s > front + self.lookahead:
                break
            if stop.kind == StopKind.TRAFFIC_LIGHT:
                wait = self._light_says_stop(index, stop, view)
            elif stop.kind == StopKind.YIELD:
                wait = self._must_yield(index, view)
            else:
                wait = self._must_wait_all_way(index, view)
            if wait:
                return stop.s - STOP_MARGIN - front
        return None

    def _can_stop(self, stop: StopPoint, deceleration: float) -> bool:
        distance = stop.s - STOP_MARGIN - self.front_s
        return self.v <= STANDSTILL_SPEED or (distance > 0.0 and self.v * self.v / (2.0 * distance) <= deceleration)

    def _light_says_stop(self, index: int, stop: StopPoint, view: TrafficView) -> bool:
        state = view.light(stop.regulatory_element_id)
        if state in STOP_STATES:
            limit = self.driver.max_deceleration
        elif state == LightState.YELLOW:
            limit = self.driver.b
        else:
            return False
        if self._can_stop(stop, limit):
            return True
        self._committed.add(index)  # too close to stop: go through, and do not reconsider
        return False

    def _must_yield(self, index: int, view: TrafficView) -> bool:
        junction = self._junctions[index]
        if junction_occupied(junction, view, self.id):
            return True
        distance = max(junction.stop.s - self.front_s, 0.0)
        own_arrival = distance / max(self.v, 1.0)
        if any(arrival < own_arrival + self.driver.critical_gap for _, arrival in priority_arrivals(junction, view, self.id)):
            return True
        if not self._can_stop(junction.stop, self.driver.b):
            self._committed.add(index)  # the gap is taken: no more braking for this line
        return False

    def _must_wait_all_way(self, index: int, view: TrafficView) -> bool:
        junction = self._junctions[index]
        rule_id = junction.stop.regulatory_element_id
        arrived = view.arrivals.arrival(rule_id, self.id)
        if arrived is None or junction_occupied(junction, view, self.id):
            return True
        waited = (view.time_ns - arrived) / NS_PER_S
        if view.arrivals.first(rule_id) != self.id and waited < ALL_WAY_PATIENCE:
            return True
        self._committed.add(index)
        return False

    def record_arrivals(self, book: ArrivalBook, time_ns: int) -> None:
        if self.body is None:
            return
        for junction in self._junctions.values():
            if junction.stop.kind == StopKind.ALL_WAY_STOP:
                book.record(junction.stop.regulatory_element_id, self.id, junction.stop.s - self.front_s, self.v,
                            time_ns)


def build_agent(spec: AgentSpec, hdmap: HDMap, *, lookahead: float = LOOKAHEAD) -> Agent:
    """The agent that simulates ``spec``."""
    behaviour = spec.behaviour
    if isinstance(behaviour, ReplayBehaviour):
        return ReplayAgent(spec)
    if isinstance(behaviour, ScriptedBehaviour):
        return ScriptedAgent(spec, hdmap)
    if isinstance(behaviour, LaneFollowerBehaviour):
        return LaneFollower(spec, hdmap, lookahead=lookahead)
    if isinstance(behaviour, PedestrianBehaviour):
        return PedestrianAgent(spec)
    raise TypeError(f"agent {spec.id}: unknown behaviour {type(behaviour).__name__}")


__all__ = [
    "ALL_WAY_PATIENCE", "APPROACH_LOOKBACK", "ARRIVAL_DISTANCE", "Agent", "ArrivalBook", "Body", "EGO_ID", "Junction",
    "LATERAL_MARGIN", "LOOKAHEAD", "LaneFollower", "PathFrame", "PedestrianAgent", "ReplayAgent", "STOP_MARGIN",
    "ScriptedAgent", "TrafficView", "build_agent", "junction_at", "junction_occupied", "priority_arrivals",
    "speed_envelope",
]
