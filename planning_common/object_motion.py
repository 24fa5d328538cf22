"""Where an object's box will be, and how big it is: its predicted paths, else constant velocity.

One definition shared by everything that checks future clearance against objects
(the fallback, the supervision OCP's obstacle parameters and its independent checker,
the switch's validator), so that all place the same box at the same time.
"""

from __future__ import annotations

import numpy as np

from planning_common.geometry import wrap_angle
from planning_common.scene import TrackedObject


#: Smallest box side (m) an object is given: one reported without extent (0, -0.0) still holds an object.
MIN_OBJECT_EXTENT = 0.1


def object_extent(obj: TrackedObject) -> tuple[float, float]:
    """The object's (length, width), m, each at least ``MIN_OBJECT_EXTENT`` (a box of zero size is an
    object of unknown size, not no object)."""
    return max(obj.length, MIN_OBJECT_EXTENT), max(obj.width, MIN_OBJECT_EXTENT)


def object_pose_hypotheses(obj: TrackedObject, list_stamp: float, times, *,
                           min_probability: float) -> list[np.ndarray]:
    """Box-centre poses ``(T, 3)`` (m, m, rad) at absolute ``times`` (s), one array per hypothesis.

    Every predicted path at least ``min_probability`` likely is one hypothesis,
    interpolated in time and held at its last pose beyond its end (and at its
    first before the list's stamp). An object without such a path moves at
    constant velocity from its current pose (box heading unchanged). An object
    less likely to exist than ``min_probability`` has no hypothesis.
    """
    t = np.asarray(times, dtype=np.float64).ravel() - list_stamp
    if obj.existence_probability < min_probability:
        return []
    hypotheses = []
    for path in obj.predicted_paths:
        if path.probability < min_probability or len(path.poses) == 0:
            continue
        grid = np.arange(len(path.poses)) * path.time_step
        heading = np.unwrap(path.poses[:, 2])
        hypotheses.append(np.column_stack((np.interp(t, grid, path.poses[:, 0]), np.interp(t, grid, path.poses[:, 1]),
                                           wrap_angle(np.interp(t, grid, heading)))))
    if hypotheses:
        return hypotheses
    elapsed = np.maximum(t, 0.0)
    vx, vy = obj.velocity
    return [np.column_stack((obj.pose.x + vx * elapsed, obj.pose.y + vy * elapsed,
                             np.full_like(elapsed, obj.pose.heading)))]
