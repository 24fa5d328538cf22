"""A source-neutral lane map, and its conversion into a Lanelet2 map that ``HDMap`` loads.

Importers fill a ``LaneGraph`` from what their format has (AV2: boundaries, marks, successors
and neighbours; ScenarioNet's nuScenes: centerlines, from which ``importers.scenarionet``
rebuilds boundaries and topology). ``write_lanelet2`` turns it into an OSM file:

* every lane a one-way lanelet between its left and right boundary (in its direction of travel);
* boundary end points closer than ``SNAP_DISTANCE`` become one Lanelet2 point, and a declared
  successor's start is snapped onto its predecessor's end (up to ``SUCCESSOR_SNAP``), so that
  Lanelet2's routing graph sees the succession;
* same-direction neighbours share one boundary line string (the right lane's left boundary), so
  that the routing graph sees them as adjacent; a lane change needs that line to be crossable;
* lane marks become Lanelet2 line types (``MARK_TYPES``), speed limits come from the source or
  ``DEFAULT_SPEED_LIMITS`` by lane type (no real format here carries them);
* crosswalks become crosswalk lanelets;
* a source's traffic light (``LaneLight``: the lane it governs and the point where that lane
  stops for it) becomes a Lanelet2 traffic-light regulatory element on that lanelet: its stop
  line runs across the lane, from the left to the right boundary, at the stop point's place
  along the lane, and its signal head is a short line over the lane there. ``write_lanelet2``
  returns the regulatory element's id of each light, so that the log's light states can be
  keyed by it (``driving_log.DrivingLog.lights_at``).

Written through a UTM projector at ``DEFAULT_ORIGIN``, so that ``HDMap.load(path)`` (the nodes'
``map`` parameter) reads back exactly the local coordinates written.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple
from dataclasses import dataclass, field
from pathlib import Path

import lanelet2
import numpy as np
from lanelet2.core import AttributeMap, Lanelet, LaneletMap, LineString3d, Point3d, TrafficLight
from lanelet2.io import Origin
from lanelet2.projection import UtmProjector

from planning_common.geometry import cumulative_arc_length
from planning_common.maps._polyline import at_fractions, midline, project_points
from planning_common.maps.hdmap import DEFAULT_ORIGIN

#: m: boundary end points closer than this are one point.
SNAP_DISTANCE = 0.05
#: m: a declared successor's boundary start within this of its predecessor's end is moved onto it.
SUCCESSOR_SNAP = 1.0
#: m: neighbours whose facing boundaries are farther apart than this (mean) are not joined.
NEIGHBOUR_GAP = 0.6

#: Lane-mark names (normalised, the AV2 vocabulary) -> Lanelet2 (type, subtype).
MARK_TYPES: dict[str, tuple[str, str | None]] = {
    "NONE": ("virtual", None),
    "SOLID_WHITE": ("line_thin", "solid"),
    "DASHED_WHITE": ("line_thin", "dashed"),
    "SOLID_YELLOW": ("line_thin", "solid"),
    "DASHED_YELLOW": ("line_thin", "dashed"),
    "DOUBLE_SOLID_YELLOW": ("line_thin", "solid_solid"),
    "DOUBLE_SOLID_WHITE": ("line_thin", "solid_solid"),
    "DOUBLE_DASH_YELLOW": ("line_thin", "dashed"),
    "DOUBLE_DASH_WHITE": ("line_thin", "dashed"),
    "SOLID_DASH_YELLOW": ("line_thin", "solid_dashed"),
    "DASH_SOLID_YELLOW": ("line_thin", "dashed_solid"),
    "SOLID_DASH_WHITE": ("line_thin", "solid_dashed"),
    "DASH_SOLID_WHITE": ("line_thin", "dashed_solid"),
    "SOLID_BLUE": ("line_thin", "solid"),
    "ROAD_BORDER": ("road_border", None),
    "UNKNOWN": ("virtual", None),
}

#: km/h by lane type where the source has no limit: the German urban default for roads, and a
#: bicycle's pace on bike lanes. Documented in the README; an imported map states it per lanelet.
DEFAULT_SPEED_LIMITS = {"VEHICLE": 50, "BUS": 50, "BIKE": 25}
_SUBTYPES = {"VEHICLE": "road", "BUS": "bus_lane", "BIKE": "bicycle_lane"}


@dataclass
class LaneSegment:
    id: str
    left: np.ndarray  # m, (N, 2), in the direction of travel
    right: np.ndarray  # m, (M, 2)
    left_mark: str = "UNKNOWN"
    right_mark: str = "UNKNOWN"
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    left_neighbour: str | None = None  # same direction only
    right_neighbour: str | None = None
    lane_type: str = "VEHICLE"
    is_intersection: bool = False
    speed_limit_kmh: float | None = None


@dataclass
class Crosswalk:
    id: str
    edge1: np.ndarray  # m, (N, 2): one kerb-to-kerb edge
    edge2: np.ndarray  # m, (N, 2): the other, in the same direction


@dataclass
class LaneLight:
    """A traffic light of the source: the lane it governs and where that lane stops for it."""

    id: str  # the source's id (the log's ``LightSeries.id`` until the map is written)
    lane_id: str
    stop_point: np.ndarray  # m, (2,)


class MapIds(NamedTuple):
    """What ``write_lanelet2`` gave each element of the graph: lane id -> lanelet id, and light id
    -> the id of its traffic-light regulatory element."""

    lanelets: dict[str, int]
    lights: dict[str, int]


@dataclass
class LaneGraph:
    lanes: dict[str, LaneSegment] = field(default_factory=dict)
    crosswalks: list[Crosswalk] = field(default_factory=list)
    lights: list[LaneLight] = field(default_factory=list)

    def shifted(self, offset) -> LaneGraph:
        """The graph moved by ``-offset`` (m): into a log's local frame."""
        o = np.asarray(offset, dtype=float)
        lanes = {k: LaneSegment(**{**lane.__dict__, "left": lane.left - o, "right": lane.right - o})
                 for k, lane in self.lanes.items()}
        return LaneGraph(lanes, [Crosswalk(c.id, c.edge1 - o, c.edge2 - o) for c in self.crosswalks],
                         [LaneLight(light.id, light.lane_id, np.asarray(light.stop_point, dtype=float) - o)
                          for light in self.lights])


def resample(polyline: np.ndarray, count: int) -> np.ndarray:
    """``count`` points evenly spaced by arc length along ``polyline`` (m, (N, 2))."""
    return at_fractions(np.asarray(polyline, dtype=float), np.linspace(0.0, 1.0, count))


class _PointPool:
    """Lanelet2 points with shared end points: one point per snapped location."""

    def __init__(self, ids) -> None:
        self._ids = ids
        self._ends: list[Point3d] = []
        self._xy = np.zeros((0, 2))

    def end(self, xy) -> Point3d:
        xy = np.asarray(xy, dtype=float)
        if len(self._xy):
            d = np.hypot(*(self._xy - xy).T)
            k = int(np.argmin(d))
            if d[k] < SNAP_DISTANCE:
                return self._ends[k]
        point = Point3d(next(self._ids), float(xy[0]), float(xy[1]), 0.0)
        self._ends.append(point)
        self._xy = np.vstack((self._xy, xy))
        return point

    def inner(self, xy) -> Point3d:
        return Point3d(next(self._ids), float(xy[0]), float(xy[1]), 0.0)


def _join_topology(graph: LaneGraph) -> dict[str, dict[str, np.ndarray]]:
    """Boundaries ready to write: successors' starts snapped onto their predecessors' ends, and
    each same-direction neighbour pair given one shared boundary (keys 'left', 'right')."""
    bounds = {k: {"left": lane.left.astype(float).copy(), "right": lane.right.astype(float).copy()}
              for k, lane in graph.lanes.items()}
    for key, lane in graph.lanes.items():  # neighbours: the right lane's left boundary is the shared one
        other = lane.left_neighbour
        if other in graph.lanes and graph.lanes[other].right_neighbour == key:
            mine, theirs = bounds[key]["left"], bounds[other]["right"]
            count = max(len(mine), len(theirs), 2)
            if np.mean(np.hypot(*(resample(mine, count) - resample(theirs, count)).T)) <= NEIGHBOUR_GAP:
                bounds[other]["right"] = bounds[key]["left"] = 0.5 * (resample(mine, count)
                                                                       + resample(theirs, count))
    for key, lane in graph.lanes.items():
        for successor in lane.successors:
            if successor not in graph.lanes:
                continue
            for side in ("left", "right"):
                end, start = bounds[key][side][-1], bounds[successor][side][0]
                if 0.0 < math.dist(end, start) <= SUCCESSOR_SNAP:
                    bounds[successor][side][0] = end
    return bounds


def build_lanelet_map(graph: LaneGraph, *, location: str = "urban") -> tuple[LaneletMap, MapIds]:
    """The Lanelet2 map of ``graph``, and the ids its lanes and lights got."""
    ids = itertools.count(1)
    points = _PointPool(ids)
    bounds = _join_topology(graph)
    lines: dict[int, LineString3d] = {}  # id(array) -> line, so a shared boundary is one line string

    def line(xy: np.ndarray, mark: str) -> LineString3d:
        if id(xy) in lines:
            return lines[id(xy)]
        type_, subtype = MARK_TYPES.get(mark, MARK_TYPES["UNKNOWN"])
        attributes = {"type": type_, **({"subtype": subtype} if subtype else {})}
        pts = [points.end(xy[0])] + [points.inner(p) for p in xy[1:-1]] + [points.end(xy[-1])]
        lines[id(xy)] = LineString3d(next(ids), pts, AttributeMap(attributes))
        return lines[id(xy)]

    lanelet_map, lanelet_ids, lanelets = LaneletMap(), {}, {}
    for key, lane in graph.lanes.items():
        left, right = bounds[key]["left"], bounds[key]["right"]
        if len(left) < 2 or len(right) < 2:
            continue
        lane_type = lane.lane_type.upper()
        speed = lane.speed_limit_kmh if lane.speed_limit_kmh else DEFAULT_SPEED_LIMITS.get(lane_type, 50)
        attributes = {"type": "lanelet", "subtype": _SUBTYPES.get(lane_type, "road"), "location": location,
                      "one_way": "yes", "region": "de", "speed_limit": f"{speed:g} km/h", "source_id": key}
        lanelet = Lanelet(next(ids), line(left, lane.left_mark), line(right, lane.right_mark),
                          AttributeMap(attributes))
        lanelet_ids[key] = lanelet.id
        lanelets[key] = lanelet
    for crosswalk in graph.crosswalks:
        if len(crosswalk.edge1) < 2 or len(crosswalk.edge2) < 2:
            continue
        edge = lambda xy: LineString3d(next(ids), [points.inner(p) for p in xy], AttributeMap({"type": "virtual"}))
        attributes = {"type": "lanelet", "subtype": "crosswalk", "location": location, "one_way": "no",
                      "region": "de", "source_id": crosswalk.id}
        lanelet_map.add(Lanelet(next(ids), edge(crosswalk.edge1), edge(crosswalk.edge2), AttributeMap(attributes)))
    light_ids = {}
    for light in graph.lights:
        lanelet = lanelets.get(light.lane_id)
        if lanelet is None or light.id in light_ids:
            continue  # the importer reports lights on no written lane (``importers.scenarionet``)
        left, right = bounds[light.lane_id]["left"], bounds[light.lane_id]["right"]
        stop_line = _across(left, right, light.stop_point)
        across = stop_line[1] - stop_line[0]
        middle = stop_line.mean(axis=0)
        stop = LineString3d(next(ids), [points.inner(p) for p in stop_line], AttributeMap({"type": "stop_line"}))
        head = LineString3d(next(ids), [Point3d(next(ids), *(middle + k * 0.25 * across), 5.0) for k in (-1, 1)],
                            AttributeMap({"type": "traffic_light", "subtype": "red_yellow_green"}))
        rule = TrafficLight(next(ids), AttributeMap({"type": "regulatory_element", "subtype": "traffic_light",
                                                     "source_id": light.id}), [head], stop)
        lanelet.addRegulatoryElement(rule)
        light_ids[light.id] = int(rule.id)
    for lanelet in lanelets.values():  # added last: the map takes in the regulatory elements they carry then
        lanelet_map.add(lanelet)
    return lanelet_map, MapIds(lanelet_ids, light_ids)


def _across(left: np.ndarray, right: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The line across a lane from its left to its right boundary where ``point`` (m) lies along it:
    at the fraction of the lane's length of its foot point on the centerline (``HDMap``'s own)."""
    centerline = midline(left, right)
    foot = project_points([point], centerline).s[0]
    fraction = float(np.clip(foot / cumulative_arc_length(centerline)[-1], 0.0, 1.0))
    return np.vstack((at_fractions(left, np.array([fraction])), at_fractions(right, np.array([fraction]))))


def write_lanelet2(graph: LaneGraph, path: str | Path, *, location: str = "urban") -> MapIds:
    """Write ``graph`` as a Lanelet2 OSM file at ``path``; returns the ids its lanes and lights got."""
    lanelet_map, written = build_lanelet_map(graph, location=location)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    lanelet2.io.write(str(path), lanelet_map, UtmProjector(Origin(*DEFAULT_ORIGIN)))
    return written
