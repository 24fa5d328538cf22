"""``hplan data import``: real logs become a normalised log, a Lanelet2 map and a scenario.

For every log found under SRC, ``DIR/<domain>/<log id>/`` gets:

* ``map.osm`` (and ``map.map_id``, the map's unique id ``<domain>/<log id>``, which
  ``HDMap.load`` reads): the source's lane map in the log's local frame, re-centred at the
  ego's first position and projected about ``DEFAULT_ORIGIN`` like every map the nodes load.
  A bag of this project (``importers.rosbag``) keeps the map it was recorded on, copied with
  its own id, and the map's frame;
* ``log.npz`` and ``log.json``: the normalised log (``driving_log``), in the same frame;
* ``scenario.yaml`` with the agents' ``replay`` tracks in ``tracks/``: the ego starts where the
  log starts, every agent replays its track, the run lasts as long as the log, and the goal lies
  ``GOAL_BEYOND`` m along the lanes beyond where the recording ends (as far as the map reaches),
  so that the stack is never told where the human stopped recording.

``DIR/import_report.json`` counts what was imported, dropped and skipped, and gives each log's
route coverage (``coverage``) with the frames where the route breaks. A source that cannot be
read is skipped with the file and the reason; it never stops the run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from planning_common.maps.hdmap import DEFAULT_ORIGIN, HDMap, MAP_ID_SUFFIX
from planning_common.maps.routing import OffMapError, UnreachableGoalError
from planning_common.scene import LightState, Pose2D
from planning_learning.coverage import route_coverage
from planning_learning.driving_log import DrivingLog, LightSeries, Track, save_log
from planning_learning.importers import SourceError
from planning_learning.lane_graph import LaneGraph, write_lanelet2
from planning_learning.lanes import end_heading, pose_at, start_heading

#: m beyond the recording's end along the lanes where the goal lies (less where the map ends).
GOAL_BEYOND = 150.0
#: Share of the logged ego's route progress a stack must make (scenario success).
MIN_PROGRESS_SHARE = 0.5
#: Route coverage below this is flagged in the report.
COVERAGE_TARGET = 0.95

Reader = Callable[[Path, str], "tuple[DrivingLog, LaneGraph, dict]"]


@dataclass(frozen=True)
class SourceLog:
    reader_name: str
    path: Path
    domain: str


def _readers() -> dict[str, Reader]:
    from planning_learning.importers.av2 import read_forecasting_scenario, read_sensor_log
    from planning_learning.importers.scenarionet import read_scenarionet

    # (this project's own bags, "rosbag2", keep their map and are read in import_one)
    return {"scenarionet": read_scenarionet, "av2_sensor": read_sensor_log, "av2_forecasting": read_forecasting_scenario}


def _domain(src: Path, holder: Path) -> str:
    """The path of ``holder`` relative to SRC; SRC's own name where that is empty."""
    relative = holder.relative_to(src).as_posix()
    return src.name if relative in ("", ".") else relative


def discover(src: str | Path) -> list[SourceLog]:
    """The logs under ``src`` (a log itself, or a folder searched recursively), with their domain:
    a ScenarioNet file's folder; for an AV2 log or scenario, or a rosbag2 directory, the folder
    above its own."""
    from planning_learning.importers.rosbag import is_own_bag

    src = Path(src).resolve()
    if src.is_file():
        return [SourceLog("scenarionet", src, src.parent.name)] if src.suffix == ".pkl" else []
    if is_own_bag(src):
        return [SourceLog("rosbag2", src, src.parent.name)]
    found = []
    for path in sorted(src.rglob("*")):
        if path.is_dir() and is_own_bag(path):
            found.append(SourceLog("rosbag2", path, _domain(src, path.parent)))
        elif path.is_file() and path.suffix == ".pkl":
            found.append(SourceLog("scenarionet", path, _domain(src, path.parent)))
        elif path.is_dir() and (path / "city_SE3_egovehicle.feather").is_file():
            found.append(SourceLog("av2_sensor", path, _domain(src, path.parent) if path != src else src.parent.name))
        elif path.is_dir() and any(path.glob("scenario_*.parquet")):
            found.append(SourceLog("av2_forecasting", path,
                                   _domain(src, path.parent) if path != src else src.parent.name))
    if not found and ((src / "city_SE3_egovehicle.feather").is_file() or any(src.glob("scenario_*.parquet"))):
        kind = "av2_sensor" if (src / "city_SE3_egovehicle.feather").is_file() else "av2_forecasting"
        found.append(SourceLog(kind, src, src.parent.name))
    return found


def _shift(track: Track, offset: np.ndarray) -> Track:
    return Track(track.id, track.object_class, track.length, track.width, track.height, track.t,
                 track.x - offset[0], track.y - offset[1], track.heading, track.vx, track.vy)


def recentre(log: DrivingLog, graph: LaneGraph) -> tuple[DrivingLog, LaneGraph]:
    """The log and its map moved so that the ego starts at the origin."""
    offset = np.array([log.ego.x[0], log.ego.y[0]])
    moved = DrivingLog(log.domain, log.log_id, log.source_format, log.source_path, _shift(log.ego, offset),
                       tuple(_shift(a, offset) for a in log.agents), log.lights,
                       (float(offset[0]) + log.origin_offset[0], float(offset[1]) + log.origin_offset[1]),
                       log.city, log.notes)
    return moved, graph.shifted(offset)


def safe_name(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text)


def goal_beyond(hdmap: HDMap, ego: Track, beyond: float = GOAL_BEYOND) -> Pose2D | None:
    """``beyond`` m along the lanes from the ego's last recorded pose, at forks the straightest
    successor; short of it where the map ends. None when the last pose is on no lanelet."""
    last = Pose2D(float(ego.x[-1]), float(ego.y[-1]), float(ego.heading[-1]))
    matches = hdmap.match(last, max_distance=1.0, max_heading_error=1.0)
    if not matches:
        return None
    lane = hdmap.lane(matches[0].lanelet_id, matches[0].inverted)
    remaining = beyond + matches[0].arc_length
    seen = {lane.id}
    while remaining > lane.length:
        onward = [s for s in hdmap.successors(lane.id, lane.inverted) if s not in seen]
        if not onward:
            break
        heading_out = end_heading(lane.centerline)
        remaining -= lane.length
        lane = min((hdmap.lane(s) for s in onward),
                   key=lambda nxt: abs(math.remainder(start_heading(nxt.centerline) - heading_out, 2 * math.pi)))
        seen.add(lane.id)
    s = min(remaining, lane.length - 1.0) if remaining > lane.length else remaining
    return pose_at(lane.centerline, max(s, 0.0))


def logged_progress(hdmap: HDMap, ego: Track, goal: Pose2D) -> float:
    """How far (m) the logged ego got along the scenario's route (planned from its start to
    ``goal``): what a stack's progress is compared with."""
    start = Pose2D(float(ego.x[0]), float(ego.y[0]), float(ego.heading[0]))
    corridor = hdmap.corridor(hdmap.plan_route(start, goal))
    s = np.atleast_1d(corridor.frenet(np.column_stack((ego.x, ego.y))).s)
    return max(float(np.max(s) - s[0]), 0.0)


def replay_agent(tracks: Path, number: int, agent: Track, times, columns) -> dict:
    """The scenario spec of ``agent`` as replay agent ``number``, its track (``times`` and the x, y,
    heading, speed ``columns``) written to ``tracks/<number>.csv``."""
    name = f"{number:04d}.csv"
    with (tracks / name).open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["t", "x", "y", "heading", "v"])
        for row in zip(times, *columns):
            writer.writerow([f"{value:.4f}" for value in row])
    return {"id": number, "type": agent.object_class.name.lower(),
            "size": {"length": round(agent.length, 3), "width": round(agent.width, 3),
                     "height": round(agent.height, 3)},
            "behaviour": {"kind": "replay", "track": f"tracks/{name}"}}


def keyed_lights(log: DrivingLog, element_ids: dict[str, int]) -> DrivingLog:
    """``log`` with each light series keyed by the traffic-light regulatory element the written map
    gave it (``lane_graph.MapIds.lights``), as every node and the encoder key lights; a series
    whose light has no element (its lane is not in the map) is left out."""
    return dataclasses.replace(log, lights=tuple(
        LightSeries(str(element_ids[series.id]), series.lane_ids, series.t, series.state)
        for series in log.lights if series.id in element_ids))


def light_programs(log: DrivingLog) -> list[dict]:
    """The scenario's ``traffic_lights``: each recorded light replayed as a program of its state
    changes over the run (simulated time = log time), the last phase outlasting the run so that
    the cycle never repeats. A program cannot show UNKNOWN (``planning_sim.lights``): an unknown
    stretch holds the last known state (before the first known one, that one); a light never
    known gets no program and shows the scenario default."""
    end = float(log.ego.t[-1])
    programs = []
    for series in log.lights:
        if not series.id.isdigit():
            continue
        changes: list[tuple[float, int]] = []
        for t, state in zip(series.t.tolist(), series.state.tolist()):
            if state == LightState.UNKNOWN or (changes and changes[-1][1] == state):
                continue
            t = round(max(t, 0.0), 3)
            if changes and t <= changes[-1][0]:
                changes.pop()  # both before the run starts: the later one holds at its start
                if changes and changes[-1][1] == state:
                    continue
            changes.append((t, state))
        if not changes:
            continue
        changes[0] = (0.0, changes[0][1])
        ends = [t for t, _ in changes[1:]] + [round(max(end, changes[-1][0]) + 1.0, 3)]
        programs.append({"id": int(series.id), "phases": [
            {"state": LightState(state).name, "duration": round(stop - start, 3)}
            for (start, state), stop in zip(changes, ends)]})
    return programs


def write_scenario(log: DrivingLog, hdmap: HDMap, folder: Path,
                   origin: tuple[float, float] = DEFAULT_ORIGIN) -> Path:
    """``scenario.yaml`` (and the agents' track files) for ``log`` on the map in ``folder``
    (projected about ``origin``)."""
    goal = goal_beyond(hdmap, log.ego)
    if goal is None:
        raise SourceError(f"{log.source_path}: the ego's last recorded pose is on no lanelet of the imported map")
    tracks = folder / "tracks"
    tracks.mkdir(parents=True, exist_ok=True)
    agents = [replay_agent(tracks, number, agent, agent.t, (agent.x, agent.y, agent.heading, agent.speed))
              for number, agent in enumerate(log.agents, start=1)]
    with (tracks / "index.csv").open("w", newline="") as stream:  # scenario agent id -> the source's track id
        writer = csv.writer(stream)
        writer.writerow(["id", "source_id", "class"])
        writer.writerows([number, agent.id, agent.object_class.name.lower()]
                         for number, agent in enumerate(log.agents, start=1))
    ego = log.ego
    try:
        progress = logged_progress(hdmap, ego, goal)
    except (OffMapError, UnreachableGoalError) as error:
        raise SourceError(f"{log.source_path}: no route from the log's start to its goal on the imported map "
                          f"({error})") from None
    document = {
        "name": safe_name(f"{log.domain}/{log.log_id}".replace("/", "__")),
        "description": f"imported {log.source_format} log {log.log_id} ({log.domain}{', ' + log.city if log.city else ''})",
        "map": {"file": "map.osm", "origin": list(origin)},
        "duration": round(float(ego.t[-1] - ego.t[0]), 2),
        "reference_progress": round(progress, 2),  # the logged ego's: the suite's progress ratio
        "ego": {"start": {"x": round(float(ego.x[0]), 4), "y": round(float(ego.y[0]), 4),
                          "heading": round(float(ego.heading[0]), 6)},
                "velocity": round(float(ego.speed[0]), 3),
                "goal": {"x": round(goal.x, 3), "y": round(goal.y, 3), "heading": round(goal.heading, 6)}},
        "agents": agents,
        **({"traffic_lights": programs} if (programs := light_programs(log)) else {}),
        # Replayed agents do not react: only a collision the ego caused counts, and the ego must
        # make at least MIN_PROGRESS_SHARE of the logged ego's progress along its route.
        "success": {"require_goal": False, "require_no_collision": False, "require_no_at_fault_collision": True,
                    "min_progress": round(MIN_PROGRESS_SHARE * progress, 2)},
    }
    path = folder / "scenario.yaml"
    path.write_text(f"# Imported by hplan data import from {log.source_path}; derived from the dataset, never commit.\n"
                    + yaml.safe_dump(document, sort_keys=False, width=120))
    return path


@dataclass
class ImportReport:
    imported: list[dict] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)

    def as_dict(self) -> dict:
        flagged = [e["uid"] for e in self.imported if e["coverage"]["share"] < COVERAGE_TARGET]
        return {"imported": len(self.imported), "skipped": len(self.skipped), "coverage_target": COVERAGE_TARGET,
                "below_coverage_target": flagged, "logs": self.imported, "skipped_sources": self.skipped}


def import_one(source: SourceLog, out: Path, map_ref: str | None = None) -> dict:
    """Import one log into ``out``; the report entry. Raises SourceError. ``map_ref`` is the map
    of a bag that names none (``importers.rosbag``)."""
    if source.reader_name == "rosbag2":
        from planning_learning.importers.rosbag import read_own_bag

        log, existing, counts = read_own_bag(source.path, source.domain, map_ref)
        folder = out / log.domain / safe_name(log.log_id)
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(existing.path, folder / "map.osm")
        map_id, origin, lanes = existing.map_id, existing.origin, None
    else:
        log, graph, counts = _readers()[source.reader_name](source.path, source.domain)
        log, graph = recentre(log, graph)
        folder = out / log.domain / safe_name(log.log_id)
        folder.mkdir(parents=True, exist_ok=True)
        written = write_lanelet2(graph, folder / "map.osm")
        log, counts = keyed_lights(log, written.lights), {**counts, "lights": len(written.lights),
                                                          "lights_off_map": len(log.lights) - len(written.lights)}
        map_id, origin, lanes = f"{log.domain}/{log.log_id}", DEFAULT_ORIGIN, len(graph.lanes)
    (folder / "map.osm").with_suffix(MAP_ID_SUFFIX).write_text(map_id + "\n")
    hdmap = HDMap.load(folder / "map.osm", origin)
    coverage = route_coverage(hdmap, log.ego)
    save_log(log, folder)
    scenario = write_scenario(log, hdmap, folder, origin)
    return {"uid": f"{log.domain}/{log.log_id}", "map_id": map_id, "format": log.source_format,
            "source": str(source.path), "folder": str(folder),
            "scenario": str(scenario), "duration": round(log.duration, 2), "city": log.city,
            "lanes": lanes, "lanelets": len(hdmap.lanelet_map.laneletLayer),
            "routing_errors": hdmap.routing_errors(), **counts, "notes": list(log.notes),
            "coverage": {"share": round(coverage.share, 4), "frames": coverage.frames, "covered": coverage.covered,
                         "breaks": [{"frame": k, "t": round(float(log.ego.t[k]), 2), "why": why}
                                    for k, why in coverage.breaks]}}


def import_all(src: str | Path, out: str | Path, echo: Callable[[str], None] = print,
               map_ref: str | None = None) -> dict:
    """Import every log under ``src`` into ``out``; writes and returns the report. ``map_ref``
    (a shipped map name or an .osm file) is the map of this project's bags that name none."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = ImportReport()
    sources = discover(src)
    if not sources:
        echo(f"no logs found under {src}")
    for source in sources:
        try:
            entry = import_one(source, out, map_ref)
        except SourceError as error:
            report.skipped.append({"source": str(source.path), "reason": str(error)})
            echo(f"SKIPPED {source.path}: {error}")
            continue
        report.imported.append(entry)
        cov = entry["coverage"]
        flag = "" if cov["share"] >= COVERAGE_TARGET else f"  BELOW {COVERAGE_TARGET:.0%}: breaks at frames " + \
            ", ".join(str(b["frame"]) for b in cov["breaks"])
        echo(f"OK      {entry['uid']}: {entry['agents']} agents, {entry['lanelets']} lanelets, "
             f"route coverage {cov['share']:.1%}{flag}")
    result = report.as_dict()
    (out / "import_report.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
