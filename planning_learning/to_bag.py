"""``hplan data to-bag LOG --out BAG``: an imported log as an environment-model rosbag2 bag.

The bag holds what the stack's environment model would have published while the log was
recorded, in the landed message types: ``/env/ego_state`` and ``/env/objects`` at every ego
sample of the log, ``/env/traffic_lights`` (the log's lights, empty where the source has none),
``/env/route`` once (latched, the imported scenario's route from the log's start to its goal)
and ``/clock``. Replayed through the stack (``hplan replay``), a real drive drives the planners.

Agents are reported at each ego sample they span, interpolated between their own samples (they
keep their own rate in the log); their ids are the scenario's (``tracks/index.csv``). Objects
carry no predictions: the planners' constant-velocity model applies. The ego's acceleration and
yaw rate are differences of its recorded speed and heading; the steering angle follows from the
yaw rate, the speed and the vehicle file's wheelbase.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from planning_common.interfaces import TOPICS, T
from planning_common.scene import EgoState, ObjectList, Pose2D, Route, TrackedObject, TrafficLight, \
    TrafficLightStates
from planning_common.vehicle import load_vehicle
from planning_learning.driving_log import DrivingLog, Track, load_log

#: Objects outside their track's span by more than this (s) are not reported.
SPAN_TOLERANCE = 1e-6


def _at(track: Track, t: float) -> tuple[float, float, float, float, float] | None:
    if t < track.t[0] - SPAN_TOLERANCE or t > track.t[-1] + SPAN_TOLERANCE:
        return None
    x, y, vx, vy = (float(np.interp(t, track.t, getattr(track, f))) for f in ("x", "y", "vx", "vy"))
    # unwrapped: between samples either side of +-pi the heading turns the short way, not through 0
    heading = math.remainder(float(np.interp(t, track.t, np.unwrap(track.heading))), 2.0 * math.pi)
    return x, y, heading, vx, vy


def track_rates(track: Track) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A track's speed, acceleration and yaw rate at its samples (differences of speed and heading)."""
    speed = track.speed
    if len(track.t) < 2:
        return speed, np.zeros(len(track.t)), np.zeros(len(track.t))
    return speed, np.gradient(speed, track.t), np.gradient(np.unwrap(track.heading), track.t)


def _ego_state(t: float, x: float, y: float, heading: float, speed: float, acceleration: float,
               yaw_rate: float) -> EgoState:
    wheelbase = load_vehicle().dimensions.wheelbase
    steering = math.atan(wheelbase * yaw_rate / speed) if speed > 0.5 else 0.0
    return EgoState(t, Pose2D(x, y, heading), speed, acceleration, yaw_rate, steering)


def ego_states(log: DrivingLog) -> list[EgoState]:
    """The log's ego as EgoStates (rear axle), one per sample."""
    ego = log.ego
    speed, acceleration, yaw_rate = track_rates(ego)
    return [_ego_state(float(ego.t[k]), float(ego.x[k]), float(ego.y[k]), float(ego.heading[k]), float(speed[k]),
                       float(acceleration[k]), float(yaw_rate[k])) for k in range(len(ego.t))]


def ego_state_at(log: DrivingLog, t: float) -> EgoState:
    """The log's ego at ``t``, interpolated between its samples (heading the short way)."""
    return track_state_at(log.ego, t)


def track_state_at(track: Track, t: float, rates: tuple[np.ndarray, ...] | None = None,
                   unwrapped: np.ndarray | None = None) -> EgoState:
    """A track at ``t`` as an EgoState of its reference point, interpolated between its samples
    (heading the short way; acceleration and yaw rate from differences). A caller asking for
    many times passes ``track_rates(track)`` and the unwrapped heading once computed."""
    rates = track_rates(track) if rates is None else rates
    unwrapped = np.unwrap(track.heading) if unwrapped is None else unwrapped
    heading = math.remainder(float(np.interp(t, track.t, unwrapped)), 2.0 * math.pi)
    return _ego_state(t, float(np.interp(t, track.t, track.x)), float(np.interp(t, track.t, track.y)), heading,
                      *(float(np.interp(t, track.t, values)) for values in rates))


def objects_at(tracks: Sequence[Track], t: float) -> ObjectList:
    """The tracks there at ``t`` (box centres), interpolated, numbered from 1 in the given order."""
    objects = []
    for number, agent in enumerate(tracks, start=1):
        state = _at(agent, t)
        if state is None:
            continue
        x, y, heading, vx, vy = state
        objects.append(TrackedObject(number, agent.object_class, Pose2D(x, y, heading), (vx, vy), (0.0, 0.0),
                                     agent.length, agent.width, agent.height, 1.0, ()))
    return ObjectList(t, tuple(objects))


def object_list_at(log: DrivingLog, t: float) -> ObjectList:
    """The log's agents at ``t``, numbered from 1 in the log's order."""
    return objects_at(log.agents, t)


def object_lists(log: DrivingLog) -> list[ObjectList]:
    return [object_list_at(log, float(t)) for t in log.ego.t]


def light_states(log: DrivingLog) -> list[TrafficLightStates]:
    return [TrafficLightStates(float(t), tuple(TrafficLight(rule, state) for rule, state in log.lights_at(t).items()))
            for t in log.ego.t]


def env_records(route: Route, egos: Sequence[EgoState], objects: Sequence[ObjectList],
                lights: Sequence[TrafficLightStates]) -> list[tuple[str, str, int, object]]:
    """``write_bag`` records of what the environment model publishes: the route once (latched, at
    time 0), then ``/clock``, ego state, objects and lights at every ego stamp."""
    from planning_common.ros.conversions import (
        ego_state_to_msg, object_list_to_msg, route_to_msg, seconds_to_time, traffic_lights_to_msg,
    )
    from rosgraph_msgs.msg import Clock

    def ns(t: float) -> int:
        return int(round(t * 1e9))

    records = [(T.ROUTE.value, TOPICS[T.ROUTE].msg_type, 0, route_to_msg(route))]
    for ego, listed, states in zip(egos, objects, lights):
        clock = Clock()
        clock.clock = seconds_to_time(ego.stamp)
        records += [(T.CLOCK.value, TOPICS[T.CLOCK].msg_type, ns(ego.stamp), clock),
                    (T.EGO_STATE.value, TOPICS[T.EGO_STATE].msg_type, ns(ego.stamp), ego_state_to_msg(ego)),
                    (T.OBJECTS.value, TOPICS[T.OBJECTS].msg_type, ns(ego.stamp), object_list_to_msg(listed)),
                    (T.TRAFFIC_LIGHTS.value, TOPICS[T.TRAFFIC_LIGHTS].msg_type, ns(ego.stamp),
                     traffic_lights_to_msg(states))]
    return records


def write_env_bag(log_folder: str | Path, out: str | Path, custom_data: Mapping[str, str] | None = None) -> Path:
    """The environment-model bag of the imported log in ``log_folder``; returns the bag directory.
    ``custom_data``: further notes for the bag's metadata (beside its source log and map)."""
    from planning_common.recording import map_note, write_bag
    from planning_sim.scenario import load_map, load_scenario

    folder = Path(log_folder)
    log = load_log(folder)
    scenario = load_scenario(folder / "scenario.yaml")
    hdmap = load_map(scenario.map)  # the imported log's own map, or a shipped one
    route = hdmap.plan_route(scenario.ego.start, scenario.ego.goal).to_route(0.0)
    records = env_records(route, ego_states(log), object_lists(log), light_states(log))
    return write_bag(out, records, custom_data={"hplan.source_log": log.uid,
                                                **map_note(scenario.map.label, scenario.map.origin),
                                                **(custom_data or {})})


__all__ = ["ego_state_at", "ego_states", "env_records", "light_states", "object_list_at", "object_lists", "objects_at",
           "track_rates", "track_state_at", "write_env_bag"]
