"""Counterfactual tests of the learned planner on encoded scenes (ego frame), and the same kind of
edits as training data (``augment_counterfactual``, below the tests).

Two edits of a frame, each with its paired unedited frame:

* ``red_light``: a green traffic-light stop line on the route ahead turns red. The prediction
  must keep its front bumper before the line (``STOP_TOLERANCE``); in the paired frame, still
  green, it must not stop.
* ``stopped_vehicle``: a stopped car is inserted on the route ``OBSTACLE_DISTANCE`` m ahead. The
  prediction must keep its front bumper behind the car's rear; in the paired frame it must not
  stop.

Frames qualify where the expert's recorded future keeps moving (its slowest speed above
``MOVING``), no route stop line within ``MAX_DISTANCE`` ahead says stop (a red, red-yellow or
yellow light, an all-way stop: ``_stop_line_ahead``), and the line or the car is reachable with at
most ``MAX_BRAKING`` of braking from the current speed (with ``STOP_GAP`` to spare). The recorded
future alone does not tell that nothing made the ego stop: the expert drives on past a red light
that turns green before it gets there, and slows for an all-way stop it reaches after the
horizon (still above ``MOVING`` at 8 s); a planner that stops for either in the paired frame
obeys the frame it was given. "Does not stop"
means the prediction's slowest speed stays above ``MOVING``. A model that always brakes passes
the edits but fails every paired frame; one that ignores the edits fails the edits.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from planning_common.maps._polyline import densify
from planning_common.scene import ObjectClass
from planning_common.scene_encoder import LIGHT_STATES, MAP_ATTRIBUTES

_A = {name: k for k, name in enumerate(MAP_ATTRIBUTES)}
MAX_BRAKING = 3.0  # m/s^2
STOP_GAP = 2.0  # m, kept free before the line or the car when judging reachability
STOP_TOLERANCE = 0.5  # m the front bumper may pass the line or the car's rear
OBSTACLE_DISTANCE = 50.0  # m, ahead along the route
OBSTACLE_LENGTH, OBSTACLE_WIDTH = 4.5, 1.8  # m
MOVING = 1.0  # m/s
MIN_DISTANCE = 8.0  # m: a line closer than this is not a fair test (it may be behind the bumper)
MAX_DISTANCE = 55.0  # m: within the encoder's view with room to spare


@dataclass(frozen=True)
class Edit:
    sample: int  # index into the samples
    scene: dict  # the edited sample's network inputs
    line_point: np.ndarray  # (2,) ego frame: a point of the line (or the car's rear centre)
    line_normal: np.ndarray  # (2,) the driving direction there


def _route_points(sample: dict) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit directions of the route's centerline polylines in view."""
    rows = sample["map_mask"] & (sample["map_attributes"][:, _A["on_route"]] > 0.5) \
        & (sample["map_attributes"][:, _A["kind_centerline"]] > 0.5)
    points = sample["map_points"][rows]
    return points[..., 0:2].reshape(-1, 2), points[..., 2:4].reshape(-1, 2)


def _braking_distance(v0: float) -> float:
    return v0 * v0 / (2.0 * MAX_BRAKING) + STOP_GAP


def _qualifying(sample: dict):
    """(the ego's speed, the route's points and directions) of a frame whose recorded future keeps
    moving and whose route is in view; None for any other frame."""
    if float(sample["future"][:, 3].min()) <= MOVING:
        return None
    points, directions = _route_points(sample)
    if not len(points):
        return None
    return float(np.linalg.norm(sample["agents"][0, -1, 4:6])), points, directions


def _candidates(samples: dict):
    """Each frame of the tests: (index, the frame, its speed, the route's points and directions),
    where it qualifies (``_qualifying``) and no route line ahead says stop (``_stop_line_ahead``)."""
    for k in range(len(samples["future"])):
        sample = {key: value[k] for key, value in samples.items()}
        found = _qualifying(sample)
        if found is not None and not _stop_line_ahead(sample, *found[1:]):
            yield (k, sample, *found)


def _says_stop(attributes: np.ndarray) -> np.ndarray:
    """(M,) the stop lines whose rule stops the ego: a light red, red-yellow or yellow, an all-way stop."""
    light = (attributes[:, _A["rule_traffic_light"]] > 0.5) & (
        (attributes[:, _A["light_red"]] > 0.5) | (attributes[:, _A["light_red_yellow"]] > 0.5)
        | (attributes[:, _A["light_yellow"]] > 0.5))
    return (attributes[:, _A["kind_stop_line"]] > 0.5) & (light | (attributes[:, _A["rule_all_way_stop"]] > 0.5))


def _stop_line_ahead(sample: dict, points: np.ndarray, directions: np.ndarray) -> bool:
    """Whether a route stop line the route approaches, at most ``MAX_DISTANCE`` ahead, says stop
    (``_says_stop``): a frame in which stopping is what its rules ask, whatever the expert's
    future shows."""
    return bool(_route_lines_ahead(sample, points, directions, _says_stop(sample["map_attributes"]), 0.0))


def _green_light_rows(sample: dict, points: np.ndarray,
                      directions: np.ndarray) -> list[tuple[int, np.ndarray, float, np.ndarray]]:
    """Green traffic-light stop lines on route lanelets ahead of the ego, at ``MIN_DISTANCE`` to
    ``MAX_DISTANCE``, that the route approaches (``_route_lines_ahead``)."""
    attributes = sample["map_attributes"]
    green = (attributes[:, _A["kind_stop_line"]] > 0.5) & (attributes[:, _A["rule_traffic_light"]] > 0.5) \
        & (attributes[:, _A["light_green"]] > 0.5)
    return _route_lines_ahead(sample, points, directions, green, MIN_DISTANCE)


def _route_lines_ahead(sample: dict, points: np.ndarray, directions: np.ndarray, lines: np.ndarray,
                       nearest: float) -> list[tuple[int, np.ndarray, float, np.ndarray]]:
    """Of the map rows ``lines`` (M,), those on route lanelets ahead of the ego, ``nearest`` to
    ``MAX_DISTANCE`` m away, that the route approaches: (row, the line's middle point, its
    distance, the route's unit direction there), in the encoder's order (nearest first).
    ``points``, ``directions``: the route's (``_route_points``). A line where the route's nearest
    point runs back towards the ego governs a route lanelet driven later the other way (a route
    around a block) and is seen from its far side: no stop before it is possible."""
    attributes, mask = sample["map_attributes"], sample["map_mask"]
    route_lanelets = set(sample["map_lanelet_id"][mask & (attributes[:, _A["on_route"]] > 0.5)])
    found = []
    for row in np.flatnonzero(mask & lines):
        if int(sample["map_lanelet_id"][row]) not in route_lanelets:
            continue
        middle = sample["map_points"][row, :, 0:2].mean(axis=0)
        distance = float(np.hypot(*middle))
        if not (middle[0] > 0 and nearest <= distance <= MAX_DISTANCE):
            continue
        direction = directions[int(np.argmin(np.linalg.norm(points - middle, axis=1)))]
        if float(direction @ middle) <= 0.0:
            continue  # seen from its far side
        found.append((int(row), middle, distance, direction / max(float(np.linalg.norm(direction)), 1e-9)))
    return found


def _turned_red(sample: dict, rows) -> dict:
    edited = {key: value.copy() for key, value in sample.items()}
    for row in rows:
        light = edited["map_attributes"][row]
        light[[_A[f"light_{state}"] for state in LIGHT_STATES]] = 0.0
        light[_A["light_red"]] = 1.0
    return edited


def _route_point_at(points: np.ndarray, directions: np.ndarray, distance: float):
    """The route point ahead nearest ``distance`` m from the ego and its unit direction; None where
    the route in view does not reach that far (within 2 m)."""
    ahead = points[:, 0] > 0
    if not ahead.any():
        return None
    error = np.where(ahead, np.abs(np.linalg.norm(points, axis=1) - distance), np.inf)
    nearest = int(np.argmin(error))
    if error[nearest] > 2.0:
        return None
    return points[nearest], directions[nearest] / max(np.linalg.norm(directions[nearest]), 1e-9)


def _lane_is_clear(sample: dict, centre: np.ndarray, direction: np.ndarray) -> bool:
    """No agent now ahead of the ego on the line through ``centre`` (within 2.5 m of it, 60 m):
    nothing already on the way to where a car would be inserted."""
    agents, mask = sample["agents"], sample["agent_mask"]
    others = np.flatnonzero(mask)[1:]
    offset = agents[others, -1, 0:2] - centre
    lateral = np.abs(direction[0] * offset[:, 1] - direction[1] * offset[:, 0])
    return not ((np.linalg.norm(offset, axis=1) < 60.0) & (agents[others, -1, 0] > 0) & (lateral < 2.5)).any()


def _free_row(mask: np.ndarray) -> int:
    """The first padded row, else the last (the farthest: rows are nearest first)."""
    return int(np.flatnonzero(~mask)[0]) if (~mask).any() else len(mask) - 1


def _with_stopped_car(sample: dict, centre: np.ndarray, heading: float, length: float, width: float) -> dict:
    """``sample`` with a stopped car (its whole history, and its future, at ``centre``) in a free
    agent row, else in the farthest."""
    return _with_stopped_cars(sample, [(centre, heading, length, width)])


def _with_stopped_cars(sample: dict, cars) -> dict:
    """``sample`` (copied once) with each of ``cars`` ((centre, heading, length, width)) stopped in
    the next free agent row, else in the farthest."""
    edited = {key: value.copy() for key, value in sample.items()}
    for centre, heading, length, width in cars:
        row = _free_row(edited["agent_mask"])
        car = np.zeros_like(edited["agents"][row])
        car[:, 0:2] = centre
        car[:, 2], car[:, 3] = math.cos(heading), math.sin(heading)
        car[:, 6], car[:, 7], car[:, 8] = length, width, 1.0
        edited["agents"][row] = car
        edited["agent_mask"][row] = True
        edited["agent_class"][row] = int(ObjectClass.CAR)
        if "agent_future" in edited:
            edited["agent_future"][row] = centre
            edited["agent_future_valid"][row] = True
    return edited


def red_light_edits(samples: dict) -> list[Edit]:
    edits = []
    for k, sample, v0, points, directions in _candidates(samples):
        for row, middle, distance, normal in _green_light_rows(sample, points, directions):
            if distance < _braking_distance(v0):
                continue
            edits.append(Edit(k, _turned_red(sample, [row]), middle, normal))
            break
    return edits


def stopped_vehicle_edits(samples: dict) -> list[Edit]:
    edits = []
    for k, sample, v0, points, directions in _candidates(samples):
        if OBSTACLE_DISTANCE - OBSTACLE_LENGTH / 2.0 < _braking_distance(v0):
            continue
        placed = _route_point_at(points, directions, OBSTACLE_DISTANCE)
        if placed is None:
            continue
        centre, direction = placed
        if not _lane_is_clear(sample, centre, direction):  # something already on the way there: not a clean pair
            continue
        edited = _with_stopped_car(sample, centre, math.atan2(direction[1], direction[0]), OBSTACLE_LENGTH,
                                   OBSTACLE_WIDTH)
        edits.append(Edit(k, edited, centre - direction * OBSTACLE_LENGTH / 2.0, direction))
    return edits


# ------------------------------------------------------------------------ training augmentation
#
# The same two situations as training data (ChauffeurNet's idea: synthesise what the logs rarely
# show): a frame whose driver drove on becomes one with a red light or a stopped car ahead, and its
# target becomes the recorded path, driven as recorded until a braking envelope that stops before
# the line or behind the car. Green lights of the map ahead are rare (about 3 % of the simulated
# frames in which the driver keeps moving), so stop lines are drawn across the route too, some of
# them green with the recorded target. Distances, car sizes and placement are drawn, not the
# tests' fixed ones, and the edited frames are a share of each batch beside the unedited ones.

COMFORT_BRAKING = 2.0  # m/s^2: the envelope's deceleration where less would do (a good driver's)
LIGHT_GAP = 1.0  # m kept between the front bumper and the stop line
CAR_GAP = STOP_GAP  # m kept behind the stopped car
ON_PATH = 1.5  # m: the line's or the car's point must lie this close to the recorded path
ENVELOPE_STEP = 0.05  # s
NEW_LIGHT_GREEN = 0.3  # share of drawn stop lines that are green


def stopping_future(future: np.ndarray, v0: float, stop: float, braking: float) -> np.ndarray:
    """``future`` ([x, y, heading, speed] per ``FUTURE_STEP``, ego frame) driven along its own path
    as recorded, but never faster than the envelope sqrt(2 * braking * (stop - s)) at arc length s:
    it stops at ``stop`` m along the path."""
    from planning_learning.samples import FUTURE_STEP

    path = np.vstack((np.zeros(2), future[:, 0:2]))
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))))
    heading = np.unwrap(np.concatenate(([0.0], future[:, 2])))
    times = FUTURE_STEP * np.arange(len(future) + 1)
    speeds = np.concatenate(([v0], future[:, 3]))
    s, out = 0.0, np.empty_like(future)
    steps = int(round(FUTURE_STEP / ENVELOPE_STEP))
    recorded = np.interp(times[:-1, None] + ENVELOPE_STEP * np.arange(steps), times, speeds)  # (T, steps)
    for k in range(len(future)):
        for j in range(steps):
            left = stop - s
            v = 0.0 if left < 0.02 else min(float(recorded[k, j]), math.sqrt(2.0 * braking * left))
            s = min(s + v * ENVELOPE_STEP, stop)
        s = min(s, arc[k + 1])
        ahead = stop - s
        speed = 0.0 if ahead < 0.02 else min(float(speeds[k + 1]), math.sqrt(2.0 * braking * ahead))
        out[k] = (np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1]),
                  math.remainder(float(np.interp(s, arc, heading)), 2 * math.pi), speed)
    return out.astype(future.dtype)


def _arc_to(future: np.ndarray, point: np.ndarray) -> float | None:
    """Arc length along the recorded path (from the ego) to where it passes ``point``; None where
    it passes farther than ``ON_PATH`` or ends before it."""
    path = np.vstack((np.zeros(2), future[:, 0:2]))
    start, step = path[:-1], np.diff(path, axis=0)
    length = np.linalg.norm(step, axis=1)
    along = np.clip(np.einsum("ij,ij->i", point - start, step) / np.maximum(length ** 2, 1e-12), 0.0, 1.0)
    miss = np.linalg.norm(start + along[:, None] * step - point, axis=1)
    k = int(np.argmin(miss))
    if miss[k] > ON_PATH or (k == len(step) - 1 and along[k] >= 1.0):
        return None
    return float(np.sum(length[:k]) + along[k] * length[k])


def _stopped(sample: dict, point: np.ndarray, gap: float, front: float, v0: float,
             max_braking: float) -> np.ndarray | None:
    """The sample's future stopping with the front bumper ``gap`` before ``point``; None where its
    path misses the point or stopping there takes more than ``max_braking``."""
    arc = _arc_to(sample["future"], point)
    if arc is None:
        return None
    stop = arc - front - gap
    if stop <= 1.0 or v0 * v0 / (2.0 * stop) > max_braking:
        return None
    return stopping_future(sample["future"], v0, stop, max(COMFORT_BRAKING, v0 * v0 / (2.0 * stop)))


def _red_light_sample(sample, rng, v0, points, directions, front, max_braking):
    rows = _green_light_rows(sample, points, directions)
    if not rows:
        return None
    row, middle, _, _ = rows[0]  # the first light the driver meets
    future = _stopped(sample, middle, LIGHT_GAP, front, v0, max_braking)
    if future is None:
        return None
    same_line = [r for r, _, _, _ in rows if sample["map_lanelet_id"][r] == sample["map_lanelet_id"][row]]
    return {**_turned_red(sample, same_line), "future": future}


def _place_ahead(sample, rng, v0, points, directions, front, max_braking, reach: float):
    """A drawn point on the clear route ahead, far enough to stop before it with at most
    ``max_braking`` (``reach`` m of the obstacle before its point), and its unit direction."""
    nearest = max(MIN_DISTANCE, v0 * v0 / (2.0 * max_braking) + front + reach + 1.0)
    if nearest >= MAX_DISTANCE:
        return None
    placed = _route_point_at(points, directions, float(rng.uniform(nearest, MAX_DISTANCE)))
    if placed is None or not _lane_is_clear(sample, *placed):
        return None
    return placed


def _stopped_car_sample(sample, rng, v0, points, directions, front, max_braking):
    length, width = float(rng.uniform(4.0, 5.2)), float(rng.uniform(1.7, 2.0))
    placed = _place_ahead(sample, rng, v0, points, directions, front, max_braking, CAR_GAP + length / 2.0)
    if placed is None:
        return None
    centre, direction = placed
    normal = np.array([-direction[1], direction[0]])
    centre = centre + normal * float(rng.uniform(-0.3, 0.3))
    heading = math.atan2(direction[1], direction[0]) + float(rng.normal(0.0, 0.03))
    future = _stopped(sample, centre - direction * length / 2.0, CAR_GAP, front, v0, max_braking)
    if future is None:
        return None
    return {**_with_stopped_car(sample, centre, heading, length, width), "future": future}


def _new_light_sample(sample, rng, v0, points, directions, front, max_braking, route_rules=False):
    """A traffic-light stop line drawn across the route ahead: red (the target stops before it) or,
    in ``NEW_LIGHT_GREEN`` of the cases, green (the target as recorded), so that the line's state
    and not its presence decides."""
    placed = _place_ahead(sample, rng, v0, points, directions, front, max_braking, LIGHT_GAP)
    if placed is None:
        return None
    centre, direction = placed
    attributes, mask = sample["map_attributes"], sample["map_mask"]
    lanes = np.flatnonzero(mask & (attributes[:, _A["kind_centerline"]] > 0.5) & (attributes[:, _A["on_route"]] > 0.5))
    lane = lanes[int(np.argmin(np.linalg.norm(sample["map_points"][lanes, :, 0:2] - centre, axis=-1).min(axis=1)))]
    green = rng.random() < NEW_LIGHT_GREEN
    future = sample["future"]
    if not green:
        future = _stopped(sample, centre, LIGHT_GAP, front, v0, max_braking)
        if future is None:
            return None
    normal = np.array([-direction[1], direction[0]]) * (1.0 if rng.random() < 0.5 else -1.0)
    half = 0.5 * max(float(attributes[lane, _A["width"]]), 2.5)
    count = sample["map_points"].shape[1]
    line = centre + np.linspace(-half, half, count)[:, None] * normal
    edited = {key: value.copy() for key, value in sample.items()}
    row = _free_row(mask)
    edited["map_points"][row] = np.column_stack((line, np.tile(normal, (count, 1))))
    edited["map_attributes"][row] = 0.0
    edited["map_attributes"][row, [_A["kind_stop_line"], _A["rule_traffic_light"]]] = 1.0
    edited["map_attributes"][row, _A["light_green" if green else "light_red"]] = 1.0
    if route_rules:  # it governs the route's lane, as the encoder marks such a line
        edited["map_attributes"][row, [_A["on_route"], _A["route_order"]]] = attributes[lane, [_A["on_route"],
                                                                                                _A["route_order"]]]
    edited["map_mask"][row] = True
    edited["map_lanelet_id"][row] = sample["map_lanelet_id"][lane]
    return {**edited, "future": future}


EDITS = {"map_light": _red_light_sample, "new_light": _new_light_sample, "stopped_car": _stopped_car_sample}


def augment_counterfactual(batch: dict, rng: np.random.Generator, share: float, front: float,
                           max_braking: float = 3.5, kinds: Sequence[str] = tuple(EDITS),
                           route_rules: bool = False) -> dict:
    """A seeded share of ``batch``'s frames (those whose driver keeps moving, as the tests' frames)
    edited, with the stopping target: a green light of the map ahead on the route turned red where
    there is one, else a drawn stop line (red, or green with the target as recorded) or a stopped
    car on the clear route ahead. ``front`` (m): rear axle to front bumper of the ego (pseudo-ego
    rows: half their own length, their reference being their centre). ``kinds`` (of ``EDITS``)
    limits the edits drawn. ``route_rules``: the data's encoder marks the route's stop lines
    (``SceneEncoderParams.route_rules``), and so does a drawn one. Frames that allow no edit stay
    as they are."""
    unknown = set(kinds) - set(EDITS)
    if unknown:
        raise ValueError(f"unknown counterfactual edits {sorted(unknown)}; known: {sorted(EDITS)}")
    edits = {**EDITS, "new_light": functools.partial(_new_light_sample, route_rules=route_rules)}
    drawn = [edits[kind] for kind in kinds if kind != "map_light"]
    first = [_red_light_sample] if "map_light" in kinds else []
    batch = {key: value.copy() for key, value in batch.items()}
    chosen = np.flatnonzero(rng.random(len(batch["future"])) < share)
    for k in chosen:
        sample = {key: value[k] for key, value in batch.items()}
        found = _qualifying(sample)
        if found is None:
            continue
        v0, points, directions = found
        ego_front = 0.5 * float(sample["agents"][0, -1, 6]) if sample.get("pseudo_ego", False) else front
        makers = list(drawn)
        rng.shuffle(makers)
        for make in first + makers:  # a light of the map first: the rarest edit
            edited = make(sample, rng, v0, points, directions, ego_front, max_braking)
            if edited is not None:
                for key, value in edited.items():
                    batch[key][k] = value
                break
    return batch


# ------------------------------------------------------------------- distractors (target unchanged)
#
# Real streets are lined with parked cars; the simulated ones are not. A planner trained on
# simulation alone learns "a car near the road: slow down", and on a real street with cars parked
# along both sides (nuScenes) it brakes to walking pace where the driver kept 8 m/s. So standing
# cars are put beside a share of the frames, clear of the ego's path and of the route's lanes, and
# the target stays the recorded one: what stands off the path does not matter.

PARKED_CLEARANCE = 0.8  # m between a parked car's body and the ego's body on its path or route
PARKED_SPACING = 5.5  # m between the centres of two cars (a parked car's length and a gap)
PARKED_AHEAD, PARKED_BEHIND, PARKED_SIDE = 60.0, 25.0, 25.0  # m: the region drawn from, ego frame
PARKED_MOST = 12  # cars per frame at most by default (the free agent rows permitting)
PARKED_ACROSS = 0.3  # share of cars standing across the road's direction (a car park)
PARKED_KERBSIDE = 0.6  # share of cars drawn beside the path or route (the rest anywhere in the region)


def _keep_out(sample: dict) -> tuple[np.ndarray, np.ndarray]:
    """Points of where the ego is, was and will be (history, recorded future) and of the route's
    lanes in view, each with its driving direction: nothing parked may come near them."""
    history = sample["agents"][0][sample["agents"][0, :, 8] > 0.5, 0:2]
    path = densify(np.vstack((history, np.zeros((1, 2)), sample["future"][:, 0:2])), 1.0)
    path_directions = np.gradient(path, axis=0) if len(path) > 1 else np.array([[1.0, 0.0]])
    route, route_directions = _route_points(sample)
    return np.vstack((path, route)), np.vstack((path_directions, route_directions))


def _body(centre: np.ndarray, heading: float, length: float, width: float) -> np.ndarray:
    """Corners, edge middles and centre of a box: points that judge its distance to a path."""
    c, s = math.cos(heading), math.sin(heading)
    half = np.array([[u * length / 2.0, v * width / 2.0] for u in (-1, 0, 1) for v in (-1, 0, 1)])
    return centre + half @ np.array([[c, s], [-s, c]])


def _with_parked_cars(sample: dict, rng: np.random.Generator, radius: float,
                      most: int = PARKED_MOST) -> dict | None:
    """``sample`` with 1 to ``most`` standing cars in its free agent rows, each at least
    ``PARKED_CLEARANCE`` clear of the ego's body along its path and route, ``PARKED_SPACING`` from
    every other agent, its centre outside every lane of the map, within ``radius`` m (the
    encoder's view); its target unchanged. None where no car found a place."""
    free = np.flatnonzero(~sample["agent_mask"])
    if not len(free):
        return None
    keep_out, directions = _keep_out(sample)
    rows = sample["map_mask"] & (sample["map_attributes"][:, _A["kind_centerline"]] > 0.5)
    lanes = sample["map_points"][rows, :, 0:2].reshape(-1, 2)
    lane_half_widths = np.repeat(0.5 * sample["map_attributes"][rows, _A["width"]], sample["map_points"].shape[1])
    ego_half_width = 0.5 * float(sample["agents"][0, -1, 7])
    agents_now = sample["agents"][sample["agent_mask"], -1, 0:2]
    wanted = int(rng.integers(1, min(most, len(free)) + 1))
    placed: list[tuple[np.ndarray, float, float, float]] = []
    taken = list(agents_now)
    for _ in range(6 * wanted):
        if len(placed) == wanted:
            break
        if rng.random() < PARKED_KERBSIDE:  # beside a point of the path or route, as along a kerb
            k = int(rng.integers(len(keep_out)))
            normal = np.array([-directions[k][1], directions[k][0]]) / max(float(np.linalg.norm(directions[k])), 1e-9)
            offset = ego_half_width + PARKED_CLEARANCE + 1.0 + float(rng.uniform(0.0, 4.0))
            centre = keep_out[k] + normal * offset * (1.0 if rng.random() < 0.5 else -1.0)
        else:
            centre = np.array([rng.uniform(-PARKED_BEHIND, PARKED_AHEAD), rng.uniform(-PARKED_SIDE, PARKED_SIDE)])
        if np.hypot(*centre) > radius:
            continue
        if taken and np.min(np.linalg.norm(np.asarray(taken) - centre, axis=1)) < PARKED_SPACING:
            continue
        direction = directions[int(np.argmin(np.linalg.norm(keep_out - centre, axis=1)))]
        along = math.atan2(direction[1], direction[0])  # parked along the nearest path or lane
        heading = along + (math.pi / 2.0 if rng.random() < PARKED_ACROSS else 0.0) + float(rng.normal(0.0, 0.05))
        # checked after the heading's draws, not before: the measured runs' draws stay as they were
        if len(lanes) and np.any(np.linalg.norm(lanes - centre, axis=1) < lane_half_widths):
            continue  # standing in a lane: a parked car stands at most half in one, beside the kerb
        length, width = float(rng.uniform(4.0, 5.2)), float(rng.uniform(1.7, 2.0))
        body = _body(centre, heading, length, width)
        gap = np.min(np.linalg.norm(body[:, None, :] - keep_out[None, :, :], axis=-1))
        if gap < ego_half_width + PARKED_CLEARANCE:
            continue
        placed.append((centre, heading, length, width))
        taken.append(centre)
    return _with_stopped_cars(sample, placed) if placed else None


def augment_parked_cars(batch: dict, rng: np.random.Generator, share: float, radius: float,
                        most: int = PARKED_MOST) -> dict:
    """A seeded share of ``batch``'s frames with 1 to ``most`` standing cars put beside the road
    (``_with_parked_cars``), their targets as recorded. Frames with no free agent row, or no place
    clear of the path, stay as they are."""
    batch = {key: value.copy() for key, value in batch.items()}
    for k in np.flatnonzero(rng.random(len(batch["future"])) < share):
        edited = _with_parked_cars({key: value[k] for key, value in batch.items()}, rng, radius, most)
        if edited is not None:
            for key, value in edited.items():
                batch[key][k] = value
    return batch


GOAL_DROP_DISTANCE = 120.0  # m: a goal farther than this is beyond any 8 s reference's reach


def drop_far_goals(batch: dict, rng: np.random.Generator, share: float) -> dict:
    """A seeded share of the frames whose goal lies farther than ``GOAL_DROP_DISTANCE`` without
    it, as a real log's frames are (no destination, the route going on beyond the view): the
    planner must not read a missing goal as one at its own position. Their targets do not
    depend on so far a goal."""
    goal = batch["goal"]
    far = (goal[:, 4] > 0.5) & (np.hypot(goal[:, 0], goal[:, 1]) > GOAL_DROP_DISTANCE)
    dropped = far & (rng.random(len(goal)) < share)
    if not dropped.any():
        return batch
    batch = {**batch, "goal": goal.copy(), "map_attributes": batch["map_attributes"].copy()}
    batch["goal"][dropped] = 0.0
    batch["map_attributes"][dropped, :, _A["goal_lanelet"]] = 0.0
    return batch


def _stack(scenes: list[dict]) -> dict:
    return {key: np.stack([s[key] for s in scenes]) for key in scenes[0]}


def run_counterfactuals(network, samples: dict, front: float) -> dict:
    """Pass rates of both tests and their paired frames; ``front`` (m): rear axle to front bumper."""
    from planning_learning.evaluate import predict_network

    report = {}
    for name, edits in (("red_light", red_light_edits(samples)), ("stopped_vehicle", stopped_vehicle_edits(samples))):
        if not edits:
            report[name] = {"frames": 0}
            continue
        edited = predict_network(network, _stack([e.scene for e in edits]))
        paired = predict_network(network, _stack([{key: value[e.sample] for key, value in samples.items()}
                                                  for e in edits]))
        stops = []
        for k, edit in enumerate(edits):
            tip = edited.xy[k] + front * np.column_stack((np.cos(edited.heading[k]), np.sin(edited.heading[k])))
            stops.append(float(np.max((tip - edit.line_point) @ edit.line_normal)) <= STOP_TOLERANCE)
        keeps_going = paired.speed.min(axis=1) > MOVING
        both = np.array(stops) & keeps_going
        report[name] = {"frames": len(edits), "edited_pass_rate": float(np.mean(stops)),
                        "paired_pass_rate": float(np.mean(keeps_going)), "pass_rate": float(np.mean(both))}
    return report


__all__ = ["EDITS", "augment_counterfactual", "augment_parked_cars", "drop_far_goals", "red_light_edits",
           "run_counterfactuals", "stopped_vehicle_edits",
           "stopping_future"]
