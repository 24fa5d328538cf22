"""A core's parameters as ROS parameters: declared, ranged and overridable like any other.

The parameter file (``params_file``, or the package's shipped one) gives every value; each is then
declared on the node under its dotted name (``objects.stop_gap``) with its unit, range and meaning
as a descriptor, so ``--params-file`` and ``-p`` override it and ``ros2 param get`` shows it. The
values ROS ends up with are validated once more by the core's own dataclass, and an override that
names no declared parameter (a typo) is refused: nothing is silently ignored.
"""

from __future__ import annotations

import typing
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from planning_common.params import ParameterError, field_metadata, flatten, from_mapping, unflatten
from planning_common.ros.runner import StartupError

C = TypeVar("C")


def _descriptor(cls: type, name: str, value: Any) -> ParameterDescriptor:
    meta = field_metadata(cls, name)
    low, high = meta.get("low"), meta.get("high")
    descriptor = ParameterDescriptor(description=f"{meta.get('description', '')} [{meta.get('unit', '')}]")
    if isinstance(value, bool) or (low is None and high is None):
        return descriptor
    if isinstance(value, int):
        descriptor.integer_range = [IntegerRange(from_value=int(low if low is not None else -2**63),
                                                 to_value=int(high if high is not None else 2**63 - 1), step=0)]
    elif isinstance(value, float):
        descriptor.floating_point_range = [FloatingPointRange(from_value=float(low if low is not None else -1e308),
                                                              to_value=float(high if high is not None else 1e308),
                                                              step=0.0)]
    return descriptor


_ARRAY_TYPES = {float: Parameter.Type.DOUBLE_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
                str: Parameter.Type.STRING_ARRAY, bool: Parameter.Type.BOOL_ARRAY}


def _array_type(cls: type, name: str) -> Parameter.Type:
    """The ROS array type of the ``tuple[T, ...]`` field at dotted ``name`` in ``cls``."""
    *sections, leaf = name.split(".")
    for section in sections:
        cls = typing.get_type_hints(cls)[section]
    (element, *_) = typing.get_args(typing.get_type_hints(cls)[leaf]) or (float,)
    return _ARRAY_TYPES.get(element, Parameter.Type.DOUBLE_ARRAY)


def declare_core_parameters(node: Node, values: C) -> C:
    """Declare every parameter of ``values`` (a loaded core dataclass) on ``node``, with the loaded values as
    defaults, and return the dataclass rebuilt from what ROS holds after its overrides; ``StartupError``
    names a bad or unknown override."""
    cls = type(values)
    declared: dict[str, Any] = {}
    for name, value in flatten(values).items():
        try:
            if isinstance(value, list) and not value:
                # ROS infers a type from the value, and [] has none: declare the array type the field holds.
                held = node.declare_parameter(name, _array_type(cls, name), _descriptor(cls, name, value)).value
                declared[name] = value if held is None else list(held)
            else:
                declared[name] = node.declare_parameter(name, value, _descriptor(cls, name, value)).value
        except (InvalidParameterTypeException, InvalidParameterValueException) as error:
            raise StartupError(f"parameter {name}: {error}") from None
    unknown = sorted(set(node._parameter_overrides) - set(node._parameters))  # noqa: SLF001 -- rclpy has no accessor
    if unknown:
        raise StartupError(f"unknown parameter(s) {', '.join(unknown)}: nothing in {cls.__name__} or the node "
                           f"declares them")
    try:
        return from_mapping(cls, unflatten(declared))
    except ParameterError as error:
        raise StartupError(str(error)) from None
