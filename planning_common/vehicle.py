"""The vehicle description shared by the OCP, the validator, the controller and
the simulator, loaded from one ``vehicle.yaml``.

The four limit sets must nest -- ``ocp ⊆ validator ⊆ controller ⊆ simulator``
-- so that each layer accepts what the layer before it may produce.
:func:`nesting_violations` lists every place where they do not.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from planning_common.params import load_parameters, parameter

#: The limit sets, innermost first.
LIMIT_LAYERS: tuple[str, ...] = ("ocp", "validator", "controller", "simulator")


def default_vehicle_file() -> Path:
    """The ``vehicle.yaml`` shipped with the package."""
    return Path(str(resources.files("planning_common") / "config" / "vehicle.yaml"))


@dataclass(frozen=True)
class Dimensions:
    wheelbase: float = parameter(unit="m", low=1.0, high=6.0, description="front to rear axle")
    length: float = parameter(unit="m", low=1.0, high=20.0, description="bumper to bumper")
    width: float = parameter(unit="m", low=0.5, high=3.0, description="body width without mirrors")
    height: float = parameter(unit="m", low=0.5, high=5.0, description="body height")
    rear_axle_to_front_bumper: float = parameter(unit="m", low=0.5, high=20.0, description="rear axle to front bumper")
    rear_axle_to_rear_bumper: float = parameter(unit="m", low=0.0, high=10.0, description="rear axle to rear bumper")
    track_width: float = parameter(unit="m", low=0.5, high=3.0, description="wheel track")
    mass: float = parameter(unit="kg", low=100.0, high=40000.0, description="vehicle mass with driver")
    understeer_gradient: float = parameter(unit="s^2/m", low=0.0, high=0.1,
                                           description="EG of the inverse single-track model")

    def __post_init__(self) -> None:
        total = self.rear_axle_to_front_bumper + self.rear_axle_to_rear_bumper
        if abs(total - self.length) > 1e-6:
            raise ValueError(f"rear_axle_to_front_bumper + rear_axle_to_rear_bumper = {total} m "
                             f"must equal length = {self.length} m")
        if self.wheelbase >= self.rear_axle_to_front_bumper:
            raise ValueError("wheelbase must be shorter than rear_axle_to_front_bumper (front axle inside the body)")

    @property
    def center_offset(self) -> float:
        """Distance from the rear axle forward to the box centre (m)."""
        return (self.rear_axle_to_front_bumper - self.rear_axle_to_rear_bumper) / 2.0


Interval = tuple[float, float]


def _interval(unit: str, description: str) -> Interval:
    return parameter(unit=unit, description=description + " [low, high]")


@dataclass(frozen=True)
class Limits:
    velocity: Interval = _interval("m/s", "longitudinal velocity")
    acceleration: Interval = _interval("m/s^2", "longitudinal acceleration")
    jerk: Interval = _interval("m/s^3", "longitudinal jerk")
    steering_angle: Interval = _interval("rad", "single-track steering angle")
    steering_rate: Interval = _interval("rad/s", "steering angle rate")
    lateral_acceleration: Interval = _interval("m/s^2", "lateral acceleration v * yaw rate")
    curvature: Interval = _interval("1/m", "path curvature")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            low, high = getattr(self, f.name)
            if low > high:
                raise ValueError(f"{f.name}: low {low} is above high {high}")


@dataclass(frozen=True)
class LimitLayers:
    ocp: Limits
    validator: Limits
    controller: Limits
    simulator: Limits


@dataclass(frozen=True)
class VehicleParams:
    dimensions: Dimensions
    limits: LimitLayers


@dataclass(frozen=True)
class _VehicleFile:
    vehicle: VehicleParams


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load and validate a vehicle file (default: the shipped one); the limits must nest."""
    params = load_parameters(_VehicleFile, path or default_vehicle_file()).vehicle
    violations = nesting_violations(params.limits)
    if violations:
        raise ValueError("vehicle limits do not nest (ocp ⊆ validator ⊆ controller ⊆ simulator): " + "; ".join(violations))
    return params


def nesting_violations(layers: LimitLayers) -> list[str]:
    """Every quantity where an inner layer's interval is not inside the next outer one."""
    problems = []
    for inner_name, outer_name in zip(LIMIT_LAYERS, LIMIT_LAYERS[1:]):
        inner, outer = getattr(layers, inner_name), getattr(layers, outer_name)
        for f in dataclasses.fields(Limits):
            (low_in, high_in), (low_out, high_out) = getattr(inner, f.name), getattr(outer, f.name)
            if low_in < low_out or high_in > high_out:
                problems.append(f"{f.name}: {inner_name} [{low_in}, {high_in}] is not inside "
                                f"{outer_name} [{low_out}, {high_out}]")
    return problems
