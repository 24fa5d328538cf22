"""The normalised driving log every importer produces, whatever the source format.

A log holds the ego's track at the rear axle (the stack's reference point everywhere), every
other agent's track at its box centre with its own timestamps, traffic-light states where the
source has them, and the source's lane map (``lane_graph.LaneGraph``). Positions are in the
log's local frame: the source's frame shifted so that the ego starts at the origin, which is
where the imported Lanelet2 map puts it too (``origin_offset`` is the shift, source frame m).

Stored as ``log.npz`` (arrays only, loaded with ``allow_pickle=False``) and ``log.json`` (the
metadata) in the log's folder; ``save_log`` and ``load_log`` round-trip it exactly.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from planning_common.scene import LightState, ObjectClass

LOG_ARRAYS = "log.npz"
LOG_METADATA = "log.json"
FORMAT_VERSION = 1
#: m, the ego box height where the source gives none (the vehicle file has no height)
EGO_HEIGHT = 1.5


class LogFormatError(ValueError):
    """A stored log that is incomplete or inconsistent."""


@dataclass(frozen=True, eq=False)
class Track:
    """One object's samples. ``t`` (s since the log's start) strictly increases; ``x``, ``y``
    (m) and ``heading`` (rad) are the reference point's pose, ``vx``, ``vy`` (m/s) its velocity
    in the log frame. ``length``, ``width``, ``height`` (m) are the box."""

    id: str
    object_class: ObjectClass
    length: float
    width: float
    height: float
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    vx: np.ndarray
    vy: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in ("x", "y", "heading", "vx", "vy"):
            if len(getattr(self, name)) != n:
                raise LogFormatError(f"track {self.id}: {name} has {len(getattr(self, name))} samples, t has {n}")
        if n and not np.all(np.diff(self.t) > 0.0):
            raise LogFormatError(f"track {self.id}: timestamps do not increase")

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.vx, self.vy)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0


@dataclass(frozen=True, eq=False)
class LightSeries:
    """A traffic light's states over time: ``state[k]`` holds from ``t[k]``; it governs the lanes
    in ``lane_ids`` (ids of the log's lane graph)."""

    id: str
    lane_ids: tuple[str, ...]
    t: np.ndarray
    state: np.ndarray  # LightState values


@dataclass(frozen=True, eq=False)
class DrivingLog:
    domain: str  # e.g. nuscenes_mini, av2/sensor_logs, sim/urban/junctions
    log_id: str
    source_format: str  # scenarionet, av2_sensor, av2_forecasting, rosbag2
    source_path: str
    ego: Track  # rear axle
    agents: tuple[Track, ...]  # box centres
    lights: tuple[LightSeries, ...] = ()
    origin_offset: tuple[float, float] = (0.0, 0.0)  # m, source frame position of the local origin
    city: str = ""
    notes: tuple[str, ...] = field(default=())  # what the importer changed (e.g. swapped ego box extents)

    @property
    def uid(self) -> str:
        """Unique over datasets: the domain and the log id."""
        return f"{self.domain}/{self.log_id}"

    @property
    def duration(self) -> float:
        return self.ego.duration

    def lights_at(self, t: float) -> dict[int, LightState]:
        """Each light's state at ``t``, by regulatory-element id: the series whose id is one (a
        Lanelet2 id of the log's map; a source's own light ids are not) and that has begun by ``t``."""
        states = {}
        for series in self.lights:
            k = int(np.searchsorted(series.t, t + 1e-9, side="right")) - 1
            if k >= 0 and series.id.isdigit():
                states[int(series.id)] = LightState(int(series.state[k]))
        return states


#: A track's per-sample arrays, in order.
TRACK_FIELDS = ("t", "x", "y", "heading", "vx", "vy")


def save_log(log: DrivingLog, folder: str | Path) -> Path:
    """Write ``log`` into ``folder`` (created); returns the folder."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tracks = (log.ego, *log.agents)
    lengths = np.array([len(tr.t) for tr in tracks], dtype=np.int64)
    arrays = {f"track_{name}": np.concatenate([getattr(tr, name) for tr in tracks]).astype(np.float64)
              for name in TRACK_FIELDS}
    arrays["track_lengths"] = lengths
    arrays["track_boxes"] = np.array([[tr.length, tr.width, tr.height] for tr in tracks], dtype=np.float64)
    arrays["track_classes"] = np.array([int(tr.object_class) for tr in tracks], dtype=np.int64)
    arrays["light_lengths"] = np.array([len(ls.t) for ls in log.lights], dtype=np.int64)
    arrays["light_t"] = np.concatenate([ls.t for ls in log.lights]).astype(np.float64) if log.lights else np.zeros(0)
    arrays["light_state"] = (np.concatenate([ls.state for ls in log.lights]).astype(np.int64) if log.lights
                             else np.zeros(0, dtype=np.int64))
    np.savez_compressed(folder / LOG_ARRAYS, **arrays)
    metadata = {"format_version": FORMAT_VERSION, "domain": log.domain, "log_id": log.log_id,
                "source_format": log.source_format, "source_path": log.source_path, "city": log.city,
                "origin_offset": list(log.origin_offset), "notes": list(log.notes),
                "track_ids": [tr.id for tr in tracks],
                "lights": [{"id": ls.id, "lane_ids": list(ls.lane_ids)} for ls in log.lights]}
    (folder / LOG_METADATA).write_text(json.dumps(metadata, indent=1) + "\n")
    return folder


def load_log(folder: str | Path) -> DrivingLog:
    """The log saved in ``folder``; LogFormatError naming the file for anything missing or
    inconsistent."""
    folder = Path(folder)
    meta_path, array_path = folder / LOG_METADATA, folder / LOG_ARRAYS
    try:
        metadata = json.loads(meta_path.read_text())
        with np.load(array_path, allow_pickle=False) as stored:
            arrays = {key: stored[key] for key in stored.files}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as error:
        # missing, truncated, not JSON, a pickled array
        raise LogFormatError(f"{folder}: unreadable log ({type(error).__name__}: {error})") from None
    if metadata.get("format_version") != FORMAT_VERSION:
        raise LogFormatError(f"{meta_path}: format_version {metadata.get('format_version')!r}, "
                             f"this code reads {FORMAT_VERSION}")
    try:
        lengths = arrays["track_lengths"]
        ids = metadata["track_ids"]
        if len(ids) != len(lengths) or len(lengths) == 0:
            raise LogFormatError(f"{folder}: {len(ids)} track ids for {len(lengths)} tracks")
        bounds = np.concatenate(([0], np.cumsum(lengths)))
        tracks = []
        for k, track_id in enumerate(ids):
            part = slice(int(bounds[k]), int(bounds[k + 1]))
            length, width, height = (float(v) for v in arrays["track_boxes"][k])
            tracks.append(Track(str(track_id), ObjectClass(int(arrays["track_classes"][k])), length, width, height,
                                *(arrays[f"track_{name}"][part] for name in TRACK_FIELDS)))
        light_bounds = np.concatenate(([0], np.cumsum(arrays["light_lengths"])))
        lights = tuple(LightSeries(str(spec["id"]), tuple(spec["lane_ids"]),
                                   arrays["light_t"][light_bounds[k]:light_bounds[k + 1]],
                                   arrays["light_state"][light_bounds[k]:light_bounds[k + 1]])
                       for k, spec in enumerate(metadata["lights"]))
        return DrivingLog(metadata["domain"], metadata["log_id"], metadata["source_format"],
                          metadata["source_path"], tracks[0], tuple(tracks[1:]), lights,
                          tuple(metadata["origin_offset"]), metadata.get("city", ""), tuple(metadata["notes"]))
    except (KeyError, IndexError, TypeError) as error:
        raise LogFormatError(f"{folder}: inconsistent log ({type(error).__name__}: {error})") from None


def log_from_states(domain: str, log_id: str, source_format: str, source: str, ego_states: Sequence,
                    object_lists: Sequence, light_states: Sequence = ()) -> DrivingLog:
    """A log from what the environment model reports: ``EgoState``s (rear axle), ``ObjectList``s
    (every object by its id, with its own stamps) and ``TrafficLightStates`` (one series per
    regulatory element, a sample wherever its state changes), as the expert's episodes and this
    project's own bags hold them. Objects seen only once carry no track and are left out."""
    from planning_common.vehicle import load_vehicle

    t = np.array([e.stamp for e in ego_states], dtype=np.float64)
    heading = np.unwrap([e.pose.heading for e in ego_states])
    v = np.array([e.velocity for e in ego_states], dtype=np.float64)
    dims = load_vehicle().dimensions
    ego = Track("ego", ObjectClass.CAR, dims.rear_axle_to_front_bumper + dims.rear_axle_to_rear_bumper, dims.width,
                EGO_HEIGHT, t, np.array([e.pose.x for e in ego_states]), np.array([e.pose.y for e in ego_states]),
                heading, v * np.cos(heading), v * np.sin(heading))
    rows: dict[int, list] = {}
    for objects in object_lists:
        for obj in objects.objects:
            if not rows.get(obj.id) or objects.stamp > rows[obj.id][-1][0]:  # a repeated stamp once
                rows.setdefault(obj.id, []).append((objects.stamp, obj))
    agents = []
    for agent_id, samples in sorted(rows.items()):
        if len(samples) < 2:
            continue
        first = samples[0][1]
        agents.append(Track(str(agent_id), first.object_class, first.length, first.width, first.height,
                            np.array([r[0] for r in samples]), np.array([r[1].pose.x for r in samples]),
                            np.array([r[1].pose.y for r in samples]), np.unwrap([r[1].pose.heading for r in samples]),
                            np.array([r[1].velocity[0] for r in samples]),
                            np.array([r[1].velocity[1] for r in samples])))
    changes: dict[int, list[tuple[float, int]]] = {}
    for states in light_states:
        for light in states.lights:
            series = changes.setdefault(light.regulatory_element_id, [])
            if (not series or int(light.state) != series[-1][1]) and (not series or states.stamp > series[-1][0]):
                series.append((states.stamp, int(light.state)))
    lights = tuple(LightSeries(str(rule), (), np.array([c[0] for c in series], dtype=np.float64),
                               np.array([c[1] for c in series], dtype=np.int64))
                   for rule, series in sorted(changes.items()))
    return DrivingLog(domain, log_id, source_format, source, ego, tuple(agents), lights)


def finite_track(track: Track) -> Track:
    """``track`` without its non-finite samples (a source's gaps)."""
    keep = np.all(np.isfinite(np.vstack([getattr(track, name) for name in TRACK_FIELDS])), axis=0)
    if keep.all():
        return track
    return Track(track.id, track.object_class, track.length, track.width, track.height,
                 *(getattr(track, name)[keep] for name in TRACK_FIELDS))


__all__ = ["DrivingLog", "LightSeries", "LightState", "LogFormatError", "Track", "finite_track", "load_log",
           "log_from_states", "save_log"]
