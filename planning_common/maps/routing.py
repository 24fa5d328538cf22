"""Pose matching and route planning on an ``HDMap``.

A pose is on a lanelet when it lies within ``max_distance`` (m) of the
lanelet's area and its heading is within ``max_heading_error`` (rad) of the
centerline's direction there (either direction for a bidirectional lanelet);
vehicles only, so crosswalks never match. The route is Lanelet2's shortest
path (its default distance cost, lane changes included) between start and
goal candidates: every matching start/goal lanelet pair is tried and the
shortest driving distance wins, which settles overlapping junction lanelets.

A path is a sequence of lanelet ids. Bidirectional lanelets may be driven
against their stored direction; ``orient_path`` recovers which way each one is
driven from the sequence itself, so a bare ``scene.Route`` is enough.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Sequence

import lanelet2
from lanelet2.core import BasicPoint2d
from lanelet2.routing import RelationType

from planning_common.geometry import angle_difference
from planning_common.maps._polyline import project_points
from planning_common.scene import Pose2D, Route

if TYPE_CHECKING:
    from planning_common.maps.hdmap import HDMap

#: How many nearest lanelets to look through for the nearest drivable one in an error message.
_NEAREST_FOR_MESSAGE = 16

_LANE_CHANGES = (RelationType.Left, RelationType.Right)


class RouteError(ValueError):
    """No route could be planned."""


class OffMapError(RouteError):
    """A pose lies on no drivable lanelet that runs in its direction."""


class UnreachableGoalError(RouteError):
    """Both poses are on the map, but no lanelet path leads from the start to the goal."""


class OrientedLanelet(NamedTuple):
    """A lanelet id and whether it is driven against its stored direction."""

    id: int
    inverted: bool


@dataclass(frozen=True)
class LaneletMatch:
    """A pose's position on one lanelet."""

    lanelet_id: int
    distance: float  # m, from the pose to the lanelet's area; 0 inside
    arc_length: float  # m, of the pose's foot point along the centerline (in the driven direction)
    lateral_offset: float  # m, from the centerline, positive to the left
    heading_error: float  # rad, pose heading minus centerline heading, in (-pi, pi]
    inverted: bool = False  # the pose drives a bidirectional lanelet against its stored direction


@dataclass(frozen=True)
class RoutePlan:
    """A planned route: the lanelet path and what the corridor needs to span around it."""

    map_id: str
    lanelet_ids: tuple[int, ...]  # the path in driving order; a lane change is a Left/Right step
    inverted: tuple[bool, ...]  # per path lanelet, as OrientedLanelet.inverted
    start: Pose2D
    goal: Pose2D
    start_match: LaneletMatch  # on lanelet_ids[0]
    goal_match: LaneletMatch  # on lanelet_ids[-1]
    route_lanelet_ids: frozenset[int]  # Lanelet2's route: the path and the lanes beside it that lead to the goal
    length: float  # m, driving distance from the start to the goal along the path

    def to_route(self, stamp: float) -> Route:
        """The ``scene.Route`` the behaviour planner publishes (``stamp`` in s)."""
        return Route(stamp=stamp, map_id=self.map_id, lanelet_ids=self.lanelet_ids, goal=self.goal)


def _pose_text(pose: Pose2D) -> str:
    return f"({pose.x:.2f} m, {pose.y:.2f} m, {math.degrees(pose.heading):.0f} deg)"


def match_pose(hdmap: HDMap, pose: Pose2D, max_distance: float, max_heading_error: float) -> tuple[LaneletMatch, ...]:
    """Drivable lanelets the pose is on, best first (nearest, then best aligned)."""
    point = BasicPoint2d(pose.x, pose.y)
    matches = []
    for distance, lanelet in lanelet2.geometry.findWithin2d(hdmap.lanelet_map.laneletLayer, point, max_distance):
        if not hdmap.traffic_rules.canPass(lanelet):
            continue
        for inverted in (False, True) if not hdmap.traffic_rules.isOneWay(lanelet) else (False,):
            lane = hdmap.lane(int(lanelet.id), inverted)
            projection = project_points([(pose.x, pose.y)], lane.centerline)
            k = int(projection.segment[0])
            direction = lane.centerline[k + 1] - lane.centerline[k]
            error = angle_difference(pose.heading, math.atan2(direction[1], direction[0]))
            if abs(error) <= max_heading_error:
                matches.append(LaneletMatch(lane.id, float(distance), float(projection.s[0]),
                                            float(projection.lateral[0]), float(error), inverted))
    return tuple(sorted(matches, key=lambda m: (m.distance, abs(m.heading_error), m.lanelet_id)))


def _matches_or_raise(hdmap: HDMap, pose: Pose2D, role: str, max_distance: float,
                      max_heading_error: float) -> tuple[LaneletMatch, ...]:
    matches = match_pose(hdmap, pose, max_distance, max_heading_error)
    if matches:
        return matches
    point = BasicPoint2d(pose.x, pose.y)
    nearest = [(d, ll) for d, ll in lanelet2.geometry.findNearest(hdmap.lanelet_map.laneletLayer, point,
                                                                  _NEAREST_FOR_MESSAGE)
               if hdmap.traffic_rules.canPass(ll)]
    where = f"{role} pose {_pose_text(pose)} on map {hdmap.map_id!r}"
    if not nearest:
        raise OffMapError(f"{where} is off the map: no drivable lanelet near it")
    distance, lanelet = nearest[0]
    if distance > max_distance:
        raise OffMapError(f"{where} is off the map: the nearest drivable lanelet, {lanelet.id}, is "
                          f"{distance:.1f} m away (at most {max_distance} m allowed)")
    raise OffMapError(f"{where} faces against every lanelet it lies on (nearest {lanelet.id}); headings "
                      f"must agree within {math.degrees(max_heading_error):.0f} deg")


def orient_path(hdmap: HDMap, lanelet_ids: Sequence[int],
                inverted: Sequence[bool] | None = None) -> tuple[OrientedLanelet, ...]:
    """The path with the direction each lanelet is driven in.

    ``inverted`` gives the directions outright; otherwise they are chosen so that
    each lanelet follows the previous one as a successor or lane change,
    preferring stored directions. Raises ValueError when the sequence is empty
    or not drivable in any directions.
    """
    if not lanelet_ids:
        raise ValueError("a route needs at least one lanelet")
    if inverted is not None:
        if len(inverted) != len(lanelet_ids):
            raise ValueError(f"{len(inverted)} directions for {len(lanelet_ids)} lanelets")
        return tuple(OrientedLanelet(int(i), bool(v)) for i, v in zip(lanelet_ids, inverted))

    def options(lanelet_id: int) -> tuple[bool, ...]:
        return (False,) if hdmap.is_one_way(lanelet_id) else (False, True)

    # Each lanelet has at most two directions, so the drivable choices form a two-state
    # chain: keep, per direction of the current lanelet, one drivable history before it,
    # preferring stored directions (dicts keep False, the stored direction, first).
    chains = {v: [v] for v in options(lanelet_ids[0])}
    for a, b in zip(lanelet_ids, lanelet_ids[1:]):
        extended = {}
        for vb in options(b):
            for va, chain in chains.items():
                if hdmap.relation(a, b, from_inverted=va, to_inverted=vb) in (RelationType.Successor, *_LANE_CHANGES):
                    extended[vb] = chain + [vb]
                    break
        chains = extended
        if not chains:
            raise ValueError(f"lanelets {a} -> {b} in map {hdmap.map_id!r} are neither successors nor "
                             "lane-change neighbours in any driving direction")
    best = chains[False] if False in chains else chains[True]
    return tuple(OrientedLanelet(int(i), v) for i, v in zip(lanelet_ids, best))


def route_steps(hdmap: HDMap, path: Sequence[OrientedLanelet]) -> list[tuple[OrientedLanelet, ...]]:
    """Split an oriented path into longitudinal steps: runs of lanelets joined by lane
    changes (Left/Right relations); consecutive steps are successors.

    Raises ValueError when two consecutive lanelets are neither.
    """
    steps = [[path[0]]]
    for a, b in zip(path, path[1:]):
        relation = hdmap.relation(a.id, b.id, from_inverted=a.inverted, to_inverted=b.inverted)
        if relation == RelationType.Successor:
            steps.append([b])
        elif relation in _LANE_CHANGES:
            steps[-1].append(b)
        else:
            raise ValueError(f"lanelets {a.id} -> {b.id} in map {hdmap.map_id!r} are neither successors nor "
                             f"lane-change neighbours (relation: {relation})")
    return [tuple(step) for step in steps]


def _driven_length(hdmap: HDMap, path: Sequence[OrientedLanelet], start: LaneletMatch, goal: LaneletMatch) -> float:
    """Distance (m) along the path from the start's foot point to the goal's; a lane
    change moves sideways within its step, so each step counts once."""
    step_lengths = [hdmap.lane(*step[-1]).length for step in route_steps(hdmap, path)]
    return float(sum(step_lengths) - start.arc_length - (step_lengths[-1] - goal.arc_length))


def _oriented_path(route) -> tuple[OrientedLanelet, ...]:
    return tuple(OrientedLanelet(int(ll.id), bool(ll.inverted())) for ll in route.shortestPath())


def _lanelet2_route(hdmap: HDMap, start: LaneletMatch, goal: LaneletMatch):
    """Lanelet2's route between two matches, or None."""
    graph = hdmap.routing_graph
    layer = hdmap.lanelet_map.laneletLayer
    a = layer[start.lanelet_id].invert() if start.inverted else layer[start.lanelet_id]
    b = layer[goal.lanelet_id].invert() if goal.inverted else layer[goal.lanelet_id]
    direct = graph.getRoute(a, b, 0, True)
    if direct is not None and _driven_length(hdmap, _oriented_path(direct), start, goal) >= 0.0:
        return direct
    # The goal lies behind the start on the same stretch of road (its lanelet or a lane
    # beside it): the route has to come round again (a loop), so it must first drive on
    # past the lanelet's end, from its own lane or after a lane change.
    exits = [n for lane in (a, *graph.besides(a)) for n in graph.following(lane, False)]
    candidates = [graph.getRouteVia(a, [n], b, 0, True) for n in exits]
    candidates = [r for r in candidates if r is not None]
    if not candidates:
        return None
    return min(candidates, key=lambda r: _driven_length(hdmap, _oriented_path(r), start, goal))


def plan_route(hdmap: HDMap, start: Pose2D, goal: Pose2D, max_distance: float, max_heading_error: float) -> RoutePlan:
    """The shortest route from ``start`` to ``goal`` (map-frame poses).

    Raises OffMapError when either pose matches no lanelet and
    UnreachableGoalError when no start candidate connects to any goal candidate.
    """
    starts = _matches_or_raise(hdmap, start, "start", max_distance, max_heading_error)
    goals = _matches_or_raise(hdmap, goal, "goal", max_distance, max_heading_error)
    best: RoutePlan | None = None
    for sm in starts:
        for gm in goals:
            route = _lanelet2_route(hdmap, sm, gm)
            if route is None:
                continue
            path = _oriented_path(route)
            length = _driven_length(hdmap, path, sm, gm)
            if best is None or length < best.length:
                lanes = frozenset(int(ll.id) for ll in route.laneletSubmap().laneletLayer)
                best = RoutePlan(hdmap.map_id, tuple(p.id for p in path), tuple(p.inverted for p in path),
                                 start, goal, sm, gm, lanes, length)
    if best is None:
        raise UnreachableGoalError(
            f"goal pose {_pose_text(goal)} (lanelet {', '.join(str(m.lanelet_id) for m in goals)}) is unreachable "
            f"from start pose {_pose_text(start)} (lanelet {', '.join(str(m.lanelet_id) for m in starts)}) "
            f"on map {hdmap.map_id!r}")
    return best


__all__ = [
    "LaneletMatch", "OffMapError", "OrientedLanelet", "RouteError", "RoutePlan", "UnreachableGoalError",
    "match_pose", "orient_path", "plan_route", "route_steps",
]
