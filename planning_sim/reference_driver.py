"""A simple pure-pursuit + P-speed driver for the World.

ONLY a test and benchmark stand-in for the real planning stack: it lets the
simulator's tests and ``world.bench_world`` drive scenarios closed loop
without any planner node. It is not part of the stack, is not safe, and is
not what the scenarios evaluate. It follows the ego route's reference line
(pure pursuit on the rear axle), and sets its speed with a P controller
towards the lowest of:

* the speed limit, and ``sqrt(lateral_acceleration / |curvature|)`` in curves,
  anticipated by braking at ``deceleration`` (``agents.speed_envelope``);
* the speed from which it can stop at ``deceleration`` at the goal, before the
  stop line of a route light that is RED or RED_YELLOW (or YELLOW while that
  is comfortable), and ``stop_gap`` behind the nearest object whose box centre
  -- now or on its most probable predicted path within ``prediction_time`` --
  lies on its path ahead.

It knows no right of way: it waits at junctions only for what the objects'
predictions put on its path, and does not stop at all-way stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from planning_common.maps import Corridor, StopKind
from planning_common.scene import EgoState, LightState, ObjectList, TrafficLightStates
from planning_sim.agents import PathFrame, speed_envelope
from planning_common.vehicle import VehicleParams
from planning_sim.lights import STOP_STATES


@dataclass(frozen=True)
class DriverGains:
    speed_gain: float = 1.0  # 1/s, P gain from speed error to acceleration
    max_acceleration: float = 2.0  # m/s^2
    max_braking: float = 6.0  # m/s^2, the most it will ask for
    deceleration: float = 2.0  # m/s^2, planned braking for limits and stops
    lateral_acceleration: float = 2.0  # m/s^2, curve speed
    lookahead_time: float = 0.8  # s, pure-pursuit look-ahead per m/s
    min_lookahead: float = 4.0  # m
    stop_gap: float = 4.0  # m, kept between the front bumper and an object ahead
    path_half_width: float = 1.8  # m, lateral distance of an object centre that counts as on the path
    prediction_time: float = 3.0  # s of each object's most probable predicted path that it keeps clear of
    horizon: float = 80.0  # m ahead along its path that it looks for objects


class ReferenceDriver:
    """Commands for the World's ego (see the module docstring)."""

    def __init__(self, corridor: Corridor, vehicle: VehicleParams, gains: DriverGains = DriverGains()) -> None:
        """Follow ``corridor`` (the ego route's, e.g. ``World.corridor``) with ``vehicle``'s dimensions."""
        self.gains = gains
        self.frame = PathFrame(corridor.reference)
        profile = corridor.at(self.frame.s)
        curve = np.sqrt(gains.lateral_acceleration / np.maximum(np.abs(profile.curvature), 1e-9))
        self._envelope = speed_envelope(self.frame.s, np.minimum(profile.speed_limit, curve), gains.deceleration)
        self._goal_s = corridor.goal_s
        self._lights = tuple((stop.s, stop.regulatory_element_id) for stop in corridor.stops
                             if stop.kind == StopKind.TRAFFIC_LIGHT)
        dims = vehicle.dimensions
        self._wheelbase = dims.wheelbase
        self._front = dims.rear_axle_to_front_bumper
        self._max_steering = vehicle.limits.controller.steering_angle[1]
        self._s = corridor.start_s

    def _stop_distances(self, front: float, v: float, objects: ObjectList | None,
                        lights: TrafficLightStates | None) -> list[float]:
        """Distances (m) from the front bumper to where it should stand: the goal, red lights,
        and objects on its path now or within ``prediction_time`` on their predicted paths."""
        g = self.gains
        stops = [self._goal_s + self._front - front]
        if lights is not None:
            for stop_s, rule_id in self._lights:
                state = lights.state_of(rule_id)
                distance = stop_s - front - 1.0
                # Yellow: stop only if that is still comfortable, as the road rules expect.
                if stop_s > front and (state in STOP_STATES or (state == LightState.YELLOW and
                                                                 v * v <= 2.0 * g.deceleration * distance)):
                    stops.append(distance)
        if objects is None or not objects.objects:
            return stops
        # One projection for all objects' current and predicted centres (a call costs more than its points).
        points, owners = [], []
        for index, obj in enumerate(objects.objects):
            points.append((obj.pose.x, obj.pose.y))
            for path in obj.predicted_paths[:1]:
                count = int(g.prediction_time / path.time_step) + 1
                points.extend(map(tuple, path.poses[1:count, :2]))
            owners.extend([index] * (len(points) - len(owners)))
        s_points, lateral = self.frame.project(np.array(points), self._s, self._s + g.horizon)
        nearest: dict[int, float] = {}
        for index, s_point, offset in zip(owners, s_points, lateral):
            obj = objects.objects[index]
            if front < s_point <= self._s + g.horizon and abs(offset) <= g.path_half_width + obj.width / 2.0:
                nearest[index] = min(nearest.get(index, math.inf), float(s_point))
        stops.extend(s_obj - objects.objects[i].length / 2.0 - front - g.stop_gap for i, s_obj in nearest.items())
        return stops

    def command(self, ego: EgoState, objects: ObjectList | None = None,
                lights: TrafficLightStates | None = None) -> tuple[float, float]:
        """(acceleration m/s^2, steering angle rad) for the current ego state, with the latest
        objects and light states (either may be None when none arrived yet)."""
        g = self.gains
        x, y, heading, v = ego.pose.x, ego.pose.y, ego.pose.heading, ego.velocity
        s, _ = self.frame.project([(x, y)], self._s - 10.0, self._s + 60.0)
        self._s = float(s[0])
        front = self._s + self._front

        # Speed: feed-forward plus P on each reference speed profile, the lowest command wins.
        # Along the envelope the feed-forward is v dv/ds; along a stop profile sqrt(2 b d) it is -b.
        env_here, env_ahead = np.interp((self._s, self._s + 1.0), self.frame.s, self._envelope)
        acceleration = v * (env_ahead - env_here) + g.speed_gain * (env_here - v)
        stopping = False
        for distance in self._stop_distances(front, v, objects, lights):
            reference = math.sqrt(2.0 * g.deceleration * max(distance, 0.0))
            if reference < env_here:
                acceleration = min(acceleration, -g.deceleration + g.speed_gain * (reference - v))
                stopping = stopping or reference < 0.1
        acceleration = min(max(acceleration, -g.max_braking), g.max_acceleration)
        if stopping and v < 0.5:
            acceleration = -1.0  # hold the brake instead of creeping towards a zero reference

        # Pure pursuit: the arc through the rear axle and a point ahead on the path.
        lookahead = max(g.min_lookahead, g.lookahead_time * v + 2.0)
        px, py, _ = self.frame.pose_at(self._s + lookahead)
        dx, dy = px - x, py - y
        alpha = math.atan2(dy, dx) - heading
        distance = math.hypot(dx, dy)
        steering = math.atan2(2.0 * self._wheelbase * math.sin(alpha), distance)
        return acceleration, min(max(steering, -self._max_steering), self._max_steering)


__all__ = ["DriverGains", "ReferenceDriver"]
