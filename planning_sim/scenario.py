"""Scenario files: schema, loader and validator.

A scenario is one YAML file. ``load_scenario(path)`` reads it, checks every
field and everything that needs the map (lanelet and regulatory-element ids,
the ego route, agent paths), and returns a frozen :class:`Scenario` whose
poses, paths and tracks are resolved and ready to simulate. Every error is a
:class:`ScenarioError` that starts with the file and names the bad field by
its dotted path, e.g. ``agents[2].behaviour.speed_profile[1].v: expected a
number, got 'fast'``.

Schema (units: m, s, rad, m/s; map frame; ``?`` marks optional fields, with
their default)::

    name: str                      # one word, e.g. the file's stem
    description: str               # one line, shown by `hplan scenario list`
    map: urban                     # a shipped map (planning_common.maps.SHIPPED_MAPS), or
    # map: {file: maps/x.osm, origin?: [49.0, 8.4]}   # .osm relative to this file, origin (lat, lon) in deg
    # map: {data: maps/x.osm, origin?: [..]}   # .osm in the data folder (data_dir()); MissingDataError where absent
    seed?: 0                       # recorded in the summary; nothing in the simulation is random
    duration: 60.0                 # s of simulated time, (0, 3600]
    reference_progress?: null      # m the reference drive made along the route (an imported log: the logged
                                   # ego's); the suite's progress ratio; without it the suite drives the expert
    ego:
      start: POSE                  # rear-axle pose
      velocity?: 0.0               # m/s, initial speed
      goal: POSE                   # rear-axle goal pose; the route is HDMap.plan_route(start, goal)
      goal_tolerance?: 2.0         # m, rear axle within this distance of the goal counts as reached
    traffic_lights?:               # programs; unlisted signals show traffic_light_default
      - id: 5004                   # traffic-light regulatory element
        offset?: 0.0               # s, program position at t = 0 (planning_sim.lights)
        phases: [{state: RED, duration: 15.0}, {state: GREEN, duration: 30.0}]   # cyclic
    traffic_light_default?: GREEN  # RED, RED_YELLOW, YELLOW, GREEN or OFF
    agents?: [AGENT, ...]
    faults?:                       # applied by the simulator node; World.active_faults(t)
      - {at: 10.0, kind: delay, topic: /env/objects, delay: 0.3, until?: 15.0}
    success?:                      # planning_sim.metrics.SuccessCriteria, field for field
      require_goal?: true
      require_no_collision?: true
      require_no_red_light_violation?: true
      max_longitudinal_acceleration?: null   # m/s^2, comfort bounds on |value|; null = not checked
      max_lateral_acceleration?: null
      max_longitudinal_jerk?: null           # m/s^3
      max_lateral_jerk?: null

    POSE: {x: .., y: .., heading: ..}  or  {lanelet: 1003, s?: 0.0}
          (s: m along the lanelet's centerline; the heading is the centerline's there)

    AGENT:
      id: 1                        # >= 0, unique; the ObjectList id
      type: car                    # car, truck, bus, motorcycle, bicycle, pedestrian, static, unknown
      size?: {length?, width?, height?}   # m; missing extents come from the type (DEFAULT_SIZES)
      initial?: POSITION           # scripted / lane_follower only: where on its path it starts
      behaviour: {kind: replay | scripted | lane_follower | pedestrian, ...}

Agent poses are box centres. ``POSITION`` is ``{x, y}`` or ``{lanelet, s}``
(a ``heading`` is allowed and needed only to plan a lane follower's route),
projected onto the agent's path; it must lie within ``INITIAL_TOLERANCE`` of
it. A lane follower's ``initial`` may also carry ``velocity`` (m/s, default 0).
Without ``initial`` an agent starts at the start of its path.

Behaviours
    ``replay``: ``track`` is a list of ``[t, x, y, heading, v]`` rows (s, m,
    m, rad, m/s; t strictly increasing, at least two rows), or the path of a
    CSV file with those five columns (relative to the scenario file; an
    optional header row ``t,x,y,heading,v``; ``#`` comments). The agent is
    absent before its first sample and disappears after its last; between
    samples position, speed and (unwrapped) heading are interpolated linearly.

    ``scripted``: ``path`` is ``{lanelets: [ids]}`` (their centerlines, lane
    changes blended as in ``Corridor``) or ``{points: [[x, y], ...]}`` (a
    polyline); ``speed_profile`` is a list of knots ``{t: s, v: m/s}`` *or*
    ``{s: m, v: m/s}`` (one axis for the whole list, positions strictly
    increasing), interpolated linearly and held beyond the first and last
    knot. A ``t`` profile is time since the agent's trigger (its start delay)
    and is integrated exactly; an ``s`` profile is speed over arc length along
    the path from the path's start (so a profile that is 0 where the agent
    stands keeps it there: a parked car). The agent follows the path exactly
    and disappears at its end.

    ``lane_follower``: an IDM driver (``driver``: ``DriverParams``, e.g.
    ``{v0: 8.3, T: 1.5}``) along ``route``: a list of lanelet ids, or
    ``{goal: POSE}`` planned from its initial position (which then needs a
    heading, i.e. the lanelet form or an explicit heading). See
    ``planning_sim.agents`` for car following, lights and gap acceptance. It
    disappears at the end of its route.

    ``pedestrian``: walks at ``speed`` (m/s, default 1.4) along a straight
    line: across crosswalk ``crosswalk`` (a crosswalk lanelet; along its
    centerline, ``reverse: true`` for the other way) or ``from: [x, y]`` ->
    ``to: [x, y]``. It waits at the start until triggered and disappears when
    it arrives.

    Triggers (``trigger``, scripted, lane_follower and pedestrian):
    ``{time: s}`` (start delay) or ``{ego_within: m, point?: [x, y]}``
    (when the ego's box centre comes within that distance of the point; the
    point defaults to the agent's initial position); ``appear?: false``.
    Until its trigger fires an agent stands at its initial position (speed 0),
    or, with ``appear: true``, is absent and appears when triggered. Once
    triggered, a lane follower starts at its initial velocity. Without a
    trigger an agent starts at t = 0.

Faults
    ``kind`` is one of ``FAULT_KINDS``; ``delay`` needs ``topic`` (one of
    ``DELAYABLE_TOPICS``) and ``delay`` (s > 0), the others take neither. A
    fault is active from ``at`` (inclusive) to ``until`` (exclusive; forever
    when omitted). ``can_bad_crc`` and ``can_repeated_counter`` corrupt the
    command frames on their way to the vehicle (at the simulator's end of the
    bus, on either engine): one bit of each frame flipped, or each frame
    replaced by the last one before the fault (a sender stuck on it: its
    counter repeats, its CRC is good).
"""

from __future__ import annotations

import csv
import functools
import math
import os
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any, Iterable, Mapping, Union

import numpy as np
import yaml

from planning_common.geometry import cumulative_arc_length, interpolate_polyline, project_point
from planning_common.interfaces import T
from planning_common.maps import DEFAULT_ORIGIN, SHIPPED_MAPS, HDMap, RouteError, TrafficLightRule
from planning_common.params import ParameterError, from_mapping, parameter
from planning_common.scene import LightState, ObjectClass, Pose2D
from planning_common.vehicle import load_vehicle
from planning_sim.lights import LightProgram, Phase
from planning_sim.metrics import SuccessCriteria

#: Folder of the shipped scenarios.
SCENARIOS_DIR = Path(__file__).resolve().parent / "scenarios"
#: Where real data (maps, recordings) lives when HPLAN_DATA_DIR does not say: ``../shared/data`` beside the
#: project. It is never shipped; scenarios that use it cannot be loaded without it.
DEFAULT_DATA_DIR = Path(__file__).resolve().parents[2] / "shared" / "data"

#: Longest scenario accepted (s of simulated time).
MAX_DURATION = 3600.0

#: How far (m) an agent's initial position may lie from its path.
INITIAL_TOLERANCE = 2.0

#: Fault kinds the simulator node applies.
FAULT_KINDS: tuple[str, ...] = ("stop_ego_state", "nan_objects", "empty_route", "stop_traffic_lights", "delay",
                                "can_bad_crc", "can_repeated_counter")

#: Topics the simulator publishes and so can delay.
DELAYABLE_TOPICS: tuple[str, ...] = (T.EGO_STATE.value, T.OBJECTS.value, T.TRAFFIC_LIGHTS.value, T.ROUTE.value)

_LIGHT_STATES = {s.name: s for s in (LightState.RED, LightState.RED_YELLOW, LightState.YELLOW, LightState.GREEN,
                                     LightState.OFF)}

#: Agent ``type`` names and the object class each reports.
AGENT_TYPES: dict[str, ObjectClass] = {c.name.lower(): c for c in ObjectClass}


class ScenarioError(ParameterError):
    """A scenario file that cannot be simulated; the message names the file and the field."""


class MissingDataError(ScenarioError):
    """A scenario that needs a file of the data folder (``map: {data: ...}``) where it is absent: a
    suite or test skips it with this message rather than failing."""


def data_dir() -> Path:
    """The real-data folder: ``$HPLAN_DATA_DIR``, else ``../shared/data`` beside the project."""
    configured = os.environ.get("HPLAN_DATA_DIR")
    return Path(configured).expanduser().resolve() if configured else DEFAULT_DATA_DIR


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class MapSpec:
    """A shipped map by name, or an .osm file with its projection origin."""

    name: str | None  # one of SHIPPED_MAPS, or None for a file
    path: Path | None  # absolute path of the .osm file, or None for a shipped map
    origin: tuple[float, float] = DEFAULT_ORIGIN  # (lat, lon) in degrees

    @property
    def label(self) -> str:
        return self.name if self.name is not None else str(self.path)


@dataclass(frozen=True)
class Size:
    length: float  # m
    width: float  # m
    height: float  # m


#: Box extents of each object class when a scenario gives none (m).
DEFAULT_SIZES: dict[ObjectClass, Size] = {
    ObjectClass.UNKNOWN: Size(1.0, 1.0, 1.0),
    ObjectClass.CAR: Size(4.5, 1.8, 1.5),
    ObjectClass.TRUCK: Size(10.0, 2.5, 3.5),
    ObjectClass.BUS: Size(12.0, 2.55, 3.2),
    ObjectClass.MOTORCYCLE: Size(2.2, 0.8, 1.5),
    ObjectClass.BICYCLE: Size(1.8, 0.6, 1.7),
    ObjectClass.PEDESTRIAN: Size(0.5, 0.5, 1.75),
    ObjectClass.STATIC: Size(1.0, 1.0, 1.0),
}


@dataclass(frozen=True)
class EgoSpec:
    start: Pose2D  # rear-axle pose
    velocity: float  # m/s
    goal: Pose2D  # rear-axle pose
    goal_tolerance: float  # m


@dataclass(frozen=True)
class Trigger:
    """When an agent starts: at ``time`` (s), or when the ego's box centre comes within
    ``ego_within`` (m) of ``point``; ``appear``: absent until then."""

    time: float | None = None
    ego_within: float | None = None
    point: tuple[float, float] | None = None  # m; set whenever ego_within is
    appear: bool = False


@dataclass(frozen=True)
class TrackSample:
    t: float  # s
    x: float  # m, box centre
    y: float  # m
    heading: float  # rad
    v: float  # m/s


@dataclass(frozen=True)
class ReplayBehaviour:
    samples: tuple[TrackSample, ...]  # by strictly increasing t


class ProfileAxis(str, Enum):
    TIME = "t"  # knots at s since the trigger
    DISTANCE = "s"  # knots at m of arc length along the path


@dataclass(frozen=True)
class SpeedKnot:
    at: float  # s or m, by the profile's axis
    v: float  # m/s


@dataclass(frozen=True)
class ScriptedBehaviour:
    lanelet_ids: tuple[int, ...] | None  # path along these lanelets, or
    points: tuple[tuple[float, float], ...] | None  # along this polyline (m)
    axis: ProfileAxis
    profile: tuple[SpeedKnot, ...]
    start_s: float  # m along the path
    trigger: Trigger | None


@dataclass(frozen=True)
class DriverParams:
    """The lane follower's Intelligent Driver Model and junction behaviour."""

    v0: float | None = parameter(None, unit="m/s", low=0.0, high=60.0,
                                 description="desired speed; null: the speed limit of the lanelet it is on")
    T: float = parameter(1.5, unit="s", low=0.1, high=10.0, description="desired time headway")
    s0: float = parameter(2.0, unit="m", low=0.0, high=20.0, description="gap kept at standstill")
    a: float = parameter(1.5, unit="m/s^2", low=0.1, high=5.0, description="maximum acceleration")
    b: float = parameter(2.0, unit="m/s^2", low=0.1, high=9.0, description="comfortable deceleration")
    delta: float = parameter(4.0, unit="-", low=1.0, high=10.0, description="acceleration exponent")
    critical_gap: float = parameter(4.0, unit="s", low=0.5, high=20.0,
                                    description="smallest time gap to right-of-way traffic it accepts")
    max_deceleration: float = parameter(6.0, unit="m/s^2", low=0.5, high=10.0,
                                        description="hardest braking (also: stops at red only if this suffices)")
    lateral_acceleration: float = parameter(2.0, unit="m/s^2", low=0.5, high=9.0,
                                            description="curve speed: v <= sqrt(lateral_acceleration / |curvature|)")


@dataclass(frozen=True)
class LaneFollowerBehaviour:
    lanelet_ids: tuple[int, ...]  # the route, resolved
    start_s: float  # m along the route's reference line
    velocity: float  # m/s once triggered
    driver: DriverParams
    trigger: Trigger | None


@dataclass(frozen=True)
class PedestrianBehaviour:
    start: tuple[float, float]  # m
    end: tuple[float, float]  # m
    speed: float  # m/s
    crosswalk_id: int | None
    trigger: Trigger | None


Behaviour = Union[ReplayBehaviour, ScriptedBehaviour, LaneFollowerBehaviour, PedestrianBehaviour]


@dataclass(frozen=True)
class AgentSpec:
    id: int
    type: str  # an AGENT_TYPES key
    object_class: ObjectClass
    size: Size
    behaviour: Behaviour


@dataclass(frozen=True)
class Fault:
    """One fault the simulator node applies while ``at <= t < until`` (s)."""

    at: float  # s
    kind: str  # one of FAULT_KINDS
    topic: str | None = None  # delay only: a DELAYABLE_TOPICS name
    delay: float | None = None  # delay only: s
    until: float | None = None  # s; None: to the end of the run

    def active(self, time: float) -> bool:
        return self.at <= time and (self.until is None or time < self.until)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    map: MapSpec
    seed: int
    duration: float  # s
    ego: EgoSpec
    traffic_lights: tuple[LightProgram, ...] = ()
    traffic_light_default: LightState = LightState.GREEN
    agents: tuple[AgentSpec, ...] = ()
    faults: tuple[Fault, ...] = ()
    success: SuccessCriteria = field(default_factory=SuccessCriteria)
    source: Path | None = None  # the file it was loaded from
    reference_progress: float | None = None  # m along the route of the reference drive (the logged ego's)


# --------------------------------------------------------------------------- maps and shipped files


@functools.lru_cache(maxsize=8)
def _cached_map(name: str | None, path: Path | None, origin: tuple[float, float]) -> HDMap:
    return HDMap.load_shipped(name) if name is not None else HDMap.load(path, origin)


def load_map(spec: MapSpec) -> HDMap:
    """The map of a scenario. Maps are cached per process: an ``HDMap`` is never
    changed after loading (it only memoises lanes), so worlds can share one."""
    return _cached_map(spec.name, spec.path, spec.origin)


def shipped_scenarios() -> tuple[str, ...]:
    """Names of the shipped scenarios, sorted."""
    return tuple(sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml")))


def shipped_scenario_path(name: str) -> Path:
    path = SCENARIOS_DIR / f"{name}.yaml"
    if not path.is_file():
        raise KeyError(f"no shipped scenario {name!r}; shipped: {', '.join(shipped_scenarios())}")
    return path


def load_shipped_scenario(name: str) -> Scenario:
    return load_scenario(shipped_scenario_path(name))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; raises ScenarioError (message starts with the path)."""
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    try:
        document = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ScenarioError(f"{path}: not valid YAML: {error}") from None
    try:
        scenario = parse_scenario(document, base_dir=path.resolve().parent)
    except ScenarioError as error:
        raise type(error)(f"{path}: {error}") from None
    return replace(scenario, source=path.resolve())


# --------------------------------------------------------------------------- reading YAML values


def _shown(raw: Any) -> str:
    if raw is None:
        return "nothing (null)"
    text = repr(raw)
    return text if len(text) <= 60 else text[:57] + "..."


class _Value:
    """A YAML value with its dotted path; the accessors raise ScenarioError naming the path."""

    __slots__ = ("raw", "path")

    def __init__(self, raw: Any, path: str) -> None:
        self.raw = raw
        self.path = path

    def error(self, message: str) -> ScenarioError:
        return ScenarioError(f"{self.path or 'scenario'}: {message}")

    def key(self, name: str) -> _Value:
        raw = self.raw.get(name) if isinstance(self.raw, Mapping) else None
        return _Value(raw, f"{self.path}.{name}" if self.path else name)

    def fields(self, required: Iterable[str] = (), optional: Iterable[str] = ()) -> dict[str, _Value]:
        """The present fields of a mapping; unknown keys and missing required ones are errors."""
        required, optional = tuple(required), tuple(optional)
        if not isinstance(self.raw, Mapping):
            raise self.error(f"expected a mapping, got {_shown(self.raw)}")
        known = required + optional
        for name in self.raw:
            if name not in known:
                raise _Value(None, f"{self.path}.{name}" if self.path else str(name)).error(
                    f"unknown field; known here: {', '.join(known)}")
        for name in required:
            if name not in self.raw:
                raise self.key(name).error("required field is missing")
        return {name: self.key(name) for name in known if name in self.raw}

    def items(self, *, non_empty: bool = False) -> list[_Value]:
        if not isinstance(self.raw, list):
            raise self.error(f"expected a list, got {_shown(self.raw)}")
        if non_empty and not self.raw:
            raise self.error("expected at least one entry")
        return [_Value(v, f"{self.path}[{i}]") for i, v in enumerate(self.raw)]

    def number(self, *, low: float | None = None, high: float | None = None, positive: bool = False) -> float:
        if isinstance(self.raw, bool) or not isinstance(self.raw, (int, float)):
            raise self.error(f"expected a number, got {_shown(self.raw)}")
        value = float(self.raw)
        if not math.isfinite(value):
            raise self.error(f"must be finite, got {value}")
        if positive and value <= 0.0:
            raise self.error(f"must be positive, got {value:g}")
        if (low is not None and value < low) or (high is not None and value > high):
            raise self.error(f"{value:g} is outside [{'-inf' if low is None else f'{low:g}'}, "
                             f"{'inf' if high is None else f'{high:g}'}]")
        return value

    def integer(self, *, low: int | None = None) -> int:
        if isinstance(self.raw, bool) or not isinstance(self.raw, int):
            raise self.error(f"expected an integer, got {_shown(self.raw)}")
        if low is not None and self.raw < low:
            raise self.error(f"must be at least {low}, got {self.raw}")
        return int(self.raw)

    def text(self) -> str:
        if not isinstance(self.raw, str) or not self.raw.strip():
            raise self.error(f"expected a non-empty string, got {_shown(self.raw)}")
        return self.raw

    def flag(self) -> bool:
        if not isinstance(self.raw, bool):
            raise self.error(f"expected true or false, got {_shown(self.raw)}")
        return self.raw

    def choice(self, options: Mapping[str, Any]) -> Any:
        if not isinstance(self.raw, str) or self.raw not in options:
            raise self.error(f"expected one of {', '.join(options)}, got {_shown(self.raw)}")
        return options[self.raw]

    def point(self) -> tuple[float, float]:
        entries = self.items()
        if len(entries) != 2:
            raise self.error(f"expected [x, y], got {_shown(self.raw)}")
        return entries[0].number(), entries[1].number()

    def parameters(self, cls: type) -> Any:
        """A ``planning_common.params`` dataclass, with its ranges and defaults."""
        try:
            return from_mapping(cls, self.raw if self.raw is not None else {}, prefix=f"{self.path}.")
        except ParameterError as error:
            raise ScenarioError(str(error)) from None


# --------------------------------------------------------------------------- the document


class _Context:
    """What the field readers share: the map and the scenario's folder."""

    def __init__(self, hdmap: HDMap, base_dir: Path) -> None:
        self.hdmap = hdmap
        self.base_dir = base_dir
        self.lanelet_ids = frozenset(hdmap.lanelet_ids())

    def lanelet(self, value: _Value) -> int:
        lanelet_id = value.integer()
        if lanelet_id not in self.lanelet_ids:
            raise value.error(f"no lanelet {lanelet_id} in map {self.hdmap.map_id!r}")
        return lanelet_id


def parse_scenario(document: Any, *, base_dir: Path) -> Scenario:
    """Validate a loaded YAML document (see the module docstring); relative paths are
    resolved against ``base_dir``. Raises ScenarioError naming the field."""
    root = _Value(document, "")
    f = root.fields(required=("name", "description", "map", "duration", "ego"),
                    optional=("seed", "traffic_lights", "traffic_light_default", "agents", "faults", "success",
                              "reference_progress"))
    # In the order of the file, so the first error reported is the first one in it.
    name, description = f["name"].text(), f["description"].text()
    map_spec = _map_spec(f["map"], base_dir)
    try:
        hdmap = load_map(map_spec)
    except (OSError, ValueError) as error:
        raise f["map"].error(f"cannot load the map: {error}") from None
    context = _Context(hdmap, base_dir)
    seed = f["seed"].integer(low=0) if "seed" in f else 0
    duration = f["duration"].number(positive=True, high=MAX_DURATION)
    ego = _ego(f["ego"], context)
    agents = tuple(_agent(v, context) for v in f["agents"].items()) if "agents" in f else ()
    _check_unique((a.id for a in agents), f["agents"] if agents else None, "agent id")
    lights = tuple(_light_program(v, context) for v in f["traffic_lights"].items()) if "traffic_lights" in f else ()
    _check_unique((p.regulatory_element_id for p in lights), f.get("traffic_lights"), "program for traffic light")
    return Scenario(
        name=name,
        description=description,
        map=map_spec,
        seed=seed,
        duration=duration,
        ego=ego,
        traffic_lights=lights,
        traffic_light_default=f["traffic_light_default"].choice(_LIGHT_STATES) if "traffic_light_default" in f
        else LightState.GREEN,
        agents=agents,
        faults=tuple(_fault(v) for v in f["faults"].items()) if "faults" in f else (),
        success=f["success"].parameters(SuccessCriteria) if "success" in f else SuccessCriteria(),
        reference_progress=(f["reference_progress"].number(low=0.0, high=1e6) if "reference_progress" in f
                            and f["reference_progress"].raw is not None else None),
    )


def _check_unique(values: Iterable[int], container: _Value | None, what: str) -> None:
    seen: dict[int, int] = {}
    for index, value in enumerate(values):
        if value in seen:
            raise ScenarioError(f"{container.path}[{index}]: duplicate {what} {value} (also at "
                                f"{container.path}[{seen[value]}])")
        seen[value] = index


def _map_spec(value: _Value, base_dir: Path) -> MapSpec:
    if isinstance(value.raw, str):
        if value.raw not in SHIPPED_MAPS:
            raise value.error(f"no shipped map {value.raw!r}; shipped: {', '.join(SHIPPED_MAPS)} "
                              "(or give {file: ..., origin: [lat, lon]})")
        return MapSpec(value.raw, None)
    f = value.fields(optional=("file", "data", "origin"))
    if ("file" in f) == ("data" in f):
        raise value.error("expected a shipped map name, {file: ...} or {data: ...}")
    if "file" in f:
        path = (base_dir / f["file"].text()).resolve()
        if not path.is_file():
            raise f["file"].error(f"no map file at {path}")
    else:
        path = (data_dir() / f["data"].text()).resolve()
        if not path.is_file():
            error = f["data"].error(f"no map file at {path}: the data folder (HPLAN_DATA_DIR, default "
                                    f"{DEFAULT_DATA_DIR}) is absent or lacks it")
            raise MissingDataError(str(error)) from None
    origin = DEFAULT_ORIGIN
    if "origin" in f:
        lat, lon = f["origin"].point()
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise f["origin"].error(f"expected [lat, lon] in degrees, got {f['origin'].raw}")
        origin = (lat, lon)
    return MapSpec(None, path, origin)


# --------------------------------------------------------------------------- poses and positions

_POSE_KEYS = ("x", "y", "heading", "lanelet", "s")


def _lane_pose(context: _Context, lanelet_value: _Value, s_value: _Value | None) -> Pose2D:
    lane = context.hdmap.lane(context.lanelet(lanelet_value))
    s = s_value.number(low=0.0, high=lane.length) if s_value is not None else 0.0
    cum = cumulative_arc_length(lane.centerline)
    k = int(np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(cum) - 2))
    dx, dy = lane.centerline[k + 1] - lane.centerline[k]
    x, y = interpolate_polyline(lane.centerline, s)
    return Pose2D(float(x), float(y), math.atan2(dy, dx))


def _pose(value: _Value, f: Mapping[str, _Value], context: _Context, *, need_heading: bool) -> Pose2D:
    """A pose from the fields of a POSE / POSITION mapping (heading NaN when not needed and not given)."""
    if "lanelet" in f:
        mixed = [k for k in ("x", "y", "heading") if k in f]
        if mixed:
            raise value.error(f"give either x/y/heading or lanelet/s, not both (found {', '.join(mixed)})")
        return _lane_pose(context, f["lanelet"], f.get("s"))
    if "s" in f:
        raise f["s"].error("s needs a lanelet")
    for name in ("x", "y") + (("heading",) if need_heading else ()):
        if name not in f:
            raise value.key(name).error("required field is missing (or give lanelet and s)")
    heading = f["heading"].number() if "heading" in f else math.nan
    return Pose2D(f["x"].number(), f["y"].number(), heading)


def _ego(value: _Value, context: _Context) -> EgoSpec:
    f = value.fields(required=("start", "goal"), optional=("velocity", "goal_tolerance"))
    start = _pose(f["start"], f["start"].fields(optional=_POSE_KEYS), context, need_heading=True)
    goal = _pose(f["goal"], f["goal"].fields(optional=_POSE_KEYS), context, need_heading=True)
    top_speed = load_vehicle().limits.simulator.velocity[1]
    velocity = f["velocity"].number(low=0.0, high=top_speed) if "velocity" in f else 0.0
    tolerance = f["goal_tolerance"].number(positive=True, high=100.0) if "goal_tolerance" in f else 2.0
    # Planning the route from the start to itself checks the start alone, so an error
    # about either pose is reported at the field it is about.
    for pose_value, start_pose, goal_pose in ((f["start"], start, start), (f["goal"], start, goal)):
        try:
            context.hdmap.plan_route(start_pose, goal_pose)
        except RouteError as error:
            raise pose_value.error(str(error)) from None
    return EgoSpec(start, velocity, goal, tolerance)


# --------------------------------------------------------------------------- agents


def _agent(value: _Value, context: _Context) -> AgentSpec:
    f = value.fields(required=("id", "type", "behaviour"), optional=("size", "initial"))
    agent_id = f["id"].integer(low=0)
    object_class = f["type"].choice(AGENT_TYPES)
    return AgentSpec(agent_id, f["type"].raw, object_class, _size(f.get("size"), object_class),
                     _behaviour(f["behaviour"], f.get("initial"), context))


def _size(value: _Value | None, object_class: ObjectClass) -> Size:
    default = DEFAULT_SIZES[object_class]
    if value is None:
        return default
    f = value.fields(optional=("length", "width", "height"))
    extents = {name: f[name].number(positive=True, high=50.0) if name in f else getattr(default, name)
               for name in ("length", "width", "height")}
    return Size(**extents)


def _behaviour(value: _Value, initial: _Value | None, context: _Context) -> Behaviour:
    kinds = {"replay": _replay, "scripted": _scripted, "lane_follower": _lane_follower, "pedestrian": _pedestrian}
    if not isinstance(value.raw, Mapping):
        raise value.error(f"expected a mapping, got {_shown(value.raw)}")
    if "kind" not in value.raw:
        raise value.key("kind").error(f"required field is missing; one of {', '.join(kinds)}")
    kind = value.key("kind").choice(kinds)
    if kind in (_replay, _pedestrian) and initial is not None:
        raise initial.error(f"a {value.raw['kind']} agent starts at the start of its "
                            f"{'track' if kind is _replay else 'walk'}; remove initial")
    return kind(value, initial, context)


def _trigger(value: _Value | None) -> Trigger | None:
    if value is None:
        return None
    f = value.fields(optional=("time", "ego_within", "point", "appear"))
    appear = f["appear"].flag() if "appear" in f else False
    if ("time" in f) == ("ego_within" in f):
        raise value.error("give exactly one of time (s) or ego_within (m)")
    if "time" in f:
        if "point" in f:
            raise f["point"].error("point goes with ego_within, not with time")
        return Trigger(time=f["time"].number(low=0.0), appear=appear)
    point = f["point"].point() if "point" in f else None
    return Trigger(ego_within=f["ego_within"].number(positive=True), point=point, appear=appear)


def _on_path(initial: _Value | None, reference: np.ndarray, context: _Context, *, allowed: tuple[str, ...],
             need_heading: bool = False) -> tuple[float, dict[str, _Value], Pose2D | None]:
    """Arc length (m) of the initial position on a path, the initial fields, and the initial pose."""
    if initial is None:
        return 0.0, {}, None
    f = initial.fields(optional=_POSE_KEYS + allowed)
    pose = _pose(initial, {k: v for k, v in f.items() if k in _POSE_KEYS}, context, need_heading=need_heading)
    projection = project_point((pose.x, pose.y), reference)
    length = float(cumulative_arc_length(reference)[-1])
    if abs(projection.lateral) > INITIAL_TOLERANCE or not -INITIAL_TOLERANCE <= projection.s <= length:
        raise initial.error(f"({pose.x:.1f}, {pose.y:.1f}) is not on the agent's path: {abs(projection.lateral):.1f} m "
                            f"beside it at {projection.s:.1f} m of {length:.1f} m (at most {INITIAL_TOLERANCE} m)")
    return float(np.clip(projection.s, 0.0, length)), f, pose


def _lanelet_path(value: _Value, context: _Context) -> tuple[tuple[int, ...], np.ndarray]:
    ids = tuple(context.lanelet(v) for v in value.items(non_empty=True))
    try:
        corridor = context.hdmap.corridor(ids)
    except ValueError as error:
        raise value.error(str(error)) from None
    return ids, corridor.reference


def _replay(value: _Value, initial: _Value | None, context: _Context) -> ReplayBehaviour:
    f = value.fields(required=("kind", "track"))
    track = f["track"]
    if isinstance(track.raw, str):
        rows = _csv_rows(track, context.base_dir / track.raw)
    else:
        rows = []
        for row in track.items():
            entries = row.items()
            if len(entries) != 5:
                raise row.error(f"expected [t, x, y, heading, v], got {_shown(row.raw)}")
            rows.append((row, tuple(e.number() for e in entries)))
    if len(rows) < 2:
        raise track.error(f"a track needs at least two samples, got {len(rows)}")
    samples = []
    for (where, (t, x, y, heading, v)), previous in zip(rows, [None] + rows[:-1]):
        if previous is not None and t <= previous[1][0]:
            raise where.error(f"t = {t:g} s does not follow {previous[1][0]:g} s (must increase)")
        if t < 0.0 or v < 0.0:
            raise where.error("t and v must not be negative")
        samples.append(TrackSample(t, x, y, heading, v))
    return ReplayBehaviour(tuple(samples))


def _csv_rows(value: _Value, path: Path) -> list[tuple[_Value, tuple[float, ...]]]:
    if not path.is_file():
        raise value.error(f"no track file at {path}")
    rows = []
    with path.open(newline="") as stream:
        for number, cells in enumerate(csv.reader(stream), start=1):
            cells = [c.strip() for c in cells]
            if not cells or not any(cells) or cells[0].startswith("#"):
                continue
            where = _Value(cells, f"{value.path} ({path.name} line {number})")
            if not rows and cells == ["t", "x", "y", "heading", "v"]:
                continue
            try:
                numbers = tuple(float(c) for c in cells)
            except ValueError:
                raise where.error(f"expected five numbers t,x,y,heading,v, got {','.join(cells)}") from None
            if len(numbers) != 5 or not all(math.isfinite(n) for n in numbers):
                raise where.error(f"expected five finite numbers t,x,y,heading,v, got {','.join(cells)}")
            rows.append((where, numbers))
    return rows


def _scripted(value: _Value, initial: _Value | None, context: _Context) -> ScriptedBehaviour:
    f = value.fields(required=("kind", "path", "speed_profile"), optional=("trigger",))
    path = f["path"].fields(optional=("lanelets", "points"))
    if len(path) != 1:
        raise f["path"].error("give exactly one of lanelets (ids) or points ([[x, y], ...])")
    lanelet_ids, points = None, None
    if "lanelets" in path:
        lanelet_ids, reference = _lanelet_path(path["lanelets"], context)
    else:
        points = tuple(p.point() for p in path["points"].items())
        reference = np.array(points, dtype=np.float64).reshape(-1, 2)
        if len(points) < 2 or cumulative_arc_length(reference)[-1] <= 0.0:
            raise path["points"].error("a path needs at least two distinct points")
    start_s, _, _ = _on_path(initial, reference, context, allowed=())
    axis, knots = _speed_profile(f["speed_profile"])
    return ScriptedBehaviour(lanelet_ids, points, axis, knots, start_s, _trigger(f.get("trigger")))


def _speed_profile(value: _Value) -> tuple[ProfileAxis, tuple[SpeedKnot, ...]]:
    axis: ProfileAxis | None = None
    knots: list[SpeedKnot] = []
    for knot in value.items(non_empty=True):
        if isinstance(knot.raw, Mapping) and ("t" in knot.raw) == ("s" in knot.raw):
            raise knot.error("expected {t: s, v: m/s} or {s: m, v: m/s}")
        this_axis = ProfileAxis.TIME if isinstance(knot.raw, Mapping) and "t" in knot.raw else ProfileAxis.DISTANCE
        f = knot.fields(required=(this_axis.value, "v"))
        if axis is not None and this_axis != axis:
            raise knot.error(f"every knot of a profile uses one axis; this one has {this_axis.value}, "
                             f"the first has {axis.value}")
        axis = this_axis
        at = f[axis.value].number(low=0.0)
        if knots and at <= knots[-1].at:
            raise f[axis.value].error(f"{at:g} does not follow {knots[-1].at:g} (must increase)")
        knots.append(SpeedKnot(at, f["v"].number(low=0.0, high=60.0)))
    return axis, tuple(knots)


def _lane_follower(value: _Value, initial: _Value | None, context: _Context) -> LaneFollowerBehaviour:
    f = value.fields(required=("kind", "route"), optional=("driver", "trigger"))
    driver = f["driver"].parameters(DriverParams) if "driver" in f else DriverParams()
    route = f["route"]
    if isinstance(route.raw, Mapping):
        goal_fields = route.fields(required=("goal",))
        if initial is None:
            raise route.error("a route given by its goal is planned from the agent's initial position; add initial")
        start = _pose(initial, {k: v for k, v in initial.fields(optional=_POSE_KEYS + ("velocity",)).items()
                                if k in _POSE_KEYS}, context, need_heading=True)
        goal = _pose(goal_fields["goal"], goal_fields["goal"].fields(optional=_POSE_KEYS), context, need_heading=True)
        try:
            plan = context.hdmap.plan_route(start, goal)
        except RouteError as error:
            raise goal_fields["goal"].error(str(error)) from None
        lanelet_ids = plan.lanelet_ids
        reference = context.hdmap.corridor(lanelet_ids).reference
    else:
        lanelet_ids, reference = _lanelet_path(route, context)
    start_s, initial_fields, _ = _on_path(initial, reference, context, allowed=("velocity",))
    velocity = initial_fields["velocity"].number(low=0.0, high=60.0) if "velocity" in initial_fields else 0.0
    return LaneFollowerBehaviour(lanelet_ids, start_s, velocity, driver, _trigger(f.get("trigger")))


def _pedestrian(value: _Value, initial: _Value | None, context: _Context) -> PedestrianBehaviour:
    f = value.fields(required=("kind",), optional=("crosswalk", "reverse", "from", "to", "speed", "trigger"))
    speed = f["speed"].number(positive=True, high=10.0) if "speed" in f else 1.4
    crosswalk_id = None
    if "crosswalk" in f:
        if "from" in f or "to" in f:
            raise value.error("give either crosswalk or from/to, not both")
        crosswalk_id = context.lanelet(f["crosswalk"])
        lane = context.hdmap.lane(crosswalk_id)
        if lane.subtype != "crosswalk":
            raise f["crosswalk"].error(f"lanelet {crosswalk_id} is a {lane.subtype or 'untyped'} lanelet, "
                                       "not a crosswalk")
        start, end = (tuple(map(float, lane.centerline[0])), tuple(map(float, lane.centerline[-1])))
        if "reverse" in f and f["reverse"].flag():
            start, end = end, start
    else:
        if "reverse" in f:
            raise f["reverse"].error("reverse goes with crosswalk; swap from and to instead")
        for name in ("from", "to"):
            if name not in f:
                raise value.key(name).error("required field is missing (or give crosswalk)")
        start, end = f["from"].point(), f["to"].point()
        if start == end:
            raise f["to"].error("the walk needs two distinct points")
    return PedestrianBehaviour(start, end, speed, crosswalk_id, _trigger(f.get("trigger")))


# --------------------------------------------------------------------------- lights and faults


def _light_program(value: _Value, context: _Context) -> LightProgram:
    f = value.fields(required=("id", "phases"), optional=("offset",))
    rule_id = f["id"].integer()
    try:
        rule = context.hdmap.regulatory_element(rule_id)
    except KeyError:
        raise f["id"].error(f"no regulatory element {rule_id} in map {context.hdmap.map_id!r}") from None
    if not isinstance(rule, TrafficLightRule):
        raise f["id"].error(f"regulatory element {rule_id} is a {rule.subtype}, not a traffic light")
    phases = []
    for phase in f["phases"].items(non_empty=True):
        pf = phase.fields(required=("state", "duration"))
        phases.append(Phase(pf["state"].choice(_LIGHT_STATES), pf["duration"].number(positive=True)))
    offset = f["offset"].number() if "offset" in f else 0.0
    return LightProgram(rule_id, tuple(phases), offset)


def _fault(value: _Value) -> Fault:
    f = value.fields(required=("at", "kind"), optional=("topic", "delay", "until"))
    at = f["at"].number(low=0.0)
    kind = f["kind"].choice({k: k for k in FAULT_KINDS})
    until = f["until"].number() if "until" in f else None
    if until is not None and until <= at:
        raise f["until"].error(f"must be after at = {at:g} s, got {until:g}")
    if kind == "delay":
        for name in ("topic", "delay"):
            if name not in f:
                raise value.key(name).error("required field is missing (a delay fault needs topic and delay)")
        topic = f["topic"].choice({t: t for t in DELAYABLE_TOPICS})
        return Fault(at, kind, topic, f["delay"].number(positive=True, high=60.0), until)
    for name in ("topic", "delay"):
        if name in f:
            raise f[name].error(f"only a delay fault takes {name}")
    return Fault(at, kind, None, None, until)


__all__ = [
    "AGENT_TYPES", "AgentSpec", "Behaviour", "DEFAULT_SIZES", "DELAYABLE_TOPICS", "DriverParams", "EgoSpec",
    "DEFAULT_DATA_DIR", "FAULT_KINDS", "Fault", "INITIAL_TOLERANCE", "LaneFollowerBehaviour", "MapSpec",
    "MissingDataError", "PedestrianBehaviour",
    "ProfileAxis", "ReplayBehaviour", "SCENARIOS_DIR", "Scenario", "ScenarioError", "ScriptedBehaviour", "Size",
    "SpeedKnot", "TrackSample", "Trigger", "data_dir", "load_map", "load_scenario", "load_shipped_scenario", "parse_scenario",
    "shipped_scenario_path", "shipped_scenarios",
]
