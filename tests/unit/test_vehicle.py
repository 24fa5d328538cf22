"""vehicle.yaml: loads, validates, and its limits nest ocp ⊆ validator ⊆ controller ⊆ simulator."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from planning_common.params import ParameterError
from planning_common.vehicle import LIMIT_LAYERS, Limits, default_vehicle_file, load_vehicle, nesting_violations


def test_shipped_vehicle_loads_with_the_paper_wheelbase():
    vehicle = load_vehicle()
    assert vehicle.dimensions.wheelbase == 2.8
    assert vehicle.dimensions.center_offset == pytest.approx((3.8 - 1.0) / 2)


def test_shipped_limits_nest():
    limits = load_vehicle().limits
    assert nesting_violations(limits) == []
    for inner, outer in zip(LIMIT_LAYERS, LIMIT_LAYERS[1:]):
        for f in dataclasses.fields(Limits):
            low_in, high_in = getattr(getattr(limits, inner), f.name)
            low_out, high_out = getattr(getattr(limits, outer), f.name)
            assert low_out <= low_in <= high_in <= high_out, (f.name, inner, outer)


def test_ocp_bounds_are_the_papers():
    ocp = load_vehicle().limits.ocp
    assert ocp.velocity == (0.0, 20.8)
    assert ocp.acceleration == (-4.5, 2.0)
    assert ocp.steering_angle == (-0.54, 0.54)
    assert ocp.steering_rate == (-0.73, 0.73)
    assert ocp.lateral_acceleration == (-3.0, 3.0)


def _edited(tmp_path, edit):
    document = yaml.safe_load(default_vehicle_file().read_text())
    edit(document["/**"]["ros__parameters"]["vehicle"])
    path = tmp_path / "vehicle.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def test_a_controller_limit_tighter_than_the_validator_is_refused(tmp_path):
    def tighten(vehicle):
        vehicle["limits"]["controller"]["acceleration"] = [-3.0, 2.0]

    with pytest.raises(ValueError, match=r"acceleration: validator \[-4.5, 2.0\] is not inside controller"):
        load_vehicle(_edited(tmp_path, tighten))


@pytest.mark.parametrize("edit, message", [
    (lambda v: v["dimensions"].pop("wheelbase"), "missing parameter vehicle.dimensions.wheelbase"),
    (lambda v: v["dimensions"].update(wheelbase="long"), "vehicle.dimensions.wheelbase: expected a number"),
    (lambda v: v["dimensions"].update(wheelbase=float("nan")), "must be finite"),
    (lambda v: v["dimensions"].update(length=30.0), "vehicle.dimensions.length = 30.0 m is outside its range"),
    (lambda v: v["dimensions"].update(colour="red"), "unknown parameter.*vehicle.dimensions.colour"),
    (lambda v: v["limits"]["ocp"].update(jerk=[2.0, -4.0]), "jerk: low 2.0 is above high -4.0"),
    (lambda v: v["limits"]["ocp"].update(jerk=[1.0]), r"vehicle.limits.ocp.jerk: expected 2 values"),
    (lambda v: v["dimensions"].update(rear_axle_to_rear_bumper=2.0), "must equal length"),
])
def test_bad_vehicle_files_name_the_problem(tmp_path, edit, message):
    with pytest.raises(ParameterError, match=message):
        load_vehicle(_edited(tmp_path, edit))


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        load_vehicle(tmp_path / "nope.yaml")
