"""Object prediction as the environment model provides it: predicted paths per tracked object.

Pure (no ROS): usable live and on recorded object lists. ``predict_objects``
returns a new ``ObjectList`` whose objects carry ``predicted_paths``;
``poses[k]`` is at ``k * time_step`` after the list's stamp, ``poses[0]`` is
the object's current pose, and ``round(horizon / time_step) + 1`` poses
cover the horizon (17 for 8 s at 0.5 s).

Which model an object gets
    * not finite (NaN or infinity anywhere, old paths included): returned
      unchanged, unpredicted -- validating input is the caller's job, and a
      made-up path for a corrupt track would be worse than none;
    * slower than ``stopped_speed``, or ``STATIC``: one path, every pose equal
      to the current one;
    * a vehicle class (``LANE_FOLLOWING_CLASSES``) that is moving forward
      (velocity within ``max_heading_error`` of its heading) and matches a
      lanelet (``HDMap.match`` with the object's heading): lane following;
    * anything else (pedestrians, unknown objects, vehicles off the map or
      with no map given): constant velocity, a straight line along the
      velocity vector with the heading held.

Lane following
    The object moves along lane sequences from its matched lanelet through
    successors (no lane changes) at its current speed, with its longitudinal
    acceleration held for ``acceleration_duration`` s and the speed clamped at
    standstill. A sequence ends when it covers the travelled distance or at a
    lanelet without successors (a map edge), beyond which the last segment is
    extended. The box centre follows the centerline with the object's
    initial lateral offset shrinking linearly to 0 over
    ``lateral_convergence_time`` s; headings are the centerline's.

Probabilities
    Every candidate lanelet the object matches is a root of the tree of
    sequences, weighted by how well the object agrees with it,
    ``exp(-(heading_error / heading_sigma)^2 / 2 - (lateral_offset / lateral_sigma)^2 / 2)``,
    so overlapping junction lanelets are told apart by the object's
    heading. A match on a lanelet that another match continues as its
    successor is the same path twice, so only one is kept: the predecessor
    while the object's foot point is still on it, else the successor. At each
    branch the probability is split uniformly among the successors (nothing
    the tracker reports says which way a vehicle will turn). The
    ``max_paths`` most probable complete sequences are kept (found best-first,
    exactly) and their probabilities renormalised to sum to 1.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from lanelet2.routing import RelationType

from planning_common.geometry import cumulative_arc_length, interpolate_polyline, polyline_heading, wrap_angle
from planning_common.params import parameter
from planning_common.scene import ObjectClass, ObjectList, PredictedPath, TrackedObject

if TYPE_CHECKING:
    from planning_common.maps import HDMap, LaneletMatch

#: Object classes that follow lanes when they are on the map.
LANE_FOLLOWING_CLASSES = frozenset({ObjectClass.CAR, ObjectClass.TRUCK, ObjectClass.BUS, ObjectClass.MOTORCYCLE,
                                    ObjectClass.BICYCLE})

#: Centerline points this close (m) at a lanelet join are one point. Shipped maps share
#: their join points exactly; a recorded map may be off by rounding, and a near-duplicate
#: vertex would give a meaningless segment heading.
_JOIN_TOLERANCE = 1e-3

#: Travelled distance (m) added to what the sequences must cover, so the last pose
#: is interpolated, not extrapolated, when the lanes are long enough.
_LENGTH_MARGIN = 1.0


@dataclass(frozen=True)
class PredictionParams:
    horizon: float = parameter(8.0, unit="s", low=0.0, high=30.0, description="time covered by every path")
    time_step: float = parameter(0.5, unit="s", low=0.01, high=5.0, description="time between path poses")
    max_paths: int = parameter(3, unit="-", low=1, high=16, description="most paths per object")
    stopped_speed: float = parameter(0.1, unit="m/s", low=0.0, high=2.0,
                                     description="below this speed an object is predicted to stay where it is")
    acceleration_duration: float = parameter(2.0, unit="s", low=0.0, high=30.0,
                                             description="how long a lane-following object keeps its "
                                                         "longitudinal acceleration (0: constant speed)")
    lateral_convergence_time: float = parameter(2.0, unit="s", low=0.0, high=30.0,
                                                description="time over which the lateral offset from the "
                                                            "centerline shrinks to 0 (0: on it from the "
                                                            "second pose)")
    max_match_distance: float = parameter(0.5, unit="m", low=0.0, high=5.0,
                                          description="how far off a lanelet the box centre may be to match it")
    max_heading_error: float = parameter(math.pi / 4, unit="rad", low=0.0, high=math.pi / 2,
                                         description="how far from the lane direction the heading (and the "
                                                     "velocity from the heading) may be")
    heading_sigma: float = parameter(0.2, unit="rad", low=1e-3, high=math.pi,
                                     description="heading-error scale of a candidate lanelet's weight")
    lateral_sigma: float = parameter(1.0, unit="m", low=1e-3, high=10.0,
                                     description="lateral-offset scale of a candidate lanelet's weight")

    def __post_init__(self) -> None:
        steps = self.horizon / self.time_step
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(f"horizon {self.horizon} s is not a whole number of time steps of {self.time_step} s")

    @property
    def count(self) -> int:
        """Poses per path, the current one included."""
        return round(self.horizon / self.time_step) + 1

    def times(self) -> np.ndarray:
        """Times (s) of the poses after the object-list stamp, ``(count,)``."""
        return np.arange(self.count) * self.time_step


@dataclass(frozen=True)
class _Sequence:
    """A lane sequence from a root match: oriented lanelets and the length ahead of the object (m)."""

    lanes: tuple[tuple[int, bool], ...]
    ahead: float


def predict_objects(objects: ObjectList, hdmap: HDMap | None,
                    params: PredictionParams | None = None) -> ObjectList:
    """``objects`` with every finite object's ``predicted_paths`` (re)computed (see the module docstring).

    ``hdmap`` may be None: every object then gets the map-free models.
    """
    params = params or PredictionParams()
    predicted = tuple(obj if not obj.is_finite() else replace(obj, predicted_paths=predict_paths(obj, hdmap, params))
                      for obj in objects.objects)
    return replace(objects, objects=predicted)


def predict_paths(obj: TrackedObject, hdmap: HDMap | None,
                  params: PredictionParams | None = None) -> tuple[PredictedPath, ...]:
    """The predicted paths of one finite object, most probable first. Raises ValueError for a
    non-finite object (``predict_objects`` passes those through instead)."""
    params = params or PredictionParams()
    if not obj.is_finite():
        raise ValueError(f"object {obj.id} holds NaN or infinity; it cannot be predicted")
    speed = math.hypot(*obj.velocity)
    if speed < params.stopped_speed or obj.object_class == ObjectClass.STATIC:
        poses = np.tile((obj.pose.x, obj.pose.y, obj.pose.heading), (params.count, 1))
        return (PredictedPath(1.0, params.time_step, poses),)
    if hdmap is not None and obj.object_class in LANE_FOLLOWING_CLASSES:
        paths = _lane_following(obj, speed, hdmap, params)
        if paths:
            return paths
    return (_constant_velocity(obj, params),)


def _constant_velocity(obj: TrackedObject, params: PredictionParams) -> PredictedPath:
    t = params.times()
    poses = np.column_stack((obj.pose.x + obj.velocity[0] * t, obj.pose.y + obj.velocity[1] * t,
                             np.full_like(t, obj.pose.heading)))
    return PredictedPath(1.0, params.time_step, poses)


def _travelled(speed: float, acceleration: float, t: np.ndarray, duration: float) -> np.ndarray:
    """Distance (m) after times ``t`` (s) starting at ``speed`` with ``acceleration`` held for
    ``duration`` s and the speed then constant; a decelerating object stops and stays."""
    t_acc = min(duration, speed / -acceleration) if acceleration < 0.0 else duration
    accelerating = np.minimum(t, t_acc)
    distance = speed * accelerating + 0.5 * acceleration * accelerating ** 2
    final_speed = speed + acceleration * t_acc  # 0 when it stopped
    return distance + final_speed * np.maximum(t - t_acc, 0.0)


def _lane_following(obj: TrackedObject, speed: float, hdmap: HDMap,
                    params: PredictionParams) -> tuple[PredictedPath, ...]:
    """Paths along lane sequences; empty when the object is not on the map moving forward."""
    motion = math.atan2(obj.velocity[1], obj.velocity[0])
    if abs(wrap_angle(motion - obj.pose.heading)) > params.max_heading_error:
        return ()  # reversing or sliding sideways: the lane graph says nothing about that
    matches = _distinct_roots(hdmap, hdmap.match(obj.pose, max_distance=params.max_match_distance,
                                                 max_heading_error=params.max_heading_error))
    if not matches:
        return ()
    unit = np.asarray(obj.velocity) / speed
    longitudinal_acceleration = float(np.dot(obj.acceleration, unit))
    t = params.times()
    travelled = _travelled(speed, longitudinal_acceleration, t, params.acceleration_duration)
    needed = float(travelled[-1]) + _LENGTH_MARGIN

    weights = np.array([_root_weight(m, params) for m in matches])
    weights /= weights.sum()
    best = _most_probable_sequences(hdmap, matches, weights, needed, params.max_paths)
    total = sum(p for p, _, _ in best)
    paths = []
    for probability, root, sequence in best:
        poses = _poses_along(hdmap, root, sequence, travelled, t, params)
        poses[0] = (obj.pose.x, obj.pose.y, obj.pose.heading)  # exactly the current pose, as the message requires
        paths.append(PredictedPath(probability / total, params.time_step, poses))
    return tuple(paths)


def _root_weight(match: LaneletMatch, params: PredictionParams) -> float:
    return math.exp(-0.5 * (match.heading_error / params.heading_sigma) ** 2
                    - 0.5 * (match.lateral_offset / params.lateral_sigma) ** 2)


def _successors(hdmap: HDMap, lanelet_id: int, inverted: bool) -> tuple[tuple[int, bool], ...]:
    """Oriented successors, ascending id. ``HDMap.successors`` gives ids only; the direction a
    bidirectional successor is entered in comes from ``HDMap.relation``."""
    result = []
    for successor in sorted(hdmap.successors(lanelet_id, inverted)):
        directions = (False,) if hdmap.is_one_way(successor) else (False, True)
        for direction in directions:
            relation = hdmap.relation(lanelet_id, successor, from_inverted=inverted, to_inverted=direction)
            if relation == RelationType.Successor:
                result.append((successor, direction))
                break
    return tuple(result)


def _distinct_roots(hdmap: HDMap, matches: tuple[LaneletMatch, ...]) -> list[LaneletMatch]:
    """The matches without the second copy of a lanelet join (see the module docstring)."""
    drop = set()
    successors = [set(_successors(hdmap, m.lanelet_id, m.inverted)) for m in matches]  # once per match, not per pair
    for a, b in itertools.permutations(range(len(matches)), 2):
        ma, mb = matches[a], matches[b]
        if (mb.lanelet_id, mb.inverted) in successors[a]:
            on_predecessor = ma.arc_length < hdmap.lane(ma.lanelet_id, ma.inverted).length
            drop.add(b if on_predecessor else a)
    return [m for i, m in enumerate(matches) if i not in drop]


def _most_probable_sequences(hdmap: HDMap, roots: list[LaneletMatch], weights: np.ndarray, needed: float,
                             max_paths: int) -> list[tuple[float, LaneletMatch, _Sequence]]:
    """The ``max_paths`` most probable lane sequences covering ``needed`` m, most probable first.

    Best-first search: extending a sequence never raises its probability, so the
    complete sequences leave the queue in descending order and the first
    ``max_paths`` are exactly the best. The counter breaks ties in insertion
    order (roots best first, successors by ascending id), so results are deterministic.
    """
    counter = itertools.count()
    queue = []
    for root, weight in zip(roots, weights):
        lane = hdmap.lane(root.lanelet_id, root.inverted)
        sequence = _Sequence(((root.lanelet_id, root.inverted),), lane.length - root.arc_length)
        heapq.heappush(queue, (-float(weight), next(counter), root, sequence))
    result = []
    while queue and len(result) < max_paths:
        negative_probability, _, root, sequence = heapq.heappop(queue)
        successors = () if sequence.ahead >= needed else _successors(hdmap, *sequence.lanes[-1])
        if not successors:
            result.append((-negative_probability, root, sequence))
            continue
        share = negative_probability / len(successors)
        for successor in successors:
            extended = _Sequence(sequence.lanes + (successor,), sequence.ahead + hdmap.lane(*successor).length)
            heapq.heappush(queue, (share, next(counter), root, extended))
    return result


def _poses_along(hdmap: HDMap, root: LaneletMatch, sequence: _Sequence, travelled: np.ndarray, t: np.ndarray,
                 params: PredictionParams) -> np.ndarray:
    """Box-centre poses ``(len(t), 3)`` along a sequence's centerlines."""
    parts = [hdmap.lane(*sequence.lanes[0]).centerline]
    for oriented in sequence.lanes[1:]:
        centerline = hdmap.lane(*oriented).centerline
        if np.linalg.norm(centerline[0] - parts[-1][-1]) <= _JOIN_TOLERANCE:
            centerline = centerline[1:]
        parts.append(centerline)
    line = np.concatenate(parts)
    s = root.arc_length + travelled  # the match's arc length is along the first centerline
    xy = interpolate_polyline(line, s, extrapolate=True)
    # Interpolate the unwrapped vertex headings by arc length; past either end np.interp
    # holds the end heading, which is the heading of the extended end segment.
    headings = np.interp(s, cumulative_arc_length(line), np.unwrap(polyline_heading(line)))
    if params.lateral_convergence_time > 0.0:
        remaining = np.clip(1.0 - t / params.lateral_convergence_time, 0.0, 1.0)
    else:
        remaining = np.zeros_like(t)
    offset = root.lateral_offset * remaining
    xy = xy + offset[:, None] * np.column_stack((-np.sin(headings), np.cos(headings)))
    return np.column_stack((xy, wrap_angle(headings)))


__all__ = ["LANE_FOLLOWING_CLASSES", "PredictionParams", "predict_objects", "predict_paths"]
