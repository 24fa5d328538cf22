"""Typed, validated parameters: one frozen dataclass per core, loaded from YAML.

A parameter file uses the ROS 2 layout, so the same file can be handed to a
node with ``--params-file``::

    /**:
      ros__parameters:
        horizon: 5.0
        limits:
          acceleration: [-4.5, 2.0]

Each field is declared with :func:`parameter`, which records its unit, range
and meaning. :func:`load_parameters` reads a file (or a mapping), maps nested
sections onto nested dataclasses and checks every value: a missing required
key, an unknown key, a wrong type, NaN, or a value out of range raises
:class:`ParameterError` naming the dotted parameter path. Nothing is silently
defaulted except fields that declare a default.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from pathlib import Path
from typing import Any, Mapping, TypeVar

import yaml

C = TypeVar("C")

_NO_DEFAULT = dataclasses.MISSING


class ParameterError(ValueError):
    """A parameter file or value is unusable; the message names the parameter."""


def parameter(default: Any = _NO_DEFAULT, *, unit: str, description: str, low: float | None = None,
              high: float | None = None) -> Any:
    """Declare a dataclass field as a parameter with unit, inclusive range and description.

    ``unit`` is "-" for dimensionless values. ``low``/``high`` apply to numbers
    and to every element of a tuple of numbers.
    """
    metadata = {"unit": unit, "description": description, "low": low, "high": high}
    if isinstance(default, (list, dict)):
        raise TypeError("mutable parameter defaults are not allowed; use a tuple")
    return dataclasses.field(default=default, metadata=metadata)


def ros_parameters_section(document: Any, node_name: str | None = None, *, source: str = "parameters") -> Mapping:
    """The ``ros__parameters`` mapping for ``node_name`` (or the ``/**`` wildcard) in a YAML document."""
    if not isinstance(document, Mapping):
        raise ParameterError(f"{source}: expected a mapping with a '/**' or node-name section, got {type(document).__name__}")
    candidates = ["/**"]
    if node_name:
        candidates = [f"/{node_name.lstrip('/')}", node_name.lstrip("/")] + candidates
    for key in candidates:
        if key in document:
            section = document[key]
            if not isinstance(section, Mapping) or "ros__parameters" not in section:
                raise ParameterError(f"{source}: section {key!r} has no 'ros__parameters' mapping")
            params = section["ros__parameters"]
            if not isinstance(params, Mapping):
                raise ParameterError(f"{source}: {key}.ros__parameters must be a mapping")
            return params
    raise ParameterError(f"{source}: no section for {' or '.join(repr(c) for c in candidates)}")


def load_parameters(cls: type[C], source: str | Path | Mapping, *, node_name: str | None = None) -> C:
    """Load and validate ``cls`` from a parameter file, a YAML document mapping, or a plain mapping.

    A plain mapping (no ``ros__parameters`` section) is taken as the parameters themselves.
    """
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise ParameterError(f"parameter file {path} does not exist")
        try:
            document = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise ParameterError(f"{path}: not valid YAML: {error}") from None
        return from_mapping(cls, ros_parameters_section(document, node_name, source=str(path)))
    if any(isinstance(v, Mapping) and "ros__parameters" in v for v in source.values()):
        return from_mapping(cls, ros_parameters_section(source, node_name))
    return from_mapping(cls, source)


def from_mapping(cls: type[C], values: Mapping, prefix: str = "") -> C:
    """Build the dataclass ``cls`` from a nested mapping, validating every field."""
    if not isinstance(values, Mapping):
        raise ParameterError(f"{prefix.rstrip('.') or 'parameters'}: expected a mapping, got {type(values).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(prefix + str(k) for k in unknown)}; "
                             f"known here: {', '.join(sorted(known))}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        path = prefix + f.name
        if f.name not in values:
            if f.default is not _NO_DEFAULT:
                continue
            if f.default_factory is not _NO_DEFAULT:  # type: ignore[misc]
                continue
            raise ParameterError(f"missing parameter {path}")
        kwargs[f.name] = _convert(hints[f.name], values[f.name], path, f.metadata)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as error:
        if isinstance(error, ParameterError):
            raise
        raise ParameterError(f"{prefix.rstrip('.') or cls.__name__}: {error}") from None


def _convert(hint: Any, value: Any, path: str, metadata: Mapping) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        return from_mapping(hint, value, prefix=path + ".")
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return None
        return _convert(options[0], value, path, metadata)
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f"{path}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            element_types = [args[0]] * len(value)
        else:
            if len(value) != len(args):
                raise ParameterError(f"{path}: expected {len(args)} values, got {len(value)}")
            element_types = list(args)
        return tuple(_convert(t, v, f"{path}[{i}]", metadata) for i, (t, v) in enumerate(zip(element_types, value)))
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        try:
            return hint[value] if isinstance(value, str) else hint(value)
        except (KeyError, ValueError):
            raise ParameterError(f"{path}: {value!r} is not one of {[m.name for m in hint]}") from None
    if hint is bool:
        if not isinstance(value, bool):
            raise ParameterError(f"{path}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(f"{path}: expected a string, got {value!r}")
        return value
    if hint in (int, float):
        return _number(hint, value, path, metadata)
    raise TypeError(f"{path}: unsupported parameter type {hint!r}")


def _number(hint: type, value: Any, path: str, metadata: Mapping) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{path}: expected a number, got {value!r}")
    if hint is int:
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(f"{path}: expected an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{path}: must be finite, got {value!r}")
    low, high, unit = metadata.get("low"), metadata.get("high"), metadata.get("unit", "")
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"[{'-inf' if low is None else low}, {'inf' if high is None else high}]"
        raise ParameterError(f"{path} = {value} {unit} is outside its range {bounds}")
    return value


# --------------------------------------------------------------------------- JSON schema


def json_schema(cls: type, title: str) -> dict[str, Any]:
    """The JSON schema (draft 2020-12) of a ROS-layout parameter file ``/**: ros__parameters:`` for ``cls``.

    It states what :func:`load_parameters` checks per value: the keys (unknown ones refused), the
    types, the inclusive ranges and the required fields, with each description and unit. Checks across
    fields (``__post_init__``) are the loader's alone. Non-finite numbers have no JSON form: a YAML file
    holding ``.nan`` or ``.inf`` is refused when it is converted to JSON for validation.
    """
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
            "properties": {"/**": {"type": "object", "properties": {"ros__parameters": _schema_of(cls, {})},
                                   "required": ["ros__parameters"], "additionalProperties": False}},
            "required": ["/**"], "additionalProperties": False}


def _schema_of(hint: Any, metadata: Mapping) -> dict[str, Any]:
    if dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        properties, required = {}, []
        for f in dataclasses.fields(hint):
            properties[f.name] = _schema_of(hints[f.name], f.metadata)
            if f.default is _NO_DEFAULT and f.default_factory is _NO_DEFAULT:  # type: ignore[misc]
                required.append(f.name)
        schema = {"type": "object", "properties": properties, "additionalProperties": False}
        return {**schema, "required": required} if required else schema
    described = {}
    if metadata.get("description"):
        described["description"] = f"{metadata['description']} [{metadata.get('unit', '')}]"
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        return {**described, "anyOf": [_schema_of(options[0], metadata), {"type": "null"}]}
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return {**described, "type": "array", "items": _schema_of(args[0], metadata)}
        return {**described, "type": "array", "prefixItems": [_schema_of(a, metadata) for a in args],
                "minItems": len(args), "maxItems": len(args)}
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        values = [m.name for m in hint] + [m.value for m in hint if not isinstance(m.value, str)]
        return {**described, "enum": values}
    simple = {bool: "boolean", str: "string", int: "integer", float: "number"}
    if hint not in simple:
        raise TypeError(f"unsupported parameter type {hint!r}")
    schema = {**described, "type": simple[hint]}
    if hint in (int, float):
        if metadata.get("low") is not None:
            schema["minimum"] = metadata["low"]
        if metadata.get("high") is not None:
            schema["maximum"] = metadata["high"]
    return schema


def flatten(values: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted name -> value of every parameter of a loaded dataclass (enums by name, tuples as lists):
    the names and values ROS sees."""
    flat: dict[str, Any] = {}
    for f in dataclasses.fields(values):
        value = getattr(values, f.name)
        if dataclasses.is_dataclass(value):
            flat.update(flatten(value, prefix + f.name + "."))
        else:
            flat[prefix + f.name] = value.name if isinstance(value, enum.Enum) else (
                list(value) if isinstance(value, tuple) else value)
    return flat


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """The nested mapping (``from_mapping``'s input) of dotted names."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        *sections, leaf = name.split(".")
        level = nested
        for section in sections:
            level = level.setdefault(section, {})
        level[leaf] = value
    return nested


def field_metadata(cls: type, name: str) -> Mapping:
    """The unit, range and description of the parameter at dotted ``name`` in ``cls``."""
    *sections, leaf = name.split(".")
    for section in sections:
        cls = typing.get_type_hints(cls)[section]
    return next(f.metadata for f in dataclasses.fields(cls) if f.name == leaf)


def describe(cls: type, prefix: str = "") -> list[tuple[str, str, str, str, str]]:
    """(name, default, unit, range, description) for every parameter, nested sections flattened."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        name = prefix + f.name
        if dataclasses.is_dataclass(hints[f.name]):
            rows += describe(hints[f.name], prefix=name + ".")
            continue
        meta = f.metadata
        low, high = meta.get("low"), meta.get("high")
        bounds = "" if low is None and high is None else f"[{'' if low is None else low}, {'' if high is None else high}]"
        default = "required" if f.default is _NO_DEFAULT else repr(f.default)
        rows.append((name, default, meta.get("unit", ""), bounds, meta.get("description", "")))
    return rows
