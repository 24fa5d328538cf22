"""The shipped trajectory_supervision_node/config/params.yaml lists every parameter, each with a unit
comment, and equals the defaults in params.py field by field; a bad value is refused by name."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from planning_common.params import ParameterError
from trajectory_supervision_node.params import SupervisionParams, default_params_file, load_supervision_params


def _leaves(obj, prefix: str = ""):
    """(dotted path, value) of every non-dataclass field, in declaration order."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from _leaves(value, f"{prefix}{f.name}.")
        else:
            yield prefix + f.name, value


def _shipped_section() -> dict:
    return yaml.safe_load(default_params_file().read_text())["/**"]["ros__parameters"]["trajectory_supervision"]


def test_shipped_file_equals_the_defaults_field_by_field():
    loaded, defaults = load_supervision_params(), SupervisionParams()
    differences = [(path, value, default) for (path, value), (_, default) in zip(_leaves(loaded), _leaves(defaults))
                   if value != default or type(value) is not type(default)]
    assert not differences, f"params.yaml and params.py disagree (path, yaml, default): {differences}"
    assert loaded == defaults


def test_shipped_file_lists_every_parameter_with_a_unit_comment():
    section = _shipped_section()
    missing = []
    for path, _ in _leaves(SupervisionParams()):
        node = section
        for part in path.split("."):
            if not isinstance(node, dict) or part not in node:
                missing.append(path)
                break
            node = node[part]
    assert not missing, f"params.yaml leaves these to the defaults: {missing}"
    value_lines = [line for line in default_params_file().read_text().splitlines()
                   if ":" in line and not line.lstrip().startswith("#") and not line.rstrip().endswith(":")]
    assert len(value_lines) == len(list(_leaves(SupervisionParams())))
    assert all("  # " in line for line in value_lines), [line for line in value_lines if "  # " not in line]


@pytest.mark.parametrize("section, name, value, message", [
    (None, "horizon", 50.0, r"trajectory_supervision\.horizon = 50.0 s is outside its range"),
    ("solver", "time_budget", 0.0, r"trajectory_supervision\.solver\.time_budget = 0.0 s is outside its range"),
    ("solver", "kind", "qpoases", r"trajectory_supervision\.solver\.kind: 'qpoases' is not one of"),
    ("corridor", "margn", 0.1, r"unknown parameter.*trajectory_supervision\.corridor\.margn"),
])
def test_a_bad_value_is_refused_naming_the_parameter(tmp_path, section, name, value, message):
    document = yaml.safe_load(default_params_file().read_text())
    target = document["/**"]["ros__parameters"]["trajectory_supervision"]
    if section is not None:
        target = target[section]
    target[name] = value
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ParameterError, match=message):
        load_supervision_params(path)
