"""The junction behind a yield or all-way-stop line of a route: who has priority there, and when they
arrive (no ROS).

One definition for everyone who judges right of way: the simulator's lane followers (gap acceptance),
its right-of-way metric, and the trajectory validator's check, which must reject what the metric
would count. A vehicle on a *right-of-way approach* -- a lanelet the line gives way to, or one of its
predecessors within ``APPROACH_LOOKBACK`` m upstream -- arrives at the junction entry (the end of
that approach chain) after ``distance / max(speed, MIN_TIME_SPEED)`` s, its front bumper counted.
"""

from __future__ import annotations

from collections.abc import Sequence, Set
from dataclasses import dataclass

import lanelet2
from lanelet2.core import BasicPoint2d

from planning_common.maps.corridor import StopPoint
from planning_common.maps.path_frame import PathFrame
from planning_common.maps.regulatory import AllWayStopRule, RightOfWayRule

#: How far upstream of a right-of-way lanelet's end (m) approaching traffic is watched.
APPROACH_LOOKBACK = 150.0

#: Slowest speed (m/s) used to turn a distance into a time (a standing vehicle is not infinitely far off).
MIN_TIME_SPEED = 0.1


@dataclass(frozen=True)
class Junction:
    """What a driver watches before one yield or all-way-stop line of its route."""

    stop: StopPoint
    approaches: dict[int, tuple[PathFrame, float]]  # lanelet -> its centerline, distance from its end to the junction
    conflicts: frozenset[int]  # lanelets crossing or merging with the movement behind the line

    def time_to_entry(self, lanelets: Set[int], centre: Sequence[float], length: float, speed: float) -> float | None:
        """Seconds until a body with centre ``centre`` (m), ``length`` (m) and ``speed`` (m/s) on ``lanelets``
        reaches the junction entry, the soonest over the approaches it is on; None when it is on none (no
        priority over the line, and always before an all-way stop)."""
        soonest = None
        for lanelet in lanelets & self.approaches.keys():
            frame, offset = self.approaches[lanelet]
            s, _ = frame.project([centre])
            to_entry = offset + frame.length - float(s[0]) - 0.5 * length
            seconds = to_entry / max(speed, MIN_TIME_SPEED)
            soonest = seconds if soonest is None else min(soonest, seconds)
        return soonest


def junction_at(hdmap, route: Sequence[int], stop: StopPoint) -> Junction:
    """The junction behind ``stop`` (a yield or all-way-stop line) of the route ``route`` (lanelet ids)."""
    after = list(route).index(stop.lanelet_id) + 1
    conflicts = frozenset(hdmap.conflicting(route[after])) if after < len(route) else frozenset()
    rule = hdmap.regulatory_element(stop.regulatory_element_id)
    approaches: dict[int, tuple[PathFrame, float]] = {}
    if isinstance(rule, RightOfWayRule):
        # Walk upstream from the right-of-way lanelets: traffic on their predecessors is approaching too.
        frontier = [(lanelet, 0.0) for lanelet in rule.right_of_way_lanelet_ids]
        while frontier:
            lanelet, offset = frontier.pop()
            if lanelet in approaches or offset > APPROACH_LOOKBACK:
                continue
            lane = hdmap.lane(lanelet)
            approaches[lanelet] = (PathFrame(lane.centerline), offset)
            frontier.extend((p, offset + hdmap.lane(p).length) for p in hdmap.predecessors(lanelet))
    elif not isinstance(rule, AllWayStopRule):
        raise TypeError(f"stop {stop} is neither a yield nor an all-way stop")
    return Junction(stop, approaches, conflicts)


def lanelets_near(hdmap, x: float, y: float, radius: float) -> frozenset[int]:
    """Lanelets within ``radius`` m of the point (x, y): those a body of width 2 ``radius`` centred there is
    at least partly on."""
    near = lanelet2.geometry.findWithin2d(hdmap.lanelet_map.laneletLayer, BasicPoint2d(x, y), radius)
    return frozenset(int(lanelet.id) for _, lanelet in near)


__all__ = ["APPROACH_LOOKBACK", "MIN_TIME_SPEED", "Junction", "junction_at", "lanelets_near"]
