"""planning_sim.vehicle_model: actuator lag, rate limits, saturation, kinematics, standstill, no command."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planning_common.params import ParameterError, load_parameters
from planning_common.vehicle import load_vehicle
from planning_sim.vehicle_model import PlantState, VehicleModel, VehicleModelParams

VEHICLE = load_vehicle()
SIM = VEHICLE.limits.simulator
L = VEHICLE.dimensions.wheelbase
DT = 0.02


def model(state: PlantState | None = None, **params) -> VehicleModel:
    m = VehicleModel(VehicleModelParams(**params), VEHICLE)
    if state is not None:
        m.reset(state)
    return m


def run(m: VehicleModel, accel, steering, steps: int) -> list[PlantState]:
    return [m.step(accel, steering, DT) for _ in range(steps)]


# --------------------------------------------------------------------------- actuator lag


@pytest.mark.parametrize("step", [0.02, 0.005])
def test_acceleration_lag_reaches_63_percent_after_one_time_constant(step):
    # Moving, so neither standstill nor the jerk limit (1 / 0.2 = 5 m/s^3 < 50) interferes.
    m = model(PlantState(velocity=5.0), step=step)
    tau = m.params.acceleration_time_constant
    m.step(1.0, 0.0, tau)
    assert m.state.acceleration == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)
    m.step(1.0, 0.0, 4.0 * tau)
    assert m.state.acceleration == pytest.approx(1.0 - math.exp(-5.0), abs=1e-9)


def test_steering_lag_reaches_63_percent_after_one_time_constant():
    # 0.05 rad / 0.1 s = 0.5 rad/s initial rate, inside the 1 rad/s steering-rate limit.
    m = model(PlantState(velocity=5.0))
    tau = m.params.steering_time_constant
    states = run(m, 0.0, 0.05, round(tau / DT))
    assert states[-1].steering_angle == pytest.approx(0.05 * (1.0 - math.exp(-1.0)), abs=1e-9)
    assert np.all(np.diff([s.steering_angle for s in states]) > 0.0)  # monotone, no overshoot


def test_zero_time_constant_follows_the_request_within_the_rate_limit():
    m = model(PlantState(velocity=5.0), acceleration_time_constant=0.0, steering_time_constant=0.0)
    m.step(0.5, 0.01, DT)
    assert (m.state.acceleration, m.state.steering_angle) == pytest.approx((0.5, 0.01), abs=1e-12)


# --------------------------------------------------------------------------- rate limits and saturation


def test_steering_rate_limit_holds():
    m = model(PlantState(velocity=5.0))
    angles = [0.0] + [s.steering_angle for s in run(m, 0.0, 0.6, 60)]
    rates = np.diff(angles) / DT
    assert np.max(np.abs(rates)) <= SIM.steering_rate[1] + 1e-9
    # The lag alone would start at 0.6 / 0.1 = 6 rad/s: the limit is what acts.
    assert rates[0] == pytest.approx(SIM.steering_rate[1])
    angles = [m.state.steering_angle] + [s.steering_angle for s in run(m, 0.0, -0.6, 80)]
    assert np.min(np.diff(angles) / DT) == pytest.approx(SIM.steering_rate[0])


def test_jerk_limit_holds():
    m = model(PlantState(velocity=20.0), acceleration_time_constant=0.0)
    accels = [0.0] + [s.acceleration for s in run(m, -9.0, 0.0, 20)]
    jerks = np.diff(accels) / DT
    assert jerks[0] == pytest.approx(SIM.jerk[0])
    assert np.min(jerks) >= SIM.jerk[0] - 1e-9
    assert accels[-1] == pytest.approx(-9.0)


@pytest.mark.parametrize("accel, steering", [(20.0, 2.0), (-20.0, -2.0)])
def test_saturation_holds(accel, steering):
    m = model(PlantState(velocity=30.0))
    states = run(m, accel, steering, 150)
    a = np.array([s.acceleration for s in states])
    d = np.array([s.steering_angle for s in states])
    assert np.all((a >= SIM.acceleration[0]) & (a <= SIM.acceleration[1]))
    assert np.all((d >= SIM.steering_angle[0]) & (d <= SIM.steering_angle[1]))
    expected_a = SIM.acceleration[1] if accel > 0 else SIM.acceleration[0]
    expected_d = SIM.steering_angle[1] if steering > 0 else SIM.steering_angle[0]
    assert a[-1] == pytest.approx(expected_a, abs=1e-4)  # 3 s = 15 time constants
    assert d[-1] == pytest.approx(expected_d, abs=1e-9)


def test_top_speed_caps_the_velocity():
    m = model(PlantState(velocity=44.9, acceleration=3.5))
    run(m, 3.5, 0.0, 10)
    assert m.state.velocity == SIM.velocity[1]
    assert m.ego_state(0.0).acceleration == 0.0  # drive saturated: the body no longer accelerates


# --------------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("x0, y0, heading0", [(0.0, 0.0, 0.0), (12.0, -3.0, 2.5)])
def test_constant_steering_drives_a_circle_of_radius_l_over_tan_delta(x0, y0, heading0):
    delta, v = 0.2, 10.0
    radius = L / math.tan(delta)
    m = model(PlantState(x0, y0, heading0, v, 0.0, delta))
    quarter = (math.pi / 2.0) * radius / v
    m.step(0.0, delta, quarter)  # split into equal sub-steps of at most 0.02 s
    # A left quarter circle ends `radius` ahead and `radius` to the left of the start.
    c, s = math.cos(heading0), math.sin(heading0)
    expected = (x0 + radius * (c - s), y0 + radius * (s + c))
    assert (m.state.x, m.state.y) == pytest.approx(expected, abs=1e-6)
    assert m.state.heading == pytest.approx(math.remainder(heading0 + math.pi / 2, 2 * math.pi), abs=1e-9)
    assert m.state.velocity == v
    ego = m.ego_state(3.0)
    assert ego.yaw_rate == pytest.approx(v / radius)
    assert (ego.pose.x, ego.pose.y, ego.velocity, ego.steering_angle) == (m.state.x, m.state.y, v, delta)


def test_straight_driving_under_constant_acceleration_is_exact():
    m = model(PlantState(velocity=2.0, acceleration=1.0))
    run(m, 1.0, 0.0, 100)  # 2 s
    assert m.state.velocity == pytest.approx(4.0, abs=1e-9)
    assert (m.state.x, m.state.y) == pytest.approx((2.0 * 2.0 + 0.5 * 1.0 * 4.0, 0.0), abs=1e-9)


# --------------------------------------------------------------------------- standstill and no command


def test_velocity_never_negative_and_brake_holds_at_standstill():
    m = model(PlantState(velocity=3.0))
    states = run(m, -9.0, 0.0, 150)
    speeds = np.array([s.velocity for s in states])
    assert np.all(speeds >= 0.0)
    assert speeds[-1] == 0.0
    stopped_at = states[-1].x
    positions = np.array([s.x for s in states])
    assert np.all(np.diff(positions) >= 0.0)  # never rolls back
    run(m, -9.0, 0.0, 50)
    assert m.state.x == stopped_at
    assert m.state.acceleration < 0.0  # the brake is still applied ...
    assert m.ego_state(5.0).acceleration == 0.0  # ... but the body does not move
    # Releasing it: drives forward once the actuator's output turns positive.
    run(m, 1.0, 0.0, 100)
    assert m.state.velocity > 0.0 and m.state.x > stopped_at


def test_no_command_brakes_to_standstill_and_holds_the_steering():
    m = model(PlantState(velocity=10.0, steering_angle=0.1))
    states = run(m, None, None, 300)  # 6 s, enough for 10 m/s at -3 m/s^2 plus the lag
    moving = [s for s in states if s.velocity > 0.0]
    assert min(s.acceleration for s in moving) == pytest.approx(m.params.no_command_deceleration, abs=1e-3)
    assert states[-1].velocity == 0.0
    assert all(s.steering_angle == 0.1 for s in states)


@pytest.mark.parametrize("accel, steering", [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0), (0.0, -math.inf)])
def test_non_finite_requests_raise(accel, steering):
    m = model(PlantState(velocity=5.0))
    with pytest.raises(ValueError, match="finite"):
        m.step(accel, steering, DT)
    assert m.state == PlantState(velocity=5.0)  # untouched


@pytest.mark.parametrize("dt", [0.0, -0.02, math.nan])
def test_bad_time_step_raises(dt):
    with pytest.raises(ValueError, match="time step"):
        model().step(0.0, 0.0, dt)


@pytest.mark.parametrize("state", [PlantState(velocity=-1.0), PlantState(velocity=50.0),
                                   PlantState(acceleration=-10.0), PlantState(steering_angle=0.7),
                                   PlantState(x=math.nan)])
def test_reset_rejects_states_driving_cannot_reach(state):
    with pytest.raises(ValueError):
        model().reset(state)


def test_params_load_from_a_scenario_mapping():
    params = load_parameters(VehicleModelParams, {"step": 0.01, "initial_state": {"x": 3.0, "velocity": 8.0}})
    m = VehicleModel(params, VEHICLE)
    assert (m.state.x, m.state.velocity, params.acceleration_time_constant) == (3.0, 8.0, 0.2)
    with pytest.raises(ParameterError, match="no_command_deceleration"):
        load_parameters(VehicleModelParams, {"no_command_deceleration": 1.0})


def test_runs_are_deterministic():
    def drive():
        m = model(PlantState(velocity=8.0))
        for k in range(200):
            m.step(math.sin(0.05 * k), 0.3 * math.cos(0.03 * k), DT)
        return m.state

    assert drive() == drive()
