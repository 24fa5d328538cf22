"""The scene encoder: one ego-centric, vectorised scene for training, evaluation and the node.

``SceneEncoder(hdmap, params).encode(scene_input)`` turns a moment of the world into
fixed-size numpy arrays with masks (``EncodedScene``), whatever the moment came from: a
recorded or simulated timeline (``planning_learning``) or the node's live inputs. numpy only, no
torch: a planner image with the ONNX Runtime backend needs no torch.

Frame: the ego's current rear-axle pose is the origin, x along its heading. Everything else is
in that frame.

Agents (ego first, then the others nearest first, within ``radius``; at most ``max_agents``):
``history_steps`` samples ``history_step`` s apart, ending now, each
``[x, y, cos h, sin h, vx, vy, length, width, valid]``; a sample the source does not have is
all zero with ``valid`` 0. ``agent_class`` holds ``ObjectClass`` values, ``agent_is_ego``
marks row 0.

Map polylines (within ``radius``; at most ``max_polylines``, nearest first, where a polyline
behind the ego counts ``behind_weight`` times as far: in a dense junction just passed, the
pieces behind would otherwise crowd out the stop line ahead), each a piece of at
most ``polyline_length`` m resampled to ``points_per_polyline`` points ``[x, y, dx, dy]``
(position and unit direction), with attributes (``MAP_ATTRIBUTES``):

* lane centerlines: width, speed limit, and the route: on the route, its order along it
  (0 at the ego's lanelet, rising by one per route lanelet, scaled by ``route_order_scale``),
  the goal's lanelet;
* lane boundaries: crossable for the lane, and its kind (painted line, road border, virtual);
* crosswalks (their centerline);
* stop lines of regulatory elements with their rule (traffic light, yield, all-way stop) and,
  for a light, its current state one-hot; with ``route_rules``, a stop line governing a route
  lanelet is on the route too, with that lanelet's order (at a junction the lights of the lanes
  side by side stand within centimetres of each other: without it only geometry tells which
  one is the route's). With ``route_stop_radius`` the route's stop lines ahead are kept up to
  that far and take the first rows: a light the ego stops at within 8 s can be 110 m away at
  urban speed, beyond ``radius``, and in a dense street the 64 rows fill up before a line 55 m
  ahead is reached.

``map_lanelet_id`` relates each polyline to its lanelet (boundaries and stop lines to the lane
they govern): the explanation's map element ids, and the relation between centerlines,
boundaries and rules. ``goal`` is ``[x, y, cos h, sin h, valid]``.

Padding is zero everywhere (never NaN: a fully padded polyline max-pooled over nothing would
give -inf); masks say what is real. Non-finite input is refused with ``ValueError``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from planning_common.maps._polyline import at_fractions
from planning_common.maps.hdmap import HDMap
from planning_common.maps.regulatory import AllWayStopRule, RightOfWayRule, TrafficLightRule
from planning_common.maps.routing import orient_path
from planning_common.params import load_parameters, parameter
from planning_common.scene import LightState, ObjectClass, Pose2D

#: The shipped encoder configuration.
DEFAULT_CONFIG = Path(__file__).resolve().parent / "config" / "scene_encoder.yaml"
#: The same with route-marked stop lines (``SceneEncoderParams.route_rules``).
ROUTE_RULES_CONFIG = DEFAULT_CONFIG.with_name("scene_encoder_route_rules.yaml")

AGENT_FEATURES = ("x", "y", "cos_heading", "sin_heading", "vx", "vy", "length", "width", "valid")
POINT_FEATURES = ("x", "y", "dx", "dy")
POLYLINE_KINDS = ("centerline", "boundary", "crosswalk", "stop_line")
BOUNDARY_KINDS = ("line", "road_border", "virtual")
RULE_KINDS = ("traffic_light", "yield", "all_way_stop")
LIGHT_STATES = tuple(state.name.lower() for state in LightState)
MAP_ATTRIBUTES = (
    *(f"kind_{k}" for k in POLYLINE_KINDS), "width", "speed_limit", "on_route", "route_order", "goal_lanelet",
    "crossable", *(f"boundary_{k}" for k in BOUNDARY_KINDS), *(f"rule_{k}" for k in RULE_KINDS),
    *(f"light_{s}" for s in LIGHT_STATES))
_A = {name: k for k, name in enumerate(MAP_ATTRIBUTES)}


@dataclass(frozen=True)
class SceneEncoderParams:
    history_steps: int = parameter(5, unit="-", low=1, high=50, description="agent samples, ending now")
    history_step: float = parameter(0.5, unit="s", low=0.05, high=2.0, description="time between agent samples")
    radius: float = parameter(60.0, unit="m", low=5.0, high=500.0,
                              description="agents and map elements farther from the ego are left out")
    max_agents: int = parameter(32, unit="-", low=1, high=512, description="agent rows, the ego included")
    max_polylines: int = parameter(64, unit="-", low=1, high=2048, description="map polyline rows")
    points_per_polyline: int = parameter(10, unit="-", low=2, high=100, description="points per map polyline")
    polyline_length: float = parameter(20.0, unit="m", low=1.0, high=200.0,
                                       description="longer map lines are cut into pieces of at most this")
    route_order_scale: float = parameter(0.1, unit="-", low=0.0, high=1.0,
                                         description="route_order attribute per route lanelet ahead")
    speed_scale: float = parameter(0.1, unit="s/m", low=0.0, high=1.0,
                                   description="speed_limit attribute per m/s")
    behind_weight: float = parameter(2.0, unit="-", low=1.0, high=10.0,
                                     description="a map polyline's distance behind the ego counts this many "
                                                 "times when choosing the nearest")
    route_rules: bool = parameter(False, unit="-",
                                  description="stop lines governing a route lanelet carry on_route and "
                                              "route_order too: which of the lights side by side at a junction "
                                              "is the route's")
    route_stop_radius: float = parameter(0.0, unit="m", low=0.0, high=500.0,
                                         description="with route_rules, the route's stop lines ahead are kept up "
                                                     "to this far and take the first map rows; 0 or at most "
                                                     "radius: ranked like every other polyline")


def load_encoder_params(path: str | Path = DEFAULT_CONFIG) -> SceneEncoderParams:
    return load_parameters(SceneEncoderParams, path)


@dataclass(frozen=True)
class AgentHistory:
    """One agent's samples at the encoder's history times (oldest first, the last one now).

    ``states`` is ``(history_steps, 5)``: x, y (m, box centre; the ego's rear axle), heading
    (rad), vx, vy (m/s, map frame); ``valid`` ``(history_steps,)`` says which samples exist
    (an invalid row's values are ignored)."""

    id: int
    object_class: ObjectClass
    length: float  # m
    width: float  # m
    states: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class SceneInput:
    ego: AgentHistory  # its last sample must be valid: the scene is built around it
    agents: Sequence[AgentHistory] = ()
    lights: Mapping[int, LightState] = field(default_factory=dict)  # traffic-light element id -> state
    route_lanelet_ids: Sequence[int] = ()  # in driving order
    goal: Pose2D | None = None  # rear-axle destination; None where there is none (a real log)


@dataclass(frozen=True)
class EncodedScene:
    agents: np.ndarray  # (A, H, len(AGENT_FEATURES)) float32
    agent_mask: np.ndarray  # (A,) bool
    agent_class: np.ndarray  # (A,) int64, ObjectClass values
    agent_is_ego: np.ndarray  # (A,) bool
    agent_ids: np.ndarray  # (A,) int64, -1 where padded
    map_points: np.ndarray  # (M, P, len(POINT_FEATURES)) float32
    map_attributes: np.ndarray  # (M, len(MAP_ATTRIBUTES)) float32
    map_mask: np.ndarray  # (M,) bool
    map_lanelet_id: np.ndarray  # (M,) int64, -1 where padded
    goal: np.ndarray  # (5,) float32: x, y, cos, sin, valid

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@dataclass(frozen=True)
class _MapElements:
    """Every polyline piece of a map, in the map frame, built once per map."""

    points: np.ndarray  # (N, P, 2)
    attributes: np.ndarray  # (N, len(MAP_ATTRIBUTES)) static part
    lanelet_id: np.ndarray  # (N,)
    rule_id: np.ndarray  # (N,), the traffic-light element of a stop line, else -1


def _pieces(line: np.ndarray, length: float, count: int) -> list[np.ndarray]:
    """``line`` cut into pieces of at most ``length`` m, each resampled to ``count`` points."""
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))))
    total = arc[-1]
    if total <= 1e-6:
        return []
    parts = max(1, int(math.ceil(total / length - 1e-9)))
    out = []
    for k in range(parts):
        t = np.linspace(k / parts, (k + 1) / parts, count)
        out.append(at_fractions(line, t))
    return out


def _boundary_kind(boundary_type: str) -> str:
    if boundary_type in ("road_border", "curbstone", "guard_rail", "wall", "fence"):
        return "road_border"
    return "virtual" if boundary_type == "virtual" else "line"


class SceneEncoder:
    def __init__(self, hdmap: HDMap, params: SceneEncoderParams | None = None) -> None:
        self.hdmap = hdmap
        self.params = params or load_encoder_params()
        self._elements = self._build_elements()
        self._route_key: tuple[int, ...] = ()
        self._against: list[int] = []

    # ----------------------------------------------------------------- the map, once

    def _build_elements(self) -> _MapElements:
        p, hdmap = self.params, self.hdmap
        points, attributes, lanelet_ids, rule_ids = [], [], [], []

        def add(line: np.ndarray, lanelet_id: int, rule_id: int = -1, **values: float) -> None:
            for piece in _pieces(np.asarray(line, dtype=float), p.polyline_length, p.points_per_polyline):
                row = np.zeros(len(MAP_ATTRIBUTES))
                for name, value in values.items():
                    row[_A[name]] = value
                points.append(piece)
                attributes.append(row)
                lanelet_ids.append(lanelet_id)
                rule_ids.append(rule_id)

        seen_boundaries: set[int] = set()
        for lanelet in hdmap.lanelet_map.laneletLayer:
            lane = hdmap.lane(int(lanelet.id))
            if lane.subtype == "crosswalk":
                add(lane.centerline, lane.id, kind_crosswalk=1.0, width=lane.width)
                continue
            if not lane.drivable:
                continue
            add(lane.centerline, lane.id, kind_centerline=1.0, width=lane.width,
                speed_limit=lane.speed_limit * p.speed_scale)
            for boundary in (lane.left, lane.right):
                if boundary.id in seen_boundaries:  # shared by neighbours: one polyline
                    continue
                seen_boundaries.add(boundary.id)
                add(boundary.points, lane.id, kind_boundary=1.0, crossable=float(boundary.crossable),
                    **{f"boundary_{_boundary_kind(boundary.type)}": 1.0})
        for rule in hdmap.regulatory_elements():
            kind = ("traffic_light" if isinstance(rule, TrafficLightRule) else
                    "yield" if isinstance(rule, RightOfWayRule) else
                    "all_way_stop" if isinstance(rule, AllWayStopRule) else None)
            if kind is None:
                continue
            for lanelet_id in rule.lanelet_ids:
                if not rule.stops(lanelet_id):
                    continue
                line = rule.stop_line_for(lanelet_id)
                if line is None or len(line) < 2:
                    continue
                add(line, lanelet_id, rule.id if kind == "traffic_light" else -1, kind_stop_line=1.0,
                    **{f"rule_{kind}": 1.0})
        count = p.points_per_polyline
        return _MapElements(np.array(points).reshape(-1, count, 2), np.array(attributes).reshape(-1, len(MAP_ATTRIBUTES)),
                            np.array(lanelet_ids, dtype=np.int64), np.array(rule_ids, dtype=np.int64))

    # ----------------------------------------------------------------- one scene

    def encode(self, scene: SceneInput) -> EncodedScene:
        p = self.params
        ego = scene.ego
        if ego.states.shape != (p.history_steps, 5) or not bool(ego.valid[-1]):
            raise ValueError(f"the ego needs {p.history_steps} samples with the last one valid")
        x0, y0, h0 = (float(v) for v in ego.states[-1, :3])
        if not all(math.isfinite(v) for v in (x0, y0, h0)):
            raise ValueError("the ego's current pose is not finite")
        c, s = math.cos(h0), math.sin(h0)
        rotation = np.array([[c, s], [-s, c]])  # map -> ego frame

        def to_ego(xy: np.ndarray) -> np.ndarray:
            return (xy - (x0, y0)) @ rotation.T

        agents, agent_mask, agent_class, agent_is_ego, agent_ids = self._agents(scene, to_ego, rotation, h0)
        map_points, map_attributes, map_mask, map_ids = self._map(scene, to_ego, rotation, x0, y0)
        goal = np.zeros(5, dtype=np.float32)
        if scene.goal is not None:
            g = (scene.goal.x, scene.goal.y, scene.goal.heading)
            if not all(math.isfinite(v) for v in g):
                raise ValueError("the goal is not finite")
            gx, gy = to_ego(np.array([[g[0], g[1]]]))[0]
            goal[:] = (gx, gy, math.cos(g[2] - h0), math.sin(g[2] - h0), 1.0)
        return EncodedScene(agents, agent_mask, agent_class, agent_is_ego, agent_ids, map_points, map_attributes,
                            map_mask, map_ids, goal)

    def _agents(self, scene: SceneInput, to_ego, rotation: np.ndarray, h0: float):
        p = self.params
        for agent in scene.agents:
            if agent.states.shape != (p.history_steps, 5) or agent.valid.shape != (p.history_steps,):
                raise ValueError(f"agent {agent.id}: expected {p.history_steps} samples")
        present = [a for a in scene.agents if bool(a.valid[-1])]  # those there now
        for agent in present:
            if not (np.all(np.isfinite(agent.states[-1])) and math.isfinite(agent.length)
                    and math.isfinite(agent.width)):
                raise ValueError(f"agent {agent.id}: non-finite state")
        if present:
            now = to_ego(np.array([a.states[-1, :2] for a in present]))
            distance = np.hypot(now[:, 0], now[:, 1])
            ids = np.array([a.id for a in present])
            keep = [k for k in np.lexsort((ids, distance)) if distance[k] <= p.radius][: p.max_agents - 1]
        else:
            keep = []
        rows = [scene.ego] + [present[k] for k in keep]
        n = len(rows)
        states = np.array([a.states for a in rows], dtype=float)  # (n, H, 5)
        valid = np.array([a.valid for a in rows], dtype=bool) & np.all(np.isfinite(states), axis=2)
        states = np.where(valid[..., None], states, 0.0)
        block = np.zeros((n, p.history_steps, len(AGENT_FEATURES)))
        block[..., 0:2] = to_ego(states[..., :2].reshape(-1, 2)).reshape(n, p.history_steps, 2)
        heading = states[..., 2] - h0
        block[..., 2], block[..., 3] = np.cos(heading), np.sin(heading)
        block[..., 4:6] = (states[..., 3:5].reshape(-1, 2) @ rotation.T).reshape(n, p.history_steps, 2)
        block[..., 6] = np.array([a.length for a in rows])[:, None]
        block[..., 7] = np.array([a.width for a in rows])[:, None]
        block[..., 8] = 1.0
        out = np.zeros((p.max_agents, p.history_steps, len(AGENT_FEATURES)), dtype=np.float32)
        out[:n] = np.where(valid[..., None], block, 0.0)
        mask = np.zeros(p.max_agents, dtype=bool)
        mask[:n] = True
        classes = np.zeros(p.max_agents, dtype=np.int64)
        classes[:n] = [int(a.object_class) for a in rows]
        agent_ids = np.full(p.max_agents, -1, dtype=np.int64)
        agent_ids[:n] = [a.id for a in rows]
        is_ego = np.zeros(p.max_agents, dtype=bool)
        is_ego[0] = True
        return out, mask, classes, is_ego, agent_ids

    def _map(self, scene: SceneInput, to_ego, rotation: np.ndarray, x0: float, y0: float):
        p, e = self.params, self._elements
        m = p.max_polylines
        points = np.zeros((m, p.points_per_polyline, len(POINT_FEATURES)), dtype=np.float32)
        attributes = np.zeros((m, len(MAP_ATTRIBUTES)), dtype=np.float32)
        mask = np.zeros(m, dtype=bool)
        ids = np.full(m, -1, dtype=np.int64)
        if len(e.points) == 0:
            return points, attributes, mask, ids
        distance = np.min(np.hypot(e.points[..., 0] - x0, e.points[..., 1] - y0), axis=1)
        within = distance <= p.radius
        route_line = None
        if p.route_rules and p.route_stop_radius > p.radius and scene.route_lanelet_ids:
            route_line = (e.attributes[:, _A["kind_stop_line"]] == 1.0) & np.isin(e.lanelet_id,
                                                                                 scene.route_lanelet_ids)
            within |= route_line & (distance <= p.route_stop_radius)
        near = np.flatnonzero(within)
        # only the polylines within the radius move into the ego frame to be ranked (a 10 Hz path)
        near_local = to_ego(e.points[near].reshape(-1, 2)).reshape(len(near), p.points_per_polyline, 2)
        ahead_x = np.where(near_local[..., 0] < 0.0, p.behind_weight * near_local[..., 0], near_local[..., 0])
        ranking = np.min(np.hypot(ahead_x, near_local[..., 1]), axis=1)
        if route_line is not None:  # the route's lines ahead first, nearest first among them
            first = route_line[near] & (near_local[..., 0] > 0.0).any(axis=1)
            ranking = np.where(first, ranking - 2.0 * p.route_stop_radius, ranking)
        order = np.lexsort((near, ranking))[:m]  # nearest first (behind weighted), ties by index
        chosen = near[order]
        n = len(chosen)
        local = near_local[order]
        against = self._driven_against(tuple(scene.route_lanelet_ids))
        if against:  # their centerlines in the driving direction, as every one-way lane's is
            flip = (e.attributes[chosen, _A["kind_centerline"]] == 1.0) & np.isin(e.lanelet_id[chosen], against)
            local[flip] = local[flip, ::-1]
        step = np.diff(local, axis=1)
        step = np.concatenate((step, step[:, -1:]), axis=1)
        norm = np.maximum(np.linalg.norm(step, axis=2, keepdims=True), 1e-9)
        points[:n] = np.concatenate((local, step / norm), axis=2)
        attributes[:n] = e.attributes[chosen]
        mask[:n] = True
        ids[:n] = e.lanelet_id[chosen]
        order = {lanelet_id: k for k, lanelet_id in enumerate(scene.route_lanelet_ids)}
        here = self._route_index_here(order, distance) if order else 0
        goal_lanelet = scene.route_lanelet_ids[-1] if scene.goal is not None and scene.route_lanelet_ids else None
        for row, element in enumerate(chosen):
            attrs = attributes[row]
            if attrs[_A["kind_centerline"]] and e.lanelet_id[element] in order:
                attrs[_A["on_route"]] = 1.0
                attrs[_A["route_order"]] = (order[int(e.lanelet_id[element])] - here) * p.route_order_scale
                attrs[_A["goal_lanelet"]] = float(int(e.lanelet_id[element]) == goal_lanelet)
            elif p.route_rules and attrs[_A["kind_stop_line"]] and e.lanelet_id[element] in order:
                attrs[_A["on_route"]] = 1.0
                attrs[_A["route_order"]] = (order[int(e.lanelet_id[element])] - here) * p.route_order_scale
            if e.rule_id[element] >= 0:
                state = LightState(scene.lights.get(int(e.rule_id[element]), LightState.UNKNOWN))
                attrs[_A[f"light_{state.name.lower()}"]] = 1.0
        return points, attributes, mask, ids

    def _driven_against(self, route_lanelet_ids: tuple[int, ...]) -> list[int]:
        """The route's two-way lanelets that it drives against their stored direction (cached
        for the last route). Their stored centerline would read as the route running towards the
        ego; the simulated maps the planner learned on are one-way. ``ValueError`` where the
        route has a two-way lanelet and is not connected in any driving direction (which way it
        is driven cannot be told)."""
        if route_lanelet_ids != self._route_key:
            against: list[int] = []
            if any(not self.hdmap.is_one_way(i) for i in route_lanelet_ids):
                try:
                    against = [o.id for o in orient_path(self.hdmap, route_lanelet_ids) if o.inverted]
                except ValueError as error:
                    raise ValueError(f"the route's driving direction through its two-way lanelets: {error}") from None
            self._route_key, self._against = route_lanelet_ids, against
        return self._against

    def _route_index_here(self, order: Mapping[int, int], distance: np.ndarray) -> int:
        """The route index of the route lanelet nearest the ego (its centerline pieces' distance
        ``distance``); 0 where no route lanelet is near."""
        e = self._elements
        centre = e.attributes[:, _A["kind_centerline"]] == 1.0
        on_route = centre & np.isin(e.lanelet_id, list(order))
        if not on_route.any():
            return 0
        nearest = np.flatnonzero(on_route)[int(np.argmin(distance[on_route]))]
        return order[int(e.lanelet_id[nearest])]


@functools.lru_cache(maxsize=4)
def _cached_encoder(hdmap: HDMap, params: SceneEncoderParams) -> SceneEncoder:
    return SceneEncoder(hdmap, params)


def encoder_for(hdmap: HDMap, params: SceneEncoderParams | None = None) -> SceneEncoder:
    """One encoder per map and configuration in a process: the map's polylines are built once."""
    return _cached_encoder(hdmap, params or load_encoder_params())


__all__ = ["AGENT_FEATURES", "AgentHistory", "EncodedScene", "MAP_ATTRIBUTES", "POINT_FEATURES", "SceneEncoder",
           "SceneEncoderParams", "SceneInput", "encoder_for", "load_encoder_params"]
