"""Regulatory elements of a Lanelet2 map as plain, read-only records.

Ids are Lanelet2's: ``TrafficLightRule.id`` is the regulatory-element id by
which ``scene.TrafficLightStates`` reports a light's state, and lanelet ids are
those of ``scene.Route``. Stop lines are ``(N, 2)`` arrays (m, map frame) in the
order the map stores them. Where an element gives no stop line, Lanelet2's
convention is that vehicles stop at the end of their lanelet;
``HDMap.stop_line`` applies that fallback.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

import lanelet2
import numpy as np

from planning_common.maps._polyline import linestring_xy


@dataclass(frozen=True, eq=False)
class RegulatoryRule:
    """Any regulatory element; the subclasses add what the planners need of the known kinds."""

    id: int
    subtype: str  # Lanelet2 subtype: traffic_light, right_of_way, all_way_stop, speed_limit, ...
    lanelet_ids: tuple[int, ...]  # the lanelets that reference the element, i.e. that it governs

    def stops(self, lanelet_id: int) -> bool:
        """Whether a vehicle on ``lanelet_id`` may have to stop for this element."""
        return False

    def stop_line_for(self, lanelet_id: int) -> np.ndarray | None:
        """The stop line (m, ``(N, 2)``) the element draws for ``lanelet_id``; None when it
        draws none (the lanelet's end applies then, if the lanelet stops at all)."""
        return None


@dataclass(frozen=True, eq=False)
class TrafficLightRule(RegulatoryRule):
    """A signal: every lanelet that references it stops at ``stop_line`` when it shows stop."""

    stop_line: np.ndarray | None  # m, (N, 2); the ref_line
    stop_line_id: int | None  # Lanelet2 line-string id of the ref_line
    signal_ids: tuple[int, ...]  # line strings / polygons of the signal heads ("refers")

    def stops(self, lanelet_id: int) -> bool:
        return lanelet_id in self.lanelet_ids

    def stop_line_for(self, lanelet_id: int) -> np.ndarray | None:
        return self.stop_line if self.stops(lanelet_id) else None


@dataclass(frozen=True, eq=False)
class RightOfWayRule(RegulatoryRule):
    """Priority between approaches: vehicles on ``yield_lanelet_ids`` give way at
    ``stop_line`` to vehicles on ``right_of_way_lanelet_ids``."""

    right_of_way_lanelet_ids: tuple[int, ...]
    yield_lanelet_ids: tuple[int, ...]
    stop_line: np.ndarray | None  # m, (N, 2); the ref_line, for the yielding lanelets
    stop_line_id: int | None

    def must_yield(self, lanelet_id: int) -> bool:
        """Whether ``lanelet_id`` gives way under this element."""
        return lanelet_id in self.yield_lanelet_ids

    def has_right_of_way(self, lanelet_id: int) -> bool:
        """Whether ``lanelet_id`` is given way to under this element."""
        return lanelet_id in self.right_of_way_lanelet_ids

    def stops(self, lanelet_id: int) -> bool:
        return self.must_yield(lanelet_id)

    def stop_line_for(self, lanelet_id: int) -> np.ndarray | None:
        return self.stop_line if self.must_yield(lanelet_id) else None


@dataclass(frozen=True, eq=False)
class AllWayStopRule(RegulatoryRule):
    """Every approach stops; the first to arrive goes first."""

    stop_lines: Mapping[int, np.ndarray | None]  # lanelet id -> its stop line (m, (N, 2)) or None
    sign_ids: tuple[int, ...]  # line strings / polygons of the stop signs

    def stops(self, lanelet_id: int) -> bool:
        return lanelet_id in self.stop_lines

    def stop_line_for(self, lanelet_id: int) -> np.ndarray | None:
        return self.stop_lines.get(lanelet_id)


def _line(linestring) -> tuple[np.ndarray | None, int | None]:
    if linestring is None:
        return None, None
    xy = linestring_xy(linestring)
    xy.flags.writeable = False
    return xy, int(linestring.id)


def rule_from_lanelet2(regelem, lanelet_ids: tuple[int, ...]) -> RegulatoryRule:
    """The record of one Lanelet2 regulatory element; ``lanelet_ids`` are the lanelets
    that reference it (``laneletLayer.findUsages``)."""
    subtype = regelem.attributes["subtype"] if "subtype" in regelem.attributes else ""
    rid = int(regelem.id)
    if isinstance(regelem, lanelet2.core.TrafficLight):
        line, line_id = _line(regelem.stopLine)
        return TrafficLightRule(rid, subtype, lanelet_ids, line, line_id,
                                tuple(int(s.id) for s in regelem.trafficLights))
    if isinstance(regelem, lanelet2.core.RightOfWay):
        line, line_id = _line(regelem.stopLine)
        return RightOfWayRule(rid, subtype, lanelet_ids,
                              tuple(int(ll.id) for ll in regelem.rightOfWayLanelets()),
                              tuple(int(ll.id) for ll in regelem.yieldLanelets()), line, line_id)
    if isinstance(regelem, lanelet2.core.AllWayStop):
        stopping = regelem.lanelets()
        lines = regelem.stopLines()
        # Lanelet2 requires stop lines for either all lanelets or none, in the same order.
        paired = lines if len(lines) == len(stopping) else [None] * len(stopping)
        stop_lines = {int(ll.id): _line(line)[0] for ll, line in zip(stopping, paired)}
        return AllWayStopRule(rid, subtype, lanelet_ids, MappingProxyType(stop_lines),
                              tuple(int(s.id) for s in regelem.trafficSigns()))
    return RegulatoryRule(rid, subtype, lanelet_ids)
