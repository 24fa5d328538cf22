"""Replay through the stack: a recorded environment model fed, in lock-step, into a stack's nodes.

``hplan replay-stack BAG [--stack NAME] [--out DIR] [--engine ros|inprocess]`` re-runs a drive after a
change to the model or a parameter: the ``/env/*`` messages of a rosbag2 recording (the simulator's, or
a real log written by ``hplan data to-bag``) reach the nodes at their recorded times, the simulator's
lock-step book-keeping waits for every node's answer before time moves on (``planning_sim.node``: the
replay *is* the simulator with a :class:`ReplayWorld` in place of the simulated world), and the stack's
outputs are recorded beside the inputs in a new bag. It is open loop: the recorded ego moves as
recorded, whatever the stack commands (its commands are recorded, not applied).

The report compares the replayed switch decisions with the recording's own, cycle by cycle (by stamp),
and gives each node's cycle times. A bag that cannot be read (damaged, no ego states, no map named) is
a :class:`ReplayError` naming the file, before any node is started.
"""

from __future__ import annotations

import bisect
import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from planning_common.interfaces import T
from planning_common.maps import DEFAULT_ORIGIN, SHIPPED_MAPS
from planning_common.recording import MAP_KEY, BagError, BagReader, deserialize, read_map_note
from planning_common.ros.conversions import (ego_state_from_msg, object_list_from_msg, route_from_msg,
                                             time_to_nanoseconds, traffic_lights_from_msg)
from planning_common.scene import EgoState, ObjectList, Route, TrafficLightStates
from planning_sim.scenario import MapSpec
from planning_sim.stacks import Stack

NS = 1_000_000_000
#: The simulator's step (ns): recorded inputs are published on this grid.
STEP_NS = 20_000_000
#: Fewer recorded ego states than this is no drive to replay.
MIN_EGO_STATES = 10

_CONVERTERS = {T.EGO_STATE: ego_state_from_msg, T.OBJECTS: object_list_from_msg,
               T.TRAFFIC_LIGHTS: traffic_lights_from_msg, T.ROUTE: route_from_msg}


class ReplayError(ValueError):
    """A recording that cannot be replayed; the message names the file and the reason."""


@dataclass(frozen=True)
class ReplayScenario:
    """What the stack's launch needs of a scenario (its name, map and length), for a recording."""

    name: str
    map: MapSpec
    duration: float  # s, from the first to the last recorded ego state
    source: Path | None = None
    faults: tuple = ()


@dataclass
class RecordedInputs:
    """The environment model of one recording, in stamp order, converted to the stack's core types."""

    path: Path
    map: MapSpec
    egos: list[EgoState]
    objects: list[ObjectList]
    lights: list[TrafficLightStates]
    routes: list[Route]
    decisions: dict[int, int]  # the recording's own switch decisions: stamp (ns) -> selected source
    rejected: int = 0  # messages that could not be converted (counted, not replayed)


def read_recording(path: str | Path) -> RecordedInputs:
    """Every ``/env/*`` message of the bag at ``path`` (and its switch decisions); ReplayError naming the file
    when it cannot be read or holds no drive."""
    path = Path(path)
    topics = {key.value: key for key in _CONVERTERS}
    received: dict[T, list] = {key: [] for key in _CONVERTERS}
    decisions: dict[int, int] = {}
    rejected = 0
    try:
        with BagReader(path) as bag:
            custom = dict(bag.custom_data)
            present = [name for name in (*topics, T.SWITCH_DECISION.value) if name in bag.topics]
            for record in (bag.messages(present) if present else ()):
                message = deserialize(record)
                if record.topic == T.SWITCH_DECISION.value:
                    decisions[time_to_nanoseconds(message.header.stamp)] = int(message.selected_source)
                    continue
                try:
                    received[topics[record.topic]].append(_CONVERTERS[topics[record.topic]](message))
                except (ValueError, TypeError):
                    rejected += 1
    except (BagError, OSError) as error:
        raise ReplayError(f"{path}: cannot be read: {error}") from None
    egos = sorted((e for e in received[T.EGO_STATE] if e.is_finite()), key=lambda e: e.stamp)
    egos = [e for k, e in enumerate(egos) if k == 0 or e.stamp > egos[k - 1].stamp]
    if len(egos) < MIN_EGO_STATES:
        raise ReplayError(f"{path}: {len(egos)} usable ego states on {T.EGO_STATE.value}, at least "
                          f"{MIN_EGO_STATES} needed")
    if not received[T.ROUTE]:
        raise ReplayError(f"{path}: no route on {T.ROUTE.value}; the planners cannot drive without one")
    return RecordedInputs(path, _map_of(path, custom), egos,
                          sorted(received[T.OBJECTS], key=lambda o: o.stamp),
                          sorted(received[T.TRAFFIC_LIGHTS], key=lambda lights: lights.stamp),
                          sorted(received[T.ROUTE], key=lambda r: r.stamp), decisions, rejected)


def _map_of(path: Path, custom: dict[str, str]) -> MapSpec:
    try:
        ref, origin = read_map_note(custom)
    except ValueError as error:
        raise ReplayError(f"{path}: {error}") from None
    if not ref:
        raise ReplayError(f"{path}: names no map (no {MAP_KEY} in its custom_data)")
    if ref in SHIPPED_MAPS:
        return MapSpec(ref, None)
    if not Path(ref).is_file():
        raise ReplayError(f"{path}: its map {ref} does not exist here")
    return MapSpec(None, Path(ref).resolve(), origin or DEFAULT_ORIGIN)


def _latest(items: list, stamps: list[float], t: float) -> Any:
    """The last of ``items`` (sorted by ``stamps``) stamped at or before ``t``; None before the first."""
    index = bisect.bisect_right(stamps, t + 1e-9) - 1
    return items[index] if index >= 0 else None


class ReplayWorld:
    """The simulator's world, played from a recording: at each 20 ms step the latest recorded message of each
    input at or before that time; the ego as recorded (commands are kept, not applied)."""

    def __init__(self, inputs: RecordedInputs) -> None:
        self.inputs = inputs
        first, last = inputs.egos[0].stamp, inputs.egos[-1].stamp
        # The steps: the simulator's 20 ms grid over the recorded ego states.
        self.start_ns = math.ceil(round(first * NS) / STEP_NS) * STEP_NS
        self.end_ns = math.floor(round(last * NS) / STEP_NS) * STEP_NS
        self.time_ns = self.start_ns
        self.step_ns = STEP_NS
        self.scenario = ReplayScenario(inputs.path.name, inputs.map, (self.end_ns - self.start_ns) / NS,
                                       source=inputs.path)
        self._stamps = {name: [item.stamp for item in items] for name, items in
                        (("ego", inputs.egos), ("objects", inputs.objects), ("lights", inputs.lights),
                         ("route", inputs.routes))}
        self.commands: list[tuple[int, float | None, float | None]] = []  # (ns, acceleration, steering) requested

    @property
    def time(self) -> float:
        return self.time_ns / NS

    def _at(self, name: str, items: list) -> Any:
        return _latest(items, self._stamps[name], self.time)

    def ego_state(self) -> EgoState:
        return self._at("ego", self.inputs.egos)

    def objects(self) -> ObjectList:
        # Before the first recorded list: none known yet, said by an empty list as old as the first ego state.
        return self._at("objects", self.inputs.objects) or ObjectList(self.inputs.egos[0].stamp)

    def traffic_lights(self) -> TrafficLightStates:
        # A log without lights replays as "no light known", which no stop line may be passed on.
        return self._at("lights", self.inputs.lights) or TrafficLightStates(self.inputs.egos[0].stamp)

    def route(self) -> Route:
        return self._at("route", self.inputs.routes) or self.inputs.routes[0]

    def active_faults(self, time_s: float) -> tuple:
        return ()

    def apply_command(self, acceleration: float | None, steering: float | None) -> None:
        self.commands.append((self.time_ns, acceleration, steering))

    def observe_selected(self, trajectory: Any) -> None:
        """The simulated world scores the selected plan; a recording has nothing to score it against."""

    def step(self) -> None:
        self.time_ns += STEP_NS

    def finished(self) -> bool:
        return self.time_ns > self.end_ns

    def summary(self) -> dict:
        return {"scenario": self.scenario.name, "map": self.inputs.map.label, "sim_time": self.scenario.duration,
                "recording": str(self.inputs.path), "rejected_input_messages": self.inputs.rejected}


@dataclass
class ReplayReport:
    """The replayed switch decisions against the recording's, and the run's summary."""

    summary: dict
    cycles: list[dict] = field(default_factory=list)  # per recorded decision: stamp, recorded, replayed source
    replayed: dict[str, int] = field(default_factory=dict)  # every replayed decision, by selected source

    @property
    def compared(self) -> int:
        return sum(1 for cycle in self.cycles if cycle["replayed"] is not None)

    @property
    def agreement(self) -> float | None:
        """Share of the recording's decisions that the replay repeated (of those it made at the same stamp)."""
        same = sum(1 for cycle in self.cycles if cycle["replayed"] is not None and cycle["replayed"] == cycle["recorded"])
        return same / self.compared if self.compared else None

    def as_dict(self) -> dict:
        return {"agreement": self.agreement, "recorded_decisions": len(self.cycles), "compared": self.compared,
                "replayed_sources": dict(sorted(self.replayed.items())),
                "summary": self.summary, "cycles": self.cycles}


def _source_name(source: int | None) -> str | None:
    from planning_common.trajectory import TrajectorySource

    return None if source is None else TrajectorySource(source).name


def replayed_decisions(bag: Path) -> dict[int, int]:
    """stamp (ns) -> selected source of the switch decisions in a bag."""
    with BagReader(bag) as reader:
        return {time_to_nanoseconds(m.header.stamp): int(m.selected_source)
                for m in (deserialize(record) for record in reader.messages([T.SWITCH_DECISION.value]))}


def replay_stack(bag: str | Path | RecordedInputs, selected: str | Stack, out: str | Path, *, engine: str = "ros",
                 progress: Any = None) -> ReplayReport:
    """Replay the recording ``bag`` (a path, or what :func:`read_recording` read from one) through the stack
    ``selected`` (or the stack of that name); the new recording and ``report.json`` go to ``out``. ReplayError
    (naming the file) before anything starts when the bag cannot be replayed."""
    from planning_sim.node import SimulatorParams
    from planning_sim.run import run_scenario
    from planning_sim.stacks import stack

    if isinstance(selected, str):
        selected = stack(selected)  # an unknown name fails before the bag is read
    inputs = bag if isinstance(bag, RecordedInputs) else read_recording(bag)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    world = ReplayWorld(inputs)
    summary = run_scenario(world.scenario, stack=selected, params=SimulatorParams(node_statistics=True),
                           record=out / "replay", engine=engine, progress=progress, world=world)
    replayed = replayed_decisions(Path(summary["recording"]))
    cycles = [{"stamp": stamp / NS, "recorded": _source_name(source), "replayed": _source_name(replayed.get(stamp))}
              for stamp, source in sorted(inputs.decisions.items())
              if world.start_ns <= stamp <= world.end_ns]  # the replayed span
    report = ReplayReport(summary, cycles, dict(Counter(_source_name(source) for source in replayed.values())))
    (out / "report.json").write_text(json.dumps(report.as_dict(), indent=2, default=str) + "\n")
    return report


__all__ = ["ReplayError", "ReplayReport", "ReplayWorld", "RecordedInputs", "read_recording", "replay_stack"]
