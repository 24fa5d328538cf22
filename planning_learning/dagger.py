"""DAgger relabelling of the switch's fallback events: what the planner learns from an event is the
privileged expert's drive from the event's state, never what the stack did there.

An event bag (``trajectory_switch_node.events``) holds every ``/env/*`` topic from ``pre`` s before
the switch to the fallback until ``post`` s after it, and names its map and trigger time. Imported
(``real_import.import_one``: a log, the map it was recorded on, a scenario), an event is re-driven:

* the ego starts at its recorded pose and speed at the trigger;
* every agent replays its recorded track from there (not reactive: it does what it did beside the
  stack), and every light replays its recorded states (the state at the trigger, each recorded
  change, then the last state holds);
* the expert (``planning_sim.expert.drive_episode``) drives to the end of the recording, its
  trajectories judged by the switch's validator as in every demonstration.

The relabelled log is the recording with the ego's track from the trigger on replaced by the
expert's drive, cropped to what a sample reads (from ``CROP_BEFORE`` s before the trigger). Its
domain is ``events/<map>``; its ``episode.json`` lists the stack's ego times before the trigger as
``fallback_times``, so that ``hplan data build`` makes samples only where the
whole 8 s future is the expert's (the stack's own driving, fallback included, never becomes a
label), with the stack's history before them: the states the learner visits, labelled by the expert.

**Recordings** of the stack's own drives (``hplan sim --record``, ``hplan suite --record``) are
relabelled the same way at many points (``relabel_recording``): every ``stride`` s the expert
re-drives ``stride`` + 8 s from the recorded state, and each such log gives the samples of its
first ``stride`` s (domain ``dagger/<map>``). That is DAgger proper: the states the learned planner
visits, wherever it drives, labelled by the expert -- not only the moments the switch fell back.

A re-drive in which the expert collides at fault or crosses a red light teaches nothing: the event
is refused with the reason (``RelabelError``), as is one whose lights the scenario format cannot
replay (an ``UNKNOWN`` state) or that ends before the trigger.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from planning_common.maps.hdmap import MAP_ID_SUFFIX
from planning_common.scene import LightState
from planning_learning.driving_log import (TRACK_FIELDS, DrivingLog, LightSeries, Track, load_log, log_from_states,
                                           save_log)
from planning_learning.real_import import replay_agent
from planning_learning.samples import FUTURE_STEP, FUTURE_STEPS

#: Domain prefix of relabelled events (``events/<map>``) and of relabelled recordings (``dagger/<map>``).
EVENT_DOMAIN = "events"
RECORDING_DOMAIN = "dagger"
#: s of history a sample needs before it (the scene encoder's shipped 5 states 0.5 s apart) and of
#: future after it (the planner's 8 s).
SAMPLE_HISTORY = 2.0
SAMPLE_HORIZON = FUTURE_STEPS * FUTURE_STEP
#: s of the recording kept before a re-drive (the samples' history and a margin)
CROP_BEFORE = SAMPLE_HISTORY + 0.5
#: s a re-drive's last recorded light state holds (longer than any recording).
HOLD_LAST_STATE = 1.0e6
#: Light states a scenario program can replay.
REPLAYABLE_STATES = {LightState.RED, LightState.RED_YELLOW, LightState.YELLOW, LightState.GREEN, LightState.OFF}


class RelabelError(ValueError):
    """An event or re-drive point that cannot be relabelled; the message names the bag and the reason."""


@dataclass(frozen=True)
class Relabelled:
    uid: str
    folder: str
    source: str
    reason: str  # why the switch fell back (an event bag's note), or which re-drive point of a recording
    trigger_s: float  # s into the log where the expert took over
    redrive_s: float  # s the expert drove
    expert_valid_share: float  # of the re-drive's expert cycles the validator accepted


def trigger_time(bag: str | Path, clock_start_s: float) -> tuple[float, str]:
    """The event's trigger in the imported log's seconds, and the reason it names."""
    from planning_common.recording import BagReader

    with BagReader(bag) as reader:
        custom = reader.custom_data
    if custom.get("trigger") != "switch_to_fallback" or "trigger_time_ns" not in custom:
        raise RelabelError(f"{bag}: not a fallback-event bag (no switch_to_fallback trigger in its custom data)")
    try:
        trigger_ns = int(custom["trigger_time_ns"])
    except ValueError:
        raise RelabelError(f"{bag}: trigger_time_ns {custom['trigger_time_ns']!r} is no integer") from None
    return trigger_ns / 1e9 - clock_start_s, custom.get("reason", "")


def light_programs(log: DrivingLog, t: float, source: str) -> list[dict]:
    """Scenario programs replaying each light's recorded states from ``t`` (offset 0 at ``t``)."""
    programs = []
    for series in log.lights:
        k = int(np.searchsorted(series.t, t + 1e-9, side="right")) - 1
        if not series.id.isdigit() or k < 0:  # not a regulatory element, or not yet seen at t
            continue
        phases, start = [], t
        for j in range(k, len(series.t)):
            state = LightState(int(series.state[j]))
            if state not in REPLAYABLE_STATES:
                raise RelabelError(f"{source}: light {series.id} is {state.name} at {series.t[j]:.2f} s, which a "
                                   "re-drive cannot replay")
            end = float(series.t[j + 1]) if j + 1 < len(series.t) else None
            duration = HOLD_LAST_STATE if end is None else end - start
            phases.append({"state": state.name, "duration": round(max(duration, 1e-3), 4)})
            start = end
        programs.append({"id": int(series.id), "offset": 0.0, "phases": phases})
    return programs


def _agent_specs(log: DrivingLog, t: float, tracks: Path) -> list[dict]:
    """Replay specs of the agents still recorded after ``t``, their tracks re-timed to start at ``t``
    (an agent already there starts from its state interpolated at ``t``)."""
    tracks.mkdir(parents=True, exist_ok=True)
    specs = []
    for number, agent in enumerate(log.agents, start=1):
        if agent.t[-1] <= t:
            continue
        later = agent.t > t + (1e-3 if agent.t[0] < t else 0.0)  # (1 ms: the start row's stamp stays unique)
        times, columns = agent.t[later] - t, [agent.x[later], agent.y[later], agent.heading[later], agent.speed[later]]
        if agent.t[0] < t:  # there at the re-drive's start: its state then
            times = np.concatenate(([0.0], times))
            columns = [np.concatenate(([np.interp(t, agent.t, values)], column))
                       for values, column in zip((agent.x, agent.y, agent.heading, agent.speed), columns)]
        if len(times) < 2:  # leaves within a millisecond: nothing to replay
            continue
        specs.append(replay_agent(tracks, number, agent, times, columns))
    return specs


def redrive_scenario(log: DrivingLog, imported: dict, at: float, folder: Path, until: float | None = None) -> dict:
    """The scenario document that re-drives ``log`` from ``at`` to ``until`` (default: the recording's
    end), its agents' tracks written under ``folder``."""
    ego = log.ego
    end = float(ego.t[-1]) if until is None else min(float(ego.t[-1]), until)
    if not ego.t[0] <= at < end - 1.0:
        raise RelabelError(f"{log.source_path}: the re-drive from {at:.2f} s is not within the recording "
                           f"({ego.t[0]:.2f}-{ego.t[-1]:.2f} s) with a future to re-drive")
    heading = float(np.interp(at, ego.t, ego.heading))
    return {
        "name": f"{imported['name']}__redrive",
        "description": f"DAgger re-drive of {log.source_path} from {at:.2f} s",
        "map": imported["map"],
        "duration": round(end - at, 2),
        "ego": {"start": {"x": round(float(np.interp(at, ego.t, ego.x)), 4),
                          "y": round(float(np.interp(at, ego.t, ego.y)), 4),
                          "heading": round(math.remainder(heading, 2 * math.pi), 6)},
                "velocity": round(float(np.interp(at, ego.t, ego.speed)), 3),
                "goal": imported["ego"]["goal"]},
        "agents": _agent_specs(log, at, folder / "tracks"),
        "traffic_lights": light_programs(log, at, log.source_path),
        "success": {"require_goal": False, "require_no_collision": False, "require_no_at_fault_collision": True},
    }


def _cropped(track: Track, start: float) -> Track | None:
    """``track`` from its last sample at or before ``start`` on; None where fewer than two samples remain."""
    first = max(0, int(np.searchsorted(track.t, start, side="right")) - 1)
    if len(track.t) - first < 2:
        return None
    return Track(track.id, track.object_class, track.length, track.width, track.height,
                 *(getattr(track, name)[first:] for name in TRACK_FIELDS))


def _cropped_lights(series: LightSeries, start: float) -> LightSeries:
    first = max(0, int(np.searchsorted(series.t, start, side="right")) - 1)  # the state at ``start`` stays
    return LightSeries(series.id, series.lane_ids, series.t[first:], series.state[first:])


def _joined(before: Track, after: Track) -> Track:
    keep = before.t < after.t[0] - 1e-6
    return Track(before.id, before.object_class, before.length, before.width, before.height,
                 *(np.concatenate((getattr(before, name)[keep], getattr(after, name))) for name in TRACK_FIELDS))


def relabel_event(imported: dict, out: str | Path) -> Relabelled:
    """Relabel one imported event (an ``import_one`` report entry) into ``out/events/<map>/<id>/``:
    the expert re-drives from the trigger to the end of the recording."""
    trigger, reason = trigger_time(imported["source"], float(imported["clock_start_s"]))
    return relabel_at(imported, out, trigger, reason=reason, domain=EVENT_DOMAIN)


def redrive_points(log: DrivingLog, stride: float, history: float = SAMPLE_HISTORY,
                   horizon: float = SAMPLE_HORIZON) -> list[float]:
    """Where a recording of the stack is re-driven: every ``stride`` s from the first time with
    ``history`` s behind it, while a re-drive of ``stride + horizon`` s fits before its end."""
    start, end = float(log.ego.t[0]) + history, float(log.ego.t[-1]) - horizon - stride
    return [round(float(t), 3) for t in np.arange(start, end + 1e-9, stride)] if end >= start else []


def relabel_recording(imported: dict, out: str | Path, stride: float) -> tuple[list[Relabelled], list[dict]]:
    """Relabel a recording of the stack's own drive (``hplan sim --record``) at every ``stride`` s
    (``redrive_points``): one log per point, into ``out/dagger/<map>/<id>__t<time>/``, each giving the
    samples of ``stride`` s, the expert's re-drive from there being their 8 s futures. Returns the
    relabelled points and the refused ones (with the reason)."""
    log = load_log(imported["folder"])
    document = yaml.safe_load((Path(imported["folder"]) / "scenario.yaml").read_text())
    done, refused = [], []
    for at in redrive_points(log, stride):
        try:
            done.append(relabel_at(imported, out, at, reason=f"re-drive point {at:.1f} s", domain=RECORDING_DOMAIN,
                                   until=at + stride + SAMPLE_HORIZON, suffix=f"__t{at:07.2f}", log=log,
                                   document=document))
        except RelabelError as error:
            refused.append({"source": imported["source"], "at": at, "reason": str(error)})
    return done, refused


def relabel_at(imported: dict, out: str | Path, at: float, *, reason: str, domain: str, until: float | None = None,
               suffix: str = "", log: DrivingLog | None = None, document: dict | None = None) -> Relabelled:
    """The imported log relabelled from ``at`` on: ``out/<domain>/<map>/<id><suffix>/``. Its split is
    drawn from ``<domain>/<map>/<id>`` (``episode.json`` ``split_group``): every point of one recording
    lands in the same split. ``log`` and ``document`` (its scenario) are read from the imported
    folder unless the caller, relabelling many points of it, has them already."""
    from planning_sim.expert import drive_episode
    from planning_sim.scenario import ScenarioError, parse_scenario
    from planning_sim.world import World

    source = Path(imported["folder"])
    log = log if log is not None else load_log(source)
    document = document if document is not None else yaml.safe_load((source / "scenario.yaml").read_text())
    map_name = imported["map_id"].replace("/", "_")
    recording_id = f"{log.domain.replace('/', '__')}__{log.log_id}"
    log_id = recording_id + suffix
    folder = Path(out) / domain / map_name / log_id
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    shutil.copyfile(source / "map.osm", folder / "map.osm")
    shutil.copyfile(source / f"map{MAP_ID_SUFFIX}", folder / f"map{MAP_ID_SUFFIX}")
    try:
        redrive = redrive_scenario(log, document, at, folder, until)
        world = World(parse_scenario(redrive, base_dir=folder))
    except ScenarioError as error:
        shutil.rmtree(folder)
        raise RelabelError(f"{imported['source']}: its re-drive is no valid scenario ({error})") from None
    except RelabelError:
        shutil.rmtree(folder)
        raise
    episode = drive_episode(world)
    metrics = episode.summary["metrics"]
    if metrics["at_fault_collisions"] or metrics["red_light_violations"]:
        shutil.rmtree(folder)
        raise RelabelError(f"{imported['source']}: the expert's re-drive from {at:.1f} s collided at fault "
                           f"{metrics['at_fault_collisions']} time(s) and crossed {metrics['red_light_violations']} "
                           "red light(s): no label")
    shift = [_restamped(e, at) for e in episode.ego]
    expert_ego = log_from_states("", "", "expert", "", shift, ()).ego
    # only what a sample reads: its history (CROP_BEFORE s before the re-drive) and the re-drive
    start = at - CROP_BEFORE
    agents = tuple(a for a in (_cropped(agent, start) for agent in log.agents) if a is not None)
    relabelled = DrivingLog(f"{domain}/{map_name}", log_id, "expert", str(imported["source"]),
                            _cropped(_joined(log.ego, expert_ego), start), agents,
                            tuple(_cropped_lights(series, start) for series in log.lights), city=log.city,
                            notes=(*log.notes, f"DAgger: the ego from {at:.2f} s on is the privileged expert's "
                                               "re-drive (planning_learning.dagger)"))
    save_log(relabelled, folder)
    (folder / "scenario.yaml").write_text(f"# DAgger re-drive of {imported['source']} (hplan retrain).\n"
                                          + yaml.safe_dump(redrive, sort_keys=False, width=120))
    # the stack's driving before the re-drive and the re-drive's fallback cycles: in no sample's future
    stack_times = [round(float(t), 6) for t in log.ego.t[(log.ego.t < at - 1e-6) & (log.ego.t >= start - 1.0)]]
    refused = [round(ego.stamp, 6) for ego, plan in zip(shift, episode.plans) if plan is None]
    result = Relabelled(relabelled.uid, str(folder), str(imported["source"]), reason, round(at, 3),
                        round(float(episode.summary["sim_time"]), 2), round(episode.valid_share, 4))
    (folder / "episode.json").write_text(json.dumps({**result.__dict__,
                                                     "split_group": f"{domain}/{map_name}/{recording_id}",
                                                     "fallback_times": stack_times + refused,
                                                     "failures": episode.failures,
                                                     "summary": episode.summary}, indent=1, default=str) + "\n")
    return result


def _restamped(ego, offset: float):
    return dataclasses.replace(ego, stamp=ego.stamp + offset)


__all__ = ["CROP_BEFORE", "EVENT_DOMAIN", "RECORDING_DOMAIN", "RelabelError", "Relabelled", "light_programs",
           "redrive_points", "redrive_scenario", "relabel_at", "relabel_event", "relabel_recording", "trigger_time"]
