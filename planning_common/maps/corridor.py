"""The drivable corridor along a route: reference line, Frenet frame, lateral bounds, stops.

Reference line
    The route's lane centerlines (``HDMap.lane``) in driving order, with
    straight stretches split so that no vertex gap exceeds ``spacing`` m
    (curves keep their own vertices, and so their curvature). A route step
    that changes lanes (consecutive lanelets that are Left/Right neighbours,
    as Lanelet2's shortest path lists them) is blended: within that step the
    reference line moves from the first lane's centerline to the last one's
    with a smoothstep over the first ``lane_change_length`` m (or the whole
    step when it is shorter). The lanelet id along the line switches where
    the blend crosses into the next lane. Which lanelet of a multi-lanelet
    stretch carries the lane change is Lanelet2's choice (all cost the same).

Bounds
    ``left_bound`` / ``right_bound`` are the signed lateral offsets (m,
    positive left, so normally ``left > 0 > right``) of the corridor's left and
    right edges from the reference line. At each step the corridor spans the
    step's lanelets and, beside them, every same-direction lane a vehicle may
    change into (dashed line, etc.) that is in ``lateral_lanelet_ids`` -- for a
    planned route, the lanes of Lanelet2's route, i.e. the ones that also lead
    to the goal. A 3.5 m lane alone gives +1.75 / -1.75; with a usable 3.5 m
    lane to its left, +5.25 / -1.75.

Stops
    Where a vehicle on the route may have to stop: traffic lights, yield
    (right-of-way) lines and all-way stops, at the arc length where the stop
    line -- or the lanelet's end when the element has none -- crosses the
    reference line.

Arc length ``s`` (m) starts at the beginning of the first route lanelet.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING, Collection, NamedTuple, Sequence

import numpy as np
from lanelet2.routing import RelationType

from planning_common.geometry import cumulative_arc_length, interpolate_polyline, polyline_curvature, \
    polyline_heading, wrap_angle
from planning_common.maps._polyline import abreast, densify, project_points
from planning_common.maps.regulatory import AllWayStopRule, RightOfWayRule, TrafficLightRule
from planning_common.maps.routing import OrientedLanelet, orient_path, route_steps
from planning_common.maps.smoothing import LineLimits, curvature_rate, smooth_line
from planning_common.scene import Pose2D

if TYPE_CHECKING:
    from planning_common.maps.hdmap import HDMap

#: Default length (m) over which a lane change moves the reference line across: 4.3 s at 50 km/h.
LANE_CHANGE_LENGTH = 60.0

#: Default largest gap (m) between reference-line vertices.
REFERENCE_SPACING = 1.0

#: m after the route's start and before its last step (the goal's) over which a corner-cutting line
#: leaves and returns to the lane's own.
END_TAPER = 20.0
#: m a corner-cutting window's vertices may always move: its grid is interpolated on the line's chords,
#: 2.5 mm inside a 50 m arc drawn every metre, and held there the Menger curvature alternates between 0
#: and twice the arc's (an expert slowed to 2.3 m/s in such a curve for the rate that makes).
CUT_MIN_BAND = 0.05

#: Reference-line points closer than this (m) at a step join are one point.
_JOIN_TOLERANCE = 1e-6


class StopKind(str, enum.Enum):
    TRAFFIC_LIGHT = "traffic_light"  # stop unless the light lets the route through
    YIELD = "yield"  # give way to the right-of-way lanelets of the element
    ALL_WAY_STOP = "all_way_stop"  # always stop, then go in order of arrival


_STOP_KINDS = ((TrafficLightRule, StopKind.TRAFFIC_LIGHT), (RightOfWayRule, StopKind.YIELD),
               (AllWayStopRule, StopKind.ALL_WAY_STOP))


@dataclass(frozen=True)
class StopPoint:
    """A place on the route where a regulatory element may make the vehicle stop."""

    s: float  # m, arc length of the stop line on the reference line
    kind: StopKind
    regulatory_element_id: int  # look up details with HDMap.regulatory_element
    lanelet_id: int  # the route lanelet the element governs here


@dataclass(frozen=True)
class LaneChange:
    """A route step that changes lanes and where its blend runs."""

    s_start: float  # m
    s_end: float  # m, where the reference line reaches the target lane's centerline
    from_lanelet_id: int
    to_lanelet_id: int


class FrenetPoints(NamedTuple):
    """Query points in the corridor's frame, arrays of shape ``(M,)``."""

    s: np.ndarray  # m, arc length of the foot point on the reference line
    lateral: np.ndarray  # m, signed offset from the reference line, positive left
    left_bound: np.ndarray  # m, offset of the corridor's left edge at s (normally > 0)
    right_bound: np.ndarray  # m, offset of the corridor's right edge at s (normally < 0)


class CorridorProfile(NamedTuple):
    """The corridor at given arc lengths, arrays of shape ``(M,)``."""

    x: np.ndarray  # m, reference point
    y: np.ndarray  # m
    heading: np.ndarray  # rad, of the reference line, in (-pi, pi]
    curvature: np.ndarray  # 1/m, of the reference line, positive left
    left_bound: np.ndarray  # m
    right_bound: np.ndarray  # m
    speed_limit: np.ndarray  # m/s, of the lanelet at s
    lanelet_id: np.ndarray  # int64, the route lanelet at s


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """0 -> 1 with zero slope at both ends, so the blended line stays tangent to both lanes."""
    return x * x * (3.0 - 2.0 * x)


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


class Corridor:
    """The corridor along an ordered lanelet sequence; build it with ``HDMap.corridor``.

    Per-vertex arrays (shape ``(K,)``, ``reference`` is ``(K, 2)``) are
    read-only. Between vertices the bounds, heading and curvature are
    interpolated linearly; speed limit and lanelet id hold per segment.
    """

    def __init__(self, *, map_id: str, lanelet_ids: tuple[int, ...], reference: np.ndarray,
                 left_bound: np.ndarray, right_bound: np.ndarray, segment_lanelet_ids: np.ndarray,
                 segment_speed_limits: np.ndarray, stops: tuple[StopPoint, ...],
                 lane_changes: tuple[LaneChange, ...], start_s: float | None, goal_s: float | None,
                 impassable: tuple[tuple[float, float], ...] = (), smoothing_offset: float = 0.0) -> None:
        self.map_id = map_id
        self.lanelet_ids = lanelet_ids  # the route, in driving order
        self.reference = _readonly(reference)
        self.s = _readonly(cumulative_arc_length(reference))
        self.heading = _readonly(polyline_heading(reference))
        # Unwrapped once: at() interpolates through a +pi/-pi step along it, not through 0.
        self._heading_unwrapped = _readonly(np.unwrap(self.heading))
        self.curvature = _readonly(polyline_curvature(reference))
        # 1/m^2, |d curvature / ds| at each vertex: the larger of its two segments' (0 on zero-length ones).
        segment_rate = np.abs(curvature_rate(reference))
        self.curvature_rate = _readonly(np.maximum(np.append(segment_rate, 0.0), np.insert(segment_rate, 0, 0.0)))
        self.left_bound = _readonly(left_bound)
        self.right_bound = _readonly(right_bound)
        self._segment_lanelet_ids = _readonly(segment_lanelet_ids)
        self._segment_speed_limits = _readonly(segment_speed_limits)
        self.stops = stops  # by ascending s
        self.lane_changes = lane_changes
        self.start_s = start_s  # m, the start pose's arc length; None for a bare lanelet sequence
        self.goal_s = goal_s  # m, the goal pose's arc length; None for a bare lanelet sequence
        # m, arc-length spans where the (smoothed) line still turns tighter than a vehicle can; by s
        self.impassable = impassable
        self.smoothing_offset = smoothing_offset  # m, the smoother's largest sideways move (0: not smoothed)

    @property
    def length(self) -> float:
        """Length (m) of the reference line."""
        return float(self.s[-1])

    def __repr__(self) -> str:
        return (f"Corridor({self.map_id!r}, {len(self.lanelet_ids)} lanelets, {self.length:.1f} m, "
                f"{len(self.stops)} stops)")

    # ----------------------------------------------------------------------- queries

    def frenet(self, points, *, s_range: tuple[float, float] | None = None) -> FrenetPoints:
        """Arc length, lateral offset and the corridor bounds for map-frame points
        (m, ``(M, 2)`` or ``(2,)``).

        Each point goes to the nearest reference segment; beyond the ends the first
        or last segment is extended (``s`` < 0 or > ``length``). ``s_range`` (m)
        restricts the search to part of the line, e.g. around the last known s
        where a route passes the same place twice.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise ValueError("query points hold NaN or infinity")
        segments = None
        if s_range is not None:
            last = len(self.s) - 2
            first = int(np.clip(np.searchsorted(self.s, s_range[0], side="right") - 1, 0, last))
            segments = (first, int(np.clip(np.searchsorted(self.s, s_range[1], side="left"), first, last)))
        projection = project_points(pts, self.reference, segments)
        return FrenetPoints(projection.s, projection.lateral,
                            np.interp(projection.s, self.s, self.left_bound),
                            np.interp(projection.s, self.s, self.right_bound))

    def at(self, s) -> CorridorProfile:
        """The corridor at arc lengths ``s`` (m, scalar or ``(M,)``), clamped to ``[0, length]``."""
        q = np.clip(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0, self.length)
        xy = interpolate_polyline(self.reference, q)
        segment = _segment_at(self.s, q)
        return CorridorProfile(
            x=xy[:, 0], y=xy[:, 1],
            heading=wrap_angle(np.interp(q, self.s, self._heading_unwrapped)),
            curvature=np.interp(q, self.s, self.curvature),
            left_bound=np.interp(q, self.s, self.left_bound),
            right_bound=np.interp(q, self.s, self.right_bound),
            speed_limit=self._segment_speed_limits[segment],
            lanelet_id=self._segment_lanelet_ids[segment],
        )

    def stops_between(self, s_from: float, s_to: float) -> tuple[StopPoint, ...]:
        """The stops with ``s_from <= s <= s_to`` (m), in driving order."""
        return tuple(stop for stop in self.stops if s_from <= stop.s <= s_to)

    # ----------------------------------------------------------------------- construction

    @classmethod
    def along(cls, hdmap: HDMap, lanelet_ids: Sequence[int], *, inverted: Sequence[bool] | None = None,
              lateral_lanelet_ids: Collection[int] = (), start: Pose2D | None = None, goal: Pose2D | None = None,
              lane_change_length: float = LANE_CHANGE_LENGTH, spacing: float = REFERENCE_SPACING,
              line_limits: LineLimits | None = None, corner_cutting: LineLimits | None = None) -> Corridor:
        """The corridor along ``lanelet_ids`` (driving order; see the module docstring).

        ``inverted`` gives the driving direction of each lanelet (see
        ``routing.orient_path``, which infers it when omitted);
        ``lateral_lanelet_ids`` are lanes beside the path that the corridor may
        widen into; ``start``/``goal`` poses give ``start_s``/``goal_s`` (projected
        onto the first / last route step). With ``line_limits`` the reference line
        is smoothed within the corridor where it turns too tight for a vehicle
        (``smoothing.smooth_line``); bounds and stops are then taken from the
        smoothed line, and ``impassable`` lists where even that breaks the limits.
        ``corner_cutting`` then smooths that line once more, within the route's own
        lanes only (never into a lane beside them the corridor may widen into), towards
        its ``cut_curvature``: a human driver's line through curves, from the outside
        towards the inside of its lane (``route_tracker.CornerCutting``), except at the
        route's start and on its last step (which holds the goal). Where
        the first pass had to move the line closer to an edge than corner cutting's
        clearance, the second keeps it there rather than push it back into the kink.
        Raises ValueError for a sequence that is not drivable.
        """
        if lane_change_length <= 0.0 or spacing <= 0.0:
            raise ValueError("lane_change_length and spacing must be positive")
        lanelet_ids = tuple(int(i) for i in lanelet_ids)
        steps = route_steps(hdmap, orient_path(hdmap, lanelet_ids, inverted))
        reference, owners, spans = _assemble(hdmap, steps, lane_change_length, spacing)
        widen_into = set(lateral_lanelet_ids) | set(lanelet_ids)
        left, right = _bounds(hdmap, steps, spans, reference, widen_into)
        impassable: tuple[tuple[float, float], ...] = ()
        largest_offset = 0.0

        def smooth(limits: LineLimits, band_left: np.ndarray, band_right: np.ndarray) -> None:
            nonlocal reference, owners, spans, left, right, impassable, largest_offset
            raw_s = cumulative_arc_length(reference)
            keep = sorted({float(raw_s[k]) for span in spans for k in span if k is not None})
            smoothed = smooth_line(reference, band_left, band_right, limits, keep=np.asarray(keep))
            if smoothed.max_offset > 0.0:
                # Each new vertex belongs to the step of the input segment it lies on (that segment's
                # end vertex's owner), and the step boundaries keep their vertices (``keep``).
                segment = np.clip(np.searchsorted(raw_s, smoothed.source_s, side="left"), 0, len(raw_s) - 1)
                owners = owners[segment]
                index_of = {value: i for i, value in enumerate(smoothed.source_s.tolist())}
                spans = [tuple(None if k is None else index_of[float(raw_s[k])] for k in span) for span in spans]
                reference = smoothed.points
                left, right = _bounds(hdmap, steps, spans, reference, widen_into)
            impassable = smoothed.impassable
            largest_offset = max(largest_offset, smoothed.max_offset)

        if line_limits is not None:
            smooth(line_limits, left, right)
        if corner_cutting is not None:
            lane_left, lane_right = _bounds(hdmap, steps, spans, reference, set())
            # The line keeps to the lane's own (within CUT_MIN_BAND) at its start, where the ego starts on
            # it (free, a start inside a curve swung round by 24 degrees), and on the last route step, which
            # holds the goal (the car would stop up to max_offset beside it); the band widens over END_TAPER m.
            # Offsets inside +-(clearance + CUT_MIN_BAND) always stay allowed, so the band holds the line
            # where it is, and a window's vertices (interpolated on the line's chords) can lie on a curve.
            along = cumulative_arc_length(reference)
            share = np.clip(np.minimum(along, along[spans[-1][0]] - along) / END_TAPER, 0.0, 1.0)
            least = corner_cutting.clearance + CUT_MIN_BAND
            smooth(corner_cutting, least + share * np.maximum(lane_left - least, 0.0),
                   -least + share * np.minimum(lane_right + least, 0.0))
        s = cumulative_arc_length(reference)
        segment_lanelets = owners[1:]  # a segment belongs to the step of its end vertex
        speed = {i: hdmap.speed_limit(i) for i in set(lanelet_ids)}

        stops: list[StopPoint] = []
        lane_changes: list[LaneChange] = []
        for step, (k0, k1, blend_end) in zip(steps, spans):
            # In a lane change an element counts only where the vehicle is in its lanelet.
            candidates = [stop for stop in _step_stops(hdmap, step, reference, _window(k0, k1))
                          if len(step) == 1 or segment_lanelets[_segment_at(s, stop.s)] == stop.lanelet_id]
            per_element: dict[int, StopPoint] = {}
            for stop in candidates:  # several lanelets of a lane change may share an element
                per_element.setdefault(stop.regulatory_element_id, stop)
            stops.extend(per_element.values())
            if blend_end is not None:
                lane_changes.append(LaneChange(float(s[k0]), float(s[blend_end]), step[0].id, step[-1].id))

        def arc_length_of(pose: Pose2D | None, span: tuple[int, int, int | None]) -> float | None:
            if pose is None:
                return None
            return float(project_points([(pose.x, pose.y)], reference, _window(*span[:2])).s[0])

        return cls(map_id=hdmap.map_id, lanelet_ids=lanelet_ids, reference=reference, left_bound=left,
                   right_bound=right, segment_lanelet_ids=segment_lanelets,
                   segment_speed_limits=np.array([speed[i] for i in segment_lanelets]),
                   stops=tuple(sorted(stops, key=lambda p: p.s)), lane_changes=tuple(lane_changes),
                   start_s=arc_length_of(start, spans[0]), goal_s=arc_length_of(goal, spans[-1]),
                   impassable=impassable, smoothing_offset=largest_offset)


def _bounds(hdmap: HDMap, steps: list[tuple[OrientedLanelet, ...]], spans: list[tuple[int, int, int | None]],
            reference: np.ndarray, widen_into: set[int]) -> tuple[np.ndarray, np.ndarray]:
    """The corridor's left and right edges (m, signed offsets) at every reference vertex."""
    left = np.empty(len(reference))
    right = np.empty(len(reference))
    for step, (k0, k1, _) in zip(steps, spans):
        vertices = reference[k0:k1 + 1]
        leftmost, rightmost = _lateral_extent(hdmap, step, widen_into)
        # A boundary's lateral offset from the reference is minus the reference's offset from it.
        left[k0:k1 + 1] = -project_points(vertices, hdmap.lane(*leftmost).left.points).lateral
        right[k0:k1 + 1] = -project_points(vertices, hdmap.lane(*rightmost).right.points).lateral
    return left, right


def _assemble(hdmap: HDMap, steps: list[tuple[OrientedLanelet, ...]], lane_change_length: float,
              spacing: float) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, int | None]]]:
    """The reference vertices of all steps joined, the lanelet at each vertex, and per
    step its first and last vertex index and, for a lane change, the index where the
    blend ends. A step's first vertex is the previous step's last (the join), so each
    step also owns the segment that leads into it."""
    pieces: list[np.ndarray] = []
    owners: list[np.ndarray] = []
    spans: list[tuple[int, int, int | None]] = []
    count = 0
    for step in steps:
        piece, piece_owners, blend_end = _step_reference(hdmap, step, lane_change_length, spacing)
        origin = count  # index the piece's own first vertex will have
        if pieces and np.linalg.norm(piece[0] - pieces[-1][-1]) <= _JOIN_TOLERANCE:
            piece, piece_owners = piece[1:], piece_owners[1:]  # the join point is the previous step's
            origin -= 1
        first = max(0, count - 1)
        pieces.append(piece)
        owners.append(piece_owners)
        count += len(piece)
        spans.append((first, count - 1, None if blend_end is None else origin + blend_end))
    return np.concatenate(pieces), np.concatenate(owners), spans


def _window(k0: int, k1: int) -> tuple[int, int]:
    """The segments between vertices ``k0`` and ``k1``."""
    return k0, max(k0, k1 - 1)


def _step_reference(hdmap: HDMap, step: tuple[OrientedLanelet, ...], lane_change_length: float,
                    spacing: float) -> tuple[np.ndarray, np.ndarray, int | None]:
    """Reference vertices of one route step, the lanelet at each vertex, and, when the
    step changes lanes, the index of the vertex where the blend is complete."""
    ids = np.array([lanelet.id for lanelet in step], dtype=np.int64)
    first = densify(hdmap.lane(*step[0]).centerline, spacing)
    if len(step) == 1:
        return first, np.full(len(first), ids[0]), None
    last = densify(hdmap.lane(*step[-1]).centerline, spacing)
    # Neighbouring lanelets share a boundary, so they span the same stretch of road.
    a, b = abreast(first, last)
    local_s = cumulative_arc_length(a)
    w = _smoothstep(np.clip(local_s / min(lane_change_length, local_s[-1]), 0.0, 1.0))
    piece = (1.0 - w)[:, None] * a + w[:, None] * b
    # The run passes len(step) - 1 lane boundaries; the vertex is in the lane it is nearest to.
    owners = ids[np.rint(w * (len(step) - 1)).astype(int)]
    return piece, owners, int(np.argmax(w >= 1.0))


def _lateral_extent(hdmap: HDMap, step: tuple[OrientedLanelet, ...],
                    widen_into: set[int]) -> tuple[OrientedLanelet, OrientedLanelet]:
    """The leftmost and rightmost lanelet of the corridor at one step."""
    leftwards = len(step) > 1 and hdmap.relation(step[0].id, step[1].id, from_inverted=step[0].inverted,
                                                 to_inverted=step[1].inverted) == RelationType.Left
    leftmost, rightmost = (step[-1], step[0]) if leftwards else (step[0], step[-1])
    # Lane-change neighbours run in the same direction, so they share the step's orientation.
    while (n := hdmap.left_neighbour(*leftmost)) is not None and n in widen_into:
        leftmost = OrientedLanelet(n, leftmost.inverted)
    while (n := hdmap.right_neighbour(*rightmost)) is not None and n in widen_into:
        rightmost = OrientedLanelet(n, rightmost.inverted)
    return leftmost, rightmost


def _segment_at(s: np.ndarray, at) -> np.ndarray:
    """Index of the reference segment holding arc length ``at`` (m), clamped to the line."""
    return np.clip(np.searchsorted(s, at, side="right") - 1, 0, len(s) - 2)


def _crossing_s(line: np.ndarray, reference: np.ndarray, window: tuple[int, int]) -> float:
    """Arc length where a line (e.g. a stop line) crosses the reference within a segment
    window; where it does not reach the reference, the s of its nearest vertex."""
    projection = project_points(line, reference, window)
    lat, s = projection.lateral, projection.s
    for i in range(len(line) - 1):
        if lat[i] == 0.0:
            return float(s[i])
        if lat[i] * lat[i + 1] < 0.0:
            t = lat[i] / (lat[i] - lat[i + 1])
            return float(s[i] + t * (s[i + 1] - s[i]))
    return float(s[int(np.argmin(np.abs(lat)))])


def _step_stops(hdmap: HDMap, step: tuple[OrientedLanelet, ...], reference: np.ndarray,
                window: tuple[int, int]) -> list[StopPoint]:
    """A stop for every element that stops a lanelet of the step, per lanelet."""
    stops = []
    for lanelet in step:
        for rule in hdmap.regulatory_elements_of(lanelet.id):
            if rule.stops(lanelet.id):
                kind = next(k for cls, k in _STOP_KINDS if isinstance(rule, cls))
                line = hdmap.stop_line(rule.id, *lanelet)
                stops.append(StopPoint(_crossing_s(line, reference, window), kind, rule.id, lanelet.id))
    return stops


__all__ = [
    "Corridor", "CorridorProfile", "FrenetPoints", "LANE_CHANGE_LENGTH", "LaneChange", "REFERENCE_SPACING",
    "StopKind", "StopPoint",
]
