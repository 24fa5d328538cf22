"""The trajectory type every planner, the switch and the controller exchange.

A trajectory is a column store: one numpy array per state quantity, all of the
same length. Points are in the ``map`` frame, referenced to the rear-axle
centre. ``stamp`` is the absolute time (s) of the first point, equal to the
stamp of the ego state it was planned from; ``t`` is relative to it.

This module is pure numpy: cores use it without ROS. Conversion to and from
``planning_msgs/Trajectory`` lives in ``planning_common.ros.conversions``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, fields, replace

import numpy as np

#: Names of the per-point arrays, in the order of ``planning_msgs/TrajectoryPoint``.
POINT_FIELDS: tuple[str, ...] = (
    "t",  # s, time from the trajectory stamp
    "x",  # m
    "y",  # m
    "heading",  # rad
    "velocity",  # m/s
    "acceleration",  # m/s^2
    "curvature",  # 1/m, positive to the left
    "steering_angle",  # rad, positive to the left
    "s",  # m, arc length from the first point
    "jerk",  # m/s^3
    "steering_rate",  # rad/s
)


class TrajectorySource(enum.IntEnum):
    """Who produced a trajectory; values equal ``planning_msgs/Trajectory.SOURCE_*``."""

    UNKNOWN = 0
    LEARNED_REFERENCE = 1
    SUPERVISED = 2
    FALLBACK = 3
    SAFE_STOP = 4


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A time-parametrised trajectory with the full state at every point."""

    stamp: float
    source: TrajectorySource
    sequence_number: int
    initialized_from_vehicle_state: bool
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    curvature: np.ndarray
    steering_angle: np.ndarray
    s: np.ndarray
    jerk: np.ndarray
    steering_rate: np.ndarray
    frame_id: str = "map"

    def __post_init__(self) -> None:
        lengths = set()
        for name in POINT_FIELDS:
            array = np.asarray(getattr(self, name), dtype=np.float64)
            if array.ndim != 1:
                raise ValueError(f"trajectory field {name!r} must be one-dimensional, got shape {array.shape}")
            array = array.copy()
            array.flags.writeable = False
            object.__setattr__(self, name, array)
            lengths.add(array.shape[0])
        if len(lengths) > 1:
            sizes = {name: getattr(self, name).shape[0] for name in POINT_FIELDS}
            raise ValueError(f"trajectory fields differ in length: {sizes}")
        object.__setattr__(self, "source", TrajectorySource(self.source))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def __eq__(self, other: object) -> bool:
        """Equal when metadata match and every array is equal (NaN equals NaN)."""
        if not isinstance(other, Trajectory):
            return NotImplemented
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if isinstance(mine, np.ndarray):
                if not np.array_equal(mine, theirs, equal_nan=True):
                    return False
            elif mine != theirs:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # mutable-looking content; not a dict key

    @property
    def duration(self) -> float:
        """Time from the first to the last point (s); 0 for fewer than two points."""
        return float(self.t[-1] - self.t[0]) if len(self) > 1 else 0.0

    def final_rest_index(self, standstill_velocity: float) -> int | None:
        """The first point from which the speed stays at or below ``standstill_velocity`` (m/s) to the
        end -- where the trajectory plans to come to rest and stay -- or None when its last point moves."""
        moving = np.flatnonzero(self.velocity > standstill_velocity)
        first = int(moving[-1]) + 1 if len(moving) else 0
        return first if first < len(self) else None

    def rest_path(self, standstill_velocity: float, point) -> tuple[np.ndarray, float] | None:
        """Where the trajectory comes to rest, seen from ``point`` (m, (x, y)): the arc lengths (m) of its
        points up to the first point of the final rest, measured from ``point``'s projection onto that
        path (so the last entry is the distance still to go, < 0 once passed); None when it does not
        come to rest. A trajectory at rest from its first point gives that point's distance along its
        heading."""
        from planning_common.geometry import cumulative_arc_length, project_point

        last = self.final_rest_index(standstill_velocity)
        if last is None:
            return None
        points = np.column_stack((self.x[:last + 1], self.y[:last + 1]))
        arc = cumulative_arc_length(points)
        if arc[-1] <= 1e-6:
            heading = float(self.heading[last])
            ahead = (points[-1, 0] - point[0]) * np.cos(heading) + (points[-1, 1] - point[1]) * np.sin(heading)
            return np.full(last + 1, float(ahead)), float(ahead)
        relative = arc - project_point(point, points).s
        return relative, float(relative[-1])

    def points(self) -> np.ndarray:
        """All point fields as an (N, 11) array, columns in ``POINT_FIELDS`` order."""
        return np.column_stack([getattr(self, name) for name in POINT_FIELDS]) if len(self) else np.zeros((0, len(POINT_FIELDS)))

    def is_finite(self) -> bool:
        """True when no point field holds NaN or infinity."""
        return bool(np.all(np.isfinite(self.points())))

    def with_points(self, **arrays: np.ndarray) -> "Trajectory":
        """A copy with some point arrays replaced (all given arrays must keep one length)."""
        return replace(self, **arrays)

    @classmethod
    def from_points(
        cls,
        points: np.ndarray,
        *,
        stamp: float,
        source: TrajectorySource,
        sequence_number: int = 0,
        initialized_from_vehicle_state: bool = False,
        frame_id: str = "map",
    ) -> "Trajectory":
        """Build from an (N, 11) array with columns in ``POINT_FIELDS`` order."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, len(POINT_FIELDS))
        columns = {name: points[:, i] for i, name in enumerate(POINT_FIELDS)}
        return cls(
            stamp=stamp,
            source=source,
            sequence_number=sequence_number,
            initialized_from_vehicle_state=initialized_from_vehicle_state,
            frame_id=frame_id,
            **columns,
        )
