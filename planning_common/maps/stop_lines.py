"""The stop-line rule for traffic lights: which lines of non-green lights the ego may still pass.

One rule, used by the planner (the safety fallback) and, in an instance of its own fed
from its own inputs, by the switch's validator as the independent check.

A vehicle that stops for a light that is not green stays behind its line until the light is
green, even when its front bumper came to rest slightly over the line. A line counts as
*committed* -- the vehicle may drive on although its light is not green -- only when the
vehicle took it in a way it could not undo:

* it crossed the line moving while the light was green (front bumper at or past the line,
  light green, speed above ``committed_speed``), or
* the light was green or yellow (not red: at or before yellow) and the vehicle could not
  stop any more: braking from its speed and acceleration, the deceleration built up at
  ``jerk`` to ``max_deceleration`` (``planning_common.braking.stopping_distance``), would end more than
  ``overrun_allowance`` past the line (a light that turned yellow too late to stop).

Creeping over the line while stopping for a red light is neither: the vehicle stays put.
A commitment ends where the vehicle stops after all (at most ``committed_speed``, its front
bumper at most ``overrun_allowance`` past the line) while the light is not green: the braking
was harder than the judgement assumed, and a vehicle standing at a red line stays behind it.
A line is forgotten once it is no longer observed (behind the vehicle, or another route),
and so is its commitment.

Observations are per line, per cycle: the front bumper's distance to the line along the
route (m, > 0 before it, < 0 past it), the speed and the light's state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Hashable, Iterable

import numpy as np

from planning_common.braking import stopping_distance
from planning_common.maps.corridor import StopKind
from planning_common.maps.junctions import Junction, junction_at
from planning_common.params import parameter
from planning_common.scene import LightState, Route, TrafficLightStates

if TYPE_CHECKING:
    from planning_common.maps.hdmap import HDMap

#: States in which a vehicle may cross a stop line.
GO_STATES = frozenset({LightState.GREEN})
#: States at or before yellow: a vehicle that cannot stop any more may commit to the line.
COMMIT_STATES = frozenset({LightState.GREEN, LightState.YELLOW})


@dataclass(frozen=True)
class StopLineRuleParams:
    max_deceleration: float = parameter(4.0, unit="m/s^2", low=0.5, high=10.0,
                                        description="hardest braking that judges whether the vehicle can still stop")
    overrun_allowance: float = parameter(1.0, unit="m", low=0.0, high=5.0,
                                         description="a stop ending at most this far past the line is still a stop")
    jerk: float = parameter(2.0, unit="m/s^3", low=0.1, high=50.0,
                            description="how fast that braking builds up")
    committed_speed: float = parameter(0.1, unit="m/s", low=0.0, high=5.0,
                                       description="crossing the line on green above this speed commits to it")


@dataclass(frozen=True)
class LineObservation:
    key: Hashable  # the line's identity, e.g. (regulatory element id, lanelet id)
    front_distance: float  # m along the route from the front bumper to the line; < 0 once past it
    speed: float  # m/s, the vehicle's
    state: LightState  # the light's, now
    acceleration: float = 0.0  # m/s^2, the vehicle's


class StopLineRule:
    """The commitments of one vehicle (see the module docstring); call :meth:`observe` once per cycle."""

    def __init__(self, params: StopLineRuleParams) -> None:
        self.params = params
        self._committed: set[Hashable] = set()

    def observe(self, observations: Iterable[LineObservation]) -> None:
        """Take this cycle's view of every line in range; lines not in it are forgotten."""
        seen = set()
        for line in observations:
            seen.add(line.key)
            if line.key in self._committed:
                if self._stopped_at(line):
                    self._committed.discard(line.key)
                continue
            if self._commits(line):
                self._committed.add(line.key)
        self._committed &= seen

    def may_pass(self, line: LineObservation) -> bool:
        """Whether the vehicle may drive over (or on past) ``line`` now."""
        return line.state in GO_STATES or line.key in self._committed

    def committed(self, key: Hashable) -> bool:
        return key in self._committed

    def _stopped_at(self, line: LineObservation) -> bool:
        """The vehicle stands at a line whose light is not green (the end of a commitment)."""
        p = self.params
        return (line.state not in GO_STATES and max(line.speed, 0.0) <= p.committed_speed
                and line.front_distance >= -p.overrun_allowance)

    def _commits(self, line: LineObservation) -> bool:
        p = self.params
        speed = max(line.speed, 0.0)
        if line.state in GO_STATES and line.front_distance <= 0.0 and speed > p.committed_speed:
            return True
        stopping = stopping_distance(speed, line.acceleration, p.max_deceleration, p.jerk)
        return line.state in COMMIT_STATES and stopping > line.front_distance + p.overrun_allowance


class RouteStopLines:
    """The traffic-light stop lines and the yield lines (with their junctions,
    ``planning_common.maps.junctions``) of one route, located along its corridor (built once per route),
    for a user that has no corridor of its own (the validator). ``front`` (m) is the rear axle to the
    front bumper: every distance here is the front bumper's."""

    #: Lines farther behind the front bumper than this (m) are out of range: passed for good.
    BEHIND = 10.0
    #: How far (m) ahead of the last position the next one is searched (a route can pass a place twice).
    SEARCH_AHEAD = 300.0

    def __init__(self, hdmap: "HDMap", route: Route, front: float) -> None:
        self.route = route
        self.corridor = hdmap.corridor(route.lanelet_ids)
        self.lines = tuple(stop for stop in self.corridor.stops if stop.kind == StopKind.TRAFFIC_LIGHT)
        self.hdmap = hdmap
        self.yields: tuple[Junction, ...] = tuple(junction_at(hdmap, self.corridor.lanelet_ids, stop)
                                                  for stop in self.corridor.stops if stop.kind == StopKind.YIELD)
        self._front = front
        self._s: float | None = None  # m, the front bumper's last arc length

    def front_s(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Arc lengths (m) of the front bumpers of rear-axle poses, searched near the last located one."""
        points = np.column_stack((x + self._front * np.cos(heading), y + self._front * np.sin(heading)))
        window = None if self._s is None else (self._s - self.BEHIND, self._s + self.SEARCH_AHEAD)
        return self.corridor.frenet(points, s_range=window).s

    def locate(self, x: float, y: float, heading: float) -> float:
        """The front bumper's arc length (m) for a rear-axle pose, remembered as the next search's start."""
        self._s = float(self.front_s(np.array([x]), np.array([y]), np.array([heading]))[0])
        return self._s

    def observe(self, x: float, y: float, heading: float, speed: float, acceleration: float,
                lights: TrafficLightStates) -> tuple[float, list[LineObservation]]:
        """Locate the vehicle (its front bumper's arc length, remembered for the next search) and observe
        every line in range."""
        front = self.locate(x, y, heading)
        return front, [LineObservation((line.regulatory_element_id, line.lanelet_id), line.s - front, speed,
                                       lights.state_of(line.regulatory_element_id), acceleration)
                       for line in self.lines if line.s >= front - self.BEHIND]


__all__ = ["COMMIT_STATES", "GO_STATES", "LineObservation", "RouteStopLines", "StopLineRule", "StopLineRuleParams"]
