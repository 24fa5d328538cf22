"""Whether finite inputs describe something a car can be in: measurement faults are refused, not planned on.

A NaN is caught by every ``is_finite`` check; a speed of 1e308 m/s is finite and passes them. Planning
on it gives NaN inside a solver, which then may never return (seen: fatrop looping on one reference
point at 1e308 m/s, found by the fuzz test). So the planners refuse such inputs with the reason, using
these bounds, far outside any real driving and far inside what floating point survives.
"""

from __future__ import annotations

import numpy as np

from planning_common.scene import EgoState, ObjectList
from planning_common.trajectory import Trajectory

#: m/s and m/s^2: beyond these an ego state, a plan or an object is a measurement fault.
MAX_PLAUSIBLE_SPEED = 100.0
MAX_PLAUSIBLE_ACCELERATION = 50.0
#: m: map-frame coordinates (a local projection: kilometres, not 1e7 m).
MAX_PLAUSIBLE_COORDINATE = 1e6
#: Bounds of a trajectory's other columns: curvature 1/m, steering rad, jerk m/s^3, steering rate rad/s,
#: time s, arc length m.
_TRAJECTORY_BOUNDS = {"curvature": 10.0, "steering_angle": 3.2, "jerk": 1000.0, "steering_rate": 100.0,
                      "t": 1000.0, "s": 1e5}


def implausible_ego(ego: EgoState) -> str:
    """Why a finite ego state cannot be a car's; "" when it can."""
    if not (abs(ego.velocity) <= MAX_PLAUSIBLE_SPEED and abs(ego.acceleration) <= MAX_PLAUSIBLE_ACCELERATION):
        return f"ego state implausible (speed {ego.velocity:.3g} m/s, acceleration {ego.acceleration:.3g} m/s^2)"
    if not (abs(ego.pose.x) <= MAX_PLAUSIBLE_COORDINATE and abs(ego.pose.y) <= MAX_PLAUSIBLE_COORDINATE):
        return f"ego state implausible (position {ego.pose.x:.3g}, {ego.pose.y:.3g} m)"
    return ""


def implausible_trajectory(trajectory: Trajectory, what: str = "trajectory") -> str:
    """Why a finite trajectory cannot be driven by a car, naming the column; "" when it can."""
    bounds = {"x": MAX_PLAUSIBLE_COORDINATE, "y": MAX_PLAUSIBLE_COORDINATE, "velocity": MAX_PLAUSIBLE_SPEED,
              "acceleration": MAX_PLAUSIBLE_ACCELERATION, **_TRAJECTORY_BOUNDS}
    for column, bound in bounds.items():
        values = np.abs(getattr(trajectory, column))
        if values.size and not float(values.max()) <= bound:
            index = int(np.argmax(values))
            return (f"{what} implausible: {column} {getattr(trajectory, column)[index]:.3g} at point {index} "
                    f"(beyond {bound:g})")
    return ""


def implausible_objects(objects: ObjectList) -> str:
    """Why a finite object list cannot hold real objects, naming the first bad one; "" when it can."""
    for obj in objects.objects:
        speed = float(np.hypot(*obj.velocity))
        acceleration = float(np.hypot(*obj.acceleration))
        far = max(abs(obj.pose.x), abs(obj.pose.y))
        if not (speed <= MAX_PLAUSIBLE_SPEED and acceleration <= MAX_PLAUSIBLE_ACCELERATION
                and far <= MAX_PLAUSIBLE_COORDINATE and max(obj.length, obj.width) <= 1000.0):
            return (f"object {obj.id} implausible (speed {speed:.3g} m/s, acceleration {acceleration:.3g} m/s^2, "
                    f"{far:.3g} m from the origin, {obj.length:.3g} x {obj.width:.3g} m)")
        for path in obj.predicted_paths:
            if path.poses.size and not float(np.abs(path.poses[:, :2]).max()) <= MAX_PLAUSIBLE_COORDINATE:
                return f"object {obj.id} implausible (a predicted path leaves the map frame)"
    return ""


__all__ = ["MAX_PLAUSIBLE_ACCELERATION", "MAX_PLAUSIBLE_COORDINATE", "MAX_PLAUSIBLE_SPEED", "implausible_ego",
           "implausible_objects", "implausible_trajectory"]
