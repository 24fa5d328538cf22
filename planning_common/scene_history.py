"""The live input path of the scene encoder: what a planner node receives becomes a ``SceneInput``.

A node cannot look into the future or replay a log: it sees one ego state, one object list and
one light list after another. ``SceneHistory`` keeps what the encoder's history needs -- the last
``(history_steps - 1) * history_step`` s of the ego and of every object by id, plus one sample
before that span to interpolate from -- the latest lights and route, and builds the scene at the
latest ego state with the same interpolation the dataset builder applies to a recorded log
(``history_at``), so that a live scene equals the scene built from the recording of the same
drive (tested). No rclpy: the node converts messages at its edge and hands the results here.

Bad input gets a defined reaction, never an exception from ``add_*``: a sample that is not newer
than the last one of its ego or object (out of order, repeated) or that is not finite is dropped
and counted in ``dropped``. ``scene_input`` says why there is no scene (no ego yet) with a
``ValueError``.
"""

from __future__ import annotations

import collections
import math
from typing import Deque

import numpy as np

from planning_common.scene import EgoState, LightState, ObjectClass, ObjectList, Route, TrafficLightStates
from planning_common.scene_encoder import AgentHistory, SceneEncoderParams, SceneInput
from planning_common.vehicle import Dimensions, load_vehicle

#: s, a sample this close to a history time counts as at it (stamps are rounded to ns)
TIME_TOLERANCE = 1e-6

_Sample = tuple[float, float, float, float, float, float]  # t, x, y, heading (unwrapped), vx, vy


def history_at(t: np.ndarray, columns: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A track sampled at ``t`` (s, increasing) with ``columns`` ``(len(t), 5)`` (x, y, heading
    unwrapped, vx, vy), linearly interpolated at ``times``: ``(len(times), 5)`` states and which
    lie within the track's span. Shared by the dataset builder and the live path."""
    valid = (times >= t[0] - TIME_TOLERANCE) & (times <= t[-1] + TIME_TOLERANCE)
    states = np.zeros((len(times), 5))
    if valid.any():
        q = times[valid]
        states[valid] = np.column_stack([np.interp(q, t, columns[:, k]) for k in range(5)])
    return states, valid


def histories_at(tracks: list[np.ndarray], times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``history_at`` for many tracks at once (each ``(S_i, 6)``: t, then the five columns), bit for
    bit: ``(n, len(times), 5)`` states and ``(n, len(times))`` validity. A 10 Hz node cycle builds
    60 agents' histories in one pass."""
    return TrackTable(tracks).at(times)


class TrackTable:
    """Many tracks (each ``(S_i, 6)``: t increasing, then x, y, heading unwrapped, vx, vy) in one
    array, interpolated at the same times for any subset of them in one numpy pass.

    The result equals ``history_at`` (``np.interp``) bit for bit: the sample at or before each
    time is found by one binary search over all tracks at once, keyed by (track, time) as complex
    numbers, which numpy orders lexicographically and compares exactly; then ``np.interp``'s own
    formula, ``slope * (time - t[j]) + f[j]``, with its ends (at or after the last sample its last
    value, before the first its first). So a dataset built through it, or a live scene, is the one
    the one-track path gives.
    """

    def __init__(self, tracks: list[np.ndarray]) -> None:
        self.lengths = np.array([len(track) for track in tracks], dtype=np.int64)
        if np.any(self.lengths == 0):
            raise ValueError("a track without samples cannot be interpolated")
        self.offsets = np.cumsum(self.lengths) - self.lengths
        self.data = np.concatenate(tracks, axis=0).astype(np.float64) if tracks else np.zeros((0, 6))
        self._keys = np.empty(len(self.data), dtype=np.complex128)
        self._keys.real = np.repeat(np.arange(len(tracks)), self.lengths)
        self._keys.imag = self.data[:, 0]
        last = self.offsets + self.lengths - 1
        self.first, self.last = self.data[self.offsets, 0], self.data[last, 0]

    def __len__(self) -> int:
        return len(self.lengths)

    def at(self, times: np.ndarray, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The tracks ``rows`` (default all) at ``times`` (s): ``(len(rows), len(times), 5)`` states,
        zero where a time lies outside a track's span (beyond ``TIME_TOLERANCE``), and which do not."""
        times = np.asarray(times, dtype=np.float64)
        rows = np.arange(len(self)) if rows is None else np.asarray(rows, dtype=np.int64)
        query = np.empty((len(rows), len(times)), dtype=np.complex128)
        query.real, query.imag = rows[:, None], times[None, :]
        at_or_before = np.searchsorted(self._keys, query.ravel(), side="right").reshape(query.shape) - 1
        start, end = self.offsets[rows][:, None], (self.offsets + self.lengths - 1)[rows][:, None]
        low = np.clip(at_or_before, start, np.maximum(end - 1, start))
        high = np.minimum(low + 1, end)
        t0, t1 = self.data[low, 0], self.data[high, 0]
        f0, f1 = self.data[low, 1:], self.data[high, 1:]
        with np.errstate(invalid="ignore", divide="ignore"):  # a one-sample track: replaced below
            states = (f1 - f0) / (t1 - t0)[..., None] * (times[None, :] - t0)[..., None] + f0
        first, last = self.first[rows][:, None], self.last[rows][:, None]
        states = np.where((times[None, :] >= last)[..., None], self.data[end, 1:], states)
        states = np.where((times[None, :] < first)[..., None], self.data[start, 1:], states)
        valid = (times[None, :] >= first - TIME_TOLERANCE) & (times[None, :] <= last + TIME_TOLERANCE)
        return np.where(valid[..., None], states, 0.0), valid


class _Track:
    """The recent samples of one ego or object, heading unwrapped as they arrive."""

    def __init__(self) -> None:
        self.samples: Deque[_Sample] = collections.deque()

    def add(self, t: float, x: float, y: float, heading: float, vx: float, vy: float, keep_from: float) -> bool:
        if not all(math.isfinite(v) for v in (t, x, y, heading, vx, vy)):
            return False
        if self.samples:
            if t <= self.samples[-1][0]:
                return False
            heading = self.samples[-1][3] + math.remainder(heading - self.samples[-1][3], 2.0 * math.pi)
        self.samples.append((t, x, y, heading, vx, vy))
        # keep one sample older than the span, to interpolate the oldest history time from
        while len(self.samples) > 2 and self.samples[1][0] <= t - keep_from:
            self.samples.popleft()
        return True

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data = np.array(self.samples, dtype=np.float64)
        return history_at(data[:, 0], data[:, 1:], times)


class SceneHistory:
    """What a planner node keeps between messages to build the encoder's scene."""

    def __init__(self, params: SceneEncoderParams, dimensions: Dimensions | None = None) -> None:
        """``dimensions``: the ego's box (default: the vehicle file's)."""
        self.params = params
        dimensions = dimensions or load_vehicle().dimensions
        self._ego_box = (dimensions.rear_axle_to_front_bumper + dimensions.rear_axle_to_rear_bumper, dimensions.width)
        self.span = (params.history_steps - 1) * params.history_step  # s
        self._ego = _Track()
        self._objects: dict[int, _Track] = {}
        self._boxes: dict[int, tuple[ObjectClass, float, float]] = {}
        self._present: tuple[int, ...] = ()  # ids in the latest object list
        self._lights: dict[int, LightState] = {}
        self.route: Route | None = None
        self.ego: EgoState | None = None
        self.dropped = 0  # samples refused: not finite, or not newer than the last of their track

    def add_ego(self, ego: EgoState) -> bool:
        heading = ego.pose.heading
        added = self._ego.add(ego.stamp, ego.pose.x, ego.pose.y, heading, ego.velocity * math.cos(heading),
                              ego.velocity * math.sin(heading), self.span)
        if added:
            self.ego = ego
        else:
            self.dropped += 1
        return added

    def add_objects(self, objects: ObjectList) -> None:
        """The latest object list: these objects are the ones there now; their samples extend
        their tracks, and objects gone for longer than the history span are forgotten."""
        present = []
        for obj in objects.objects:
            track = self._objects.setdefault(obj.id, _Track())
            if track.add(objects.stamp, obj.pose.x, obj.pose.y, obj.pose.heading, obj.velocity[0], obj.velocity[1],
                         self.span):
                self._boxes[obj.id] = (obj.object_class, obj.length, obj.width)
                present.append(obj.id)
            else:
                self.dropped += 1
        self._present = tuple(present)
        for object_id in [i for i, track in self._objects.items()
                          if not track.samples or track.samples[-1][0] < objects.stamp - self.span - TIME_TOLERANCE]:
            del self._objects[object_id]
            self._boxes.pop(object_id, None)

    def set_lights(self, lights: TrafficLightStates) -> None:
        self._lights = {light.regulatory_element_id: light.state for light in lights.lights}

    def set_route(self, route: Route) -> None:
        self.route = route

    def history_times(self, now: float) -> np.ndarray:
        return now + (np.arange(self.params.history_steps) - (self.params.history_steps - 1)) * self.params.history_step

    def scene_input(self) -> SceneInput:
        """The scene at the latest ego state. ValueError when there is no ego state yet."""
        if self.ego is None:
            raise ValueError("no ego state yet")
        now = self.ego.stamp
        times = self.history_times(now)
        ego = AgentHistory(0, ObjectClass.CAR, *self._ego_box, *self._ego.at(times))
        here = []
        for object_id in self._present:
            track = self._objects.get(object_id)
            last = track.samples[-1] if track is not None else None
            if last is None or abs(now - last[0]) > self.params.history_step + TIME_TOLERANCE:
                continue  # not reported within one history step of now: not there now
            here.append((object_id, track))
        all_states, all_valid = histories_at([np.array(track.samples) for _, track in here], times)
        agents = []
        for (object_id, track), states, valid in zip(here, all_states, all_valid):
            last = track.samples[-1]
            if not valid[-1]:
                # Objects come at their own rate, behind the ego state or (a newer list than the
                # newest ego state) just ahead of it: the sample nearest now is carried to now at
                # its velocity (a recorded log, sampled at its object stamps, needs none).
                if last[0] > now:
                    last = next(sample for sample in track.samples if sample[0] > now)
                dt = now - last[0]
                states[-1] = (last[1] + last[4] * dt, last[2] + last[5] * dt, last[3], last[4], last[5])
                valid[-1] = True
            object_class, length, width = self._boxes[object_id]
            agents.append(AgentHistory(object_id, object_class, length, width, states, valid))
        route = self.route
        return SceneInput(ego, agents, dict(self._lights), route.lanelet_ids if route is not None else (),
                          route.goal if route is not None else None)


__all__ = ["SceneHistory", "TrackTable", "histories_at", "history_at"]
