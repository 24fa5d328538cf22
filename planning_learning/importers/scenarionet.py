"""ScenarioNet scenario descriptions (here: nuScenes-mini), read with the restricted unpickler.

Tracks: ``state.position`` (T, 3), ``heading`` (T,), ``velocity`` (T, 2), ``valid`` (T,) and the
box extents, at ``metadata.ts`` (10 Hz; nuScenes annotates at 2 Hz and ScenarioNet interpolates).
The ego (``metadata.sdc_id``) is nuScenes' ego pose, the rear axle's centre, so it needs no
shift; every other position is a box centre. ScenarioNet writes the ego's extents swapped
(length 1.73 m, width 4.08 m for a Renault Zoe of 4.08 x 1.73 m): a box wider than long is
swapped back, and the log's notes say so.

Map: ``LANE_SURFACE_STREET`` features carry a centerline whose points are (x, y, heading), and
for nuScenes' lanes (not its lane connectors) the lane's polygon; there is no topology and no
boundary. The importer rebuilds it:

* successors: a lane whose centerline starts within ``JOIN_DISTANCE`` of another's end, heading
  on within ``JOIN_HEADING``;
* width: twice the median distance from the centerline to its polygon's outline; a connector
  takes the mean of the lanes it joins, else ``DEFAULT_WIDTH``;
* boundaries: the centerline offset by half the width; at each junction node (the end points that
  meet there) every lane ends and starts on the same two boundary points, across the node's mean
  heading, so that Lanelet2 sees the succession;
* neighbours: two lanes side by side in the same direction (their facing boundaries within
  ``NEIGHBOUR_GAP`` of each other over most of their length, starts and ends abreast) share
  that boundary, dashed, so a lane change is possible.
Speed limits: nuScenes has none (the connectors' 100 km/h is a placeholder), so the default.

Traffic lights: ``dynamic_map_states`` (empty in every nuScenes scene here; ScenarioNet's Waymo and
nuPlan conversions fill it): each ``TRAFFIC_LIGHT`` entry names the lane it governs (``lane``), the
point where that lane stops for it (``stop_point``) and its state at every frame
(``state.object_state``: Waymo's ``LANE_STATE_*`` or MetaDrive's ``TRAFFIC_LIGHT_*`` names, read
as MetaDrive reads them: ``LIGHT_STATES``). Each becomes a ``LaneLight`` of the lane graph (a
traffic-light regulatory element in the written map) and a ``LightSeries`` of the log with its
state changes. A state name outside the table is read as unknown and named in the counts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from planning_common.geometry import polyline_heading
from planning_common.scene import ObjectClass
from planning_common.scene import LightState
from planning_learning.driving_log import DrivingLog, LightSeries, Track
from planning_learning.importers import SourceError
from planning_learning.lane_graph import LaneGraph, LaneLight, LaneSegment, resample
from planning_learning.safe_pickle import UnsafePickleError, load_restricted

JOIN_DISTANCE = 0.6  # m
JOIN_HEADING = math.radians(60.0)
DEFAULT_WIDTH = 3.5  # m
WIDTH_RANGE = (2.4, 5.5)  # m: a polygon outside this gives the default
NEIGHBOUR_GAP = 0.6  # m

TYPE_CLASSES = {"PEDESTRIAN": ObjectClass.PEDESTRIAN, "CYCLIST": ObjectClass.BICYCLE,
                "TRAFFIC_CONE": ObjectClass.STATIC, "TRAFFIC_BARRIER": ObjectClass.STATIC,
                "VEHICLE": ObjectClass.CAR}
#: nuScenes categories that refine ScenarioNet's VEHICLE.
CATEGORY_CLASSES = {"vehicle.truck": ObjectClass.TRUCK, "vehicle.trailer": ObjectClass.TRUCK,
                    "vehicle.construction": ObjectClass.TRUCK, "vehicle.bus.bendy": ObjectClass.BUS,
                    "vehicle.bus.rigid": ObjectClass.BUS, "vehicle.motorcycle": ObjectClass.MOTORCYCLE,
                    "vehicle.bicycle": ObjectClass.BICYCLE, "vehicle.emergency.police": ObjectClass.CAR}
#: A light's state names in ScenarioNet files -> ``LightState``, as MetaDrive simplifies them (a
#: flashing red, like an unknown state, is no signal to go or to stop by).
LIGHT_STATES = {
    **dict.fromkeys(("LANE_STATE_STOP", "LANE_STATE_ARROW_STOP", "TRAFFIC_LIGHT_RED", "TRAFFIC_LIGHT_ARROW_RED"),
                    LightState.RED),
    **dict.fromkeys(("LANE_STATE_CAUTION", "LANE_STATE_ARROW_CAUTION", "LANE_STATE_FLASHING_CAUTION",
                     "TRAFFIC_LIGHT_YELLOW", "TRAFFIC_LIGHT_ARROW_YELLOW"), LightState.YELLOW),
    **dict.fromkeys(("LANE_STATE_GO", "LANE_STATE_ARROW_GO", "TRAFFIC_LIGHT_GREEN", "TRAFFIC_LIGHT_ARROW_GREEN"),
                    LightState.GREEN),
    **dict.fromkeys(("LANE_STATE_UNKNOWN", "LANE_STATE_FLASHING_STOP", "TRAFFIC_LIGHT_UNKNOWN"), LightState.UNKNOWN),
}


def _class(track: dict) -> ObjectClass:
    category = str(track.get("metadata", {}).get("type", ""))
    if category in CATEGORY_CLASSES:
        return CATEGORY_CLASSES[category]
    return TYPE_CLASSES.get(str(track.get("type", "")), ObjectClass.UNKNOWN)


def read_scenarionet(path: Path, domain: str) -> tuple[DrivingLog, LaneGraph, dict]:
    """A ScenarioNet file's ``DrivingLog`` (source frame), rebuilt lane graph and counts."""
    try:
        scenario = load_restricted(path)
    except UnsafePickleError as error:
        raise SourceError(str(error)) from None
    except (OSError, ValueError) as error:
        raise SourceError(f"{path}: {error}") from None
    try:
        metadata, tracks = scenario["metadata"], scenario["tracks"]
        ts = np.asarray(metadata["ts"], dtype=float)
        sdc = metadata["sdc_id"]
        if sdc not in tracks:
            raise SourceError(f"{path}: the ego track {sdc!r} is missing")
        ego, agents, dropped, notes = None, [], 0, []
        for track_id, track in tracks.items():
            state = track["state"]
            valid = np.asarray(state["valid"]).astype(bool).reshape(-1)
            if len(valid) != len(ts):
                raise SourceError(f"{path}: track {track_id} has {len(valid)} frames, ts has {len(ts)}")
            if np.count_nonzero(valid) < 2:
                dropped += 1
                continue
            position = np.asarray(state["position"], dtype=float)[valid]
            velocity = np.asarray(state["velocity"], dtype=float)[valid]
            heading = np.unwrap(np.asarray(state["heading"], dtype=float).reshape(-1)[valid])
            extent = [float(np.median(np.asarray(state[k], dtype=float).reshape(-1)[valid]))
                      for k in ("length", "width", "height")]
            if track_id == sdc and extent[1] > extent[0]:
                extent[0], extent[1] = extent[1], extent[0]
                notes.append(f"ego box extents swapped back to length {extent[0]:.2f} m, width {extent[1]:.2f} m")
            t = ts[valid]
            built = Track("ego" if track_id == sdc else str(track_id),
                          ObjectClass.CAR if track_id == sdc else _class(track), *extent, t, position[:, 0],
                          position[:, 1], heading, velocity[:, 0], velocity[:, 1])
            if track_id == sdc:
                ego = built
            else:
                agents.append(built)
        graph = _lane_graph(scenario["map_features"])
        lights, unknown_states = _lights(path, scenario.get("dynamic_map_states") or {}, ts, graph)
    except SourceError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise SourceError(f"{path}: not a ScenarioNet scenario ({type(error).__name__}: {error})") from None
    log_id = str(metadata.get("scenario_id", metadata.get("id", path.stem)))
    log = DrivingLog(domain, log_id, "scenarionet", str(path), ego, tuple(agents), lights,
                     city=str(metadata.get("map", "")), notes=tuple(notes))
    return log, graph, {"agents": len(agents), "dropped_tracks": dropped, "unknown_categories": [],
                        "unknown_light_states": unknown_states}


def _lights(path: Path, states: dict, ts: np.ndarray, graph: LaneGraph) -> tuple[tuple[LightSeries, ...], list[str]]:
    """The traffic lights of ``dynamic_map_states``: added to ``graph`` as ``LaneLight``s, and
    returned as the log's ``LightSeries`` (their source ids, for ``real_import`` to key by the
    written map's elements) with the state names the table does not know."""
    series, unknown = [], set()
    for key, entry in states.items():
        if str(entry.get("type", "")) != "TRAFFIC_LIGHT":
            continue
        frames = list(entry["state"]["object_state"])
        if len(frames) != len(ts):
            raise SourceError(f"{path}: traffic light {key} has {len(frames)} states, ts has {len(ts)}")
        stop_point = np.asarray(entry["stop_point"], dtype=float).reshape(-1)
        if len(stop_point) < 2 or not np.all(np.isfinite(stop_point[:2])):
            raise SourceError(f"{path}: traffic light {key} has no usable stop_point ({entry['stop_point']!r})")
        values = []
        for frame in frames:
            name = "TRAFFIC_LIGHT_UNKNOWN" if frame is None else str(frame).upper()
            if name not in LIGHT_STATES:
                unknown.add(name)
            values.append(int(LIGHT_STATES.get(name, LightState.UNKNOWN)))
        values = np.asarray(values, dtype=np.int64)
        changes = np.concatenate(([True], values[1:] != values[:-1]))
        light_id, lane_id = f"scenarionet:{key}", str(entry["lane"])
        graph.lights.append(LaneLight(light_id, lane_id, stop_point[:2].copy()))
        series.append(LightSeries(light_id, (lane_id,), ts[changes].astype(np.float64), values[changes]))
    return tuple(series), sorted(unknown)


def _polygon_width(centre: np.ndarray, polygon: np.ndarray) -> float | None:
    if len(polygon) < 3:
        return None
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    lengths = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    distances = []
    for p in centre:
        u = np.clip(np.einsum("ij,ij->i", p - a, ab) / lengths, 0.0, 1.0)
        distances.append(float(np.min(np.hypot(*(a + u[:, None] * ab - p).T))))
    width = 2.0 * float(np.median(distances))
    return width if WIDTH_RANGE[0] <= width <= WIDTH_RANGE[1] else None


def _tangent(line: np.ndarray, at_end: bool) -> float:
    d = line[-1] - line[-2] if at_end else line[1] - line[0]
    return math.atan2(d[1], d[0])


def _lane_graph(features: dict) -> LaneGraph:
    centres, widths = {}, {}
    for key, feature in features.items():
        if feature.get("type") != "LANE_SURFACE_STREET":
            continue
        line = np.asarray(feature["polyline"], dtype=float)[:, :2]
        keep = np.concatenate(([True], np.hypot(*np.diff(line, axis=0).T) > 1e-3))  # no repeated points
        line = line[keep]
        if len(line) < 2:
            continue
        centres[str(key)] = line
        polygon = feature.get("polygon")
        widths[str(key)] = _polygon_width(line, np.asarray(polygon, dtype=float)[:, :2]) \
            if polygon is not None and len(polygon) else None
    keys = list(centres)
    starts = np.array([centres[k][0] for k in keys])
    successors = {k: [] for k in keys}
    predecessors = {k: [] for k in keys}
    for a in keys:
        end = centres[a][-1]
        for j in np.flatnonzero(np.hypot(*(starts - end).T) < JOIN_DISTANCE):
            b = keys[j]
            turn = abs((_tangent(centres[b], False) - _tangent(centres[a], True) + math.pi) % (2 * math.pi) - math.pi)
            if b != a and turn < JOIN_HEADING:
                successors[a].append(b)
                predecessors[b].append(a)
    for k in keys:  # a connector's width is the mean of the lanes it joins
        if widths[k] is None:
            joined = [widths[o] for o in successors[k] + predecessors[k] if widths[o] is not None]
            widths[k] = float(np.mean(joined)) if joined else DEFAULT_WIDTH
    nodes = _junction_nodes(keys, centres, successors, widths)
    graph = LaneGraph()
    for k in keys:
        line = centres[k]
        heading = polyline_heading(line)
        normal = np.column_stack((-np.sin(heading), np.cos(heading)))
        left, right = line + 0.5 * widths[k] * normal, line - 0.5 * widths[k] * normal
        for index, end_key in ((0, ("start", k)), (-1, ("end", k))):
            if end_key in nodes:
                left[index], right[index] = nodes[end_key]
        graph.lanes[k] = LaneSegment(k, left, right, "UNKNOWN", "UNKNOWN", tuple(successors[k]),
                                     tuple(predecessors[k]))
    _join_neighbours(graph)
    return graph


def _junction_nodes(keys, centres, successors, widths) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """For every lane end that meets another lane: the node's (left, right) boundary points."""
    parent: dict[tuple[str, str], tuple[str, str]] = {}

    def find(x):
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    for a in keys:
        for b in successors[a]:
            parent[find(("start", b))] = find(("end", a))
    groups: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for member in list(parent):
        groups.setdefault(find(member), []).append(member)
    nodes = {}
    for members in groups.values():
        points = np.array([centres[k][0 if side == "start" else -1] for side, k in members])
        angles = np.array([_tangent(centres[k], side == "end") for side, k in members])
        heading = math.atan2(np.mean(np.sin(angles)), np.mean(np.cos(angles)))
        half = 0.5 * float(np.mean([widths[k] for _, k in members]))
        centre = points.mean(axis=0)
        normal = np.array([-math.sin(heading), math.cos(heading)])
        for member in members:
            nodes[member] = (centre + half * normal, centre - half * normal)
    return nodes


def _join_neighbours(graph: LaneGraph) -> None:
    """Lanes side by side in the same direction become neighbours sharing their facing boundary."""
    lanes = list(graph.lanes.values())
    for a in lanes:
        for b in lanes:
            if a is b or a.left_neighbour is not None or b.right_neighbour is not None:
                continue
            # b to the left of a: a's left boundary along b's right one, ends abreast
            if math.dist(a.left[0], b.right[0]) > NEIGHBOUR_GAP or math.dist(a.left[-1], b.right[-1]) > NEIGHBOUR_GAP:
                continue
            count = max(len(a.left), len(b.right), 2)
            if np.max(np.hypot(*(resample(a.left, count) - resample(b.right, count)).T)) > NEIGHBOUR_GAP:
                continue
            a.left_neighbour, b.right_neighbour = b.id, a.id
            a.left_mark = b.right_mark = "DASHED_WHITE"
