"""``hplan evaluate``: open-loop evaluation of the learned planner against its baselines (the
paper's Table 1), every method on the same samples in the same run.

Sources: a dataset of ``hplan data build`` (its manifest's logs of one split), folders of
imported or generated logs, or raw recordings (anything ``hplan data import`` reads: they are
imported into a scratch folder first; unreadable files are named and skipped). Samples are
drawn from each log as ``hplan data build`` draws them (``LogSampler``), every ``stride`` s, so
each method sees exactly the same scenes.

Methods (``METHODS``), each giving 16 poses and speeds at 0.5 s in the ego frame of t:

* ``planner``: the network (a ``model.safetensors``);
* ``constant_velocity``: straight ahead at the current speed;
* ``route_following``: along the route's reference line (``HDMap.corridor`` of the scenario's
  route) at the current speed;
* ``fallback_open_loop``: the safety fallback planner on the scene of t (the logged ego,
  objects and lights as its inputs, the scenario's route), one planner per log fed in time
  order; past the end of its 5 s plan it goes on along its last heading, braking on at its
  last deceleration until it stands, else at its last speed; where it returns no trajectory
  the car stands (counted).

Metrics (``METRICS``) per domain, over the 4 s and 8 s horizons: position, velocity and heading
ADE; the collision ratio (the ego's box along the prediction against every other agent's box at
its recorded pose, at each step); red-light crossings (the front bumper passes a traffic-light
stop line of the route while the log shows it red); the off-corridor ratio (a predicted
rear-axle point outside the route corridor's bounds). Domains are the logs' domains cut to
their first ``domain_depth`` parts (``sim/urban/traffic`` -> ``sim/urban``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from planning_common.geometry import OrientedBox, boxes_overlap, wrap_angle
from planning_common.maps.corridor import StopKind
from planning_common.planning import PlanningInput
from planning_common.provenance import git_state
from planning_common.scene import LightState, Pose2D, TrafficLight, TrafficLightStates
from planning_common.scene_encoder import SceneEncoderParams
from planning_common.vehicle import load_vehicle
from planning_learning.samples import FUTURE_STEP, FUTURE_STEPS, LogSampler, find_logs
from planning_learning.to_bag import objects_at, track_rates, track_state_at

METHODS = ("planner", "constant_velocity", "route_following", "fallback_open_loop")
#: Not a method: the recorded future itself, through the same metrics -- what a perfect imitation
#: would score (a log's own collisions with annotation noise, crossings at the yellow-red change,
#: corner cutting beyond the corridor), to read the other rows against.
LOGGED = "logged"
HORIZONS = (4.0, 8.0)
METRICS = ("pos_ade_4s", "pos_ade_8s", "vel_ade_4s", "vel_ade_8s", "heading_ade_deg_4s", "heading_ade_deg_8s",
           "collision_rate_4s", "collision_rate_8s", "red_light_crossings", "off_corridor_rate")
STEP_TIMES = np.arange(1, FUTURE_STEPS + 1) * FUTURE_STEP


@dataclass
class Prediction:
    """Poses and speeds of one method for N samples, in each sample's ego frame."""

    xy: np.ndarray  # (N, T, 2)
    heading: np.ndarray  # (N, T)
    speed: np.ndarray  # (N, T)


@dataclass
class LogFrames:
    """The evaluated samples of one log and what the metrics need beside them."""

    folder: Path
    domain: str
    uid: str
    samples: dict[str, np.ndarray]
    poses: np.ndarray  # (N, 3) the ego's map-frame pose at each sample time
    predictions: dict[str, Prediction] = field(default_factory=dict)
    fallback_failures: int = 0


# ---------------------------------------------------------------------------- sources


def resolve_sources(sources: Sequence[str | Path], split: str | None, scratch: Path,
                    echo: Callable[[str], None]) -> tuple[list[Path], list[dict], dict]:
    """The log folders to evaluate, the sources skipped (with the reason) and what was read."""
    from planning_learning.real_import import import_all

    folders: list[Path] = []
    skipped: list[dict] = []
    described = {"sources": [], "split": split}
    for number, source in enumerate(map(Path, sources)):
        if (source / "index.json").is_file():  # a dataset: its manifest's logs of the split
            index = json.loads((source / "index.json").read_text())
            chosen = [m for m in index["logs"] if split in (None, "all") or m["split"] == split]
            missing = [m["folder"] for m in chosen if not Path(m["folder"]).is_dir()]
            for folder in missing:
                skipped.append({"source": folder, "reason": "log folder of the dataset manifest is missing"})
            folders += [Path(m["folder"]) for m in chosen if Path(m["folder"]).is_dir()]
            described["sources"].append({"dataset": str(source), "index_sha256": hashlib.sha256(
                (source / "index.json").read_bytes()).hexdigest(), "logs": len(chosen)})
            continue
        logs = find_logs([source])
        if logs:  # imported or generated logs
            folders += logs
            described["sources"].append({"logs": str(source), "count": len(logs)})
            continue
        out = scratch / f"import_{number}"  # raw recordings: import them first
        report = import_all(source, out, echo=echo)
        skipped += [{"source": e["source"], "reason": e["reason"]} for e in report.get("skipped_sources", [])]
        imported = find_logs([out])
        folders += imported
        described["sources"].append({"recordings": str(source), "imported": len(imported),
                                     "skipped": report.get("skipped", 0)})
    return folders, skipped, described


# ---------------------------------------------------------------------------- one log


def _to_ego(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = points - pose[:2]
    return np.stack((c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]), axis=-1)


def _to_map(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.stack((pose[0] + c * points[..., 0] - s * points[..., 1],
                     pose[1] + s * points[..., 0] + c * points[..., 1]), axis=-1)


class _LogContext:
    """What the metrics and the baselines of one ego of a log need: the map, the route and its
    corridor, a fallback planner, the ego's box and the other tracks.

    ``ego_index`` 0 is the log's ego (rear axle, the vehicle file's box, the scenario's route);
    a pseudo-ego (another vehicle's track, box centre, its own box) follows the route its track
    records (``LogSampler``'s), and the fallback plans for it from its rear axle, assumed where the
    vehicle file puts it behind the centre. The log's own ego then is one of the others."""

    def __init__(self, sampler: LogSampler, ego_index: int = 0) -> None:
        from planning_common.scene import Route
        from planning_sim.scenario import load_scenario
        from safety_fallback_node.core import FallbackPlanner

        self.sampler = sampler
        self.log = sampler.log
        self.hdmap = sampler.hdmap
        vehicle = load_vehicle().dimensions
        tracks = (self.log.ego, *self.log.agents)
        self.ego_track = tracks[ego_index]
        centre_ahead = 0.5 * (vehicle.rear_axle_to_front_bumper - vehicle.rear_axle_to_rear_bumper)
        if ego_index == 0:
            scenario = load_scenario(sampler.folder / "scenario.yaml")
            plan = self.hdmap.plan_route(scenario.ego.start, scenario.ego.goal)
            self.route = plan.to_route(0.0)
            self.corridor = self.hdmap.corridor(plan)
            self.box = (vehicle.rear_axle_to_front_bumper, vehicle.rear_axle_to_rear_bumper, vehicle.width)
            self.reference_ahead = 0.0  # the ego's reference is its rear axle, as the fallback's
            self.others = self.log.agents
        else:
            lanelets = sampler._recorded_route(self.ego_track, float(self.ego_track.t[0]))
            if not lanelets:
                raise ValueError(f"track {self.ego_track.id} passes no lanelet")
            end = self.hdmap.lane(lanelets[-1]).centerline
            goal = Pose2D(float(end[-1, 0]), float(end[-1, 1]),
                          math.atan2(*(end[-1] - end[-2])[::-1]))
            self.route = Route(0.0, self.hdmap.map_id, tuple(lanelets), goal)
            self.corridor = self.hdmap.corridor(lanelets)
            half = 0.5 * self.ego_track.length
            self.box = (half, half, self.ego_track.width)
            self.reference_ahead = centre_ahead  # its reference is its centre, ahead of its rear axle
            # the recording car, moved from its rear axle to its box centre
            ego = self.log.ego
            shifted = dataclasses.replace(ego, x=ego.x + centre_ahead * np.cos(ego.heading),
                                          y=ego.y + centre_ahead * np.sin(ego.heading))
            self.others = tuple(t for k, t in enumerate(tracks) if k not in (0, ego_index)) + (shifted,)
        self.fallback = FallbackPlanner(self.hdmap)
        self.front = self.box[0]
        # computed once per log, not once per sample and method
        self._ego_rates = track_rates(self.ego_track)
        self._unwrapped: dict[int, np.ndarray] = {}
        self._s0: dict[tuple[float, float], float] = {}
        self.light_stops = [stop for stop in self.corridor.stops if stop.kind is StopKind.TRAFFIC_LIGHT]

    def unwrapped(self, track) -> np.ndarray:
        """``track``'s heading unwrapped (interpolated the short way across +-pi), once per track."""
        if id(track) not in self._unwrapped:
            self._unwrapped[id(track)] = np.unwrap(track.heading)
        return self._unwrapped[id(track)]

    def s_at(self, pose: np.ndarray) -> float:
        """The arc length of a sample's ego pose on the route, once per pose (every method asks)."""
        key = (float(pose[0]), float(pose[1]))
        if key not in self._s0:
            self._s0[key] = float(self.s_of(pose[None, :2]).s[0])
        return self._s0[key]

    def s_of(self, xy: np.ndarray, s_near: float | None = None):
        window = None if s_near is None else (s_near - 30.0, s_near + 300.0)
        return self.corridor.frenet(xy, s_range=window)

    def route_following(self, pose: np.ndarray, v0: float) -> tuple[np.ndarray, np.ndarray]:
        s0 = self.s_at(pose)
        profile = self.corridor.at(s0 + v0 * STEP_TIMES)
        xy = _to_ego(np.column_stack((profile.x, profile.y)), pose)
        return xy, wrap_angle(profile.heading - pose[2])

    def fallback_open_loop(self, t: float, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        state = track_state_at(self.ego_track, t, self._ego_rates, self.unwrapped(self.ego_track))
        back = self.reference_ahead  # from the reference point to the rear axle the fallback plans for
        h = state.pose.heading
        ego = dataclasses.replace(state, pose=Pose2D(state.pose.x - back * math.cos(h), state.pose.y - back * math.sin(h),
                                                      h))
        lights = TrafficLightStates(t, tuple(TrafficLight(r, s) for r, s in self.log.lights_at(t).items()))
        objects = objects_at(self.others, t)
        output = self.fallback.plan(PlanningInput(now=t, ego=ego, objects=objects, lights=lights, route=self.route))
        trajectory = output.trajectory
        if trajectory is None or len(trajectory.t) < 2:
            return None
        # The fallback plans a shorter horizon (5 s). Past its end the plan goes on along its last
        # heading: braking on at its last deceleration until it stands, else at its last speed.
        times = np.clip(STEP_TIMES, trajectory.t[0], trajectory.t[-1])
        beyond = np.maximum(STEP_TIMES - trajectory.t[-1], 0.0)
        heading = np.interp(times, trajectory.t, np.unwrap(trajectory.heading))
        v_end, a_end = float(trajectory.velocity[-1]), min(0.0, float(trajectory.acceleration[-1]))
        coast = beyond if a_end >= 0.0 else np.minimum(beyond, v_end / -a_end)
        speed = np.where(beyond > 0.0, np.maximum(0.0, v_end + a_end * beyond),
                         np.interp(times, trajectory.t, trajectory.velocity))
        further = v_end * coast + 0.5 * a_end * coast ** 2
        x = np.interp(times, trajectory.t, trajectory.x) + (back + further) * np.cos(heading)
        y = np.interp(times, trajectory.t, trajectory.y) + (back + further) * np.sin(heading)
        return _to_ego(np.column_stack((x, y)), pose), wrap_angle(heading - pose[2]), speed

    # ------------------------------------------------------------------ metrics of one prediction

    def collides(self, t: float, pose: np.ndarray, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """(T,) whether the ego box along the prediction overlaps any other track's box there."""
        world = _to_map(xy, pose)
        world_heading = heading + pose[2]
        hit = np.zeros(len(xy), dtype=bool)
        front, rear, width = self.box
        reach = 0.5 * math.hypot(front + rear, width)
        ahead = 0.5 * (front - rear)
        centre = world + ahead * np.column_stack((np.cos(world_heading), np.sin(world_heading)))
        times = t + STEP_TIMES
        for track in self.others:
            inside = (times >= track.t[0] - 1e-6) & (times <= track.t[-1] + 1e-6)
            if not inside.any():
                continue
            ax = np.interp(times, track.t, track.x)
            ay = np.interp(times, track.t, track.y)
            near = inside & (np.hypot(ax - centre[:, 0], ay - centre[:, 1])
                             <= reach + 0.5 * math.hypot(track.length, track.width) + 0.1)
            for k in np.flatnonzero(near & ~hit):
                agent_heading = float(np.interp(times[k], track.t, self.unwrapped(track)))
                ego_box = OrientedBox(float(centre[k, 0]), float(centre[k, 1]), float(world_heading[k]),
                                      front + rear, width)
                other = OrientedBox(float(ax[k]), float(ay[k]), agent_heading, max(track.length, 0.1),
                                    max(track.width, 0.1))
                hit[k] = boxes_overlap(ego_box, other)
        return hit

    def runs_red(self, t: float, pose: np.ndarray, xy: np.ndarray) -> bool:
        """Whether the front bumper passes a red traffic-light stop line of the route: the light's
        state when the bumper reaches the line, its time interpolated between the prediction's
        steps (a step is 0.5 s: the step after the line would judge up to that much late)."""
        if not self.light_stops:
            return False
        s0 = self.s_at(pose)
        front0 = s0 + self.front
        s = np.concatenate(([front0], self.s_of(_to_map(xy, pose), s0).s + self.front))
        times = np.concatenate(([0.0], STEP_TIMES))
        for stop in self.light_stops:
            if not front0 < stop.s <= float(s.max()):
                continue
            k = int(np.argmax(s >= stop.s))  # >= 1: the bumper starts before the line
            share = (stop.s - s[k - 1]) / max(float(s[k] - s[k - 1]), 1e-9)
            reached = times[k - 1] + float(np.clip(share, 0.0, 1.0)) * (times[k] - times[k - 1])
            state = self.log.lights_at(t + reached).get(stop.regulatory_element_id, LightState.UNKNOWN)
            if state == LightState.RED:
                return True
        return False

    def off_corridor(self, pose: np.ndarray, xy: np.ndarray) -> bool:
        s0 = self.s_at(pose)
        f = self.s_of(_to_map(xy, pose), s0)
        inside = (f.lateral <= f.left_bound + 1e-6) & (f.lateral >= f.right_bound - 1e-6) \
            & (f.s >= -1e-6) & (f.s <= self.corridor.length + 1e-6)
        return not bool(np.all(inside))


PSEUDO_EGO_SUFFIX = " (pseudo-ego)"


def _frames(folder: Path, stride: float, pseudo_ego: bool, skipped: list[dict],
            encoder: SceneEncoderParams | None = None) -> list[tuple[LogFrames, _LogContext]]:
    """The evaluated samples of one log, one ``LogFrames`` per ego: the log's own, and with
    ``pseudo_ego`` every other vehicle that serves as one (its domain marked ``PSEUDO_EGO_SUFFIX``).
    A pseudo-ego whose route gives no corridor is skipped with the reason."""
    from planning_learning.samples import FilterReport

    sampler = LogSampler(folder, stride=stride, pseudo_ego=pseudo_ego, encoder=encoder)
    by_ego: dict[int, list[dict]] = {}
    for ego_index, row in sampler.windows(FilterReport()):
        by_ego.setdefault(ego_index, []).append(row)
    log = sampler.log
    tracks = (log.ego, *log.agents)
    built = []
    for ego_index, rows in by_ego.items():
        track = tracks[ego_index]
        try:
            context = _LogContext(sampler, ego_index)
        except Exception as error:  # noqa: BLE001 -- one unusable pseudo-ego never stops the log
            if ego_index == 0:
                raise
            skipped.append({"source": f"{folder} track {track.id}", "reason": f"{type(error).__name__}: {error}"})
            continue
        samples = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
        times = samples["time"]
        poses = np.column_stack((np.interp(times, track.t, track.x), np.interp(times, track.t, track.y),
                                 wrap_angle(np.interp(times, track.t, context.unwrapped(track)))))
        domain = log.domain if ego_index == 0 else log.domain + PSEUDO_EGO_SUFFIX
        uid = log.uid if ego_index == 0 else f"{log.uid}#{track.id}"
        built.append((LogFrames(folder, domain, uid, samples, poses), context))
    return built


def _predict_baselines(frames: LogFrames, context: _LogContext) -> None:
    n = len(frames.poses)
    v0 = np.linalg.norm(frames.samples["agents"][:, 0, -1, 4:6], axis=-1)
    cv_xy = np.zeros((n, FUTURE_STEPS, 2))
    cv_xy[..., 0] = v0[:, None] * STEP_TIMES
    frames.predictions["constant_velocity"] = Prediction(cv_xy, np.zeros((n, FUTURE_STEPS)),
                                                         np.repeat(v0[:, None], FUTURE_STEPS, axis=1))
    route_xy, route_heading = zip(*(context.route_following(pose, float(v)) for pose, v in zip(frames.poses, v0)))
    frames.predictions["route_following"] = Prediction(np.array(route_xy), np.array(route_heading),
                                                       np.repeat(v0[:, None], FUTURE_STEPS, axis=1))
    xy, heading, speed = [], [], []
    for t, pose in zip(frames.samples["time"], frames.poses):
        planned = context.fallback_open_loop(float(t), pose)
        if planned is None:
            frames.fallback_failures += 1
            planned = (np.zeros((FUTURE_STEPS, 2)), np.zeros(FUTURE_STEPS), np.zeros(FUTURE_STEPS))
        xy.append(planned[0])
        heading.append(planned[1])
        speed.append(planned[2])
    frames.predictions["fallback_open_loop"] = Prediction(np.array(xy), np.array(heading), np.array(speed))
    future = frames.samples["future"].astype(np.float64)
    frames.predictions[LOGGED] = Prediction(future[..., 0:2], future[..., 2], future[..., 3])


def predict_network(network, samples: dict[str, np.ndarray], batch: int = 256) -> Prediction:
    import torch

    from behavior_planner_node.network import INPUT_NAMES, outputs_by_name

    parts = []
    with torch.no_grad():
        for start in range(0, len(samples["future"]), batch):
            inputs = tuple(torch.from_numpy(np.ascontiguousarray(samples[name][start:start + batch]))
                           for name in INPUT_NAMES)
            out = outputs_by_name(network(*inputs))
            parts.append((out["positions"].numpy(), out["heading"].numpy(), out["velocity"].numpy()))
    return Prediction(*(np.concatenate([p[k] for p in parts]).astype(np.float64) for k in range(3)))


# ---------------------------------------------------------------------------- metrics


def _metrics_of(frames: LogFrames, context: _LogContext, prediction: Prediction) -> dict[str, np.ndarray]:
    """Per-sample values of every metric (averaged later over a domain's samples)."""
    future = frames.samples["future"].astype(np.float64)
    position_error = np.linalg.norm(prediction.xy - future[..., 0:2], axis=-1)
    speed_error = np.abs(prediction.speed - future[..., 3])
    heading_error = np.degrees(np.abs(wrap_angle(prediction.heading - future[..., 2])))
    values: dict[str, list] = {name: [] for name in METRICS}
    for horizon in HORIZONS:
        steps = STEP_TIMES <= horizon + 1e-9
        tag = f"{horizon:.0f}s"
        values[f"pos_ade_{tag}"] = position_error[:, steps].mean(axis=1)
        values[f"vel_ade_{tag}"] = speed_error[:, steps].mean(axis=1)
        values[f"heading_ade_deg_{tag}"] = heading_error[:, steps].mean(axis=1)
    hits = np.array([context.collides(float(t), pose, xy, h) for t, pose, xy, h in
                     zip(frames.samples["time"], frames.poses, prediction.xy, prediction.heading)])
    for horizon in HORIZONS:
        values[f"collision_rate_{horizon:.0f}s"] = hits[:, STEP_TIMES <= horizon + 1e-9].any(axis=1).astype(float)
    values["red_light_crossings"] = np.array([float(context.runs_red(float(t), pose, xy)) for t, pose, xy in
                                              zip(frames.samples["time"], frames.poses, prediction.xy)])
    values["off_corridor_rate"] = np.array([float(context.off_corridor(pose, xy)) for pose, xy in
                                            zip(frames.poses, prediction.xy)])
    return values


def _draw(frames: LogFrames, method: str, folder: Path, domain: str) -> None:
    from planning_learning.figures import draw_sample

    n = len(frames.poses)
    prediction = frames.predictions[method]
    for k in sorted({n // 4, n // 2, (3 * n) // 4}):
        sample = {key: value[k] for key, value in frames.samples.items()}
        name = f"{domain.replace('/', '_')}_{frames.uid.replace('/', '_')}_{float(sample['time']):.1f}s.png"
        draw_sample(sample, prediction.xy[k], prediction.speed[k], folder / name,
                    f"{frames.uid} t={float(sample['time']):.1f} s ({method})")


def _domain_of(domain: str, depth: int) -> str:
    suffix = PSEUDO_EGO_SUFFIX if domain.endswith(PSEUDO_EGO_SUFFIX) else ""
    return "/".join(domain.removesuffix(suffix).split("/")[:depth]) + suffix


def _git_commit() -> str:
    """The checkout's commit, with ``-dirty`` where tracked files differ from it."""
    state = git_state()
    return state["commit"] + ("-dirty" if state["dirty"] else "")


FIGURES_PER_DOMAIN = 3


def evaluate(model: str | Path | None, sources: Sequence[str | Path], *, split: str | None = "val",
             stride: float = 0.5, domain_depth: int = 2, echo: Callable[[str], None] = print,
             figures: str | Path | None = None, agents: str = "ego") -> dict:
    """The evaluation report: per domain, the sample count and every method's metrics. With
    ``figures``, BEV figures of the first log's samples at a quarter, half and three quarters of
    each domain (the planner's prediction, else route following's). ``agents="all"`` adds the
    pseudo-ego windows, reported as domains of their own (``PSEUDO_EGO_SUFFIX``)."""
    from behavior_planner_node.model_file import load_model
    from planning_common.scene_encoder import load_encoder_params

    if model is not None:
        from behavior_planner_node.inference import model_file

        model = model_file(model, "torch")  # a model folder (models/<name>/) or its model.safetensors
    # the frames are encoded as the model was trained to read them (its file records the encoder)
    loaded = load_model(model) if model is not None else None
    encoder = loaded.network.scene if loaded is not None else load_encoder_params()
    methods = (METHODS if loaded is not None else METHODS[1:]) + (LOGGED,)
    per_domain: dict[str, dict[str, dict[str, list]]] = {}
    counts: dict[str, int] = {}
    failures: dict[str, int] = {}
    logs_used: list[dict] = []
    drawn: set[str] = set()
    collected: list[dict[str, np.ndarray]] = []  # every evaluated sample, for the counterfactual tests
    with tempfile.TemporaryDirectory(prefix="hplan-evaluate-") as scratch:
        folders, skipped, described = resolve_sources(sources, split, Path(scratch), echo)
        for folder in folders:
            try:
                built = _frames(folder, stride, agents == "all", skipped, encoder)
            except Exception as error:  # noqa: BLE001 -- a bad log is named and skipped, the rest goes on
                skipped.append({"source": str(folder), "reason": f"{type(error).__name__}: {error}"})
                echo(f"SKIPPED {folder}: {error}")
                continue
            for frames, context in built:
                _predict_baselines(frames, context)
                if loaded is not None:
                    frames.predictions["planner"] = predict_network(loaded.network, frames.samples)
                domain = _domain_of(frames.domain, domain_depth)
                counts[domain] = counts.get(domain, 0) + len(frames.poses)
                failures[domain] = failures.get(domain, 0) + frames.fallback_failures
                logs_used.append({"uid": frames.uid, "domain": frames.domain, "samples": len(frames.poses)})
                if loaded is not None and not frames.domain.endswith(PSEUDO_EGO_SUFFIX):
                    collected.append(frames.samples)
                if figures is not None and domain not in drawn:
                    drawn.add(domain)
                    _draw(frames, methods[0], Path(figures), domain)
                for method in methods:
                    values = _metrics_of(frames, context, frames.predictions[method])
                    bucket = per_domain.setdefault(domain, {}).setdefault(method, {})
                    for name, array in values.items():
                        bucket.setdefault(name, []).append(np.asarray(array, dtype=float))
                echo(f"{frames.uid}: {len(frames.poses)} samples")
    domains = {}
    for domain in sorted(per_domain):
        entry = {"samples": counts[domain], "fallback_open_loop_without_trajectory": failures[domain]}
        for method in methods:
            merged = {name: np.concatenate(parts) for name, parts in per_domain[domain][method].items()}
            entry[method] = {name: (float(np.sum(v)) if name == "red_light_crossings" else float(np.mean(v)))
                             for name, v in merged.items()}
        domains[domain] = entry
    provenance = {"git_commit": _git_commit(), "split": split, "stride_s": stride, "domain_depth": domain_depth,
                  "agents": agents, "scene_encoder": dataclasses.asdict(encoder),
                  "data": described, "data_hash": hashlib.sha256(json.dumps(
                      logs_used, sort_keys=True).encode()).hexdigest(), "logs": logs_used, "skipped": skipped}
    if loaded is not None:
        provenance.update({"model_name": loaded.name, "model_version": loaded.version, "model_sha256": loaded.sha256,
                           "model_manifest_sha256": loaded.metadata.get("manifest_sha256", ""),
                           "train_config": json.loads(loaded.metadata.get("train_config", "{}"))})
    report = {"model": str(model) if model is not None else None, "domains": domains, "provenance": provenance}
    if loaded is not None and collected:
        from planning_learning.counterfactual import run_counterfactuals

        merged = {key: np.concatenate([c[key] for c in collected]) for key in collected[0]}
        report["counterfactuals"] = run_counterfactuals(loaded.network, merged,
                                                        load_vehicle().dimensions.rear_axle_to_front_bumper)
    return report


# ---------------------------------------------------------------------------- output

_COLUMNS = (("pos_ade_4s", "ADE 4 s [m]", 2), ("pos_ade_8s", "ADE 8 s [m]", 2), ("vel_ade_8s", "vel ADE 8 s [m/s]", 2),
            ("heading_ade_deg_8s", "heading ADE 8 s [deg]", 1), ("collision_rate_4s", "coll. 4 s [%]", 1),
            ("collision_rate_8s", "coll. 8 s [%]", 1), ("red_light_crossings", "red-light crossings", 0),
            ("off_corridor_rate", "off-corridor [%]", 1))


def markdown_table(report: dict) -> str:
    lines = []
    p = report["provenance"]
    lines.append(f"Evaluation of `{p.get('model_name', 'no model')}` "
                 f"({p.get('model_version', '-')}, sha256 {p.get('model_sha256', '-')[:12]}), commit "
                 f"{p['git_commit'][:12]}, split {p['split']}, stride {p['stride_s']} s, data hash "
                 f"{p['data_hash'][:12]}")
    lines.append("")
    lines.append("| domain | samples | method | " + " | ".join(c[1] for c in _COLUMNS) + " |")
    lines.append("|---" * (3 + len(_COLUMNS)) + "|")
    for domain, entry in report["domains"].items():
        for method in (*METHODS, LOGGED):
            if method not in entry:
                continue
            cells = []
            for key, _, digits in _COLUMNS:
                value = entry[method][key]
                if key.endswith("rate") or key.startswith("collision"):
                    value *= 100.0
                cells.append(f"{value:.{digits}f}")
            lines.append(f"| {domain} | {entry['samples']} | {method} | " + " | ".join(cells) + " |")
    for name, entry in report.get("counterfactuals", {}).items():
        if entry["frames"]:
            lines.append(f"\nCounterfactual {name}: {entry['frames']} frames, edited frames pass "
                         f"{100 * entry['edited_pass_rate']:.1f} %, paired frames pass "
                         f"{100 * entry['paired_pass_rate']:.1f} %, both {100 * entry['pass_rate']:.1f} %")
        else:
            lines.append(f"\nCounterfactual {name}: no qualifying frames")
    return "\n".join(lines) + "\n"


__all__ = ["HORIZONS", "LOGGED", "METHODS", "METRICS", "evaluate", "markdown_table", "predict_network", "resolve_sources"]
