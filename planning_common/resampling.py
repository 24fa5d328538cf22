"""Sampling trajectories in time and arc length, and building them from control rollouts.

Pure numpy. Every function takes and returns ``planning_common.trajectory.Trajectory``
(times relative to its stamp, rear-axle points in its frame). Interpolation is
linear in every field except the heading, which is interpolated on the circle
(through unwrapped headings) and returned wrapped to ``(-pi, pi]``.
"""

from __future__ import annotations

import math

import numpy as np

from planning_common.geometry import cumulative_arc_length, wrap_angle
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource

_T = POINT_FIELDS.index("t")
_HEADING = POINT_FIELDS.index("heading")
_S = POINT_FIELDS.index("s")

#: Where ``_validated_points`` keeps its result on a trajectory.
_POINTS_ATTRIBUTE = "_interpolation_points"

#: Slack (s or m) so that a grid end computed in floating point still counts as inside.
_TOLERANCE = 1e-9


def _validated_points(traj: Trajectory) -> np.ndarray:
    """The (N, 11) points of a trajectory that can be interpolated, headings unwrapped (read-only).

    Kept on the trajectory after the first call: its arrays are read-only copies, so the points cannot
    change, and a controller or validator samples the same plan dozens of times per cycle."""
    cached = traj.__dict__.get(_POINTS_ATTRIBUTE)
    if cached is not None:
        return cached
    if len(traj) < 2:
        raise ValueError(f"trajectory needs at least 2 points to interpolate, got {len(traj)}")
    points = traj.points()
    if not np.all(np.isfinite(points)):
        raise ValueError("trajectory holds NaN or infinity")
    if not np.all(np.diff(points[:, _T]) > 0.0):
        raise ValueError("trajectory times must be strictly increasing")
    # Unwrapped, a step from +3.1 to -3.1 rad is a 0.08 rad turn, not a 6.2 rad spin.
    points[:, _HEADING] = np.unwrap(points[:, _HEADING])
    points.flags.writeable = False
    object.__setattr__(traj, _POINTS_ATTRIBUTE, points)  # a frozen dataclass: a derived value, not a field
    return points


def _blend(points: np.ndarray, lower: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """Rows ``lower + fraction`` of ``points`` by linear interpolation, headings re-wrapped."""
    rows = points[lower] + fraction[:, None] * (points[lower + 1] - points[lower])
    rows[:, _HEADING] = wrap_angle(rows[:, _HEADING])
    return rows


def _at_times(points: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Interpolated rows at times inside ``[t[0], t[-1]]`` (s)."""
    t = points[:, _T]
    lower = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    fraction = (times - t[lower]) / (t[lower + 1] - t[lower])
    return _blend(points, lower, fraction)


def state_at(traj: Trajectory, t: float, *, extrapolate: bool) -> dict[str, float]:
    """Every point field at time ``t`` (s, relative to the stamp), keyed by ``POINT_FIELDS``.

    Outside ``[t[0], t[-1]]``, ``extrapolate=False`` raises ValueError and
    ``extrapolate=True`` holds the first or last point unchanged, including its
    ``t``, so the caller can see the time was clamped. Holding rather than
    extending linearly keeps a decelerating trajectory from reversing.
    Raises ValueError for fewer than two points, non-finite values or times
    that are not strictly increasing.
    """
    points = _validated_points(traj)
    if not math.isfinite(t):
        raise ValueError(f"query time must be finite, got {t}")
    t_first, t_last = points[0, _T], points[-1, _T]
    if not extrapolate and not (t_first - _TOLERANCE <= t <= t_last + _TOLERANCE):
        raise ValueError(f"time {t} s outside the trajectory [{t_first}, {t_last}] s without extrapolate")
    row = _at_times(points, np.array([min(max(t, t_first), t_last)]))[0]
    return {name: float(value) for name, value in zip(POINT_FIELDS, row)}


def states_at(traj: Trajectory, times) -> np.ndarray:
    """Every point field (columns in ``POINT_FIELDS`` order, ``(M, 11)``) at ``times`` (s, relative to
    the stamp), each held at the first or last point outside ``[t[0], t[-1]]`` as ``state_at`` with
    ``extrapolate=True`` does. Same errors as ``state_at``."""
    points = _validated_points(traj)
    query = np.asarray(times, dtype=np.float64).ravel()
    if not np.all(np.isfinite(query)):
        raise ValueError("query times must be finite")
    return _at_times(points, np.clip(query, points[0, _T], points[-1, _T]))


def resample_time(traj: Trajectory, dt: float, horizon: float) -> Trajectory:
    """The trajectory at ``t[0] + k * dt`` (s) for every ``k * dt <= horizon``.

    The horizon (s) must not exceed the trajectory's duration: resampling never
    invents states. Metadata (stamp, source, sequence number, frame) are kept.
    Raises ValueError for fewer than two points, non-finite values, times that
    are not strictly increasing, or a non-positive ``dt``.
    """
    points = _validated_points(traj)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    if not (math.isfinite(horizon) and horizon >= 0.0):
        raise ValueError(f"horizon must be non-negative and finite, got {horizon}")
    t_first, t_last = points[0, _T], points[-1, _T]
    if t_first + horizon > t_last + _TOLERANCE:
        raise ValueError(f"horizon {horizon} s exceeds the trajectory duration {t_last - t_first} s")
    count = math.floor(horizon / dt + _TOLERANCE) + 1
    # Multiples of dt rather than repeated addition, so the grid does not drift;
    # clip away the rounding that may put the last sample a hair past the end.
    times = np.minimum(t_first + dt * np.arange(count), t_last)
    return _with_rows(traj, _at_times(points, times))


def resample_arc_length(traj: Trajectory, ds: float) -> Trajectory:
    """The trajectory every ``ds`` (m) of driven distance, plus its end point.

    Distance is measured along the x, y points (not taken from the ``s``
    field); the output ``s`` is ``s[0]`` plus that distance, so it is spaced
    exactly ``ds``. All other fields, time included, are interpolated between
    the points that bracket each distance.

    Standstill: a sample at a distance where the vehicle stands still takes the
    state at its first arrival there, so waiting is not represented (a path
    parametrised by distance cannot express it) and a trajectory that stops
    and waits ends at the time it stops. A trajectory that never moves gives a
    single point, its first. Use ``resample_time`` when the timing of a stop matters.

    Raises ValueError for fewer than two points, non-finite values, times that
    are not strictly increasing, or a non-positive ``ds``.
    """
    points = _validated_points(traj)
    if not (math.isfinite(ds) and ds > 0.0):
        raise ValueError(f"ds must be positive and finite, got {ds}")
    driven = cumulative_arc_length(points[:, 1:3])
    total = driven[-1]
    count = math.floor(total / ds + _TOLERANCE) + 1
    distances = np.minimum(ds * np.arange(count), total)
    if total - distances[-1] > _TOLERANCE:
        distances = np.append(distances, total)  # keep the end of the path
    # First index reaching each distance; its predecessor is then the last
    # point short of it, i.e. the departure from any standstill before it, so
    # the bracket always has positive length. Distance 0 is the first point.
    upper = np.searchsorted(driven, distances, side="left")
    lower = np.maximum(upper - 1, 0)
    span = driven[upper] - driven[lower]
    fraction = np.where(upper == 0, 0.0, (distances - driven[lower]) / np.where(upper == 0, 1.0, span))
    rows = _blend(points, lower, fraction)
    rows[:, _S] = points[0, _S] + distances
    return _with_rows(traj, rows)


def _with_rows(traj: Trajectory, rows: np.ndarray) -> Trajectory:
    return traj.with_points(**{name: rows[:, i] for i, name in enumerate(POINT_FIELDS)})


def from_kinematic_rollout(x0: float, y0: float, heading0: float, v0: float, accel, steering,
                           dt: float, wheelbase: float, stamp: float, source: TrajectorySource, *,
                           sequence_number: int = 0, initialized_from_vehicle_state: bool = False,
                           frame_id: str = "map") -> Trajectory:
    """Roll out the kinematic single-track model from a rear-axle state.

    Model: ``x' = v cos(psi)``, ``y' = v sin(psi)``, ``psi' = v tan(delta) / L``,
    ``v' = a``, with ``accel[k]`` (m/s^2) and ``steering[k]`` (rad) held
    constant over step k of ``dt`` (s). ``N`` controls give ``N + 1`` points
    at ``t = k * dt``. Each step is integrated exactly: with constant a and
    delta the path is an arc of curvature ``tan(delta) / L`` whose length is the
    distance driven, so no integration error accumulates.

    No reversing: the velocity is clamped at 0. Braking below zero speed stops
    the vehicle part-way through a step and it stays stopped until a positive
    acceleration; the acceleration field is 0 while stopped with a
    non-positive command, so velocity, acceleration and position stay consistent.

    Fields: at point k, ``acceleration`` and ``steering_angle`` are the values
    applied from that point on, ``curvature = tan(steering_angle) / L``, ``s``
    the distance driven, ``heading`` wrapped to ``(-pi, pi]``; ``jerk`` and
    ``steering_rate`` are forward differences of acceleration and steering. The
    last point holds the last controls (as if they continued), so its jerk
    and steering rate are 0.
    """
    accel = np.asarray(accel, dtype=np.float64).reshape(-1)
    steering = np.asarray(steering, dtype=np.float64).reshape(-1)
    _check_rollout_inputs(x0, y0, heading0, v0, accel, steering, dt, wheelbase)
    count = len(accel) + 1
    # The last point continues the last controls.
    command = np.append(accel, accel[-1])
    delta = np.append(steering, steering[-1])
    curvature = np.tan(delta) / wheelbase

    velocity = np.empty(count)
    acceleration = np.empty(count)
    step = np.empty(count - 1)  # distance driven in each step, m
    velocity[0] = v0
    for k in range(count - 1):
        velocity[k + 1], step[k] = _speed_and_distance(velocity[k], command[k], dt)
    # A vehicle at rest does not accelerate backwards: vdot is 0 there, not the command.
    acceleration[:] = np.where((velocity <= 0.0) & (command <= 0.0), 0.0, command)

    # Exact arc per step: heading advances by kappa * d; the chord has length
    # d * sinc(kappa d / 2) in the direction of the mid-step heading (np.sinc is
    # normalised, sin(pi x) / (pi x)). This form has no singularity at kappa = 0.
    turn = curvature[:-1] * step
    heading = heading0 + np.concatenate(([0.0], np.cumsum(turn)))
    chord = step * np.sinc(turn / (2.0 * math.pi))
    mid = heading[:-1] + turn / 2.0
    x = x0 + np.concatenate(([0.0], np.cumsum(chord * np.cos(mid))))
    y = y0 + np.concatenate(([0.0], np.cumsum(chord * np.sin(mid))))

    return Trajectory(
        stamp=stamp, source=source, sequence_number=sequence_number,
        initialized_from_vehicle_state=initialized_from_vehicle_state, frame_id=frame_id,
        t=dt * np.arange(count), x=x, y=y, heading=wrap_angle(heading), velocity=velocity,
        acceleration=acceleration, curvature=curvature, steering_angle=delta,
        s=np.concatenate(([0.0], np.cumsum(step))),
        jerk=np.append(np.diff(acceleration) / dt, 0.0),
        steering_rate=np.append(np.diff(delta) / dt, 0.0),
    )


def _speed_and_distance(v: float, a: float, dt: float) -> tuple[float, float]:
    """Speed (m/s) after ``dt`` (s) at acceleration ``a`` and the distance (m) driven, stopping at 0."""
    if v + a * dt >= 0.0:
        return v + a * dt, v * dt + 0.5 * a * dt * dt
    # Stops part-way (a < 0 here): v^2 / (2 |a|) before standing still.
    return 0.0, v * v / (-2.0 * a)


def _check_rollout_inputs(x0, y0, heading0, v0, accel, steering, dt, wheelbase) -> None:
    if accel.shape != steering.shape or len(accel) == 0:
        raise ValueError(f"accel and steering need the same non-zero length, got {len(accel)} and {len(steering)}")
    scalars = (x0, y0, heading0, v0, dt, wheelbase)
    if not (all(math.isfinite(v) for v in scalars) and np.all(np.isfinite(accel)) and np.all(np.isfinite(steering))):
        raise ValueError("rollout inputs hold NaN or infinity")
    if dt <= 0.0 or wheelbase <= 0.0:
        raise ValueError(f"dt and wheelbase must be positive, got dt={dt}, wheelbase={wheelbase}")
    if v0 < 0.0:
        raise ValueError(f"initial velocity must be non-negative (no reversing), got {v0}")
    if np.any(np.abs(steering) >= math.pi / 2.0):
        raise ValueError("steering angles must lie in (-pi/2, pi/2)")


def straight_line_trajectory(x0: float, y0: float, heading: float, velocity: float, dt: float,
                             num_steps: int, *, stamp: float, source: TrajectorySource) -> Trajectory:
    """Constant ``velocity`` (m/s) along ``heading`` (rad) for ``num_steps`` steps of ``dt`` (s).

    A zero-control kinematic rollout; the wheelbase does not matter for a
    straight line, so 1 m is used. Handy as a reference and in tests.
    """
    zeros = np.zeros(int(num_steps))
    return from_kinematic_rollout(x0, y0, heading, velocity, zeros, zeros, dt, 1.0, stamp, source)


__all__ = [
    "from_kinematic_rollout", "resample_arc_length", "resample_time", "state_at", "straight_line_trajectory",
]
