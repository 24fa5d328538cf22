"""Independent constraint checker of the trajectory supervision.

Re-evaluates every constraint of the supervision OCP on an *output* trajectory
with its own numpy code (no CasADi, nothing shared with ``ocp.py``/``core.py``
but the object-motion definition of ``planning_common.object_motion``, which
both must agree on by design). A solver that reports success on a trajectory
this checker rejects is not trusted.

The model is the kinematic single-track at the rear axle, state
``[x, y, s, v, a, psi, delta]`` and controls ``[jerk, steering_rate]``, with
one RK4 step per interval and the point's controls held over the interval to
the next point.

Every group's violation is ``>= 0`` and ``0`` when satisfied, in the group's
unit (``GROUP_UNITS``). A non-finite value never reads as satisfied: the
affected groups report ``NON_FINITE_VIOLATION`` instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from planning_common.geometry import covering_circles_local, wrap_angle
from planning_common.object_motion import object_extent, object_pose_hypotheses
from planning_common.trajectory import POINT_FIELDS

CONSTRAINT_GROUPS: tuple[str, ...] = (
    "velocity", "acceleration", "jerk", "steering_angle", "steering_rate", "curvature",
    "lateral_acceleration", "friction", "dynamics", "corridor", "obstacles",
)

#: Unit of each group's violation.
GROUP_UNITS: dict[str, str] = {
    "velocity": "m/s",
    "acceleration": "m/s^2",
    "jerk": "m/s^3",
    "steering_angle": "rad",
    "steering_rate": "rad/s",
    "curvature": "1/m",
    "lateral_acceleration": "m/s^2",
    "friction": "m/s^2",
    "dynamics": "mixed (m, m/s, m/s^2, rad, 1/m: max absolute state defect)",
    "corridor": "m",
    "obstacles": "-",
}

#: Reported for a group touched by NaN/infinity, or for non-increasing time (finite, so sums and JSON stay sane).
NON_FINITE_VIOLATION = 1e9

#: Friction circle radius (m/s^2): combined acceleration may not exceed 1 g.
GRAVITY = 9.81

_BOUND_GROUPS = ("velocity", "acceleration", "jerk", "steering_angle", "steering_rate")


@dataclass(frozen=True)
class CheckReport:
    """Largest violation of every constraint group and the point where it occurs."""

    max_violation: dict[str, float]  # every group in CONSTRAINT_GROUPS, >= 0, in GROUP_UNITS
    worst_index: dict[str, int]  # point index of the maximum; -1 where the group is satisfied

    def violated(self, tolerance: float) -> list[str]:
        """Groups whose violation exceeds ``tolerance``, in ``CONSTRAINT_GROUPS`` order."""
        return [g for g in CONSTRAINT_GROUPS if self.max_violation[g] > tolerance]

    @property
    def max_overall(self) -> float:
        """The largest violation over all groups (units differ; for a pass/fail threshold only)."""
        return max(self.max_violation.values(), default=0.0)


# --------------------------------------------------------------------------- helpers


def _interval_violation(values: np.ndarray, interval) -> np.ndarray:
    low, high = float(interval[0]), float(interval[1])
    return np.maximum(np.maximum(low - values, values - high), 0.0)  # NaN propagates


def _reduce(per_point: np.ndarray) -> tuple[float, int]:
    """Max (non-finite -> NON_FINITE_VIOLATION) and its index; (0, -1) when satisfied."""
    if per_point.size == 0:
        return 0.0, -1
    values = np.where(np.isfinite(per_point), per_point, NON_FINITE_VIOLATION)
    values = np.minimum(np.maximum(values, 0.0), NON_FINITE_VIOLATION)
    index = int(np.argmax(values))
    worst = float(values[index])
    return (worst, index) if worst > 0.0 else (0.0, -1)


def _derivative(state: np.ndarray, controls: np.ndarray, wheelbase: float) -> np.ndarray:
    """Single-track model, ``state`` (M, 7) = [x, y, s, v, a, psi, delta], ``controls`` (M, 2)."""
    v, a, psi, delta = state[:, 3], state[:, 4], state[:, 5], state[:, 6]
    return np.column_stack((v * np.cos(psi), v * np.sin(psi), v, a, controls[:, 0],
                            v * np.tan(delta) / wheelbase, controls[:, 1]))


def _rk4(state: np.ndarray, controls: np.ndarray, dt: np.ndarray, wheelbase: float) -> np.ndarray:
    h = dt[:, None]
    k1 = _derivative(state, controls, wheelbase)
    k2 = _derivative(state + 0.5 * h * k1, controls, wheelbase)
    k3 = _derivative(state + 0.5 * h * k2, controls, wheelbase)
    k4 = _derivative(state + h * k3, controls, wheelbase)
    return state + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _dynamics(trajectory, wheelbase: float) -> np.ndarray:
    """Per-point defect: RK4 from point k-1 against point k, curvature consistency, increasing time."""
    n = len(trajectory)
    tan_delta = np.tan(trajectory.steering_angle)
    per_point = np.abs(trajectory.curvature - tan_delta / wheelbase)
    if n < 2:
        return per_point
    state = np.column_stack((trajectory.x, trajectory.y, trajectory.s, trajectory.velocity, trajectory.acceleration,
                             trajectory.heading, trajectory.steering_angle))
    controls = np.column_stack((trajectory.jerk, trajectory.steering_rate))
    dt = np.diff(trajectory.t)
    with np.errstate(all="ignore"):
        predicted = _rk4(state[:-1], controls[:-1], dt, wheelbase)
        defect = np.abs(predicted - state[1:])
        defect[:, 5] = np.abs(wrap_angle(predicted[:, 5] - state[1:, 5]))
        interval = np.max(defect, axis=1)  # NaN propagates
    per_point[1:] = np.maximum(per_point[1:], interval)
    per_point[1:][~(dt > 0.0)] = NON_FINITE_VIOLATION  # also catches NaN times
    return per_point


def _non_finite(trajectory, names) -> np.ndarray:
    """Per point: does any of the fields ``names`` hold NaN or infinity."""
    return ~np.all(np.isfinite(np.column_stack([getattr(trajectory, name) for name in names])), axis=1)


def _ego_circle_centres(trajectory, dims, index: np.ndarray) -> tuple[np.ndarray, float]:
    """Ego covering-circle centres (T, E, 2) in the map frame at points ``index``, and the radius."""
    local, radius = covering_circles_local(dims.length, dims.width)
    lx = local[:, 0] + dims.center_offset
    ly = local[:, 1]
    x, y, psi = trajectory.x[index], trajectory.y[index], trajectory.heading[index]
    c, s = np.cos(psi)[:, None], np.sin(psi)[:, None]
    centres = np.stack((x[:, None] + c * lx - s * ly, y[:, None] + s * lx + c * ly), axis=-1)
    return centres, radius


def _arc_length(x: np.ndarray, y: np.ndarray) -> float:
    steps = np.hypot(np.diff(x), np.diff(y))
    return float(np.sum(steps[np.isfinite(steps)]))


def _corridor(trajectory, dims, margin: float, corridor, index: np.ndarray, s_hint) -> np.ndarray:
    """Per-point (over ``index``) worst corridor-edge violation of the ego circles (m)."""
    if index.size == 0:
        return np.zeros(0)
    if s_hint is None or not np.isfinite(s_hint):
        origin = np.column_stack((trajectory.x, trajectory.y))
        finite = np.all(np.isfinite(origin), axis=1)
        s_hint = float(corridor.frenet(origin[np.argmax(finite)]).s[0]) if finite.any() else None
    s_range = None
    if s_hint is not None:
        s_range = (s_hint - 10.0, s_hint + _arc_length(trajectory.x, trajectory.y) + 20.0)
    centres, radius = _ego_circle_centres(trajectory, dims, index)
    flat = centres.reshape(-1, 2)
    finite = np.all(np.isfinite(flat), axis=1)
    violation = np.full(flat.shape[0], np.nan)
    if finite.any():
        f = corridor.frenet(flat[finite], s_range=s_range)
        reach = radius + margin
        violation[finite] = np.maximum(np.maximum(f.lateral + reach - f.left_bound, f.right_bound + reach - f.lateral),
                                       0.0)
    return np.max(violation.reshape(centres.shape[:2]), axis=1)


def _object_circles(objects, trajectory, obstacle_params, index: np.ndarray):
    """Object circle centres (C, T, 2) and radii (C,) over the considered objects' hypotheses.

    Returns also whether some considered object could not be placed (non-finite or empty box).
    """
    x0, y0, psi0 = trajectory.x[0], trajectory.y[0], trajectory.heading[0]
    c0, s0 = np.cos(psi0), np.sin(psi0)
    times = trajectory.stamp + trajectory.t[index]
    centres, radii, invalid = [], [], False
    for obj in objects.objects:
        probability = obj.existence_probability
        if not np.isfinite(probability):
            invalid = True
            continue
        if probability < obstacle_params.min_probability:
            continue
        ahead = (obj.pose.x - x0) * c0 + (obj.pose.y - y0) * s0
        if ahead < -obstacle_params.behind_distance:  # NaN compares False: kept, and flagged below
            continue
        try:
            local, radius = covering_circles_local(*object_extent(obj))
        except ValueError:
            invalid = True
            continue
        for pose in object_pose_hypotheses(obj, objects.stamp, times, min_probability=obstacle_params.min_probability):
            c, s = np.cos(pose[:, 2])[None, :], np.sin(pose[:, 2])[None, :]
            lx, ly = local[:, 0][:, None], local[:, 1][:, None]
            centres.append(np.stack((pose[:, 0][None, :] + c * lx - s * ly,
                                     pose[:, 1][None, :] + s * lx + c * ly), axis=-1))
            radii.append(np.full(local.shape[0], radius))
    if not centres:
        return np.zeros((0, index.size, 2)), np.zeros(0), invalid
    return np.concatenate(centres, axis=0), np.concatenate(radii), invalid


def _obstacles(trajectory, dims, obstacle_params, objects, index: np.ndarray) -> np.ndarray:
    """Per-point (over ``index``) worst ellipse violation ``max(0, 1 - h)`` over ego/object circle pairs."""
    per_point = np.zeros(index.size)
    if index.size == 0:
        return per_point
    obj_centres, obj_radii, invalid = _object_circles(objects, trajectory, obstacle_params, index)
    if obj_radii.size:
        ego, ego_radius = _ego_circle_centres(trajectory, dims, index)  # (T, E, 2)
        psi, v = trajectory.heading[index], trajectory.velocity[index]
        c, s = np.cos(psi)[None, :, None], np.sin(psi)[None, :, None]
        d = obj_centres[:, :, None, :] - ego[None, :, :, :]  # (C, T, E, 2)
        d_lon = d[..., 0] * c + d[..., 1] * s
        d_lat = -d[..., 0] * s + d[..., 1] * c
        radii = ego_radius + obj_radii[:, None, None]
        a = radii + obstacle_params.longitudinal_margin + obstacle_params.time_headway * v[None, :, None]
        b = radii + obstacle_params.lateral_margin
        with np.errstate(all="ignore"):
            h = (d_lon / a) ** 2 + (d_lat / b) ** 2
            per_point = np.max(np.maximum(1.0 - h, 0.0), axis=(0, 2))  # NaN propagates
    if invalid:
        per_point[0] = NON_FINITE_VIOLATION
    return per_point


# --------------------------------------------------------------------------- entry points


def check_trajectory(trajectory, *, vehicle, params, corridor=None, objects=None, first_point: int = 0,
                     corridor_s_hint: float | None = None) -> CheckReport:
    """Re-check every OCP constraint group on ``trajectory`` (a ``planning_common.trajectory.Trajectory``).

    ``vehicle`` is a ``VehicleParams`` (its ``limits.ocp`` and ``dimensions``), ``params`` a
    ``SupervisionParams`` (corridor margin and obstacle parameters). ``corridor`` (a
    ``Corridor``) and ``objects`` (an ``ObjectList``) are optional; without them their groups
    are 0. Points before ``first_point`` are skipped by every group but ``dynamics``.
    ``corridor_s_hint`` (m) is the corridor arc length near point 0; by default point 0 is
    projected on the whole corridor.
    """
    n = len(trajectory)
    limits, dims = vehicle.limits.ocp, vehicle.dimensions
    wheelbase = dims.wheelbase
    first = max(int(first_point), 0)
    index = np.arange(min(first, n), n)
    per_point: dict[str, np.ndarray] = {}

    with np.errstate(all="ignore"):
        for group in _BOUND_GROUPS:
            per_point[group] = _interval_violation(getattr(trajectory, group), getattr(limits, group))
        kappa = np.tan(trajectory.steering_angle) / wheelbase
        per_point["curvature"] = _interval_violation(kappa, limits.curvature)
        lateral = trajectory.velocity ** 2 * kappa
        per_point["lateral_acceleration"] = _interval_violation(lateral, limits.lateral_acceleration)
        per_point["friction"] = np.maximum(np.hypot(trajectory.acceleration, lateral) - GRAVITY, 0.0)
        for group in per_point:
            per_point[group] = per_point[group].copy()
            per_point[group][: min(first, n)] = 0.0

        dynamics = _dynamics(trajectory, wheelbase)
        dynamics[_non_finite(trajectory, POINT_FIELDS)] = NON_FINITE_VIOLATION

        corridor_pp = np.zeros(n)
        if corridor is not None:
            corridor_pp[index] = _corridor(trajectory, dims, params.corridor.margin, corridor, index,
                                           corridor_s_hint)
            corridor_pp[index[_non_finite(trajectory, ("x", "y", "heading"))[index]]] = NON_FINITE_VIOLATION
        per_point["corridor"] = corridor_pp

        obstacles_pp = np.zeros(n)
        if objects is not None and len(objects.objects) > 0 and n > 0:
            obstacles_pp[index] = _obstacles(trajectory, dims, params.obstacles, objects, index)
            bad = _non_finite(trajectory, ("t", "x", "y", "heading", "velocity"))
            bad |= not math.isfinite(trajectory.stamp)
            obstacles_pp[index[bad[index]]] = NON_FINITE_VIOLATION
        per_point["obstacles"] = obstacles_pp

    max_violation, worst_index = {}, {}
    for group in CONSTRAINT_GROUPS:
        values = dynamics if group == "dynamics" else per_point[group]
        max_violation[group], worst_index[group] = _reduce(values)
    if n == 0:  # nothing to drive is never a feasible plan
        max_violation["dynamics"], worst_index["dynamics"] = NON_FINITE_VIOLATION, 0
    return CheckReport(max_violation=max_violation, worst_index=worst_index)


def check_messages(trajectory_msg, *, vehicle, params, objects_msg=None, corridor=None,
                   first_point: int = 0) -> CheckReport:
    """``check_trajectory`` on the published messages (``planning_msgs/Trajectory``, ``ObjectList``)."""
    from planning_common.ros.conversions import object_list_from_msg, trajectory_from_msg

    trajectory = trajectory_from_msg(trajectory_msg)
    objects = object_list_from_msg(objects_msg) if objects_msg is not None else None
    return check_trajectory(trajectory, vehicle=vehicle, params=params, corridor=corridor, objects=objects,
                            first_point=first_point)
