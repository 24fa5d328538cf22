"""``hplan data build``: logs (imported or generated) become training samples, sharded.

A sample is the encoded scene at time t (``planning_common.scene_encoder``) and the ego's
future: ``FUTURE_STEPS`` steps of ``FUTURE_STEP`` s, each ``[x, y, heading, speed]`` in the
ego frame of t. Each agent row of the scene carries its own recorded future too
(``agent_future``: ``AGENT_FUTURE_STEPS`` positions ``[x, y]`` in that frame, and
``agent_future_valid``; the ego's row and padding are invalid), the target of the network's
auxiliary object prediction. Samples are taken every ``stride`` s of a log where 2 s of history and the whole
future exist. With ``pseudo_ego`` every moving vehicle of a log with that much history and
future also serves as an ego (marked ``pseudo_ego``; the recording car is then one of its agents).

The route of a sample: for a generated episode, its scenario's route and goal (a real
destination, as a navigation goal on the car); for a real log, the lanelets its recorded path
passes from t on, extended along successors (the straightest at forks) at least
``ROUTE_BEYOND`` m beyond the log's end, and no goal -- it never ends where the recording ends.

Filtering removes samples inconsistent with the driving context, counted by reason:
``off_map`` (the ego on no lanelet), ``teleport`` (a jump between samples no car makes),
``implausible_speed``, ``implausible_yaw_rate``, ``fallback_in_future`` (a generated episode
whose fallback drove within the future window: not the expert's driving); ``short_future`` and
``short_history`` are windows that do not fit. Splits are by log, never by sample (``split_of``: a hash of the log's
unique id, or of the recording a DAgger re-drive point was cut from: ``episode.json`` ``split_group``),
written into the manifest with the exact logs of each split.

Storage: ``shard_NNNNN.npz`` (arrays only, ``allow_pickle=False``) and ``index.json`` with each
shard's sample count and SHA-256, the split manifest and the filter report. ``load_shards``
checks every shard; a damaged one is reported and skipped, and the rest loads.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
import yaml

from planning_common.scene import ObjectClass, Pose2D
from planning_common.scene_encoder import AgentHistory, SceneEncoderParams, SceneInput, encoder_for, \
    load_encoder_params
from planning_common.scene_history import TrackTable
from planning_learning.driving_log import DrivingLog, Track, load_log
from planning_learning.lanes import end_heading, start_heading

FUTURE_STEPS = 16
FUTURE_STEP = 0.5  # s
#: The agents' recorded futures (the network's auxiliary prediction target): 3 s at FUTURE_STEP.
AGENT_FUTURE_STEPS = 6
ROUTE_BEYOND = 150.0  # m
SHARD_SIZE = 2048
#: Version 2 added the agents' futures (version 1 datasets also predate traffic lights in samples).
DATASET_FORMAT_VERSION = 2
#: Plausibility bounds of the filter.
MAX_SPEED = 45.0  # m/s
MAX_YAW_RATE = 1.5  # rad/s (while faster than 2 m/s)
MAX_JUMP_SPEED = 60.0  # m/s between consecutive samples: faster is a teleport
SPLITS = (("train", 0.8), ("val", 0.1), ("test", 0.1))
VEHICLES = (ObjectClass.CAR, ObjectClass.TRUCK, ObjectClass.BUS)


def split_of(uid: str) -> str:
    """The split of a log: a stable hash of its unique id, never of a sample."""
    u = int(hashlib.sha256(uid.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF
    edge = 0.0
    for name, share in SPLITS:
        edge += share
        if u <= edge:
            return name
    return SPLITS[-1][0]


def find_logs(roots) -> list[Path]:
    """Every log folder (``log.json`` with ``scenario.yaml`` beside it) under ``roots``."""
    found = set()
    for root in roots:
        root = Path(root)
        candidates = [root] if (root / "log.json").is_file() else [p.parent for p in root.rglob("log.json")]
        found.update(c for c in candidates if (c / "scenario.yaml").is_file())
    return sorted(found)


def _columns(track: Track) -> np.ndarray:
    """``track``'s samples as ``TrackTable`` takes them: (len, 6) t, x, y, heading unwrapped (so that
    it turns the short way across +-pi), vx, vy."""
    return np.column_stack((track.t, track.x, track.y, np.unwrap(track.heading), track.vx, track.vy))


@dataclass
class FilterReport:
    kept: int = 0
    removed: dict[str, int] = field(default_factory=dict)

    def remove(self, reason: str) -> None:
        self.removed[reason] = self.removed.get(reason, 0) + 1


class LogSampler:
    """The samples of one log."""

    def __init__(self, folder: Path, *, stride: float, pseudo_ego: bool,
                 encoder: SceneEncoderParams | None = None) -> None:
        from planning_sim.scenario import ScenarioError, load_map, parse_scenario

        self.folder = folder
        self.log: DrivingLog = load_log(folder)
        # The map, start and goal are what a sample needs: the agents' replay tracks (most of an
        # imported scene's loading time) come from the log, so they are not parsed again.
        try:
            document = yaml.safe_load((folder / "scenario.yaml").read_text())
        except (OSError, yaml.YAMLError) as error:
            raise ScenarioError(f"{folder / 'scenario.yaml'}: unreadable ({error})") from None
        if isinstance(document, dict):
            document = {**document, "agents": []}
        scenario = parse_scenario(document, base_dir=folder)
        self.hdmap = load_map(scenario.map)  # the one the scenario loaded (cached per process)
        self.encoder = encoder_for(self.hdmap, encoder)  # None: the shipped configuration
        self.params = self.encoder.params
        self.stride = stride
        self.pseudo_ego = pseudo_ego
        self.simulated = self.log.source_format == "expert"
        self._lanelet_cache: dict[int, tuple[np.ndarray, tuple[int, ...]]] = {}
        #: every track, the ego's first, interpolated together: a sample reads dozens of them
        self.tracks = (self.log.ego, *self.log.agents)
        self._table = TrackTable([_columns(track) for track in self.tracks])
        # A generated episode's cycles where the fallback drove (expert_data): not the expert's driving.
        self._fallback_times = np.zeros(0)
        #: what the log's split is drawn from: its uid, or the recording it was cut from (a DAgger re-drive
        #: point, ``planning_learning.dagger``), so that one drive's pieces never straddle two splits
        self.split_key = self.log.uid
        episode = folder / "episode.json"
        if self.simulated and episode.is_file():
            record = json.loads(episode.read_text())
            self._fallback_times = np.asarray(record.get("fallback_times", []), dtype=float)
            self.split_key = str(record.get("split_group") or self.log.uid)
        if self.simulated:
            plan = self.hdmap.plan_route(scenario.ego.start, scenario.ego.goal)
            self._route, self._goal = tuple(plan.lanelet_ids), scenario.ego.goal
        else:
            self._route, self._goal = None, None

    def _frame_lanelets(self, track: Track) -> tuple[np.ndarray, tuple[int, ...]]:
        """The lanelet each frame of ``track`` matches (-1: none), and the extension of its last
        lanelet along successors (the straightest at forks) ``ROUTE_BEYOND`` m beyond; once per track."""
        key = id(track)
        if key not in self._lanelet_cache:
            ids = np.full(len(track.t), -1, dtype=np.int64)
            for k in range(len(track.t)):
                matches = self.hdmap.match(Pose2D(float(track.x[k]), float(track.y[k]), float(track.heading[k])),
                                           max_distance=1.0, max_heading_error=1.0)
                if matches:
                    ids[k] = matches[0].lanelet_id
            extension: list[int] = []
            last = next((int(i) for i in ids[::-1] if i >= 0), None)
            remaining = ROUTE_BEYOND
            while last is not None and remaining > 0.0:
                onward = [s for s in self.hdmap.successors(last) if s not in extension and s not in ids]
                if not onward:
                    break
                heading_out = end_heading(self.hdmap.lane(last).centerline)
                last = min(onward, key=lambda s: abs(math.remainder(
                    start_heading(self.hdmap.lane(s).centerline) - heading_out, 2 * math.pi)))
                extension.append(last)
                remaining -= self.hdmap.lane(last).length
            self._lanelet_cache[key] = (ids, tuple(extension))
        return self._lanelet_cache[key]

    def _recorded_route(self, track: Track, t: float) -> tuple[int, ...]:
        """The lanelets ``track`` passes from ``t`` on, extended ``ROUTE_BEYOND`` m beyond its end."""
        ids, extension = self._frame_lanelets(track)
        route: list[int] = []
        for lanelet_id in ids[track.t >= t - 1e-6]:
            if lanelet_id >= 0 and int(lanelet_id) not in route:
                route.append(int(lanelet_id))
        return tuple(route) + tuple(e for e in extension if e not in route) if route else ()

    def _histories(self, indices: list[int], as_ids: list[int], t: float) -> list[AgentHistory]:
        """The encoder's histories at ``t`` of the tracks ``indices``, named ``as_ids``."""
        times = t + (np.arange(self.params.history_steps) - (self.params.history_steps - 1)) * self.params.history_step
        states, valid = self._table.at(times, np.array(indices, dtype=np.int64))
        return [AgentHistory(as_id, self.tracks[k].object_class, self.tracks[k].length, self.tracks[k].width,
                             states[row], valid[row]) for row, (k, as_id) in enumerate(zip(indices, as_ids))]

    def samples(self, report: FilterReport) -> Iterator[dict]:
        for _, sample in self.windows(report):
            yield sample

    def windows(self, report: FilterReport) -> Iterator[tuple[int, dict]]:
        """Each sample with the index of the track it is the ego of (0: the log's ego, else the
        pseudo-ego's index in ``(log.ego, *log.agents)``)."""
        tracks = self.tracks
        egos = [0]
        if self.pseudo_ego:
            egos += [k for k, tr in enumerate(tracks) if k > 0 and tr.object_class in VEHICLES
                     and tr.duration >= 10.0 and float(np.max(tr.speed)) > 2.0]
        history_span = (self.params.history_steps - 1) * self.params.history_step
        future_times = np.arange(1, FUTURE_STEPS + 1) * FUTURE_STEP
        for ego_index in egos:
            ego = tracks[ego_index]
            t = float(ego.t[0])
            while t <= float(ego.t[-1]) + 1e-9:
                if t - history_span < ego.t[0] - 1e-6:
                    report.remove("short_history")
                elif t + FUTURE_STEPS * FUTURE_STEP > ego.t[-1] + 1e-6:
                    report.remove("short_future")
                else:
                    sample = self._sample(tracks, ego_index, t, future_times, report)
                    if sample is not None:
                        report.kept += 1
                        yield ego_index, sample
                t = round(t + self.stride, 6)

    def _sample(self, tracks, ego_index: int, t: float, future_times: np.ndarray,
                report: FilterReport) -> dict | None:
        ego = tracks[ego_index]
        window = (ego.t >= t - 2.0 - 1e-6) & (ego.t <= t + FUTURE_STEPS * FUTURE_STEP + 1e-6)
        tw, xw, yw = ego.t[window], ego.x[window], ego.y[window]
        if len(tw) > 1:
            jump = np.hypot(np.diff(xw), np.diff(yw)) / np.maximum(np.diff(tw), 1e-6)
            if float(np.max(jump)) > MAX_JUMP_SPEED:
                report.remove("teleport")
                return None
            if float(np.max(ego.speed[window])) > MAX_SPEED:
                report.remove("implausible_speed")
                return None
            yaw_rate = np.abs(np.diff(np.unwrap(ego.heading[window])) / np.maximum(np.diff(tw), 1e-6))
            if float(np.max(np.where(ego.speed[window][1:] > 2.0, yaw_rate, 0.0))) > MAX_YAW_RATE:
                report.remove("implausible_yaw_rate")
                return None
        if ego_index == 0 and self._fallback_times.size and np.any(
                (self._fallback_times >= t - 1e-6) & (self._fallback_times <= t + FUTURE_STEPS * FUTURE_STEP + 1e-6)):
            report.remove("fallback_in_future")  # its label would teach the fallback's driving
            return None
        # Every track there now (the ego among them) at t, in one pass: the ego's pose, and the others'
        # distances from it.
        table = self._table
        there = np.flatnonzero((table.first <= t + 1e-6) & (t + 1e-6 <= table.last + 2e-6))
        now = table.at(np.array([t]), there)[0][:, 0]
        x0, y0, h0 = now[there == ego_index][0, :3]
        if not self.hdmap.match(Pose2D(x0, y0, h0), max_distance=2.0, max_heading_error=math.pi):
            report.remove("off_map")
            return None
        if self.simulated and ego_index == 0:
            route, goal = self._route, self._goal
        else:
            route, goal = self._recorded_route(ego, t), None
        # The agents the encoder will keep -- there now, within its radius, the nearest first (ties by id)
        # -- chosen before their histories are built: a busy real scene has over a hundred tracks.
        # a coarse cut in numpy, then the exact distance of what is left
        positions = now[:, :2]
        close = (there != ego_index) & (np.hypot(positions[:, 0] - x0, positions[:, 1] - y0)
                                        <= self.params.radius + 2e-3)
        nearby = []
        for k, (x, y) in zip(there[close].tolist(), positions[close].tolist()):
            distance = math.hypot(x - x0, y - y0)
            if distance <= self.params.radius + 1e-3:
                # an agent keeps its object id where the log has one (as the node's live scene does)
                nearby.append((distance, int(tracks[k].id) if tracks[k].id.isdigit() else k, k))
        nearby.sort(key=lambda entry: entry[:2])
        kept = nearby[: self.params.max_agents - 1]
        indices = [ego_index] + [k for _, _, k in kept]  # the ego first, then the agents kept
        ego_history, *agents = self._histories(indices, [-1 if ego_index else 0] + [as_id for _, as_id, _ in kept], t)
        scene = self.encoder.encode(SceneInput(ego_history, agents, self.log.lights_at(t), route, goal))
        futures, futures_valid = table.at(t + future_times, np.array(indices, dtype=np.int64))
        future = futures[0]
        c, s = math.cos(h0), math.sin(h0)

        def to_frame(xy: np.ndarray) -> np.ndarray:
            dx, dy = xy[..., 0] - x0, xy[..., 1] - y0
            return np.stack((c * dx + s * dy, -s * dx + c * dy), axis=-1)

        target = np.column_stack((to_frame(future[:, :2]),
                                  np.array([math.remainder(h - h0, 2 * math.pi) for h in future[:, 2]]),
                                  np.hypot(future[:, 3], future[:, 4])))
        agent_future = np.zeros((self.params.max_agents, AGENT_FUTURE_STEPS, 2), dtype=np.float32)
        agent_future_valid = np.zeros((self.params.max_agents, AGENT_FUTURE_STEPS), dtype=bool)
        position_of = {as_id: 1 + n for n, (_, as_id, _) in enumerate(kept)}  # in ``indices``
        rows = np.flatnonzero(scene.agent_mask & ~scene.agent_is_ego)
        of_rows = np.array([position_of[int(scene.agent_ids[row])] for row in rows], dtype=np.int64)
        states, valid = futures[of_rows, :AGENT_FUTURE_STEPS], futures_valid[of_rows, :AGENT_FUTURE_STEPS]
        agent_future[rows] = np.where(valid[..., None], to_frame(states[..., :2]), 0.0)
        agent_future_valid[rows] = valid
        return {**scene.arrays(), "future": target.astype(np.float32), "agent_future": agent_future,
                "agent_future_valid": agent_future_valid, "time": np.float64(t),
                "pseudo_ego": np.bool_(ego_index != 0)}


def _write_shard(path: Path, rows: list[dict], log_index: list[int]) -> dict:
    arrays = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
    arrays["log_index"] = np.array(log_index, dtype=np.int64)
    np.savez(path, **arrays)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return {"file": path.name, "samples": len(rows), "sha256": digest}


def build_dataset(roots, out: str | Path, *, stride: float = 0.1, pseudo_ego: bool = False,
                  shard_size: int = SHARD_SIZE, encoder: SceneEncoderParams | None = None,
                  echo: Callable[[str], None] = print) -> dict:
    """Samples of every log under ``roots`` into ``out``, encoded with ``encoder`` (None: the
    shipped configuration); returns (and writes) ``index.json``."""
    params = encoder or load_encoder_params()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    logs = find_logs(roots)
    report, shards, rows, row_logs, manifest, skipped = FilterReport(), [], [], [], [], []
    started = time.perf_counter()
    for index, folder in enumerate(logs):
        try:
            sampler = LogSampler(folder, stride=stride, pseudo_ego=pseudo_ego, encoder=params)
        except Exception as error:  # noqa: BLE001 -- a bad log is skipped with the reason, the rest goes on
            skipped.append({"log": str(folder), "reason": f"{type(error).__name__}: {error}"})
            echo(f"SKIPPED {folder}: {error}")
            continue
        uid = sampler.log.uid
        before = report.kept
        for sample in sampler.samples(report):
            rows.append(sample)
            row_logs.append(index)
            if len(rows) == shard_size:
                shards.append(_write_shard(out / f"shard_{len(shards):05d}.npz", rows, row_logs))
                rows, row_logs = [], []
        manifest.append({"index": index, "uid": uid, "domain": sampler.log.domain, "folder": str(folder),
                         "split": split_of(sampler.split_key), "samples": report.kept - before})
    if rows:
        shards.append(_write_shard(out / f"shard_{len(shards):05d}.npz", rows, row_logs))
    wall = time.perf_counter() - started
    index = {"format_version": DATASET_FORMAT_VERSION, "samples": report.kept, "shards": shards, "logs": manifest,
             "skipped_logs": skipped, "filter": {"kept": report.kept, "removed": report.removed},
             "splits": {name: [m["uid"] for m in manifest if m["split"] == name] for name, _ in SPLITS},
             "stride_s": stride, "pseudo_ego": pseudo_ego, "future": {"steps": FUTURE_STEPS, "step_s": FUTURE_STEP},
             "agent_future": {"steps": AGENT_FUTURE_STEPS, "step_s": FUTURE_STEP},
             "encoder": params.__dict__, "build_wall_s": round(wall, 1),
             "samples_per_s": round(report.kept / wall, 1) if wall else None}
    (out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return index


def load_shards(dataset: str | Path, split: str | None = None, echo: Callable[[str], None] = print) -> dict:
    """Every intact shard of ``dataset`` concatenated (only ``split``'s logs if given); a shard whose
    checksum or content is wrong is reported and skipped."""
    dataset = Path(dataset)
    index = json.loads((dataset / "index.json").read_text())
    if index.get("format_version") != DATASET_FORMAT_VERSION:
        raise ValueError(f"{dataset / 'index.json'}: dataset format_version {index.get('format_version')!r}, "
                         f"this code reads {DATASET_FORMAT_VERSION}; rebuild it with hplan data build")
    wanted = None if split is None else {m["index"] for m in index["logs"] if m["split"] == split}
    parts: dict[str, list] = {}
    damaged = []
    for shard in index["shards"]:
        path = dataset / shard["file"]
        try:
            data = path.read_bytes()
            if hashlib.sha256(data).hexdigest() != shard["sha256"]:
                raise ValueError("checksum mismatch")
            with np.load(path, allow_pickle=False) as stored:
                arrays = {k: stored[k] for k in stored.files}
        except (OSError, ValueError, EOFError) as error:
            damaged.append({"shard": shard["file"], "reason": str(error)})
            echo(f"DAMAGED {path}: {error}; skipped")
            continue
        keep = np.ones(len(arrays["log_index"]), dtype=bool) if wanted is None else np.isin(arrays["log_index"],
                                                                                            list(wanted))
        for key, value in arrays.items():
            parts.setdefault(key, []).append(value[keep])
    merged = {key: np.concatenate(values) for key, values in parts.items()}
    merged["damaged"] = damaged
    return merged


def augment(batch: dict, rng: np.random.Generator, *, position_noise: float = 0.2, heading_noise: float = 0.03,
            speed_noise: float = 0.3, dropout: float = 0.1, interaction_distance: float = 15.0,
            track_starts: float = 0.0) -> dict:
    """A seeded, on-the-fly augmentation of a batch (arrays with a leading sample axis): noise on
    the agents' (ego included) history positions, headings and velocities, and dropout of agents
    that do not interact with the ego (now farther than ``interaction_distance`` m from it and from
    its future path). Masks and padding stay consistent: a dropped agent is zero and masked.
    ``track_starts``: the share of the other agents whose track begins within the history, as a
    real perception's tracks do where a car comes into view: their first 1 to H - 1 steps (drawn)
    become invalid and zero, as the encoder pads them (no draws at 0, so earlier runs stay)."""
    agents = batch["agents"].copy()
    mask = batch["agent_mask"].copy()
    valid = agents[..., 8:9] > 0.5
    noise = np.concatenate([rng.normal(0.0, position_noise, agents[..., 0:2].shape),
                            np.zeros(agents[..., 2:4].shape), rng.normal(0.0, speed_noise, agents[..., 4:6].shape),
                            np.zeros(agents[..., 6:].shape)], axis=-1)
    angle = rng.normal(0.0, heading_noise, agents[..., 0].shape)
    cos, sin = agents[..., 2].copy(), agents[..., 3].copy()
    agents[..., 2] = cos * np.cos(angle) - sin * np.sin(angle)
    agents[..., 3] = sin * np.cos(angle) + cos * np.sin(angle)
    agents = np.where(valid, agents + noise, 0.0).astype(np.float32)
    now = agents[:, :, -1, 0:2]  # (B, A, 2)
    path = batch["future"][:, None, :, 0:2]  # (B, 1, T, 2)
    distance = np.minimum(np.linalg.norm(now, axis=-1),
                          np.min(np.linalg.norm(now[:, :, None, :] - path, axis=-1), axis=-1))
    drop = (rng.random(mask.shape) < dropout) & (distance > interaction_distance) & ~batch["agent_is_ego"]
    mask &= ~drop
    agents[drop] = 0.0
    if track_starts > 0.0:
        steps = agents.shape[2]
        late = (rng.random(mask.shape) < track_starts) & mask & ~batch["agent_is_ego"]
        begins = rng.integers(1, steps, size=mask.shape)  # the first valid step
        unseen = late[..., None] & (np.arange(steps) < begins[..., None])  # (B, A, H)
        agents[unseen] = 0.0
    return {**batch, "agents": agents, "agent_mask": mask}


__all__ = ["AGENT_FUTURE_STEPS", "FUTURE_STEP", "FUTURE_STEPS", "augment", "build_dataset", "find_logs", "load_shards", "split_of"]
