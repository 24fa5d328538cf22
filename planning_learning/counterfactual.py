"""Counterfactual tests of the learned planner on encoded scenes (ego frame).

Two edits of a frame, each with its paired unedited frame:

* ``red_light``: a green traffic-light stop line on the route ahead turns red. The prediction
  must keep its front bumper before the line (``STOP_TOLERANCE``); in the paired frame, still
  green, it must not stop.
* ``stopped_vehicle``: a stopped car is inserted on the route ``OBSTACLE_DISTANCE`` m ahead. The
  prediction must keep its front bumper behind the car's rear; in the paired frame it must not
  stop.

Frames qualify where the expert's recorded future keeps moving (its slowest speed above
``MOVING``: nothing else made it stop) and the line or the car is reachable with at most
``MAX_BRAKING`` of braking from the current speed (with ``STOP_GAP`` to spare). "Does not stop"
means the prediction's slowest speed stays above ``MOVING``. A model that always brakes passes
the edits but fails every paired frame; one that ignores the edits fails the edits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def _candidates(samples: dict):
    """Each frame whose recorded future keeps moving and whose route is in view: (index, the
    frame, its speed, the route's points and directions)."""
    for k in range(len(samples["future"])):
        sample = {key: value[k] for key, value in samples.items()}
        if float(sample["future"][:, 3].min()) <= MOVING:
            continue
        points, directions = _route_points(sample)
        if len(points):
            yield k, sample, float(np.linalg.norm(sample["agents"][0, -1, 4:6])), points, directions


def red_light_edits(samples: dict) -> list[Edit]:
    edits = []
    for k, sample, v0, points, directions in _candidates(samples):
        attributes = sample["map_attributes"]
        route_lanelets = set(sample["map_lanelet_id"][sample["map_mask"] & (attributes[:, _A["on_route"]] > 0.5)])
        for row in np.flatnonzero(sample["map_mask"] & (attributes[:, _A["kind_stop_line"]] > 0.5)
                                  & (attributes[:, _A["rule_traffic_light"]] > 0.5)
                                  & (attributes[:, _A["light_green"]] > 0.5)):
            if int(sample["map_lanelet_id"][row]) not in route_lanelets:
                continue
            middle = sample["map_points"][row, :, 0:2].mean(axis=0)
            distance = float(np.hypot(*middle))
            if middle[0] <= 0 or not MIN_DISTANCE <= distance <= MAX_DISTANCE or distance < _braking_distance(v0):
                continue
            normal = directions[int(np.argmin(np.linalg.norm(points - middle, axis=1)))]
            edited = {key: value.copy() for key, value in sample.items()}
            light = edited["map_attributes"][row]
            light[[_A[f"light_{state}"] for state in LIGHT_STATES]] = 0.0
            light[_A["light_red"]] = 1.0
            edits.append(Edit(k, edited, middle, normal / max(np.linalg.norm(normal), 1e-9)))
            break
    return edits


def stopped_vehicle_edits(samples: dict) -> list[Edit]:
    edits = []
    for k, sample, v0, points, directions in _candidates(samples):
        if OBSTACLE_DISTANCE - OBSTACLE_LENGTH / 2.0 < _braking_distance(v0):
            continue
        ahead = points[:, 0] > 0
        if not ahead.any():
            continue
        distance = np.where(ahead, np.abs(np.linalg.norm(points, axis=1) - OBSTACLE_DISTANCE), np.inf)
        nearest = int(np.argmin(distance))
        if distance[nearest] > 2.0:  # the route in view does not reach 50 m ahead
            continue
        centre, direction = points[nearest], directions[nearest] / max(np.linalg.norm(directions[nearest]), 1e-9)
        agents, mask = sample["agents"], sample["agent_mask"]
        others = np.flatnonzero(mask)[1:]
        offset = agents[others, -1, 0:2] - centre
        lateral = np.abs(direction[0] * offset[:, 1] - direction[1] * offset[:, 0])
        blocking = (np.linalg.norm(offset, axis=1) < 60.0) & (agents[others, -1, 0] > 0) & (lateral < 2.5)
        if blocking.any():  # something already on the way there: not a clean pair
            continue
        edited = {key: value.copy() for key, value in sample.items()}
        row = int(np.flatnonzero(~mask)[0]) if (~mask).any() else len(mask) - 1  # a free row, else the farthest
        car = np.zeros_like(agents[row])
        heading = math.atan2(direction[1], direction[0])
        car[:, 0:2] = centre
        car[:, 2], car[:, 3] = math.cos(heading), math.sin(heading)
        car[:, 6], car[:, 7], car[:, 8] = OBSTACLE_LENGTH, OBSTACLE_WIDTH, 1.0
        edited["agents"][row] = car
        edited["agent_mask"][row] = True
        edited["agent_class"][row] = int(ObjectClass.CAR)
        edits.append(Edit(k, edited, centre - direction * OBSTACLE_LENGTH / 2.0, direction))
    return edits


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


__all__ = ["red_light_edits", "run_counterfactuals", "stopped_vehicle_edits"]
