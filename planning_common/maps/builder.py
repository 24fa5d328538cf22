"""Generates the maps this project ships: a proving-ground loop and a small urban grid.

Both are built from ``lanelet2.core`` primitives and written with
``lanelet2.io.write`` through a UTM projector at ``DEFAULT_ORIGIN``; the same
code always yields the same files (ids come from fixed counters, not from
Lanelet2's global id pool). Right-hand traffic, 3.5 m lanes, German rules.

Construction rules that keep the routing graph sound:

* line strings meet only at their end points, and end points at the same
  place (to 1 mm) are the same ``Point3d``, so consecutive lanelets share
  their end points and Lanelet2 sees them as successors;
* lanelets side by side share one boundary ``LineString3d`` (inverted for the
  opposite direction), so Lanelet2 sees them as neighbours;
* curves are sampled every ``CURVE_SPACING`` m, straights every
  ``STRAIGHT_SPACING`` m; every boundary is an exact offset of its lane's
  centre curve.

Ids: lanelets from 1001, regulatory elements from 5001, line strings from
10001, points from 100001, in construction order. ``maps.yaml`` beside the
maps lists the ids that scenarios refer to.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import lanelet2
import numpy as np
import yaml
from lanelet2.core import (
    AllWayStop,
    AttributeMap,
    Lanelet,
    LaneletMap,
    LaneletWithStopLine,
    LineString3d,
    Point3d,
    RightOfWay,
    TrafficLight,
)
from lanelet2.io import Origin
from lanelet2.projection import UtmProjector

from planning_common.maps.hdmap import DEFAULT_ORIGIN, HDMap

LANE_WIDTH = 3.5  # m
CURVE_SPACING = 1.0  # m between samples on curves
STRAIGHT_SPACING = 10.0  # m between samples on straights

#: End points closer than this (m) are one point.
_POINT_KEY_DECIMALS = 3

#: First id of each primitive kind; the counters never meet for maps of this size.
_ID_BASES = {"lanelet": 1001, "regulatory_element": 5001, "line_string": 10001, "point": 100001}

_HALF = LANE_WIDTH / 2.0

#: Name of the metadata file written beside the maps.
METADATA_FILE = "maps.yaml"


# --------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class _Curve:
    """A sampled centre curve: points (m, (N, 2)) and headings (rad, (N,))."""

    xy: np.ndarray
    heading: np.ndarray

    def offset(self, d: float) -> np.ndarray:
        """The curve shifted by ``d`` (m) to its left (negative: right)."""
        normal = np.column_stack((-np.sin(self.heading), np.cos(self.heading)))
        return self.xy + d * normal


def _straight(p0, p1) -> _Curve:
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    length = float(np.hypot(*(p1 - p0)))
    n = max(2, math.ceil(length / STRAIGHT_SPACING - 1e-9) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    heading = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
    return _Curve(p0 + t * (p1 - p0), np.full(n, heading))


def _arc(centre, radius: float, start_angle: float, end_angle: float) -> _Curve:
    """A circular arc from ``start_angle`` to ``end_angle`` (rad, polar angles about the
    centre); counter-clockwise when ``end_angle > start_angle``."""
    sweep = end_angle - start_angle
    n = max(2, math.ceil(abs(sweep) * radius / CURVE_SPACING - 1e-9) + 1)
    angles = np.linspace(start_angle, end_angle, n)
    xy = np.asarray(centre, dtype=float) + radius * np.column_stack((np.cos(angles), np.sin(angles)))
    return _Curve(xy, angles + math.copysign(math.pi / 2.0, sweep))


def _bezier(p0, heading0: float, p3, heading3: float) -> _Curve:
    """A cubic Bezier from ``p0`` to ``p3`` leaving and arriving with the given headings.

    The control points lie on the two tangent lines, at 4/3 tan(theta/4) /
    tan(theta/2) of the way to where those lines meet: for a symmetric turn
    that is the classic close approximation of a circular arc, for an
    asymmetric one (lanes at different offsets) a quarter-ellipse-like curve.
    A straight connector stays straight.
    """
    p0, p3 = np.asarray(p0, dtype=float), np.asarray(p3, dtype=float)
    d0, d3 = _unit(heading0), _unit(heading3)
    turn = abs(math.remainder(heading3 - heading0, 2.0 * math.pi))
    chord = float(np.hypot(*(p3 - p0)))
    if turn < 1e-9:
        arm0 = arm3 = chord / 3.0
    else:
        # Distances along each tangent to the corner: p0 + a d0 = p3 - b d3.
        a, b = np.linalg.solve(np.column_stack((d0, d3)), p3 - p0)
        k = 4.0 / 3.0 * math.tan(turn / 4.0) / math.tan(turn / 2.0)
        arm0, arm3 = k * a, k * b
    p1, p2 = p0 + arm0 * d0, p3 - arm3 * d3
    # Dense enough for the curve spacing (the control polygon is longer than the curve);
    # a straight needs no more than its straight spacing.
    polygon = arm0 + arm3 + float(np.hypot(*(p2 - p1)))
    n = max(2, math.ceil(polygon / (STRAIGHT_SPACING if turn < 1e-9 else CURVE_SPACING) - 1e-9) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    xy = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3
    tangent = 3 * (1 - t) ** 2 * (p1 - p0) + 6 * (1 - t) * t * (p2 - p1) + 3 * t ** 2 * (p3 - p2)
    return _Curve(xy, np.arctan2(tangent[:, 1], tangent[:, 0]))


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _xy(point) -> np.ndarray:
    return np.array([point.x, point.y])


# --------------------------------------------------------------------------- primitives


def _regulatory_attributes(subtype: str, name: str) -> AttributeMap:
    return AttributeMap({"type": "regulatory_element", "subtype": subtype, "name": name})


class _MapBuilder:
    """Id counters, shared end points and the lanelets of one map under construction."""

    def __init__(self, location: str) -> None:
        self._ids = {kind: itertools.count(base) for kind, base in _ID_BASES.items()}
        self._ends: dict[tuple[float, float, float], Point3d] = {}
        self._location = location
        self.lanelets: list[Lanelet] = []

    def _id(self, kind: str) -> int:
        return next(self._ids[kind])

    def _end_point(self, x: float, y: float, z: float) -> Point3d:
        key = (round(x, _POINT_KEY_DECIMALS), round(y, _POINT_KEY_DECIMALS), round(z, _POINT_KEY_DECIMALS))
        point = self._ends.get(key)
        if point is None:
            point = self._ends[key] = Point3d(self._id("point"), float(x), float(y), float(z))
        return point

    def line(self, xy, type_: str, subtype: str | None = None, z: float = 0.0, **tags: str) -> LineString3d:
        """A line string through ``xy`` (m, (N, 2)) whose end points are shared."""
        xy = np.asarray(xy, dtype=float)
        points = [self._end_point(*xy[0], z)]
        points += [Point3d(self._id("point"), float(x), float(y), z) for x, y in xy[1:-1]]
        points.append(self._end_point(*xy[-1], z))
        attributes = {"type": type_, **({"subtype": subtype} if subtype else {}), **tags}
        return LineString3d(self._id("line_string"), points, AttributeMap(attributes))

    def road(self, left: LineString3d, right: LineString3d, speed_kmh: int, name: str, **tags: str) -> Lanelet:
        """A one-way road lanelet for vehicles with an explicit speed limit."""
        attributes = {"type": "lanelet", "subtype": "road", "location": self._location, "one_way": "yes",
                      "region": "de", "speed_limit": f"{speed_kmh} km/h", "name": name, **tags}
        lanelet = Lanelet(self._id("lanelet"), left, right, AttributeMap(attributes))
        self.lanelets.append(lanelet)
        return lanelet

    def crosswalk(self, left: LineString3d, right: LineString3d, name: str) -> Lanelet:
        """A crosswalk lanelet: pedestrians walk it both ways, across the road lanelets."""
        attributes = {"type": "lanelet", "subtype": "crosswalk", "location": self._location, "one_way": "no",
                      "region": "de", "name": name}
        lanelet = Lanelet(self._id("lanelet"), left, right, AttributeMap(attributes))
        self.lanelets.append(lanelet)
        return lanelet

    def traffic_light(self, lanelet: Lanelet, stop_line: LineString3d, signal: LineString3d,
                      name: str) -> TrafficLight:
        light = TrafficLight(self._id("regulatory_element"), _regulatory_attributes("traffic_light", name),
                             [signal], stop_line)
        lanelet.addRegulatoryElement(light)
        return light

    def right_of_way(self, priority: list[Lanelet], yielding: list[Lanelet], stop_line: LineString3d,
                     name: str) -> RightOfWay:
        rule = RightOfWay(self._id("regulatory_element"), _regulatory_attributes("right_of_way", name),
                          priority, yielding, stop_line)
        for lanelet in priority + yielding:
            lanelet.addRegulatoryElement(rule)
        return rule

    def all_way_stop(self, stops: list[tuple[Lanelet, LineString3d]], signs: list[LineString3d],
                     name: str) -> AllWayStop:
        rule = AllWayStop(self._id("regulatory_element"), _regulatory_attributes("all_way_stop", name),
                          [LaneletWithStopLine(lanelet, line) for lanelet, line in stops], signs)
        for lanelet, _ in stops:
            lanelet.addRegulatoryElement(rule)
        return rule

    def lanelet_map(self) -> LaneletMap:
        lanelet_map = LaneletMap()
        for lanelet in self.lanelets:  # adds bounds, points and regulatory elements with them
            lanelet_map.add(lanelet)
        return lanelet_map


def _lane(b: _MapBuilder, centre: _Curve, speed_kmh: int, name: str, left_type=("road_border", None),
          right_type=("road_border", None), **tags: str) -> Lanelet:
    """A lanelet of its own boundaries around a centre curve."""
    left = b.line(centre.offset(_HALF), *left_type)
    right = b.line(centre.offset(-_HALF), *right_type)
    return b.road(left, right, speed_kmh, name, **tags)


@dataclass
class BuiltMap:
    """A generated map, before it is written."""

    name: str
    description: str
    lanelet_map: LaneletMap
    key_ids: dict  # name -> id, or nested groups of them; goes into maps.yaml


# --------------------------------------------------------------------------- test track

TRACK_STRAIGHT = 500.0  # m, the two-lane main straight
TRACK_SEGMENT = 100.0  # m, lanelet length on the straight
TRACK_RADIUS = 50.0  # m, centre-line radius of both 180-degree turns
TRACK_JUNCTION_X = 250.0  # m, where the crossing road meets the back straight
TRACK_JUNCTION_HALF = 6.0  # m, half the size of the junction box
TRACK_CROSSING_START = 250.0  # m, y where the crossing road begins (north of the loop)
TRACK_CROSSING_END = 40.0  # m, y where it ends, a dead end inside the loop


def build_test_track() -> BuiltMap:
    """A counter-clockwise proving-ground loop with a two-lane straight and a yield junction.

    The main straight runs along y = 0 from x = 0 to 500 m (eastwards), with a
    passing lane to its left that is reached and left by lane changes over a
    dashed line; both turns are left turns of 50 m radius (30 km/h); the back
    straight runs westwards along y = 100 m. A one-way crossing road comes from
    the north (the right of loop traffic) at x = 250 m, crosses the loop and ends
    inside it; a right-turn connector lets it join the loop. Traffic from the
    right has priority: the loop's approach yields to the crossing road.
    """
    b = _MapBuilder("nonurban")
    dashed = ("line_thin", "dashed")
    right_lane, left_lane = [], []
    for i in range(round(TRACK_STRAIGHT / TRACK_SEGMENT)):
        centre = _straight((i * TRACK_SEGMENT, 0.0), ((i + 1) * TRACK_SEGMENT, 0.0))
        outer = b.line(centre.offset(-_HALF), "road_border")
        lane_line = b.line(centre.offset(_HALF), *dashed)
        inner = b.line(centre.offset(_HALF + LANE_WIDTH), "road_border")
        right_lane.append(b.road(lane_line, outer, 50, f"straight right lane {i + 1}"))
        left_lane.append(b.road(inner, lane_line, 50, f"straight left lane {i + 1}"))

    east_turn = _lane(b, _arc((TRACK_STRAIGHT, TRACK_RADIUS), TRACK_RADIUS, -math.pi / 2, math.pi / 2), 30,
                      "east turn")
    y_back = 2.0 * TRACK_RADIUS
    x_east, x_west = TRACK_JUNCTION_X + TRACK_JUNCTION_HALF, TRACK_JUNCTION_X - TRACK_JUNCTION_HALF
    approach = _lane(b, _straight((TRACK_STRAIGHT, y_back), (x_east, y_back)), 50, "back straight approach")
    virtual = ("virtual", None)
    loop_junction = _lane(b, _straight((x_east, y_back), (x_west, y_back)), 50, "back straight junction",
                          virtual, virtual)
    exit_ = _lane(b, _straight((x_west, y_back), (0.0, y_back)), 50, "back straight exit")
    west_turn = _lane(b, _arc((0.0, TRACK_RADIUS), TRACK_RADIUS, math.pi / 2, 3 * math.pi / 2), 30, "west turn")

    y_north, y_south = y_back + TRACK_JUNCTION_HALF, y_back - TRACK_JUNCTION_HALF
    crossing_approach = _lane(b, _straight((TRACK_JUNCTION_X, TRACK_CROSSING_START), (TRACK_JUNCTION_X, y_north)),
                              30, "crossing road approach")
    crossing_junction = _lane(b, _straight((TRACK_JUNCTION_X, y_north), (TRACK_JUNCTION_X, y_south)), 30,
                              "crossing road junction", virtual, virtual, turn_direction="straight")
    crossing_exit = _lane(b, _straight((TRACK_JUNCTION_X, y_south), (TRACK_JUNCTION_X, TRACK_CROSSING_END)), 30,
                          "crossing road exit")
    # Heading south, a right turn ends heading west on the back straight's exit lanelet.
    right_turn = _lane(b, _arc((x_west, y_north), TRACK_JUNCTION_HALF, 0.0, -math.pi / 2), 30,
                       "crossing road right turn", virtual, virtual, turn_direction="right")

    yield_line = b.line([_xy(approach.leftBound[-1]), _xy(approach.rightBound[-1])], "stop_line")
    priority = b.right_of_way([crossing_approach], [approach], yield_line, "crossing road from the right")

    key_ids = {
        "straight_right_lane": [int(ll.id) for ll in right_lane],
        "straight_left_lane": [int(ll.id) for ll in left_lane],
        "east_turn": int(east_turn.id),
        "back_straight_approach": int(approach.id),
        "back_straight_junction": int(loop_junction.id),
        "back_straight_exit": int(exit_.id),
        "west_turn": int(west_turn.id),
        "crossing_approach": int(crossing_approach.id),
        "crossing_junction": int(crossing_junction.id),
        "crossing_exit": int(crossing_exit.id),
        "crossing_right_turn": int(right_turn.id),
        "right_of_way": int(priority.id),
    }
    return BuiltMap("test_track", build_test_track.__doc__.split("\n")[0], b.lanelet_map(), key_ids)


# --------------------------------------------------------------------------- urban grid

GRID_COLUMNS = (0.0, 100.0, 200.0)  # m, x of the north-south roads
GRID_ROWS = (0.0, 100.0)  # m, y of the east-west roads
GRID_STUB = 50.0  # m from an outer junction centre to the map edge
JUNCTION_FACE = 10.0  # m from a junction centre to where its connector lanelets begin
CROSSWALK = (11.0, 15.0)  # m from the centre of a signalised junction: the crosswalk's extent
SIGNAL_STOP = 16.0  # m from the centre of a signalised junction: the stop line
POCKET_LENGTH = 30.0  # m, left-turn pockets on the boulevard's inner block
BOULEVARD = 1  # column index of the boulevard (median, left-turn pockets, signals)

_CONTROL = {(0, 0): "all_way_stop", (1, 0): "traffic_light", (1, 1): "traffic_light",
            (0, 1): "priority", (2, 0): "priority", (2, 1): "priority"}
_ARMS = {"E": 0.0, "N": math.pi / 2, "W": math.pi, "S": -math.pi / 2}  # arm direction from the centre
_MOVEMENTS = {"straight": 0.0, "left": math.pi / 2, "right": -math.pi / 2}  # heading change
_ALL_MOVEMENTS = tuple(_MOVEMENTS)

_CURB = ("curbstone", "high")
_SOLID = ("line_thin", "solid")
_DASHED = ("line_thin", "dashed")


@dataclass(frozen=True)
class _LaneSpec:
    """One lane of a road section: lateral extent (m, offsets from the road's reference
    line, positive left of its forward direction) and driving direction."""

    right: float
    left: float
    forward: bool
    key: str  # name of the lane within its road, e.g. "north" or "north pocket"
    movements: tuple[str, ...] = _ALL_MOVEMENTS  # allowed at the junction it enters


@dataclass
class _Arm:
    """The lanes of one road end at a junction face."""

    incoming: list[tuple[Lanelet, tuple[str, ...]]] = field(default_factory=list)
    outgoing: list[Lanelet] = field(default_factory=list)


def _arm_name(direction: float) -> str:
    return next(name for name, angle in _ARMS.items() if abs(math.remainder(angle - direction, 2 * math.pi)) < 1e-9)


class _Grid:
    def __init__(self) -> None:
        self.b = _MapBuilder("urban")
        self.arms: dict[tuple[int, int], dict[str, _Arm]] = {}
        self.speed_kmh: dict[int, int] = {}  # road lanelet id -> its limit, for the connectors
        self.key_ids: dict = {"junctions": {}, "roads": {}, "left_turn_pockets": {}, "crosswalks": []}

    def junction_centre(self, junction: tuple[int, int]) -> np.ndarray:
        return np.array([GRID_COLUMNS[junction[0]], GRID_ROWS[junction[1]]])

    def arm(self, junction: tuple[int, int], name: str) -> _Arm:
        return self.arms.setdefault(junction, {}).setdefault(name, _Arm())

    def road(self, name: str, p0, p1, sections: list[tuple[float, list[_LaneSpec], dict[float, tuple]]],
             speed_kmh: int, start_junction, end_junction) -> None:
        """A straight road from ``p0`` to ``p1`` made of consecutive sections.

        ``sections`` holds (length, lanes, line types by offset) in forward order;
        forward lanes enter ``end_junction``, backward lanes ``start_junction``
        (either may be None at the map edge).
        """
        p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
        direction = (p1 - p0) / np.hypot(*(p1 - p0))
        heading = math.atan2(direction[1], direction[0])
        at = 0.0
        lanes_by_key: dict[str, list[int]] = {}
        first_lanes, last_lanes = None, None
        for length, lanes, line_types in sections:
            centre = _straight(p0 + at * direction, p0 + (at + length) * direction)
            lines = {offset: self.b.line(centre.offset(offset), *kind) for offset, kind in line_types.items()}
            built = []
            for spec in lanes:
                if spec.forward:
                    left, right = lines[spec.left], lines[spec.right]
                else:  # driving against the reference, its left is the lower offset
                    left, right = lines[spec.right].invert(), lines[spec.left].invert()
                lanelet = self.b.road(left, right, speed_kmh, f"{name} {spec.key} {at:.0f}-{at + length:.0f} m")
                self.speed_kmh[int(lanelet.id)] = speed_kmh
                lanes_by_key.setdefault(spec.key, []).append(int(lanelet.id))
                built.append((spec, lanelet))
            first_lanes = first_lanes or built
            last_lanes = built
            at += length
        self.key_ids["roads"][name] = lanes_by_key
        if end_junction is not None:
            arm = self.arm(end_junction, _arm_name(heading + math.pi))
            arm.incoming += [(ll, spec.movements) for spec, ll in last_lanes if spec.forward]
            arm.outgoing += [ll for spec, ll in last_lanes if not spec.forward]
        if start_junction is not None:
            arm = self.arm(start_junction, _arm_name(heading))
            arm.incoming += [(ll, spec.movements) for spec, ll in first_lanes if not spec.forward]
            arm.outgoing += [ll for spec, ll in first_lanes if spec.forward]

    def connectors(self, junction: tuple[int, int]) -> dict[str, list[int]]:
        """Straight, left and right connector lanelets from every incoming lane."""
        built: dict[str, list[int]] = {}
        for arm_name, arm in self.arms[junction].items():
            for incoming, movements in arm.incoming:
                heading_in = _ARMS[arm_name] + math.pi
                for movement in movements:
                    heading_out = heading_in + _MOVEMENTS[movement]
                    outgoing = self.arms[junction][_arm_name(heading_out)].outgoing[0]
                    start = (_xy(incoming.leftBound[-1]) + _xy(incoming.rightBound[-1])) / 2.0
                    end = (_xy(outgoing.leftBound[0]) + _xy(outgoing.rightBound[0])) / 2.0
                    centre = _bezier(start, heading_in, end, heading_out)
                    virtual = ("virtual", None)
                    lanelet = _lane(self.b, centre, min(self.speed_kmh[incoming.id], self.speed_kmh[outgoing.id]),
                                    f"J{junction[0]}{junction[1]} from {arm_name} {movement}", virtual, virtual,
                                    turn_direction=movement)
                    built.setdefault(f"from_{arm_name}_{movement}", []).append(int(lanelet.id))
        return built

    def signals(self, junction: tuple[int, int]) -> dict[str, int]:
        """A traffic light with its own stop line for every incoming lane, and a
        crosswalk across every arm."""
        centre = self.junction_centre(junction)
        lights = {}
        for arm_name, arm in self.arms[junction].items():
            along = _unit(_ARMS[arm_name])  # from the centre outwards
            across = _unit(_ARMS[arm_name] + math.pi / 2)
            for incoming, movements in arm.incoming:
                # The incoming lanelet ends at the face; its bounds there, moved out to the stop line.
                back = (SIGNAL_STOP - JUNCTION_FACE) * along
                left = _xy(incoming.leftBound[-1]) + back
                right = _xy(incoming.rightBound[-1]) + back
                stop_line = self.b.line([left, right], "stop_line")
                mid = (left + right) / 2.0
                # The signal head hangs over the lane at the stop line, 5 m up.
                head = self.b.line([mid - 0.25 * across, mid + 0.25 * across], "traffic_light", "red_yellow_green",
                                   z=5.0)
                kind = "left" if movements == ("left",) else "main"
                light = self.b.traffic_light(incoming, stop_line, head,
                                             f"J{junction[0]}{junction[1]} {arm_name} {kind}")
                lights[f"{arm_name}_{kind}"] = int(light.id)
            # Crosswalk over the whole road end, walked along `across`; its left bound is
            # the edge nearer the junction.
            offsets = [np.dot(_xy(p) - centre, across) for ll in [*(ll for ll, _ in arm.incoming), *arm.outgoing]
                       for p in (ll.leftBound[0], ll.rightBound[0])]
            lo, hi = min(offsets), max(offsets)
            near, far = (centre + CROSSWALK[0] * along, centre + CROSSWALK[1] * along)
            left = self.b.line([near + lo * across, near + hi * across], "pedestrian_marking")
            right = self.b.line([far + lo * across, far + hi * across], "pedestrian_marking")
            crosswalk = self.b.crosswalk(left, right, f"J{junction[0]}{junction[1]} {arm_name} crosswalk")
            self.key_ids["crosswalks"].append(int(crosswalk.id))
        return lights

    def _face_line(self, lanelet: Lanelet) -> LineString3d:
        """A stop line along the end of a lanelet (at the junction face), left to right."""
        return self.b.line([_xy(lanelet.leftBound[-1]), _xy(lanelet.rightBound[-1])], "stop_line")

    def priority(self, junction: tuple[int, int]) -> list[int]:
        """The east-west road has right of way; each north-south approach yields at its face."""
        arms = self.arms[junction]
        main = [ll for name in ("E", "W") for ll, _ in arms[name].incoming]
        rules = []
        for name in ("N", "S"):
            for ll, _ in arms[name].incoming:
                rules.append(int(self.b.right_of_way(main, [ll], self._face_line(ll),
                                                     f"J{junction[0]}{junction[1]} {name} yields").id))
        return rules

    def all_way_stop(self, junction: tuple[int, int]) -> int:
        stops, signs = [], []
        for name, arm in self.arms[junction].items():
            for ll, _ in arm.incoming:
                stops.append((ll, self._face_line(ll)))
                # A stop sign (de206) 1 m right of the lane's right edge at the stop line.
                edge = _xy(ll.rightBound[-1])
                outward = _unit(_ARMS[name] + math.pi / 2)  # right of a vehicle heading into the junction
                signs.append(self.b.line([edge + 1.0 * outward, edge + 1.6 * outward], "traffic_sign", "de206"))
        return int(self.b.all_way_stop(stops, signs, f"J{junction[0]}{junction[1]} all-way stop").id)


def _plain_section(length: float, centre_line: tuple) -> tuple[float, list[_LaneSpec], dict[float, tuple]]:
    return (length, [_LaneSpec(-LANE_WIDTH, 0.0, True, "forward"), _LaneSpec(0.0, LANE_WIDTH, False, "backward")],
            {-LANE_WIDTH: _CURB, 0.0: centre_line, LANE_WIDTH: _CURB})


def _boulevard_sections(length: float, pockets: bool) -> list[tuple[float, list[_LaneSpec], dict[float, tuple]]]:
    """The boulevard's cross-section: a lane each way either side of a 3.5 m median,
    which on an inner block opens into a left-turn pocket before each junction."""
    outer = _HALF + LANE_WIDTH
    north = _LaneSpec(-outer, -_HALF, True, "forward")
    south = _LaneSpec(_HALF, outer, False, "backward")
    median = (length, [north, south], {-outer: _CURB, -_HALF: _SOLID, _HALF: _SOLID, outer: _CURB})
    if not pockets:
        return [median]
    straight_right = ("straight", "right")
    south_pocket = (POCKET_LENGTH,
                    [north, _LaneSpec(-_HALF, _HALF, False, "backward pocket", ("left",)),
                     _LaneSpec(_HALF, outer, False, "backward", straight_right)],
                    {-outer: _CURB, -_HALF: _SOLID, _HALF: _DASHED, outer: _CURB})
    north_pocket = (POCKET_LENGTH,
                    [_LaneSpec(-outer, -_HALF, True, "forward", straight_right),
                     _LaneSpec(-_HALF, _HALF, True, "forward pocket", ("left",)), south],
                    {-outer: _CURB, -_HALF: _DASHED, _HALF: _SOLID, outer: _CURB})
    return [south_pocket, (length - 2 * POCKET_LENGTH, *median[1:]), north_pocket]


def build_urban() -> BuiltMap:
    """A 3 x 2 grid of junctions, 100 m apart, with one lane each way on every road.

    Rows (east-west, y = 0 and 100 m) are 50 km/h main roads; the outer columns
    (x = 0 and 200 m) are 30 km/h side streets; the middle column is a 50 km/h
    boulevard with a median that opens into a left-turn pocket before each
    junction of its inner block. The boulevard's junctions are signalised (a
    light and stop line per incoming lane, crosswalks on every arm), J00 is an
    all-way stop and J01, J20, J21 give the main road right of way. Every
    junction has straight, left and right connectors; roads run 50 m past the
    outer junctions to the map edge.
    """
    grid = _Grid()
    n_cols, n_rows = len(GRID_COLUMNS), len(GRID_ROWS)

    for r, y in enumerate(GRID_ROWS):  # west to east, forward lanes eastbound
        xs = [GRID_COLUMNS[0] - GRID_STUB, *GRID_COLUMNS, GRID_COLUMNS[-1] + GRID_STUB]
        for k in range(len(xs) - 1):
            start = None if k == 0 else (k - 1, r)
            end = None if k == n_cols else (k, r)
            x0 = xs[k] + (0.0 if start is None else JUNCTION_FACE)
            x1 = xs[k + 1] - (0.0 if end is None else JUNCTION_FACE)
            grid.road(f"row{r} x{xs[k]:.0f}..{xs[k + 1]:.0f}", (x0, y), (x1, y),
                      [_plain_section(x1 - x0, _SOLID)], 50, start, end)
    for c, x in enumerate(GRID_COLUMNS):  # south to north, forward lanes northbound
        ys = [GRID_ROWS[0] - GRID_STUB, *GRID_ROWS, GRID_ROWS[-1] + GRID_STUB]
        for k in range(len(ys) - 1):
            start = None if k == 0 else (c, k - 1)
            end = None if k == n_rows else (c, k)
            y0 = ys[k] + (0.0 if start is None else JUNCTION_FACE)
            y1 = ys[k + 1] - (0.0 if end is None else JUNCTION_FACE)
            if c == BOULEVARD:
                sections = _boulevard_sections(y1 - y0, pockets=start is not None and end is not None)
            else:
                sections = [_plain_section(y1 - y0, _DASHED)]
            grid.road(f"column{c} y{ys[k]:.0f}..{ys[k + 1]:.0f}", (x, y0), (x, y1), sections,
                      50 if c == BOULEVARD else 30, start, end)

    for junction in sorted(grid.arms):
        key = f"J{junction[0]}{junction[1]}"
        control = _CONTROL[junction]
        arms = grid.arms[junction]
        info: dict = {"centre": [float(v) for v in grid.junction_centre(junction)], "control": control,
                      "incoming": {name: [int(ll.id) for ll, _ in arm.incoming] for name, arm in arms.items()},
                      "connectors": grid.connectors(junction)}
        if control == "traffic_light":
            info["traffic_lights"] = grid.signals(junction)
        elif control == "priority":
            info["right_of_way"] = grid.priority(junction)
        else:
            info["all_way_stop"] = grid.all_way_stop(junction)
        grid.key_ids["junctions"][key] = info
    boulevard_inner = grid.key_ids["roads"][f"column{BOULEVARD} y{GRID_ROWS[0]:.0f}..{GRID_ROWS[1]:.0f}"]
    grid.key_ids["left_turn_pockets"] = {
        "northbound_into_J11": boulevard_inner["forward pocket"][0],
        "southbound_into_J10": boulevard_inner["backward pocket"][0],
    }
    return BuiltMap("urban", build_urban.__doc__.split("\n")[0], grid.b.lanelet_map(), grid.key_ids)


# --------------------------------------------------------------------------- output


def write_map(built: BuiltMap, output_dir: str | Path) -> Path:
    """Write one map as ``<name>.osm`` into ``output_dir``; returns the path."""
    path = Path(output_dir) / f"{built.name}.osm"
    lanelet2.io.write(str(path), built.lanelet_map, UtmProjector(Origin(*DEFAULT_ORIGIN)))
    return path


def check_map(path: str | Path) -> list[str]:
    """Problems of a written map: load errors and Lanelet2 routing-graph issues."""
    try:
        hdmap = HDMap.load(path)
    except ValueError as error:
        return [str(error)]
    return hdmap.routing_errors()


def build_all(output_dir: str | Path) -> list[Path]:
    """Generate every shipped map and ``maps.yaml`` (ids for scenarios) into ``output_dir``.

    Raises RuntimeError when a written map does not load back cleanly or its
    routing graph has issues. Returns the paths written.
    """
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    metadata, paths = {}, []
    for built in (build_test_track(), build_urban()):
        path = write_map(built, output_dir)
        problems = check_map(path)
        if problems:
            raise RuntimeError(f"{path} is not sound: " + "; ".join(problems))
        metadata[built.name] = {"file": path.name, "map_id": built.name, "origin": list(DEFAULT_ORIGIN),
                                "description": built.description, "lanelets": len(built.lanelet_map.laneletLayer),
                                "regulatory_elements": len(built.lanelet_map.regulatoryElementLayer),
                                "ids": built.key_ids}
        paths.append(path)
    meta_path = output_dir / METADATA_FILE
    header = "# Generated by planning_common.maps.builder (hplan maps build); do not edit.\n"
    meta_path.write_text(header + yaml.safe_dump(metadata, sort_keys=False, default_flow_style=None, width=110))
    return [*paths, meta_path]


__all__ = ["BuiltMap", "METADATA_FILE", "build_all", "build_test_track", "build_urban", "check_map", "write_map"]
