"""The parameter loader: ROS layout, nested sections, types, ranges, clear errors."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import pytest

from planning_common.params import ParameterError, describe, load_parameters, parameter


class Mode(enum.Enum):
    FAST = 1
    SAFE = 2


@dataclass(frozen=True)
class Inner:
    gain: float = parameter(1.0, unit="-", low=0.0, high=10.0, description="a gain")


@dataclass(frozen=True)
class Example:
    horizon: float = parameter(unit="s", low=0.1, high=20.0, description="planning horizon")
    steps: int = parameter(50, unit="-", low=1, high=500, description="number of stages")
    enabled: bool = parameter(True, unit="-", description="switch")
    name: str = parameter("x", unit="-", description="label")
    mode: Mode = parameter(Mode.SAFE, unit="-", description="mode")
    table: tuple[float, ...] = parameter((0.0, 1.0), unit="m/s", low=0.0, description="breakpoints")
    inner: Inner = Inner()


def test_ros_layout_file(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    horizon: 5\n    mode: FAST\n    table: [0, 2.5, 5]\n    inner: {gain: 2.0}\n")
    params = load_parameters(Example, path)
    assert params == Example(horizon=5.0, mode=Mode.FAST, table=(0.0, 2.5, 5.0), inner=Inner(gain=2.0))
    assert isinstance(params.horizon, float)


def test_node_section_wins_over_wildcard():
    document = {"/**": {"ros__parameters": {"horizon": 1.0}}, "/planner": {"ros__parameters": {"horizon": 2.0}}}
    assert load_parameters(Example, document, node_name="planner").horizon == 2.0
    assert load_parameters(Example, document, node_name="other").horizon == 1.0


@pytest.mark.parametrize("values, message", [
    ({}, "missing parameter horizon"),
    ({"horizon": 50.0}, r"horizon = 50.0 s is outside its range \[0.1, 20.0\]"),
    ({"horizon": True}, "horizon: expected a number"),
    ({"horizon": 1.0, "steps": 2.5}, "steps: expected an integer"),
    ({"horizon": 1.0, "enabled": "yes"}, "enabled: expected true or false"),
    ({"horizon": 1.0, "mode": "TURBO"}, "mode: 'TURBO' is not one of"),
    ({"horizon": 1.0, "table": [0.0, -1.0]}, r"table\[1\] = -1.0 m/s is outside"),
    ({"horizon": 1.0, "inner": {"gain": 11}}, "inner.gain = 11.0 - is outside"),
    ({"horizon": 1.0, "inner": {"gian": 1}}, "unknown parameter.*inner.gian"),
    ({"horizon": float("inf")}, "horizon: must be finite"),
])
def test_errors_name_the_parameter(values, message):
    with pytest.raises(ParameterError, match=message):
        load_parameters(Example, values)


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**: [unclosed")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_parameters(Example, bad)
    bad.write_text("planner:\n  horizon: 1\n")
    with pytest.raises(ParameterError, match="no section for"):
        load_parameters(Example, bad, node_name="x")


def test_describe_lists_units_and_ranges():
    rows = {row[0]: row for row in describe(Example)}
    assert rows["horizon"][1:4] == ("required", "s", "[0.1, 20.0]")
    assert rows["inner.gain"][2] == "-"
