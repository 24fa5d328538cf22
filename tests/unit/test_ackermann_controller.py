"""The cascaded-PID controller core against hand-computed cases, limits, anti-windup and rejections."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from ackermann_controller_node.core import (AckermannController, ControlMode, ControllerFile, ControllerInputs,
                                            GainSchedule, Pid, StopReason, default_params_file,
                                            load_controller_file)
from planning_common.params import ParameterError, load_parameters
from planning_common.resampling import from_kinematic_rollout, state_at
from planning_common.scene import EgoState, Pose2D
from planning_common.trajectory import TrajectorySource
from planning_common.vehicle import load_vehicle

VEHICLE = load_vehicle()
L = VEHICLE.dimensions.wheelbase
EG = VEHICLE.dimensions.understeer_gradient
DT = 0.02  # s, the 50 Hz cycle
SHIPPED = yaml.safe_load(default_params_file().read_text())


def flat(kp: float, ki: float = 0.0, kd: float = 0.0) -> dict:
    """A gain schedule with one breakpoint: the same gains at every speed."""
    return {"velocity": [0.0], "kp": [kp], "ki": [ki], "kd": [kd]}


def controller(overrides: dict | None = None) -> AckermannController:
    """A controller from the shipped file with ``overrides`` deep-merged into its ``controller`` section."""
    document = copy.deepcopy(SHIPPED)

    def merge(into: dict, changes: dict) -> None:
        for key, value in changes.items():
            if isinstance(value, dict) and isinstance(into.get(key), dict) and "velocity" not in value:
                merge(into[key], value)
            else:
                into[key] = value

    merge(document["/**"]["ros__parameters"]["controller"], overrides or {})
    return AckermannController(load_parameters(ControllerFile, document).controller, VEHICLE)


#: Lateral limits wide enough that one step reaches the commanded curvature.
WIDE_LATERAL = {"curvature_rate_limit": {"velocity": [0.0], "value": [10.0]}, "curvature_acceleration_limit": 100.0}


def trajectory(v0=10.0, accel=0.0, steering=0.0, stamp=0.0, steps=50, step=0.1, **meta):
    return from_kinematic_rollout(0.0, 0.0, 0.0, v0, np.full(steps, accel), np.full(steps, steering), step, L,
                                  stamp, TrajectorySource.FALLBACK, **meta)


def ego(stamp=0.0, x=0.0, y=0.0, heading=0.0, v=10.0, a=0.0, steering=0.0) -> EgoState:
    return EgoState(stamp=stamp, pose=Pose2D(x, y, heading), velocity=v, acceleration=a, yaw_rate=0.0,
                    steering_angle=steering)


def ego_at(traj, t: float, stamp: float, **changes) -> EgoState:
    """The ego exactly on ``traj`` at its time ``t`` (s), with ``changes`` applied."""
    s = state_at(traj, t, extrapolate=False)
    values = dict(x=s["x"], y=s["y"], heading=s["heading"], v=s["velocity"], a=s["acceleration"],
                  steering=s["steering_angle"])
    values.update(changes)
    return ego(stamp=stamp, **values)


# ------------------------------------------------------------------ parameters


def test_shipped_parameter_file_loads():
    config = load_controller_file()
    assert 50.0 <= config.node.rate <= 100.0
    assert config.controller.longitudinal.lookahead == config.controller.lateral.lookahead == 0.1
    assert config.controller.inputs.max_trajectory_age == 0.3 and config.controller.inputs.max_ego_age == 0.2


def test_bad_parameter_file_names_the_parameter(tmp_path):
    document = copy.deepcopy(SHIPPED)
    document["/**"]["ros__parameters"]["controller"]["lateral"]["heading_pid"]["gains"]["kp"] = [1.0, 1.0]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ParameterError, match="heading_pid.gains"):
        load_controller_file(path)


def test_gain_schedule_interpolates_and_holds_beyond_the_ends():
    schedule = GainSchedule(velocity=(-5.0, 0.0, 10.0), kp=(1.0, 2.0, 4.0), ki=(0.0, 0.5, 1.0), kd=(0.0, 0.0, 0.2))
    assert schedule.at(5.0) == pytest.approx((3.0, 0.75, 0.1))
    assert schedule.at(-2.5) == pytest.approx((1.5, 0.25, 0.0))  # between reverse and standstill
    assert schedule.at(20.0) == pytest.approx((4.0, 1.0, 0.2))
    assert schedule.at(-9.0) == pytest.approx((1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="strictly increasing"):
        GainSchedule(velocity=(0.0, 0.0), kp=(1.0, 1.0), ki=(0.0, 0.0), kd=(0.0, 0.0))


def test_scheduled_gain_is_used_at_the_ego_speed():
    # kp 1 at 0 m/s, 3 at 10 m/s: at 5 m/s a 0.02 m/s error gives 2 * 0.02 m/s^2 (below the jerk step).
    c = controller({"longitudinal": {"pid": {"gains": {"velocity": [0.0, 10.0], "kp": [1.0, 3.0], "ki": [0.0, 0.0],
                                                       "kd": [0.0, 0.0]}}}})
    traj = trajectory(v0=5.02)
    out = c.step(ControllerInputs(0.0, traj, ego_at(traj, 0.1, 0.0, v=5.0, a=0.0)), DT)
    assert out.acceleration == pytest.approx(0.04, abs=1e-12)


# ------------------------------------------------------------------ longitudinal


def test_zero_error_gives_exactly_the_feed_forward():
    c = controller({"longitudinal": {"feed_forward_gain": 0.8}})
    traj = trajectory(v0=10.0, accel=1.0)
    now = 0.2
    # Ego on the longitudinal target (0.1 s ahead): zero velocity error; already at the commanded acceleration.
    out = c.step(ControllerInputs(now, traj, ego_at(traj, now + 0.1, now, a=0.8)), DT)
    assert out.mode is ControlMode.ACTIVE and out.reason is StopReason.NONE
    assert out.velocity_error == pytest.approx(0.0, abs=1e-12)
    assert out.target_velocity == pytest.approx(10.3)
    assert out.acceleration == pytest.approx(0.8, abs=1e-12)
    assert out.steering_angle == pytest.approx(0.0, abs=1e-12)


def test_small_velocity_step_gives_kp_error_plus_integral():
    c = controller({"longitudinal": {"pid": {"gains": flat(kp=1.0, ki=0.5)}}})
    traj = trajectory(v0=10.05)
    out = c.step(ControllerInputs(0.0, traj, ego_at(traj, 0.1, 0.0, v=10.0, a=0.0)), DT)
    # kp e + ki e dt = 0.05 + 0.5 * 0.05 * 0.02, under the jerk step 4 * 0.02 = 0.08.
    assert out.acceleration == pytest.approx(0.05 + 0.0005, abs=1e-12)
    assert out.jerk == pytest.approx((0.05 + 0.0005) / DT)


def test_large_velocity_step_ramps_at_the_jerk_limit_then_clamps():
    c = controller({"longitudinal": {"pid": {"gains": flat(kp=1.0)}}})
    accelerations, jerks = [], []
    for k in range(40):  # the ego speed held at 10 m/s: an open-loop step of 4 m/s
        now = k * DT
        out = c.step(ControllerInputs(now, trajectory(v0=14.0, stamp=now), ego(stamp=now, v=10.0)), DT)
        accelerations.append(out.acceleration)
        jerks.append(out.jerk)
    expected = np.minimum(0.08 * np.arange(1, 41), 2.0)  # +4 m/s^3 * 0.02 s per cycle up to the 2 m/s^2 clamp
    assert accelerations == pytest.approx(expected)
    assert max(jerks) == pytest.approx(4.0)
    assert "acceleration" in out.limited


def test_closed_loop_speed_step_settles_without_large_overshoot():
    c = controller()
    v, a = 10.0, 0.0
    speeds = []
    for k in range(750):  # 15 s; the trajectory is re-stamped each cycle so it never ages
        now = k * DT
        out = c.step(ControllerInputs(now, trajectory(v0=12.0, stamp=now), ego(stamp=now, v=v, a=a)), DT)
        a = out.acceleration
        v += a * DT
        speeds.append(v)
    assert max(speeds) < 12.0 + 0.3
    assert speeds[-1] == pytest.approx(12.0, abs=0.05)


# ------------------------------------------------------------------ lateral


def test_circle_gives_kinematic_steering_plus_understeer():
    radius, v = 50.0, 10.0
    c = controller()
    traj = trajectory(v0=v, steering=math.atan(L / radius))
    now = 0.3
    expected = math.atan(L / radius) + EG * v * v / radius
    # On the lateral target, steering already there: no error and no limit acts.
    out = c.step(ControllerInputs(now, traj, ego_at(traj, now + 0.1, now, steering=expected)), DT)
    assert out.lateral_error == pytest.approx(0.0, abs=1e-9)
    assert out.heading_error == pytest.approx(0.0, abs=1e-9)
    assert out.steering_angle == pytest.approx(expected, abs=1e-9)
    assert out.steering_rate == pytest.approx(0.0, abs=1e-6)
    assert out.limited == ()


@pytest.mark.parametrize("offset", [0.5, -0.5])
def test_lateral_offset_steers_towards_the_path_by_the_gains(offset):
    k_lateral, k_heading, v, dt = 0.08, 2.0, 10.0, 0.05
    c = controller({"lateral": {"displacement_pid": {"gains": flat(k_lateral)},
                                "heading_pid": {"gains": flat(k_heading)}, **WIDE_LATERAL}})
    traj = trajectory(v0=v)
    out = c.step(ControllerInputs(0.0, traj, ego(y=offset, v=v)), dt)
    heading_correction = -k_lateral * offset  # rad, towards the path
    yaw_rate = k_heading * heading_correction  # rad/s
    expected = math.atan(math.tan(yaw_rate * (L + EG * v * v) / v))  # delta = atan(kappa L) of the inverse model
    assert out.lateral_error == pytest.approx(offset)
    assert out.heading_error == pytest.approx(heading_correction)
    assert out.steering_angle == pytest.approx(expected, rel=1e-9)
    assert math.copysign(1.0, out.steering_angle) == -math.copysign(1.0, offset)


def test_heading_error_below_the_speed_floor_uses_the_floor():
    c = controller({"lateral": {"displacement_pid": {"gains": flat(0.0)}, "heading_pid": {"gains": flat(1.0)},
                                "min_velocity": 2.0, **WIDE_LATERAL}})
    traj = trajectory(v0=0.5)
    out = c.step(ControllerInputs(0.0, traj, ego(heading=-0.05, v=0.5)), 0.1)
    # yaw rate 0.05 rad/s; v floored to 2 m/s: delta = 0.05 (L + EG 0.25) / 2.
    assert out.steering_angle == pytest.approx(0.05 * (L + EG * 0.25) / 2.0, rel=1e-9)


# ------------------------------------------------------------------ limits


def test_outputs_stay_within_the_vehicle_limits_under_large_errors():
    limits = VEHICLE.limits.controller
    c = controller()
    previous = None
    for k in range(200):
        now = k * DT
        out = c.step(ControllerInputs(now, trajectory(v0=20.0, stamp=now), ego(stamp=now, y=-5.0 if k < 100 else 5.0, heading=0.4, v=1.0)), DT)
        assert limits.acceleration[0] <= out.acceleration <= limits.acceleration[1]
        assert limits.jerk[0] - 1e-9 <= out.jerk <= limits.jerk[1] + 1e-9
        assert limits.steering_angle[0] <= out.steering_angle <= limits.steering_angle[1]
        assert limits.steering_rate[0] - 1e-6 <= out.steering_rate <= limits.steering_rate[1] + 1e-6
        if previous is not None:
            assert out.steering_angle - previous == pytest.approx(out.steering_rate * DT)
        previous = out.steering_angle


def test_curvature_limit_depends_on_speed():
    c = controller({"lateral": WIDE_LATERAL})
    steering = []
    for k in range(100):  # far right of the path at 20 m/s: the table allows |kappa| <= 0.01 1/m
        now = k * DT
        fresh = trajectory(v0=20.0, stamp=now)
        steering.append(c.step(ControllerInputs(now, fresh, ego(stamp=now, y=-10.0, v=20.0)), DT).steering_angle)
    assert max(steering) == pytest.approx(math.atan(0.01 * L), rel=1e-9)


def test_curvature_acceleration_limits_the_first_step():
    c = controller({"lateral": {"curvature_acceleration_limit": 0.5}})
    out = c.step(ControllerInputs(0.0, trajectory(v0=5.0), ego(y=-3.0, v=5.0)), DT)
    # From rest the curvature rate may grow by 0.5 * 0.02 per cycle: kappa = 0.01 * 0.02.
    assert out.steering_angle == pytest.approx(math.atan(0.5 * DT * DT * L), rel=1e-9)


# ------------------------------------------------------------------ anti-windup


def _saturate_then_reverse(c: AckermannController) -> tuple[float, int]:
    """Hold a 5 m/s speed error for 4 s, then a -0.5 m/s one; (integral at saturation, cycles until braking)."""
    for k in range(200):
        now = k * DT
        c.step(ControllerInputs(now, trajectory(v0=15.0, stamp=now), ego(stamp=now, v=10.0)), DT)
    integral = c.pids[0].integral
    for k in range(200, 400):
        now = k * DT
        out = c.step(ControllerInputs(now, trajectory(v0=10.0, stamp=now), ego(stamp=now, v=10.5)), DT)
        if out.acceleration < 0.0:
            return integral, k - 200
    return integral, 10**6


def test_back_calculation_bounds_the_integral_and_recovers_sooner():
    gains = {"longitudinal": {"pid": {"gains": flat(kp=0.2, ki=1.0), "integrator_limit": 5.0}}}
    wound = controller({**gains, "anti_windup": {"mode": "BACK_CALCULATION", "back_calculation_gain": 0.0}})
    guarded = controller({**gains, "anti_windup": {"mode": "BACK_CALCULATION", "back_calculation_gain": 5.0}})
    wound_integral, wound_cycles = _saturate_then_reverse(wound)
    guarded_integral, guarded_cycles = _saturate_then_reverse(guarded)
    assert wound_integral == pytest.approx(5.0)  # only the integrator clamp stopped it
    assert guarded_integral < 2.0
    assert guarded_cycles < wound_cycles


def test_reset_anti_windup_clears_an_integral_pushing_into_the_limit():
    c = controller({"longitudinal": {"pid": {"gains": flat(kp=0.2, ki=1.0), "integrator_limit": 5.0}},
                    "anti_windup": {"mode": "RESET"}})
    integral, cycles = _saturate_then_reverse(c)
    # Reset whenever the 2 m/s^2 clamp cuts: never more than the 1 m/s^2 that kp e leaves below
    # it plus one cycle's integration (1 * 5 m/s * 0.02 s); unguarded it reaches its 5 m/s^2 clamp.
    assert integral <= 1.0 + 0.1 + 1e-9
    assert cycles < _saturate_then_reverse(controller({"longitudinal": {"pid": {"gains": flat(kp=0.2, ki=1.0),
        "integrator_limit": 5.0}}, "anti_windup": {"back_calculation_gain": 0.0}}))[1]


# ------------------------------------------------------------------ re-initialisation


def test_pids_reset_once_per_new_initialised_sequence():
    # No back-calculation: the jerk limit after the reset would otherwise move the integral too.
    c = controller({"longitudinal": {"pid": {"gains": flat(kp=0.0, ki=1.0)}}, "anti_windup": {"back_calculation_gain": 0.0}})
    for k in range(10):  # integral 10 * 1 * 1 m/s * 0.02 s
        now = k * DT
        c.step(ControllerInputs(now, trajectory(v0=11.0, stamp=now, sequence_number=1), ego(stamp=now, v=10.0)), DT)
    assert c.pids[0].integral == pytest.approx(0.2)
    now = 10 * DT
    init = trajectory(v0=11.0, stamp=now, sequence_number=2, initialized_from_vehicle_state=True)
    c.step(ControllerInputs(now, init, ego(stamp=now, v=10.0)), DT)
    assert c.pids[0].integral == pytest.approx(0.02)  # reset, then one cycle integrated
    c.step(ControllerInputs(now + DT, init, ego(stamp=now + DT, v=10.0)), DT)
    assert c.pids[0].integral == pytest.approx(0.04)  # the same sequence does not reset again


# ------------------------------------------------------------------ rejections


def _with_nan(traj):
    x = traj.x.copy()
    x[3] = math.nan
    return traj.with_points(x=x)


NOW = 1.0
#: Inputs of each rejection at time ``now`` (s); True where the ego speed stays measured.
REJECTIONS = {
    StopReason.NO_TRAJECTORY: lambda now: (None, ego(stamp=now)),
    StopReason.NO_EGO_STATE: lambda now: (trajectory(stamp=now), None),
    StopReason.EGO_NOT_FINITE: lambda now: (trajectory(stamp=now), ego(stamp=now, heading=math.nan)),
    StopReason.TRAJECTORY_NOT_FINITE: lambda now: (_with_nan(trajectory(stamp=now)), ego(stamp=now)),
    StopReason.TRAJECTORY_MALFORMED: lambda now: (trajectory(stamp=now).with_points(
        t=np.r_[0.0, 0.0, np.arange(2, 51) * 0.1]), ego(stamp=now)),
    StopReason.EGO_STALE: lambda now: (trajectory(stamp=now), ego(stamp=now - 0.25)),
    StopReason.TRAJECTORY_STALE: lambda now: (trajectory(stamp=now - 0.35), ego(stamp=now)),
    StopReason.TRAJECTORY_TOO_SHORT: lambda now: (trajectory(stamp=now, steps=3, step=0.05), ego(stamp=now)),
    StopReason.TRAJECTORY_RUNS_OUT: lambda now: (trajectory(stamp=now - 0.25, steps=4), ego(stamp=now)),
}
#: Rejections without a fresh, finite ego state: the speed is dead-reckoned from the commands.
DEAD_RECKONED = {StopReason.NO_EGO_STATE, StopReason.EGO_NOT_FINITE, StopReason.EGO_STALE}


@pytest.mark.parametrize("reason", list(REJECTIONS), ids=lambda r: r.value)
def test_every_rejection_commands_the_controlled_stop(reason):
    c = controller()
    # One good cycle at 10 m/s first: it sets the speed and the steering to hold.
    good = c.step(ControllerInputs(NOW - DT, trajectory(stamp=NOW - DT), ego(stamp=NOW - DT, y=0.3, steering=0.02)), DT)
    previous, speed = good.acceleration, 10.0
    for k in range(100):
        now = NOW + k * DT
        out = c.step(ControllerInputs(now, *REJECTIONS[reason](now)), DT)
        if reason in DEAD_RECKONED:
            speed = max(speed + previous * DT, 0.0)
        # a = -clip(0.5 v, 1, 3) while moving, the 1.5 m/s^2 hold at rest, reached at no more than 4 m/s^3.
        desired = -1.5 if speed <= 0.05 else -min(max(0.5 * speed, 1.0), 3.0)
        expected = float(np.clip(desired, previous - 4.0 * DT, previous + 4.0 * DT))
        assert out.mode is ControlMode.CONTROLLED_STOP and out.reason is reason
        assert out.acceleration == pytest.approx(expected, abs=1e-12)
        assert out.steering_angle == good.steering_angle and out.steering_rate == 0.0
        assert out.target_velocity == 0.0
        previous = out.acceleration
    if reason not in DEAD_RECKONED:
        assert out.acceleration == pytest.approx(-3.0)  # max(-0.5 * 10, -3): capped at 3 m/s^2


@pytest.mark.parametrize("speed, expected", [(4.0, -2.0), (1.0, -1.0), (0.04, -1.5)])
def test_controlled_stop_deceleration_is_proportional_to_the_speed_between_its_bounds(speed, expected):
    c = controller()
    for k in range(100):
        now = k * DT
        out = c.step(ControllerInputs(now, trajectory(v0=speed, stamp=now - 0.5), ego(stamp=now, v=speed)), DT)
    assert out.reason is StopReason.TRAJECTORY_STALE
    # -0.5 1/s * 4 m/s; at 1 m/s the 1 m/s^2 floor (not 0.5: the stop must reach standstill); at rest the hold.
    assert out.acceleration == pytest.approx(expected)


def test_missing_ego_dead_reckons_the_speed_to_standstill():
    c = controller()
    c.step(ControllerInputs(0.0, trajectory(v0=4.0), ego(v=4.0)), DT)
    for k in range(1, 500):
        out = c.step(ControllerInputs(k * DT, trajectory(v0=4.0, stamp=k * DT), None), DT)
    assert out.reason is StopReason.NO_EGO_STATE
    # a = -clip(0.5 v, 1, 3) brings the estimate to 0 within about 3 s, then the brake is held.
    assert out.acceleration == pytest.approx(-1.5)


@pytest.mark.parametrize("age, mode", [(0.29, ControlMode.ACTIVE), (0.31, ControlMode.CONTROLLED_STOP)])
def test_trajectory_age_threshold(age, mode):
    c = controller()
    assert c.step(ControllerInputs(NOW, trajectory(stamp=NOW - age), ego(stamp=NOW)), DT).mode is mode


@pytest.mark.parametrize("which", ["ego", "trajectory"])
@pytest.mark.parametrize("factor, mode", [(0.95, ControlMode.ACTIVE), (1.05, ControlMode.CONTROLLED_STOP)])
def test_an_input_stamped_ahead_of_the_clock_beyond_the_tolerance_stops_with_its_reason(which, factor, mode):
    c = controller()
    ahead = NOW + factor * c.params.inputs.future_tolerance
    stamps = {"ego": (NOW, ahead), "trajectory": (ahead, NOW)}[which]
    out = c.step(ControllerInputs(NOW, trajectory(stamp=stamps[0]), ego(stamp=stamps[1])), DT)
    assert out.mode is mode
    if mode is ControlMode.CONTROLLED_STOP:
        assert out.reason is {"ego": StopReason.EGO_FROM_FUTURE, "trajectory": StopReason.TRAJECTORY_FROM_FUTURE}[which]
        assert "in the future" in out.detail


def test_a_clock_jump_integrates_one_capped_cycle_not_the_jump():
    """After 5 s of no cycle (a paused process), the jerk limit allows only max_dt's worth of change."""
    def first_command_after(gap: float) -> float:
        c = controller()
        c.step(ControllerInputs(NOW, trajectory(v0=10.0, stamp=NOW), ego(stamp=NOW, v=5.0)), DT)  # far too slow
        later = NOW + gap
        return c.step(ControllerInputs(later, trajectory(v0=10.0, stamp=later), ego(stamp=later, v=5.0)), gap)
    capped, jumped = first_command_after(controller().params.inputs.max_dt), first_command_after(5.0)
    assert jumped.acceleration == pytest.approx(capped.acceleration) and jumped.jerk == pytest.approx(capped.jerk)
    assert abs(jumped.jerk) <= max(abs(j) for j in VEHICLE.limits.controller.jerk) + 1e-9


def test_the_derivative_term_is_low_passed():
    """One noisy sample in the error moves a kd-only PID's output by dt / (tau + dt) of the raw quotient."""
    params = controller().params.longitudinal.pid
    tau = params.derivative_time_constant
    pid = Pid(dataclasses.replace(params, gains=GainSchedule((0.0,), (0.0,), (0.0,), (1.0,)), output_limit=100.0),
              controller().params.anti_windup)
    pid.update(0.0, DT, 5.0)
    out = pid.update(0.1, DT, 5.0)  # raw difference quotient 5 1/s
    assert tau > 0.0 and out == pytest.approx(DT / (tau + DT) * 0.1 / DT)
    steady = [pid.update(0.1, DT, 5.0) for _ in range(100)]
    assert abs(steady[-1]) < 1e-6  # and it decays once the error is constant


def test_resume_after_a_stop_is_active_again():
    c = controller()
    c.step(ControllerInputs(NOW, trajectory(stamp=NOW - 1.0), ego(stamp=NOW)), DT)
    out = c.step(ControllerInputs(NOW + DT, trajectory(stamp=NOW + DT), ego(stamp=NOW + DT)), DT)
    assert out.mode is ControlMode.ACTIVE and out.reason is StopReason.NONE


def test_step_is_deterministic():
    def run():
        c = controller()
        return [c.step(ControllerInputs(k * DT, trajectory(stamp=k * DT, steering=0.05),
                                        ego(stamp=k * DT, y=0.4, v=9.0)), DT) for k in range(50)]
    assert run() == run()


# ------------------------------------------------------------------ stopping at the planned standstill point

from planning_sim.vehicle_model import PlantState, VehicleModel, VehicleModelParams  # noqa: E402

BRAKING = 2.0  # m/s^2, the planned deceleration
PLAN_JERK = 2.0  # m/s^3, its onset


def braking_plan(v0: float, stamp: float, x0: float = 0.0, a0: float = 0.0, *, horizon: float = 8.0) -> "Trajectory":
    """From (x0, v0, a0) braking at BRAKING (reached at PLAN_JERK) to rest, 0.1 s steps over ``horizon``."""
    step = 0.1
    steps = round(horizon / step)
    accel = np.maximum(a0 - PLAN_JERK * step * np.arange(steps), -BRAKING)
    return from_kinematic_rollout(x0, 0.0, 0.0, v0, accel, np.zeros(steps), step, L, stamp, TrajectorySource.FALLBACK)


def drive_to_standstill(c: AckermannController, plan_at, v0: float, seconds: float):
    """The controller at 50 Hz on the simulator's plant (lagged actuators) with ``plan_at(now, plant)`` giving
    the trajectory each 0.1 s; returns the plant states after every cycle."""
    plant = VehicleModel(VehicleModelParams(initial_state=PlantState(velocity=v0)), VEHICLE)
    states, traj = [], None
    for k in range(round(seconds / DT)):
        now = k * DT
        if k % 5 == 0:
            traj = plan_at(now, plant.state)
        out = c.step(ControllerInputs(now, traj, plant.ego_state(now)), DT)
        states.append((plant.step(out.acceleration, out.steering_angle, DT), out))
    return states


def replanned_from_the_ego(stop_x: float):
    """A planner that replans from the measured state each cycle to rest at the fixed ``stop_x`` (as the fallback
    does for a stop line): the braking that ends exactly there, from the vehicle's speed and acceleration."""
    def plan_at(now, state):
        distance = max(stop_x - state.x, 1e-3)
        b = min(state.velocity ** 2 / (2.0 * distance), 4.0)
        steps = 80
        accel = np.full(steps, -b)
        # The last part of a step that would go past the point: from_kinematic_rollout stops at v = 0.
        return from_kinematic_rollout(state.x, 0.0, 0.0, state.velocity, accel, np.zeros(steps), 0.1, L, now,
                                      TrajectorySource.FALLBACK)
    return plan_at


def planned_once(v0: float):
    """One plan made at t = 0 and republished every cycle from its state at that time (as supervision's warm
    start from its previous plan does): a vehicle that lags the plan in time must still stop at its point."""
    plan = braking_plan(v0, 0.0)

    def plan_at(now, state):
        on_plan = state_at(plan, now, extrapolate=True)
        return braking_plan(on_plan["velocity"], now, on_plan["x"], on_plan["acceleration"])
    return plan, plan_at


@pytest.mark.parametrize("v0", [2.0, 5.0, 10.0])
def test_stops_within_a_tenth_of_a_metre_of_a_plan_made_once(v0):
    plan, plan_at = planned_once(v0)
    stop_x = float(plan.x[-1])
    states = drive_to_standstill(controller(), plan_at, v0, seconds=float(plan.t[np.argmax(plan.velocity <= 0.0)]) + 4.0)
    final, out = states[-1]
    assert final.velocity == 0.0 and out.holding
    assert abs(final.x - stop_x) <= 0.1, f"stopped at {final.x:.3f} m, planned {stop_x:.3f} m"
    # It stays at rest: the last 2 s are all at 0.0 m/s with the brake held.
    assert all(s.velocity == 0.0 and o.acceleration < 0.0 for s, o in states[-100:])


@pytest.mark.parametrize("v0", [2.0, 5.0, 10.0])
def test_stops_within_a_tenth_of_a_metre_of_a_point_replanned_each_cycle(v0):
    stop_x = v0 * v0 / (2.0 * BRAKING) + v0 * 0.5  # needs about BRAKING, after half a second of cruising
    states = drive_to_standstill(controller(), replanned_from_the_ego(stop_x), v0, seconds=v0 / BRAKING + 6.0)
    final, out = states[-1]
    assert final.velocity == 0.0 and out.holding
    assert abs(final.x - stop_x) <= 0.1, f"stopped at {final.x:.3f} m, planned {stop_x:.3f} m"
    assert all(s.velocity == 0.0 for s, _ in states[-100:])


def test_the_hold_is_released_when_the_plan_departs():
    c = controller()
    for k in range(20):
        out = c.step(ControllerInputs(k * DT, braking_plan(0.0, k * DT),
                                      ego(stamp=k * DT, v=0.0)), DT)
    assert out.holding and out.acceleration == pytest.approx(-1.5)
    depart = trajectory(v0=0.0, accel=1.0, stamp=20 * DT)
    moving = [c.step(ControllerInputs((20 + k) * DT, trajectory(v0=0.0, accel=1.0, stamp=(20 + k) * DT),
                                      ego(stamp=(20 + k) * DT, v=0.0)), DT) for k in range(50)]
    assert depart.velocity[-1] > 0.0
    assert not moving[0].holding and moving[-1].acceleration > 0.0


def test_controlled_stop_reaches_standstill_and_holds():
    c = controller()
    plant = VehicleModel(VehicleModelParams(initial_state=PlantState(velocity=8.0)), VEHICLE)
    for k in range(600):  # 12 s without a trajectory
        out = c.step(ControllerInputs(k * DT, None, plant.ego_state(k * DT)), DT)
        state = plant.step(out.acceleration, out.steering_angle, DT)
    assert out.reason is StopReason.NO_TRAJECTORY
    assert state.velocity == 0.0 and out.acceleration == pytest.approx(-1.5)


def test_an_overflowing_control_law_stops_and_leaves_no_trace_in_the_command_memory():
    # Finite but absurd: a measured speed of 1e308 m/s. The control law overflows; the cycle must not
    # command NaN (the CAN frame cannot carry it) nor keep it for the next cycles.
    c = controller()
    traj = trajectory()
    out = c.step(ControllerInputs(now=0.0, trajectory=traj, ego=ego(v=1e308)), DT)
    assert out.mode is ControlMode.CONTROLLED_STOP and out.reason is StopReason.COMMAND_NOT_FINITE
    assert out.is_finite()
    normal = c.step(ControllerInputs(now=DT, trajectory=traj, ego=ego(stamp=DT, x=1.0)), DT)
    assert normal.mode is ControlMode.ACTIVE and normal.is_finite()
