"""Cascaded-PID Ackermann trajectory controller emitting CAN frames (issue 4).

:mod:`.core` is the pure controller (no ROS); :mod:`.node` runs it as a ROS
node (``python -m ackermann_controller_node.node``).
"""

from .core import (
    AckermannController,
    ControlMode,
    ControllerFile,
    ControllerInputs,
    ControllerOutput,
    ControllerParams,
    StopReason,
    default_params_file,
    load_controller_file,
)

__all__ = [
    "AckermannController", "ControlMode", "ControllerFile", "ControllerInputs", "ControllerOutput",
    "ControllerParams", "StopReason", "default_params_file", "load_controller_file",
]
