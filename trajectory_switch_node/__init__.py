"""trajectory_switch_node: validator and rule-based switch between the supervised and the fallback trajectory.

Pure cores: :mod:`.validator` (the checks), :mod:`.switch` (the selection,
hysteresis and rules), :mod:`.events` (data-collection bags). The ROS
adapter is :mod:`.node` (``python -m trajectory_switch_node.node``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from planning_common.params import load_parameters, parameter
from trajectory_switch_node.events import EventParams
from trajectory_switch_node.switch import RuleParams, SwitchParams
from trajectory_switch_node.validator import ValidatorParams


@dataclass(frozen=True)
class NodeParameters:
    """Everything in ``config/params.yaml``."""

    period: float = parameter(0.1, unit="s", low=0.01, high=1.0, description="cycle period (10 Hz)")
    vehicle_file: str = parameter("", unit="-", description="vehicle.yaml with the validator limits; '' = shipped")
    switch: SwitchParams = field(default_factory=SwitchParams)
    validator: ValidatorParams = field(default_factory=ValidatorParams)
    rules: RuleParams = field(default_factory=RuleParams)
    events: EventParams = field(default_factory=EventParams)


def default_params_file() -> Path:
    """The parameter file shipped with the package."""
    return Path(str(resources.files("trajectory_switch_node") / "config" / "params.yaml"))


def load_node_parameters(path: str | Path | None = None) -> NodeParameters:
    """Load and validate a parameter file (default: the shipped one)."""
    return load_parameters(NodeParameters, path or default_params_file(), node_name="trajectory_switch")


__all__ = ["NodeParameters", "default_params_file", "load_node_parameters"]
