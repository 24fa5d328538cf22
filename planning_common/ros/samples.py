"""Deterministic, fully populated instances of any ROS message type.

Used by the message round-trip tests and by ``hplan demo``: every field of a
message (nested messages and sequences included) gets a distinct value, so a
field that is dropped or garbled in transport shows up as a difference.
``extreme=True`` fills floating-point fields with NaN, infinities, the largest
finite double and negative zero, which transport must carry unchanged.
"""

from __future__ import annotations

import importlib
import itertools
import math
import struct

from rosidl_parser.definition import NamespacedType

PLANNING_MSG_TYPES: tuple[str, ...] = (
    "ActuatorCommand", "EgoState", "Object", "ObjectList", "ObjectPrediction", "PlannerExplanation",
    "PredictedPath", "Route", "StepAck", "SupervisionStatus", "SwitchDecision", "TrafficLightState",
    "TrafficLightStates", "Trajectory", "TrajectoryPoint",
)

_EXTREMES = (math.nan, math.inf, -math.inf, 1.7976931348623157e308, -0.0, 5e-324)
_INT_RANGES = {"int8": (-128, 127), "uint8": (0, 255), "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
               "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1), "int64": (-2**63, 2**63 - 1),
               "uint64": (0, 2**64 - 1), "byte": (0, 255), "char": (0, 255), "octet": (0, 255)}


def planning_message_classes() -> dict[str, type]:
    module = importlib.import_module("planning_msgs.msg")
    return {name: getattr(module, name) for name in PLANNING_MSG_TYPES}


def populated(message_class: type, *, extreme: bool = False, sequence_length: int = 2) -> object:
    """An instance of ``message_class`` with every field set, deterministically."""
    counter = itertools.count(1)
    return _fill(message_class(), counter, extreme, sequence_length)


def _fill(message: object, counter: itertools.count, extreme: bool, n: int) -> object:
    for name, slot in zip(message.get_fields_and_field_types(), message.SLOT_TYPES):  # type: ignore[attr-defined]
        setattr(message, name, _value(slot, getattr(message, name), counter, extreme, n))
    return message


def _value(slot, current, counter, extreme, n):
    kind = type(slot).__name__
    if kind in ("UnboundedSequence", "BoundedSequence", "Array"):
        size = slot.size if kind == "Array" else (min(n, slot.maximum_size) if kind == "BoundedSequence" else n)
        return [_scalar_or_message(slot.value_type, counter, extreme, n) for _ in range(size)]
    if isinstance(slot, NamespacedType):
        return _fill(current, counter, extreme, n)
    return _scalar_or_message(slot, counter, extreme, n)


def _scalar_or_message(slot, counter, extreme, n):
    if isinstance(slot, NamespacedType):
        module = importlib.import_module(".".join(slot.namespaces))
        return _fill(getattr(module, slot.name)(), counter, extreme, n)
    kind = type(slot).__name__
    i = next(counter)
    if kind in ("UnboundedString", "BoundedString", "UnboundedWString", "BoundedWString"):
        text = f"value-{i} Ünïcode ✓"
        return text[: slot.maximum_size] if hasattr(slot, "maximum_size") else text
    typename = slot.typename
    if typename == "boolean":
        return i % 2 == 1
    if typename in ("float", "double", "long double"):
        if extreme:
            return _EXTREMES[i % len(_EXTREMES)] if typename != "float" else (math.nan if i % 2 else math.inf)
        return i * 0.25 + 0.125  # exactly representable in float32 and float64
    low, high = _INT_RANGES[typename]
    if extreme:
        value = high if i % 2 else low
    else:
        value = low + (i * 7919) % (high - low + 1) if low < 0 else (i * 7919) % (high + 1)
    return bytes([value]) if typename in ("byte", "octet") else value  # rclpy holds byte fields as bytes


def same_message(a: object, b: object) -> bool:
    """Field-by-field equality where floats compare by bit pattern: NaN equals NaN, -0.0 differs from 0.0.

    (Comparing serialized bytes does not work: CDR alignment padding is not initialised by the
    serializer, so two serializations of one message can differ in their padding bytes.)
    """
    if type(a) is not type(b):
        return False
    if hasattr(a, "get_fields_and_field_types"):
        return all(same_message(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types())
    if isinstance(a, float):
        return struct.pack("<d", a) == struct.pack("<d", b)
    if isinstance(a, (list, tuple)) or type(a).__name__ in ("ndarray", "array"):
        return len(a) == len(b) and all(same_message(x, y) for x, y in zip(list(a), list(b)))
    if type(a).__module__ == "numpy":  # numpy scalars inside arrays
        return same_message(a.item(), b.item())
    return a == b
