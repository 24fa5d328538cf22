"""Scene types: what the environment model tells the planners.

Pure-Python mirrors of the planning_msgs environment messages, used by every
core. All poses are in the ``map`` frame. The ego pose is the rear-axle
centre; object poses are box centres. Times are absolute seconds (ROS time).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class ObjectClass(enum.IntEnum):
    """Values equal ``planning_msgs/Object.CLASS_*``."""

    UNKNOWN = 0
    CAR = 1
    TRUCK = 2
    BUS = 3
    MOTORCYCLE = 4
    BICYCLE = 5
    PEDESTRIAN = 6
    STATIC = 7


class LightState(enum.IntEnum):
    """Values equal ``planning_msgs/TrafficLightState.*``."""

    UNKNOWN = 0
    RED = 1
    RED_YELLOW = 2
    YELLOW = 3
    GREEN = 4
    OFF = 5


@dataclass(frozen=True)
class Pose2D:
    x: float  # m
    y: float  # m
    heading: float  # rad, counter-clockwise from the map x-axis


@dataclass(frozen=True)
class EgoState:
    stamp: float  # s
    pose: Pose2D  # rear-axle centre
    velocity: float  # m/s, longitudinal
    acceleration: float  # m/s^2, longitudinal
    yaw_rate: float  # rad/s
    steering_angle: float  # rad
    frame_id: str = "map"

    def is_finite(self) -> bool:
        values = (self.stamp, self.pose.x, self.pose.y, self.pose.heading, self.velocity,
                  self.acceleration, self.yaw_rate, self.steering_angle)
        return bool(np.all(np.isfinite(values)))


@dataclass(frozen=True, eq=False)
class PredictedPath:
    """A predicted future of one object: ``poses[k]`` is at ``k * time_step``
    after the ObjectList stamp, as an (N, 3) array of box-centre x, y, heading."""

    probability: float  # [0, 1]
    time_step: float  # s
    poses: np.ndarray  # (N, 3): m, m, rad

    def __post_init__(self) -> None:
        poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 3).copy()
        poses.flags.writeable = False
        object.__setattr__(self, "poses", poses)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PredictedPath):
            return NotImplemented
        return (_same_float(self.probability, other.probability) and _same_float(self.time_step, other.time_step)
                and np.array_equal(self.poses, other.poses, equal_nan=True))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class TrackedObject:
    id: int
    object_class: ObjectClass
    pose: Pose2D  # box centre
    velocity: tuple[float, float]  # m/s, map-frame (vx, vy)
    acceleration: tuple[float, float]  # m/s^2, map-frame (ax, ay)
    length: float  # m, box extent along its heading
    width: float  # m
    height: float  # m
    existence_probability: float  # [0, 1]
    predicted_paths: tuple[PredictedPath, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "object_class", ObjectClass(self.object_class))

    def is_finite(self) -> bool:
        values = (self.pose.x, self.pose.y, self.pose.heading, *self.velocity, *self.acceleration,
                  self.length, self.width, self.height, self.existence_probability)
        finite = bool(np.all(np.isfinite(values)))
        return finite and all(np.all(np.isfinite(p.poses)) and np.isfinite(p.time_step) for p in self.predicted_paths)


@dataclass(frozen=True)
class ObjectList:
    stamp: float  # s; predictions are relative to it
    objects: tuple[TrackedObject, ...] = ()
    frame_id: str = "map"


@dataclass(frozen=True)
class TrafficLight:
    regulatory_element_id: int  # Lanelet2 regulatory-element id
    state: LightState

    def __post_init__(self) -> None:
        object.__setattr__(self, "state", LightState(self.state))


@dataclass(frozen=True)
class TrafficLightStates:
    stamp: float  # s
    lights: tuple[TrafficLight, ...] = ()

    def state_of(self, regulatory_element_id: int) -> LightState:
        """The state of one light; UNKNOWN when it is not reported."""
        for light in self.lights:
            if light.regulatory_element_id == regulatory_element_id:
                return light.state
        return LightState.UNKNOWN


@dataclass(frozen=True)
class Route:
    stamp: float  # s
    map_id: str
    lanelet_ids: tuple[int, ...]  # ordered, Lanelet2 lanelet ids
    goal: Pose2D  # rear-axle target pose
    frame_id: str = "map"

    def is_valid(self) -> bool:
        """A usable route: at least one lanelet and a finite goal."""
        goal = (self.goal.x, self.goal.y, self.goal.heading)
        return bool(self.lanelet_ids) and bool(np.all(np.isfinite(goal)))


def _same_float(a: float, b: float) -> bool:
    return a == b or (np.isnan(a) and np.isnan(b))


__all__ = [
    "EgoState", "LightState", "ObjectClass", "ObjectList", "Pose2D", "PredictedPath", "Route",
    "TrackedObject", "TrafficLight", "TrafficLightStates",
]
