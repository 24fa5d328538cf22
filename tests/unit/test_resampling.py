"""Unit tests for planning_common.resampling, against hand-computed values."""

import math

import numpy as np
import pytest

from planning_common.geometry import angle_difference, polyline_curvature
from planning_common.resampling import (
    from_kinematic_rollout,
    resample_arc_length,
    resample_time,
    state_at,
    states_at,
    straight_line_trajectory,
)
from planning_common.trajectory import POINT_FIELDS, Trajectory, TrajectorySource

PI = math.pi
SOURCE = TrajectorySource.SUPERVISED

# Every field of LINEAR is a + b * t, so linear interpolation must reproduce it exactly.
SLOPES = {
    "x": (1.0, 2.0), "y": (3.0, -1.0), "heading": (0.3, 0.1), "velocity": (2.0, 0.5),
    "acceleration": (0.5, -0.2), "curvature": (0.01, 0.002), "steering_angle": (0.02, 0.004),
    "s": (0.0, 2.2), "jerk": (-0.2, 0.05), "steering_rate": (0.004, -0.001),
}


def linear_field(name, t):
    if name == "t":
        return np.asarray(t, dtype=float)
    offset, slope = SLOPES[name]
    return offset + slope * np.asarray(t, dtype=float)


def make_trajectory(t, **overrides):
    """A trajectory with every field linear in t unless overridden."""
    t = np.asarray(t, dtype=float)
    columns = {name: linear_field(name, t) for name in POINT_FIELDS}
    columns.update({name: np.asarray(value, dtype=float) for name, value in overrides.items()})
    return Trajectory(stamp=100.0, source=SOURCE, sequence_number=7, initialized_from_vehicle_state=True,
                      frame_id="map", **columns)


LINEAR = make_trajectory([0.0, 1.0, 2.5, 3.0])


def path_trajectory(t, x):
    """Driving along +x with the given positions; velocity and the s field follow x."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    zeros = np.zeros_like(t)
    return make_trajectory(t, x=x, y=zeros, heading=zeros, velocity=np.gradient(x, t), s=x - x[0])


# --------------------------------------------------------------------------- state_at


def test_state_at_reproduces_linear_fields():
    state = state_at(LINEAR, 1.75, extrapolate=False)
    assert set(state) == set(POINT_FIELDS)
    for name in POINT_FIELDS:
        assert state[name] == pytest.approx(float(linear_field(name, 1.75)), abs=1e-12), name


def test_state_at_end_points_are_exact():
    assert state_at(LINEAR, 0.0, extrapolate=False)["x"] == LINEAR.x[0]
    assert state_at(LINEAR, 3.0, extrapolate=False)["x"] == LINEAR.x[-1]


def test_states_at_equals_state_at_at_every_time_and_holds_the_ends():
    times = np.array([-1.0, 0.0, 0.4, 1.75, 2.9, 3.0, 7.0])
    rows = states_at(LINEAR, times)
    assert rows.shape == (len(times), len(POINT_FIELDS))
    for row, t in zip(rows, times):
        expected = state_at(LINEAR, float(t), extrapolate=True)
        np.testing.assert_allclose(row, [expected[name] for name in POINT_FIELDS], atol=1e-12)
    with pytest.raises(ValueError, match="finite"):
        states_at(LINEAR, [0.5, np.nan])


@pytest.mark.parametrize("t, expected", [(0.25, PI - 0.05), (0.5, PI), (0.75, -PI + 0.05)])
def test_state_at_interpolates_heading_across_the_seam(t, expected):
    traj = make_trajectory([0.0, 1.0], heading=[PI - 0.1, -PI + 0.1])
    heading = state_at(traj, t, extrapolate=False)["heading"]
    assert -PI < heading <= PI
    assert angle_difference(heading, expected) == pytest.approx(0.0, abs=1e-12)


def test_state_at_outside_range_raises_without_extrapolate():
    for t in (-0.1, 3.1):
        with pytest.raises(ValueError):
            state_at(LINEAR, t, extrapolate=False)
    with pytest.raises(ValueError):
        state_at(LINEAR, math.nan, extrapolate=True)


def test_state_at_extrapolate_holds_end_points():
    before = state_at(LINEAR, -5.0, extrapolate=True)
    after = state_at(LINEAR, 9.0, extrapolate=True)
    np.testing.assert_array_equal([before[name] for name in POINT_FIELDS], LINEAR.points()[0])
    np.testing.assert_array_equal([after[name] for name in POINT_FIELDS], LINEAR.points()[-1])


def test_state_at_has_no_default_for_extrapolate():
    with pytest.raises(TypeError):
        state_at(LINEAR, 1.0)  # type: ignore[call-arg]


# --------------------------------------------------------------------------- invalid input, all entry points

INVALID = {
    "one point": make_trajectory([0.0]),
    "nan": make_trajectory([0.0, 1.0, 2.0], velocity=[1.0, math.nan, 1.0]),
    "inf": make_trajectory([0.0, 1.0, 2.0], x=[0.0, math.inf, 2.0]),
    "backwards time": make_trajectory([0.0, 2.0, 1.0]),
    "repeated time": make_trajectory([0.0, 1.0, 1.0, 2.0]),
}
ENTRY_POINTS = {
    "state_at": lambda traj: state_at(traj, 0.5, extrapolate=True),
    "resample_time": lambda traj: resample_time(traj, 0.5, 0.0),
    "resample_arc_length": lambda traj: resample_arc_length(traj, 0.5),
}


@pytest.mark.parametrize("call", ENTRY_POINTS.values(), ids=ENTRY_POINTS.keys())
@pytest.mark.parametrize("traj", INVALID.values(), ids=INVALID.keys())
def test_invalid_trajectories_raise(call, traj):
    with pytest.raises(ValueError):
        call(traj)


# --------------------------------------------------------------------------- resample_time


def test_resample_time_reproduces_linear_fields_and_metadata():
    result = resample_time(LINEAR, 0.5, 3.0)
    expected_t = np.arange(7) * 0.5
    np.testing.assert_allclose(result.t, expected_t, atol=1e-15)
    for name in POINT_FIELDS:
        np.testing.assert_allclose(getattr(result, name), linear_field(name, expected_t), rtol=1e-12, atol=1e-12,
                                   err_msg=name)
    assert (result.stamp, result.source, result.sequence_number, result.initialized_from_vehicle_state,
            result.frame_id) == (100.0, SOURCE, 7, True, "map")


def test_resample_time_starts_at_first_time_and_stops_within_horizon():
    traj = make_trajectory([0.5, 1.5, 4.0])
    result = resample_time(traj, 1.0, 2.9)
    np.testing.assert_allclose(result.t, [0.5, 1.5, 2.5])
    np.testing.assert_allclose(result.x, linear_field("x", result.t))
    assert len(resample_time(traj, 1.0, 0.0)) == 1


def test_resample_time_grid_over_full_duration_with_rounding_dt():
    # 0.1 * 30 is 3.0000000000000004: the last sample must still be accepted.
    result = resample_time(LINEAR, 0.1, 3.0)
    assert len(result) == 31
    assert result.t[-1] == 3.0
    # 0.7 / 0.1 is 6.999999999999999: the sample at 0.7 s must not be dropped.
    assert len(resample_time(LINEAR, 0.1, 0.7)) == 8


@pytest.mark.parametrize("dt, horizon", [(0.0, 1.0), (-0.5, 1.0), (math.nan, 1.0), (0.5, 3.1), (0.5, -1.0)])
def test_resample_time_rejects_bad_grid(dt, horizon):
    with pytest.raises(ValueError):
        resample_time(LINEAR, dt, horizon)


# --------------------------------------------------------------------------- resample_arc_length


def test_resample_arc_length_constant_speed_and_end_point():
    traj = straight_line_trajectory(1.0, 2.0, PI / 2, 2.0, 0.5, 4, stamp=5.0, source=SOURCE)  # 4 m north
    result = resample_arc_length(traj, 1.5)
    np.testing.assert_allclose(result.s, [0.0, 1.5, 3.0, 4.0])
    np.testing.assert_allclose(result.t, result.s / 2.0)  # 2 m/s
    np.testing.assert_allclose(result.y, 2.0 + result.s)
    np.testing.assert_allclose(result.x, 1.0)
    assert result.stamp == 5.0


def test_resample_arc_length_uses_driven_distance_not_s_field():
    traj = path_trajectory([0.0, 1.0, 2.0], [0.0, 1.0, 3.0]).with_points(s=np.array([10.0, 10.5, 11.0]))
    result = resample_arc_length(traj, 1.0)
    np.testing.assert_allclose(result.x, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(result.t, [0.0, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(result.s, [10.0, 11.0, 12.0, 13.0])  # s[0] + distance


def test_resample_arc_length_standstill_takes_first_arrival():
    # 0..4 m in 2 s, stands still 2 s, then 4..8 m in 2 s.
    traj = path_trajectory([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0], [0.0, 2.0, 4.0, 4.0, 4.0, 6.0, 8.0])
    result = resample_arc_length(traj, 1.0)
    np.testing.assert_allclose(result.x, np.arange(9.0))
    # Up to 4 m the times follow 2 m/s; from the departure at t = 4 s again 2 m/s.
    np.testing.assert_allclose(result.t, [0.0, 0.5, 1.0, 1.5, 2.0, 4.5, 5.0, 5.5, 6.0])


def test_resample_arc_length_stop_and_wait_ends_at_arrival():
    traj = path_trajectory([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 2.0, 2.0])
    result = resample_arc_length(traj, 1.0)
    np.testing.assert_allclose(result.t, [0.0, 1.0, 2.0])


def test_resample_arc_length_without_motion_gives_first_point():
    traj = path_trajectory([0.0, 1.0, 2.0], [3.0, 3.0, 3.0])
    result = resample_arc_length(traj, 0.5)
    assert len(result) == 1
    np.testing.assert_array_equal(result.points()[0], traj.points()[0])


def test_resample_arc_length_heading_across_seam():
    traj = make_trajectory([0.0, 1.0], x=[0.0, -2.0], y=[0.0, 0.0], heading=[PI - 0.1, -PI + 0.1])
    result = resample_arc_length(traj, 1.0)
    assert angle_difference(result.heading[1], PI) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("ds", [0.0, -1.0, math.inf])
def test_resample_arc_length_rejects_bad_step(ds):
    with pytest.raises(ValueError):
        resample_arc_length(LINEAR, ds)


# --------------------------------------------------------------------------- rollout


def test_rollout_constant_steering_closes_one_circle():
    wheelbase, delta, steps, dt = 2.7, 0.2, 100, 0.1
    radius = wheelbase / math.tan(delta)
    speed = 2 * PI * radius / (steps * dt)  # exactly one lap in the horizon
    x0, y0, psi0 = 3.0, -2.0, 0.7
    traj = from_kinematic_rollout(x0, y0, psi0, speed, np.zeros(steps), np.full(steps, delta), dt, wheelbase,
                                  stamp=12.0, source=SOURCE)
    assert len(traj) == steps + 1
    assert (traj.x[-1], traj.y[-1]) == pytest.approx((x0, y0), abs=1e-9)
    assert angle_difference(traj.heading[-1], psi0) == pytest.approx(0.0, abs=1e-12)
    # Half way round: diametrically opposite, 2R to the left of the start, facing backwards.
    assert (traj.x[50], traj.y[50]) == pytest.approx((x0 - 2 * radius * math.sin(psi0),
                                                      y0 + 2 * radius * math.cos(psi0)), abs=1e-9)
    assert angle_difference(traj.heading[50], psi0 + PI) == pytest.approx(0.0, abs=1e-12)
    assert traj.s[-1] == pytest.approx(2 * PI * radius)
    np.testing.assert_allclose(traj.curvature, 1 / radius, rtol=1e-12)
    # The points lie on the circle: the discrete curvature of the path agrees.
    np.testing.assert_allclose(polyline_curvature(np.column_stack((traj.x, traj.y))[:-1]), 1 / radius, rtol=1e-9)
    np.testing.assert_allclose(traj.velocity, speed)
    np.testing.assert_allclose(traj.t, np.arange(steps + 1) * dt)
    assert traj.stamp == 12.0 and traj.source == SOURCE


def _rk4_reference(x0, y0, psi0, v0, accel, steering, dt, wheelbase, substeps=200):
    """Fine RK4 integration of the same ODE, for comparison with the exact arcs."""
    state = np.array([x0, y0, psi0, v0])
    out = [state.copy()]
    for a, delta in zip(accel, steering):
        def f(s):
            return np.array([s[3] * math.cos(s[2]), s[3] * math.sin(s[2]), s[3] * math.tan(delta) / wheelbase, a])
        h = dt / substeps
        for _ in range(substeps):
            k1 = f(state)
            k2 = f(state + h / 2 * k1)
            k3 = f(state + h / 2 * k2)
            k4 = f(state + h * k3)
            state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(state.copy())
    return np.array(out)


def test_rollout_matches_numerical_integration_of_the_model():
    accel = np.array([1.0, 0.5, -0.5, 0.0, -1.0, 0.3])
    steering = np.array([0.0, 0.1, 0.25, -0.2, -0.05, 0.15])
    traj = from_kinematic_rollout(0.5, 1.0, -2.0, 5.0, accel, steering, 0.4, 2.9, stamp=0.0, source=SOURCE)
    reference = _rk4_reference(0.5, 1.0, -2.0, 5.0, accel, steering, 0.4, 2.9)
    np.testing.assert_allclose(traj.x, reference[:, 0], atol=1e-9)
    np.testing.assert_allclose(traj.y, reference[:, 1], atol=1e-9)
    np.testing.assert_allclose(angle_difference(traj.heading, reference[:, 2]), 0.0, atol=1e-9)
    np.testing.assert_allclose(traj.velocity, reference[:, 3], atol=1e-9)


def test_rollout_fields_and_finite_differences():
    accel = [1.0, -0.5, -0.5]
    steering = [0.0, 0.1, 0.3]
    traj = from_kinematic_rollout(0.0, 0.0, 0.0, 2.0, accel, steering, 0.5, 2.5, stamp=0.0, source=SOURCE)
    np.testing.assert_allclose(traj.velocity, [2.0, 2.5, 2.25, 2.0])
    np.testing.assert_allclose(traj.acceleration, [1.0, -0.5, -0.5, -0.5])
    np.testing.assert_allclose(traj.jerk, [-3.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(traj.steering_angle, [0.0, 0.1, 0.3, 0.3])
    np.testing.assert_allclose(traj.steering_rate, [0.2, 0.4, 0.0, 0.0])
    np.testing.assert_allclose(traj.curvature, np.tan([0.0, 0.1, 0.3, 0.3]) / 2.5)
    # Distance per step: v dt + a dt^2 / 2.
    np.testing.assert_allclose(traj.s, np.cumsum([0.0, 1.125, 1.1875, 1.0625]))
    assert traj.is_finite()


def test_rollout_clamps_velocity_at_zero_and_restarts():
    traj = from_kinematic_rollout(0.0, 0.0, 0.0, 2.0, [-1.0, -1.0, -1.0, 0.5], [0.0] * 4, 1.0, 2.5,
                                  stamp=0.0, source=SOURCE)
    np.testing.assert_allclose(traj.velocity, [2.0, 1.0, 0.0, 0.0, 0.5])
    np.testing.assert_allclose(traj.acceleration, [-1.0, -1.0, 0.0, 0.5, 0.5])  # at rest: no backwards pull
    np.testing.assert_allclose(traj.s, [0.0, 1.5, 2.0, 2.0, 2.25])
    np.testing.assert_allclose(traj.x, traj.s)
    np.testing.assert_allclose(traj.jerk, [0.0, 1.0, 0.5, 0.0, 0.0])


def test_rollout_stops_part_way_through_a_step():
    traj = from_kinematic_rollout(0.0, 0.0, PI, 1.0, [-2.0], [0.0], 1.0, 2.5, stamp=0.0, source=SOURCE)
    np.testing.assert_allclose(traj.velocity, [1.0, 0.0])
    np.testing.assert_allclose(traj.s, [0.0, 0.25])  # v^2 / (2 |a|), not v dt + a dt^2 / 2 = 0
    assert (traj.x[-1], traj.y[-1]) == pytest.approx((-0.25, 0.0))
    np.testing.assert_allclose(traj.acceleration, [-2.0, 0.0])


@pytest.mark.parametrize("overrides", [
    {"accel": [0.0, 0.0], "steering": [0.0]},
    {"accel": [], "steering": []},
    {"accel": [math.nan], "steering": [0.0]},
    {"x0": math.inf},
    {"dt": 0.0},
    {"wheelbase": -2.0},
    {"v0": -0.1},
    {"steering": [PI / 2]},
])
def test_rollout_rejects_invalid_input(overrides):
    arguments = dict(x0=0.0, y0=0.0, heading0=0.0, v0=1.0, accel=[0.0], steering=[0.0], dt=0.1, wheelbase=2.5,
                     stamp=0.0, source=SOURCE)
    arguments.update(overrides)
    with pytest.raises(ValueError):
        from_kinematic_rollout(**arguments)


def test_straight_line_trajectory_then_resample_time_is_exact():
    traj = straight_line_trajectory(1.0, -1.0, -PI / 3, 4.0, 0.25, 8, stamp=3.0, source=SOURCE)
    expected_t = np.arange(9) * 0.25
    np.testing.assert_allclose(traj.x, 1.0 + 4.0 * expected_t * math.cos(-PI / 3), atol=1e-12)
    np.testing.assert_allclose(traj.y, -1.0 + 4.0 * expected_t * math.sin(-PI / 3), atol=1e-12)
    np.testing.assert_allclose(traj.heading, -PI / 3)
    np.testing.assert_array_equal(traj.curvature, 0.0)
    fine = resample_time(traj, 0.1, 2.0)
    np.testing.assert_allclose(fine.x, 1.0 + 4.0 * fine.t * math.cos(-PI / 3), atol=1e-12)
    np.testing.assert_allclose(fine.s, 4.0 * fine.t, atol=1e-12)
