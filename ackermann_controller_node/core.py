"""Cascaded-PID Ackermann trajectory controller: the pure core (no ROS).

One call of :meth:`AckermannController.step` per control cycle turns the
latest trajectory and ego state into a steering and acceleration command.

Longitudinal loop (targets at the longitudinal look-ahead)::

    a_cmd = PID(v_target - v) + feed_forward_gain * a_target

clamped to the vehicle's controller acceleration limits and jerk-limited.

Lateral cascade (targets at the lateral look-ahead):

1. displacement PID: lateral deviation (m) -> heading correction (rad);
2. heading PID: heading error (rad) -> feedback yaw rate (rad/s);
3. inverse single-track model with understeer gradient EG:
   ``kappa_fb = tan(yaw_rate * (L + EG v^2) / v) / L`` with ``|v|`` floored;
4. feed-forward: the trajectory's steering angle, ``tan(delta_target) / L``,
   plus the understeer steering its path curvature needs at this speed
   (``EG v^2 kappa``), so a circle of radius R is driven with
   ``delta = atan(L / R) + EG v^2 / R`` and no error;
5. curvature, curvature-rate (speed-dependent tables, and the vehicle's
   steering limits) and curvature-acceleration limits;
6. ``delta = atan(kappa L)`` and its rate.

Here "curvature" kappa is steering curvature, ``tan(delta) / L``: the path
curvature of the kinematic model for that steering angle.

Gains are scheduled over velocity (linear interpolation, held beyond the
ends). Each PID keeps its integrator in output units, so a change of gain does
not bump the output, and winds it back (reset or back-calculation) when a
limit cuts its output.

Stopping at a place (a trajectory that comes to rest and stays at rest to its
end plans a *standstill point*): a stop is a place, not a time, so while a
standstill is planned the longitudinal targets are read at the ego's own arc
length along the trajectory (plus ``v * lookahead``) instead of at a time: an
ego that lags its plan in time still arrives at the point instead of stopping
short. Within ``stopping.distance`` of the point the speed PID gives way to a
stopping law: from the state predicted ``stopping.delay`` ahead (the actuator
lag), the deceleration that -- reached at the controller's jerk limit, building
up or releasing the braking -- comes to rest exactly at the point, up to
``stopping.max_deceleration`` (also once the point is passed). Where even
``stopping.approach_deceleration`` would stop short, the ego is short and slow
(the plan ran ahead of it and already rests there): the speed PID brings it up
to the approach profile ``sqrt(2 approach_deceleration d)`` first.
At standstill (speed <= ``stopping.stopped_velocity``) within
``stopping.restart_distance`` of the point the brake is held at
``stopping.hold_deceleration`` until the plan moves its standstill point
farther ahead or drops it (Autoware's longitudinal controller has the same
STOPPING and STOPPED states).

Rejected inputs (:class:`StopReason`) give a controlled stop: deceleration
``clip(k v, a_min, a_max)`` (default k = 0.5 1/s, a_min = 1, a_max = 3 m/s^2),
jerk-limited, down to standstill and then the held brake, steering held, and
every PID reset so a later resume starts clean.

Frames and units: ``map`` frame, rear-axle reference point, SI units, angles
in rad and positive to the left.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planning_common.geometry import wrap_angle
from planning_common.braking import stopping_distance
from planning_common.freshness import future_tolerance_parameter, stamp_problem
from planning_common.params import load_parameters, parameter
from planning_common.resampling import state_at
from planning_common.scene import EgoState
from planning_common.trajectory import Trajectory, TrajectorySource
from planning_common.vehicle import VehicleParams

#: An output cut by less than this (output units) does not count as limited;
#: it absorbs float rounding in the clamps.
_LIMIT_TOLERANCE = 1e-12


# ------------------------------------------------------------------ parameters


def _strictly_increasing(name: str, values: tuple[float, ...]) -> None:
    if len(values) == 0:
        raise ValueError(f"{name} needs at least one breakpoint")
    if any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"{name} must be strictly increasing, got {values}")


@dataclass(frozen=True)
class GainSchedule:
    """PID gains over velocity; interpolated linearly, held beyond the first and last breakpoint."""

    velocity: tuple[float, ...] = parameter(unit="m/s", low=-50.0, high=100.0,
                                            description="breakpoints, strictly increasing; <0 reverse, 0 standstill")
    kp: tuple[float, ...] = parameter(unit="output/error", low=0.0, high=100.0, description="proportional gain")
    ki: tuple[float, ...] = parameter(unit="output/(error s)", low=0.0, high=100.0, description="integral gain")
    kd: tuple[float, ...] = parameter(unit="output s/error", low=0.0, high=100.0, description="derivative gain")

    def __post_init__(self) -> None:
        _strictly_increasing("velocity", self.velocity)
        for name in ("kp", "ki", "kd"):
            if len(getattr(self, name)) != len(self.velocity):
                raise ValueError(f"{name} needs one value per velocity breakpoint ({len(self.velocity)})")

    def at(self, velocity: float) -> tuple[float, float, float]:
        """(kp, ki, kd) at ``velocity`` (m/s)."""
        return tuple(float(np.interp(velocity, self.velocity, getattr(self, name))) for name in ("kp", "ki", "kd"))


@dataclass(frozen=True)
class SpeedTable:
    """A non-negative limit over velocity; interpolated linearly, held beyond the ends."""

    velocity: tuple[float, ...] = parameter(unit="m/s", low=-50.0, high=100.0,
                                            description="breakpoints, strictly increasing")
    value: tuple[float, ...] = parameter(unit="see section", low=1e-6, high=10.0, description="limit magnitude")

    def __post_init__(self) -> None:
        _strictly_increasing("velocity", self.velocity)
        if len(self.value) != len(self.velocity):
            raise ValueError(f"value needs one entry per velocity breakpoint ({len(self.velocity)})")

    def at(self, velocity: float) -> float:
        return float(np.interp(velocity, self.velocity, self.value))


@dataclass(frozen=True)
class PidParams:
    gains: GainSchedule
    output_limit: float = parameter(unit="output", low=0.0, high=100.0,
                                    description="symmetric clamp of this PID's own output")
    integrator_limit: float = parameter(unit="output", low=0.0, high=100.0,
                                        description="symmetric clamp of the integral term")
    derivative_time_constant: float = parameter(0.05, unit="s", low=0.0, high=1.0,
                                                description="first-order low-pass on the derivative term; "
                                                            "0 = the raw difference quotient")


class AntiWindupMode(enum.Enum):
    RESET = "reset"  # zero the integral while a limit cuts the output it pushes into
    BACK_CALCULATION = "back_calculation"  # bleed the cut-off excess out of that integral, down to zero


@dataclass(frozen=True)
class AntiWindupParams:
    mode: AntiWindupMode = parameter(AntiWindupMode.BACK_CALCULATION, unit="-",
                                     description="RESET or BACK_CALCULATION")
    back_calculation_gain: float = parameter(5.0, unit="1/s", low=0.0, high=100.0,
                                             description="tracking gain of back-calculation")


@dataclass(frozen=True)
class LongitudinalParams:
    pid: PidParams  # velocity error (m/s) -> acceleration (m/s^2)
    lookahead: float = parameter(0.1, unit="s", low=0.0, high=1.0, description="look-ahead time of the targets")
    feed_forward_gain: float = parameter(1.0, unit="-", low=0.0, high=2.0, description="factor on a_target")


@dataclass(frozen=True)
class LateralParams:
    displacement_pid: PidParams  # lateral deviation (m) -> heading correction (rad)
    heading_pid: PidParams  # heading error (rad) -> yaw rate (rad/s)
    curvature_limit: SpeedTable  # 1/m
    curvature_rate_limit: SpeedTable  # 1/(m s)
    lookahead: float = parameter(0.1, unit="s", low=0.0, high=1.0, description="look-ahead time of the targets")
    curvature_acceleration_limit: float = parameter(1.0, unit="1/(m s^2)", low=1e-3, high=100.0,
                                                    description="limit of the curvature rate's change")
    min_velocity: float = parameter(1.0, unit="m/s", low=0.1, high=10.0,
                                    description="speed floor of the inverse single-track model")


@dataclass(frozen=True)
class InputLimits:
    max_trajectory_age: float = parameter(0.3, unit="s", low=0.0, high=2.0, description="older trajectories are rejected")
    max_ego_age: float = parameter(0.2, unit="s", low=0.0, high=2.0, description="older ego states are rejected")
    future_tolerance: float = future_tolerance_parameter()
    max_dt: float = parameter(0.1, unit="s", low=0.01, high=1.0,
                              description="longest cycle the control law integrates: a clock jump counts as this")


@dataclass(frozen=True)
class ControlledStopParams:
    velocity_gain: float = parameter(0.5, unit="1/s", low=0.0, high=10.0, description="k in a = -clip(k v, a_min, a_max)")
    min_deceleration: float = parameter(1.0, unit="m/s^2", low=0.1, high=10.0,
                                        description="a_min: the stop never brakes softer, so it reaches standstill")
    max_deceleration: float = parameter(3.0, unit="m/s^2", low=0.1, high=10.0, description="a_max in a = -clip(k v, a_min, a_max)")

    def __post_init__(self) -> None:
        if self.min_deceleration > self.max_deceleration:
            raise ValueError(f"min_deceleration {self.min_deceleration} exceeds max_deceleration {self.max_deceleration}")


@dataclass(frozen=True)
class StoppingParams:
    """Coming to rest at the trajectory's standstill point and staying there (see the module docstring)."""

    standstill_velocity: float = parameter(0.01, unit="m/s", low=0.0, high=0.5,
                                           description="a trajectory at or below this speed to its end plans a standstill")
    distance: float = parameter(3.0, unit="m", low=0.0, high=20.0,
                                description="the stopping law acts within this distance of the standstill point")
    delay: float = parameter(0.2, unit="s", low=0.0, high=1.0,
                             description="actuator delay the stopping law predicts the state over")
    max_deceleration: float = parameter(3.0, unit="m/s^2", low=0.1, high=10.0,
                                        description="hardest braking of the stopping law, and past the point")
    stopped_velocity: float = parameter(0.05, unit="m/s", low=0.0, high=0.5,
                                        description="at or below this speed near the point the brake is held")
    restart_distance: float = parameter(0.1, unit="m", low=0.0, high=5.0,
                                        description="the hold is released when the standstill point moves farther ahead")
    hold_deceleration: float = parameter(1.5, unit="m/s^2", low=0.1, high=10.0,
                                         description="brake held at standstill (also after a controlled stop)")
    approach_deceleration: float = parameter(0.5, unit="m/s^2", low=0.05, high=5.0,
                                             description="short of the point with the plan at rest: close the gap "
                                                         "no faster than this deceleration can stop from")


@dataclass(frozen=True)
class ControllerParams:
    longitudinal: LongitudinalParams
    lateral: LateralParams
    inputs: InputLimits
    controlled_stop: ControlledStopParams
    stopping: StoppingParams
    anti_windup: AntiWindupParams


@dataclass(frozen=True)
class NodeParams:
    rate: float = parameter(50.0, unit="Hz", low=50.0, high=100.0, description="control cycle rate")
    diagnostics_period: float = parameter(1.0, unit="s", low=0.1, high=10.0, description="period of /diagnostics")


@dataclass(frozen=True)
class ControllerFile:
    """Everything in the node's parameter file: the node's timing and the core's parameters."""

    node: NodeParams
    controller: ControllerParams


def default_params_file() -> Path:
    """The ``config/params.yaml`` shipped with the package."""
    return Path(__file__).resolve().parent / "config" / "params.yaml"


def load_controller_file(path: str | Path | None = None) -> ControllerFile:
    """Load and validate a parameter file (default: the shipped one); raises ParameterError."""
    return load_parameters(ControllerFile, path or default_params_file())


# ------------------------------------------------------------------ inputs and outputs


class ControlMode(enum.IntEnum):
    """Values equal ``planning_msgs/ActuatorCommand.MODE_*`` and the CAN ``VehicleMode``."""

    ACTIVE = 1
    CONTROLLED_STOP = 2


class StopReason(str, enum.Enum):
    """Why a cycle commanded a controlled stop; NONE when active."""

    NONE = "none"
    NO_TRAJECTORY = "no_trajectory"
    NO_EGO_STATE = "no_ego_state"
    EGO_NOT_FINITE = "ego_not_finite"
    TRAJECTORY_NOT_FINITE = "trajectory_not_finite"
    TRAJECTORY_MALFORMED = "trajectory_malformed"  # fewer than 2 points, or times not strictly increasing
    EGO_STALE = "ego_stale"
    TRAJECTORY_STALE = "trajectory_stale"
    EGO_FROM_FUTURE = "ego_from_future"  # stamped ahead of the clock beyond inputs.future_tolerance
    TRAJECTORY_FROM_FUTURE = "trajectory_from_future"
    TRAJECTORY_TOO_SHORT = "trajectory_too_short"  # duration under twice the look-ahead
    TRAJECTORY_RUNS_OUT = "trajectory_runs_out"  # under twice the look-ahead left ahead of now
    COMMAND_NOT_FINITE = "command_not_finite"  # finite but extreme inputs overflowed the control law


@dataclass(frozen=True)
class ControllerInputs:
    now: float  # s, the node clock
    trajectory: Trajectory | None
    ego: EgoState | None


@dataclass(frozen=True)
class FollowedPlan:
    """The trajectory a command follows: its stamp (s, that of the EgoState it was planned from), producer
    and sequence number (the trace from a command back to its plan)."""

    stamp: float
    source: TrajectorySource
    sequence_number: int


@dataclass(frozen=True)
class ControllerOutput:
    steering_angle: float  # rad, single-track front wheel, positive to the left
    steering_rate: float  # rad/s
    acceleration: float  # m/s^2
    jerk: float  # m/s^3
    target_velocity: float  # m/s; 0 in a controlled stop
    mode: ControlMode
    reason: StopReason
    detail: str = ""  # the numbers behind the reason
    lateral_error: float = 0.0  # m, ego left of the lateral target positive
    heading_error: float = 0.0  # rad, target (with correction) minus ego heading
    velocity_error: float = 0.0  # m/s, target minus ego velocity
    limited: tuple[str, ...] = ()  # names of the limits that cut this command
    stop_distance: float | None = None  # m along the trajectory to its standstill point (< 0: passed); None: none
    holding: bool = False  # the brake is held at standstill
    followed: FollowedPlan | None = None  # the trajectory this command follows; None in a controlled stop

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.steering_angle, self.steering_rate, self.acceleration, self.jerk,
                                                self.target_velocity))


@dataclass(frozen=True)
class PlannedStop:
    """Where a trajectory comes to rest, seen from the ego, and its targets at the ego's place."""

    distance: float  # m along the trajectory from the ego's rear axle to the standstill point; < 0 once passed
    velocity: float  # m/s, the trajectory's speed at the ego's arc length plus v * lookahead
    acceleration: float  # m/s^2, likewise


def planned_stop(trajectory: Trajectory, ego: EgoState, standstill_velocity: float,
                 lookahead: float) -> PlannedStop | None:
    """The standstill that ``trajectory`` plans (it is at or below ``standstill_velocity`` from some
    point to its end), located from ``ego``; None when it does not come to rest."""
    rest = trajectory.rest_path(standstill_velocity, (ego.pose.x, ego.pose.y))
    if rest is None:
        return None
    relative, distance = rest
    count = len(relative)
    velocity, acceleration = trajectory.velocity[:count], trajectory.acceleration[:count]
    if relative[-1] - relative[0] <= 1e-6:  # at rest from its first point
        return PlannedStop(distance, 0.0, 0.0)
    ahead = max(ego.velocity, 0.0) * lookahead  # from the ego's place on the path
    if ahead < relative[0]:
        # Behind the first point (the plan runs ahead of the vehicle): the speed the plan had here,
        # continuing its first acceleration backwards, v^2 = v0^2 + 2 a0 s.
        v_target = math.sqrt(max(velocity[0] ** 2 + 2.0 * acceleration[0] * (ahead - relative[0]), 0.0))
    else:
        v_target = float(np.interp(ahead, relative, velocity))
    return PlannedStop(distance, v_target, float(np.interp(ahead, relative, acceleration)))


# ------------------------------------------------------------------ PID


class Pid:
    """PID with a velocity-scheduled gain set, integrator in output units and anti-windup.

    Each :meth:`update` must be followed by one :meth:`settle` with the output
    that was finally applied, so the integrator learns what the limits did.
    """

    def __init__(self, params: PidParams, anti_windup: AntiWindupParams) -> None:
        self._params = params
        self._anti_windup = anti_windup
        self.reset()

    @property
    def integral(self) -> float:
        """The integral term (output units)."""
        return self._integral

    def reset(self) -> None:
        self._integral = 0.0
        self._previous_error: float | None = None
        self._derivative = 0.0  # the filtered derivative of the error, 1/s x error units
        self._raw = 0.0

    def update(self, error: float, dt: float, velocity: float) -> float:
        """The output for ``error`` after ``dt`` (s) at ``velocity`` (m/s), clamped to the output limit."""
        kp, ki, kd = self._params.gains.at(velocity)
        limit = self._params.integrator_limit
        self._integral = float(np.clip(self._integral + ki * error * dt, -limit, limit))
        # No derivative on the first sample after a reset: there is no previous error to difference.
        if self._previous_error is not None:
            # Low-passed: a difference quotient over 10-20 ms amplifies the measurement noise of a real
            # ego state by 1/dt, which a non-zero kd would pass straight to the actuators.
            raw = (error - self._previous_error) / dt
            self._derivative += dt / (self._params.derivative_time_constant + dt) * (raw - self._derivative)
        self._previous_error = error
        self._raw = kp * error + self._integral + kd * self._derivative
        return float(np.clip(self._raw, -self._params.output_limit, self._params.output_limit))

    def settle(self, applied: float, dt: float) -> bool:
        """Anti-windup against the ``applied`` output; True when a limit cut the output."""
        excess = applied - self._raw
        if abs(excess) <= _LIMIT_TOLERANCE:
            return False
        # Only an integral that pushes into the limit is wound up; one that pulls
        # out of it helps and is kept. Unwinding stops at zero: driving the
        # integral past it (e.g. against a jerk-limited ramp) would fight the error.
        if self._integral * excess < 0.0:
            if self._anti_windup.mode is AntiWindupMode.RESET:
                self._integral = 0.0
            else:
                unwound = self._integral + self._anti_windup.back_calculation_gain * excess * dt
                self._integral = max(unwound, 0.0) if self._integral > 0.0 else min(unwound, 0.0)
        return True


# ------------------------------------------------------------------ controller


class AckermannController:
    """The cascaded-PID controller. Deterministic: the same inputs give the same outputs."""

    def __init__(self, params: ControllerParams, vehicle: VehicleParams) -> None:
        self.params = params
        self._wheelbase = vehicle.dimensions.wheelbase
        self._understeer = vehicle.dimensions.understeer_gradient
        self._limits = vehicle.limits.controller
        self._speed_pid = Pid(params.longitudinal.pid, params.anti_windup)
        self._displacement_pid = Pid(params.lateral.displacement_pid, params.anti_windup)
        self._heading_pid = Pid(params.lateral.heading_pid, params.anti_windup)
        self._lookahead_margin = 2.0 * max(params.longitudinal.lookahead, params.lateral.lookahead)
        self._reset_sequence: int | None = None
        # Previous command; None before the first ego state, then seeded from it.
        self._acceleration: float | None = None
        self._curvature: float | None = None
        self._curvature_rate = 0.0
        self._velocity_estimate: float | None = None
        self._holding = False  # the brake is held at a standstill point

    @property
    def pids(self) -> tuple[Pid, Pid, Pid]:
        """(speed, displacement, heading) PIDs."""
        return self._speed_pid, self._displacement_pid, self._heading_pid

    def reset(self) -> None:
        """Reset every PID (integrators and derivative memory); the previous command is kept."""
        for pid in self.pids:
            pid.reset()

    def step(self, inputs: ControllerInputs, dt: float) -> ControllerOutput:
        """One control cycle of ``dt`` (s) ending at ``inputs.now``."""
        if not (math.isfinite(dt) and dt > 0.0) or not math.isfinite(inputs.now):
            raise ValueError(f"dt must be positive and now finite, got dt={dt}, now={inputs.now}")
        # After a clock jump (a paused process, a sim clock that leapt) the jerk and rate limits would
        # allow a step as large as the jump; the command memory only ever advances by one plausible cycle.
        dt = min(dt, self.params.inputs.max_dt)
        ego = inputs.ego if inputs.ego is not None and inputs.ego.is_finite() else None
        limits = self.params.inputs
        fresh = ego is not None and not stamp_problem("ego state", inputs.now, ego.stamp, limits.max_ego_age,
                                                      limits.future_tolerance)
        if ego is not None:
            self._seed(ego, fresh)
        reason, detail = self._reject(inputs)
        if reason is not StopReason.NONE:
            return self._controlled_stop(reason, detail, fresh, dt)
        memory = (self._acceleration, self._curvature, self._curvature_rate, self._velocity_estimate, self._holding)
        output = self._track(inputs, ego, dt)
        if output.is_finite():
            return output
        # Finite but absurd inputs (positions of 1e308 m, say) can overflow the control law. Nothing of
        # that cycle may stay in the command memory, or every later command would be NaN as well.
        (self._acceleration, self._curvature, self._curvature_rate, self._velocity_estimate,
         self._holding) = memory
        return self._controlled_stop(StopReason.COMMAND_NOT_FINITE, "the control law overflowed", fresh, dt)

    def _track(self, inputs: ControllerInputs, ego: EgoState, dt: float) -> ControllerOutput:
        """The active command for a trajectory that passed ``_reject``."""
        trajectory = inputs.trajectory
        if trajectory.initialized_from_vehicle_state and trajectory.sequence_number != self._reset_sequence:
            self.reset()
            self._reset_sequence = trajectory.sequence_number
        elapsed = inputs.now - trajectory.stamp
        lon = state_at(trajectory, elapsed + self.params.longitudinal.lookahead, extrapolate=True)
        lat = state_at(trajectory, elapsed + self.params.lateral.lookahead, extrapolate=True)
        stop = planned_stop(trajectory, ego, self.params.stopping.standstill_velocity,
                            self.params.longitudinal.lookahead)
        if stop is not None:
            velocity = stop.velocity
            if stop.distance <= self.params.stopping.distance:
                # Short of the point with the plan already at rest there (it ran ahead of the vehicle):
                # close the gap at no more than the speed that stops at approach_deceleration.
                velocity = max(velocity, math.sqrt(2.0 * self.params.stopping.approach_deceleration
                                                   * max(stop.distance, 0.0)))
            lon = dict(lon, velocity=velocity, acceleration=stop.acceleration)
        acceleration, jerk, velocity_error, lon_limited = self._longitudinal(lon, ego, dt, stop)
        steering, rate, lateral_error, heading_error, lat_limited = self._lateral(lat, lon["velocity"], ego, dt)
        return ControllerOutput(
            steering_angle=steering, steering_rate=rate, acceleration=acceleration, jerk=jerk,
            target_velocity=lon["velocity"], mode=ControlMode.ACTIVE, reason=StopReason.NONE,
            lateral_error=lateral_error, heading_error=heading_error, velocity_error=velocity_error,
            limited=lon_limited + lat_limited, stop_distance=None if stop is None else stop.distance,
            holding=self._holding,
            followed=FollowedPlan(trajectory.stamp, trajectory.source, trajectory.sequence_number))

    # -------------------------------------------------------------- validation

    def _reject(self, inputs: ControllerInputs) -> tuple[StopReason, str]:
        trajectory, ego, now = inputs.trajectory, inputs.ego, inputs.now
        if trajectory is None:
            return StopReason.NO_TRAJECTORY, ""
        if ego is None:
            return StopReason.NO_EGO_STATE, ""
        if not ego.is_finite():
            return StopReason.EGO_NOT_FINITE, ""
        if not (trajectory.is_finite() and math.isfinite(trajectory.stamp)):
            return StopReason.TRAJECTORY_NOT_FINITE, ""
        if len(trajectory) < 2 or not np.all(np.diff(trajectory.t) > 0.0):
            return StopReason.TRAJECTORY_MALFORMED, f"{len(trajectory)} points"
        limits = self.params.inputs
        for what, stamp, max_age, stale, future in (
                ("ego state", ego.stamp, limits.max_ego_age, StopReason.EGO_STALE, StopReason.EGO_FROM_FUTURE),
                ("trajectory", trajectory.stamp, limits.max_trajectory_age, StopReason.TRAJECTORY_STALE,
                 StopReason.TRAJECTORY_FROM_FUTURE)):
            problem = stamp_problem(what, now, stamp, max_age, limits.future_tolerance)
            if problem:
                return (future if stamp > now else stale), problem
        age = now - trajectory.stamp
        if trajectory.duration < self._lookahead_margin:
            return StopReason.TRAJECTORY_TOO_SHORT, f"duration {trajectory.duration:.3f} s < {self._lookahead_margin} s"
        left = float(trajectory.t[-1]) - max(age, float(trajectory.t[0]))
        if left < self._lookahead_margin:
            return StopReason.TRAJECTORY_RUNS_OUT, f"{left:.3f} s left < {self._lookahead_margin} s"
        return StopReason.NONE, ""

    # -------------------------------------------------------------- shared state

    def _seed(self, ego: EgoState, fresh: bool) -> None:
        """Track the speed; on the first ego state, start the command memory from the vehicle's state."""
        if fresh:
            self._velocity_estimate = ego.velocity
        if self._acceleration is None:
            low, high = self._limits.acceleration
            self._acceleration = float(np.clip(ego.acceleration, low, high))
        if self._curvature is None:
            low, high = self._limits.steering_angle
            self._curvature = math.tan(float(np.clip(ego.steering_angle, low, high))) / self._wheelbase

    def _limit_acceleration(self, desired: float, dt: float) -> tuple[float, float, tuple[str, ...]]:
        """Jerk-limit then clamp ``desired`` (m/s^2); returns (acceleration, jerk, limits hit)."""
        previous = 0.0 if self._acceleration is None else self._acceleration
        jerk_low, jerk_high = self._limits.jerk
        low, high = self._limits.acceleration
        limited = []
        value = float(np.clip(desired, previous + jerk_low * dt, previous + jerk_high * dt))
        if value != desired:
            limited.append("jerk")
        clamped = float(np.clip(value, low, high))  # the acceleration bound wins over jerk
        if clamped != value:
            limited.append("acceleration")
        self._acceleration = clamped
        return clamped, (clamped - previous) / dt, tuple(limited)

    def _steering(self) -> float:
        return 0.0 if self._curvature is None else math.atan(self._curvature * self._wheelbase)

    # -------------------------------------------------------------- controlled stop

    def _controlled_stop(self, reason: StopReason, detail: str, fresh_ego: bool, dt: float) -> ControllerOutput:
        stop = self.params.controlled_stop
        if not fresh_ego and self._velocity_estimate is not None:
            # No fresh speed: dead-reckon it from what was commanded, stopping at 0.
            previous = self._velocity_estimate
            estimate = previous + (self._acceleration or 0.0) * dt
            self._velocity_estimate = 0.0 if estimate * previous <= 0.0 else estimate
        if self._velocity_estimate is None:
            desired = -stop.max_deceleration  # speed never known: assume the vehicle may be moving
        elif self._velocity_estimate <= self.params.stopping.stopped_velocity:
            desired = -self.params.stopping.hold_deceleration  # at rest: hold it there
        else:
            # Never softer than a_min: a deceleration proportional to the speed alone decays
            # exponentially and would never reach standstill.
            desired = -min(max(stop.velocity_gain * self._velocity_estimate, stop.min_deceleration),
                           stop.max_deceleration)
        acceleration, jerk, limited = self._limit_acceleration(desired, dt)
        self.reset()
        self._holding = False  # a resume judges its standstill afresh
        self._curvature_rate = 0.0  # steering held: a resume starts from rest
        return ControllerOutput(
            steering_angle=self._steering(), steering_rate=0.0, acceleration=acceleration, jerk=jerk,
            target_velocity=0.0, mode=ControlMode.CONTROLLED_STOP, reason=reason, detail=detail, limited=limited)

    # -------------------------------------------------------------- longitudinal

    def _longitudinal(self, target: dict, ego: EgoState, dt: float, stop: PlannedStop | None):
        params, stopping = self.params.longitudinal, self.params.stopping
        error = target["velocity"] - ego.velocity
        near = stop is not None and stop.distance <= stopping.restart_distance
        self._holding = near and (self._holding or ego.velocity <= stopping.stopped_velocity)
        if self._holding:
            self._speed_pid.reset()  # a departure starts from a clean integrator
            acceleration, jerk, limited = self._limit_acceleration(-stopping.hold_deceleration, dt)
            return acceleration, jerk, error, limited
        law = self._stopping_law(stop.distance, ego) if stop is not None and stop.distance <= stopping.distance else None
        if law is not None:
            # The last metre is a distance, not a speed, to control: the law replaces the speed PID
            # (which keeps its state, as in a jerk- or acceleration-limited cycle).
            acceleration, jerk, limited = self._limit_acceleration(law, dt)
            return acceleration, jerk, error, limited
        feedback = self._speed_pid.update(error, dt, ego.velocity)
        desired = feedback + params.feed_forward_gain * target["acceleration"]
        acceleration, jerk, limited = self._limit_acceleration(desired, dt)
        self._speed_pid.settle(feedback + (acceleration - desired), dt)
        return acceleration, jerk, error, limited

    def _stopping_law(self, distance: float, ego: EgoState) -> float | None:
        """The acceleration (m/s^2, <= 0) that stops the ego ``distance`` (m) ahead along the path: from the
        state predicted over the actuator delay at the current acceleration, the deceleration that, reached
        at the controller's jerk limit (building up or releasing the braking), comes to rest exactly there;
        the hardest when even that does not. None where the ego is short and slow: even braking at only
        ``approach_deceleration`` it would stop short (the speed PID then brings it up to the approach
        profile)."""
        p = self.params.stopping
        v, a = max(ego.velocity, 0.0), ego.acceleration
        if v <= 0.0:
            return -p.max_deceleration if distance < 0.0 else None
        jerk = min(abs(j) for j in self._limits.jerk)
        if v + a * p.delay <= 0.0:
            delay = v / -a  # at rest within the delay already
        else:
            delay = p.delay
        v_p = v + a * delay
        d_p = distance - (v * delay + 0.5 * a * delay * delay)
        if d_p <= 0.0 or stopping_distance(v_p, a, p.max_deceleration, jerk) > d_p:
            return -p.max_deceleration
        low, high = p.approach_deceleration, p.max_deceleration
        if stopping_distance(v_p, a, low, jerk) < d_p:
            return None
        for _ in range(30):  # the stopping distance falls as the deceleration grows: bisect
            middle = 0.5 * (low + high)
            low, high = (middle, high) if stopping_distance(v_p, a, middle, jerk) > d_p else (low, middle)
        return -0.5 * (low + high)

    # -------------------------------------------------------------- lateral

    def _floored(self, velocity: float) -> float:
        floor = self.params.lateral.min_velocity
        return math.copysign(max(abs(velocity), floor), velocity) if velocity != 0.0 else floor

    def _understeer_length(self, velocity: float) -> float:
        """``L + EG v^2`` (m): the single-track model's effective wheelbase at ``velocity``."""
        return self._wheelbase + self._understeer * velocity * velocity

    def _max_steering(self) -> float:
        return max(abs(v) for v in self._limits.steering_angle)

    def curvature_of_yaw_rate(self, yaw_rate: float, velocity: float) -> float:
        """Inverse single-track model: steering curvature (1/m) for ``yaw_rate`` (rad/s) at ``velocity`` (m/s)."""
        v = self._floored(velocity)
        # The argument is a steering angle; past the steering limit tan() would
        # only grow towards its pole and flip sign, so cap it there.
        angle = float(np.clip(yaw_rate * self._understeer_length(velocity) / v, -self._max_steering(), self._max_steering()))
        return math.tan(angle) / self._wheelbase

    def yaw_rate_of_curvature(self, curvature: float, velocity: float) -> float:
        """The single-track model forward: yaw rate (rad/s) that steering curvature (1/m) gives."""
        return math.atan(curvature * self._wheelbase) * self._floored(velocity) / self._understeer_length(velocity)

    def feed_forward_curvature(self, steering_target: float, velocity: float) -> float:
        """Steering curvature (1/m) for the trajectory's steering angle, with its understeer steering added."""
        path_curvature = math.tan(steering_target) / self._wheelbase
        angle = steering_target + self._understeer * velocity * velocity * path_curvature
        return math.tan(float(np.clip(angle, -self._max_steering(), self._max_steering()))) / self._wheelbase

    def _lateral(self, target: dict, target_velocity: float, ego: EgoState, dt: float):
        v = ego.velocity
        heading = target["heading"]
        dx, dy = ego.pose.x - target["x"], ego.pose.y - target["y"]
        lateral_error = -math.sin(heading) * dx + math.cos(heading) * dy
        # Reversing, the heading that brings the rear axle back onto the path turns the other way.
        direction = -1.0 if target_velocity < 0.0 else 1.0
        correction = self._displacement_pid.update(-lateral_error, dt, v)
        self._displacement_pid.settle(correction, dt)  # its own output clamp is its only limit
        heading_error = float(wrap_angle(heading + direction * correction - ego.pose.heading))
        yaw_rate = self._heading_pid.update(heading_error, dt, v)
        feed_forward = self.feed_forward_curvature(target["steering_angle"], v)
        desired = feed_forward + self.curvature_of_yaw_rate(yaw_rate, v)
        curvature, limited = self._limit_curvature(desired, v, dt)
        self._heading_pid.settle(self.yaw_rate_of_curvature(curvature - feed_forward, v) if limited else yaw_rate, dt)
        previous_steering = self._steering()
        self._curvature = curvature
        steering = self._steering()
        return steering, (steering - previous_steering) / dt, lateral_error, heading_error, limited

    def _limit_curvature(self, desired: float, velocity: float, dt: float) -> tuple[float, tuple[str, ...]]:
        """Curvature (1/m) after the curvature, rate and acceleration limits, and the limits that acted."""
        params = self.params.lateral
        L = self._wheelbase
        previous = self._curvature
        steer_low, steer_high = self._limits.steering_angle
        curv_low, curv_high = self._limits.curvature
        table = params.curvature_limit.at(velocity)
        low = max(curv_low, math.tan(steer_low) / L, -table)
        high = min(curv_high, math.tan(steer_high) / L, table)
        # d kappa / d delta = 1 / (L cos^2 delta): the steering-rate limit in curvature units.
        slope = 1.0 / (L * math.cos(math.atan(previous * L)) ** 2)
        rate_low, rate_high = self._limits.steering_rate
        rate_table = params.curvature_rate_limit.at(velocity)
        rate_min, rate_max = max(rate_low * slope, -rate_table), min(rate_high * slope, rate_table)
        acceleration = params.curvature_acceleration_limit
        limited = []
        target = float(np.clip(desired, low, high))
        if target != desired:
            limited.append("curvature")
        delta = target - previous
        # Fastest rate from which the curvature acceleration can still stop at the target.
        braking = math.sqrt(2.0 * acceleration * abs(delta))
        wanted = float(np.clip(delta / dt, -braking, braking))
        if wanted != delta / dt:
            limited.append("curvature_acceleration")
        rate = float(np.clip(wanted, rate_min, rate_max))
        if rate != wanted:
            limited.append("curvature_rate")
        accelerated = float(np.clip(rate, self._curvature_rate - acceleration * dt, self._curvature_rate + acceleration * dt))
        if accelerated != rate and "curvature_acceleration" not in limited:
            limited.append("curvature_acceleration")
        unbounded = previous + accelerated * dt
        curvature = float(np.clip(unbounded, low, high))  # a shrinking bound wins over smoothness
        if curvature != unbounded and "curvature" not in limited:
            limited.append("curvature")
        if not limited:
            curvature = target  # exactly, not previous + rate * dt with its rounding
        self._curvature_rate = (curvature - previous) / dt
        return curvature, tuple(limited)


__all__ = [
    "AckermannController", "AntiWindupMode", "AntiWindupParams", "ControlMode", "ControlledStopParams",
    "ControllerFile", "ControllerInputs", "ControllerOutput", "ControllerParams", "FollowedPlan", "GainSchedule",
    "InputLimits",
    "LateralParams", "LongitudinalParams", "NodeParams", "Pid", "PidParams", "PlannedStop", "SpeedTable",
    "StopReason", "StoppingParams", "default_params_file", "load_controller_file", "planned_stop",
]
