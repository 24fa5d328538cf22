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
    """``history_at`` for many tracks at once (each ``(S_i, 6)``: t, then the five columns), with
    the same linear interpolation to within rounding: ``(n, len(times), 5)`` states and
    ``(n, len(times))`` validity. A 10 Hz node cycle builds 60 agents' histories in one pass."""
    n, width = len(tracks), max((len(track) for track in tracks), default=1)
    data = np.full((n, width, 6), np.inf)
    lengths = np.array([len(track) for track in tracks], dtype=np.int64)
    for k, track in enumerate(tracks):
        data[k, :len(track)] = track
    t = data[:, :, 0]
    first, last = t[:, 0], t[np.arange(n), lengths - 1]
    valid = (times[None, :] >= first[:, None] - TIME_TOLERANCE) & (times[None, :] <= last[:, None] + TIME_TOLERANCE)
    below = (t[:, :, None] <= times[None, None, :]).sum(axis=1) - 1  # (n, H): the sample at or before each time
    low = np.clip(below, 0, np.maximum(lengths - 2, 0)[:, None])
    high = np.minimum(low + 1, (lengths - 1)[:, None])
    rows = np.arange(n)[:, None]
    t0, t1 = t[rows, low], t[rows, high]
    with np.errstate(invalid="ignore", divide="ignore"):
        weight = np.where(t1 > t0, np.clip((times[None, :] - t0) / (t1 - t0), 0.0, 1.0), 0.0)
    lower, upper = data[rows, low, 1:], data[rows, high, 1:]
    states = np.where(valid[..., None], lower + weight[..., None] * (upper - lower), 0.0)
    return states, valid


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


__all__ = ["SceneHistory", "histories_at", "history_at"]
