"""The simulated car: a kinematic single-track model behind lagged, rate-limited actuators.

Plant
    Reference point at the rear-axle centre, wheelbase ``L`` from
    ``vehicle.yaml``. With speed ``v``, steering angle ``delta`` and
    longitudinal acceleration ``a``::

        x' = v cos(psi)    y' = v sin(psi)    psi' = v tan(delta) / L    v' = a

Actuators
    Each actuator (drive/brake as a longitudinal acceleration, steering as the
    single-track road-wheel angle) turns its request into its actual value in
    three stages per integration step:

    1. saturation: the request is clipped to the ``simulator`` limit set of
       ``vehicle.yaml`` (``acceleration``, ``steering_angle``), the physical
       range of the actuator;
    2. first-order lag with time constant ``tau`` towards that target,
       discretised exactly for a request held over the step (zero-order
       hold), so the step response is ``1 - exp(-t / tau)`` at every sample
       independent of the step size;
    3. rate limit: the change over the step is clipped to the ``jerk`` or
       ``steering_rate`` interval of the same limit set times the step.

    The actual value therefore never leaves the saturation range (it moves
    from one in-range value towards another). The requested jerk and steering
    rate that the CAN frames also carry are *not* used: they are the
    controller's own derivative plans, and a real actuator follows its
    setpoint, not the sender's expectation of how fast it will get there.

Integration
    Fixed sub-steps of at most ``VehicleModelParams.step`` (s). Within a
    sub-step the actuator outputs are taken at their mean over the sub-step
    (trapezoidal), and the body moves on the exact circular arc of curvature
    ``tan(delta) / L`` for the distance that the speed profile ``v0 + a t``
    gives. This is exact for constant inputs at any speed, needs no RK
    stages, and is deterministic (no randomness, no adaptive stepping).

Speed limits
    No reverse: speed never drops below 0. A braking (negative) acceleration
    at standstill holds the car -- the brake is applied, the body does not
    move, and the reported body acceleration is 0 while the brake actuator
    keeps its (negative) state, so releasing it takes the actuator lag.
    Speed never exceeds the ``simulator`` velocity upper limit (top speed)
    either, with the same treatment of the body acceleration.

No command
    A ``None`` request means the actuator receives no command (mode OFF, no
    valid frame, or a command timeout; the ROS node decides). The driver-less
    vehicle then brakes to standstill and holds: the acceleration actuator
    targets ``VehicleModelParams.no_command_deceleration`` (m/s^2, negative),
    and the steering actuator holds its current angle (a steering motor
    without a setpoint keeps its position; steering back to zero would turn
    the car).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from planning_common.geometry import wrap_angle
from planning_common.params import parameter
from planning_common.scene import EgoState, Pose2D
from planning_common.vehicle import Limits, VehicleParams, load_vehicle


@dataclass(frozen=True)
class PlantState:
    """The full plant state; also the initial-state section of ``VehicleModelParams``."""

    x: float = parameter(0.0, unit="m", description="rear-axle centre, map frame")
    y: float = parameter(0.0, unit="m", description="rear-axle centre, map frame")
    heading: float = parameter(0.0, unit="rad", low=-math.pi, high=math.pi,
                               description="counter-clockwise from the map x-axis")
    velocity: float = parameter(0.0, unit="m/s", low=0.0, description="longitudinal speed (no reverse)")
    acceleration: float = parameter(0.0, unit="m/s^2",
                                    description="actual output of the drive/brake actuator")
    steering_angle: float = parameter(0.0, unit="rad", description="actual single-track road-wheel angle, left > 0")

    def is_finite(self) -> bool:
        return all(math.isfinite(getattr(self, f.name)) for f in fields(self))


@dataclass(frozen=True)
class VehicleModelParams:
    step: float = parameter(0.02, unit="s", low=1e-4, high=0.1,
                            description="largest integration sub-step; longer steps are split evenly")
    acceleration_time_constant: float = parameter(0.2, unit="s", low=0.0, high=2.0,
                                                  description="first-order lag of the drive/brake actuator "
                                                              "(0: no lag, rate limit only)")
    steering_time_constant: float = parameter(0.1, unit="s", low=0.0, high=2.0,
                                              description="first-order lag of the steering actuator "
                                                          "(0: no lag, rate limit only)")
    no_command_deceleration: float = parameter(-3.0, unit="m/s^2", low=-9.0, high=-0.1,
                                               description="acceleration the driver-less vehicle requests "
                                                           "when it receives no command (mode OFF)")
    initial_state: PlantState = PlantState()


def _actuator(actual: float, target: float, time_constant: float, rate: tuple[float, float], dt: float) -> float:
    """One step of a saturated (``target`` is already clipped), lagged, rate-limited actuator."""
    # Exact zero-order-hold discretisation of tau x' = u - x: the sampled response
    # does not depend on dt, which is what lets a test check 63 % at t = tau.
    decay = math.exp(-dt / time_constant) if time_constant > 0.0 else 0.0
    lagged = target + (actual - target) * decay
    change = min(max(lagged - actual, rate[0] * dt), rate[1] * dt)
    return actual + change


def _clip(value: float, interval: tuple[float, float]) -> float:
    return min(max(value, interval[0]), interval[1])


def _distance_and_speed(v0: float, a: float, dt: float, v_max: float) -> tuple[float, float]:
    """Distance (m) and final speed (m/s) over ``dt`` at constant ``a``, with speed kept in [0, v_max]."""
    v1 = v0 + a * dt
    if v1 < 0.0:
        # Stops within the step and is held there (no reverse).
        return v0 * v0 / (-2.0 * a), 0.0
    if v1 > v_max:
        # Reaches top speed within the step and cruises at it for the rest.
        t_cap = (v_max - v0) / a
        return 0.5 * (v0 + v_max) * t_cap + v_max * (dt - t_cap), v_max
    return v0 * dt + 0.5 * a * dt * dt, v1


class VehicleModel:
    """The simulated vehicle; ``step`` advances it by one simulator step."""

    def __init__(self, params: VehicleModelParams | None = None, vehicle: VehicleParams | None = None) -> None:
        self.params = params or VehicleModelParams()
        self.vehicle = vehicle or load_vehicle()
        self.wheelbase = self.vehicle.dimensions.wheelbase  # m
        self.limits: Limits = self.vehicle.limits.simulator
        self._state = PlantState()
        self.reset(self.params.initial_state)

    @property
    def state(self) -> PlantState:
        return self._state

    def reset(self, state: PlantState | None = None) -> PlantState:
        """Put the vehicle into ``state`` (default: the configured initial state).

        Raises ValueError for a non-finite state, a negative speed or one above
        top speed, or actuator values outside the saturation limits: such a
        state cannot arise from driving, so a scenario that asks for it is wrong.
        """
        state = self.params.initial_state if state is None else state
        if not state.is_finite():
            raise ValueError(f"plant state holds NaN or infinity: {state}")
        checks = (("velocity", state.velocity, (0.0, self.limits.velocity[1])),
                  ("acceleration", state.acceleration, self.limits.acceleration),
                  ("steering_angle", state.steering_angle, self.limits.steering_angle))
        for name, value, (low, high) in checks:
            if not low <= value <= high:
                raise ValueError(f"initial {name} {value} is outside the simulator range [{low}, {high}]")
        self._state = PlantState(state.x, state.y, wrap_angle(state.heading), state.velocity,
                                 state.acceleration, state.steering_angle)
        return self._state

    def step(self, accel_request: float | None, steering_request: float | None,
             dt: float | None = None) -> PlantState:
        """Advance by ``dt`` s (default ``params.step``) holding the requests.

        ``accel_request`` (m/s^2) and ``steering_request`` (rad, left > 0) are
        what the CAN command frames carry; ``None`` means that actuator
        receives no command (see the module docstring). Raises ValueError for
        a NaN or infinite request or a non-positive or non-finite ``dt``.
        """
        dt = self.params.step if dt is None else dt
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"time step must be positive and finite, got {dt}")
        for name, value in (("acceleration", accel_request), ("steering", steering_request)):
            if value is not None and not math.isfinite(value):
                raise ValueError(f"{name} request must be finite, got {value}")
        accel_target = _clip(self.params.no_command_deceleration if accel_request is None else accel_request,
                             self.limits.acceleration)
        n = max(1, math.ceil(dt / self.params.step - 1e-9))
        sub = dt / n
        for _ in range(n):
            # Holding the current angle is re-evaluated per sub-step, so it stays exact.
            steering_target = self._state.steering_angle if steering_request is None else steering_request
            self._state = self._advance(accel_target, _clip(steering_target, self.limits.steering_angle), sub)
        return self._state

    def _advance(self, accel_target: float, steering_target: float, dt: float) -> PlantState:
        s = self._state
        p = self.params
        a1 = _actuator(s.acceleration, accel_target, p.acceleration_time_constant, self.limits.jerk, dt)
        d1 = _actuator(s.steering_angle, steering_target, p.steering_time_constant, self.limits.steering_rate, dt)
        a_mean = 0.5 * (s.acceleration + a1)
        d_mean = 0.5 * (s.steering_angle + d1)
        distance, v1 = _distance_and_speed(s.velocity, a_mean, dt, self.limits.velocity[1])
        turn = distance * math.tan(d_mean) / self.wheelbase  # rad, heading change on the arc
        # Chord of the arc: length distance * sin(turn/2)/(turn/2), along the mean heading.
        # np.sinc(x) = sin(pi x)/(pi x) stays exact as turn -> 0 (straight driving).
        chord = distance * float(np.sinc(turn / (2.0 * math.pi)))
        mid = s.heading + 0.5 * turn
        return PlantState(s.x + chord * math.cos(mid), s.y + chord * math.sin(mid), wrap_angle(s.heading + turn),
                          v1, a1, d1)

    def body_acceleration(self) -> float:
        """Longitudinal acceleration of the body (m/s^2): the actuator output, or 0 where
        the speed is held at standstill (brake applied) or at top speed (drive saturated)."""
        s = self._state
        if (s.velocity <= 0.0 and s.acceleration < 0.0) or (s.velocity >= self.limits.velocity[1]
                                                            and s.acceleration > 0.0):
            return 0.0
        return s.acceleration

    def yaw_rate(self) -> float:
        """Yaw rate (rad/s) of the kinematic model, ``v tan(delta) / L``."""
        s = self._state
        return s.velocity * math.tan(s.steering_angle) / self.wheelbase

    def ego_state(self, stamp: float) -> EgoState:
        """The state as the environment model reports it, at time ``stamp`` (s)."""
        s = self._state
        return EgoState(stamp=stamp, pose=Pose2D(s.x, s.y, s.heading), velocity=s.velocity,
                        acceleration=self.body_acceleration(), yaw_rate=self.yaw_rate(),
                        steering_angle=s.steering_angle)


__all__ = ["PlantState", "VehicleModel", "VehicleModelParams"]
