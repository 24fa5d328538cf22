"""Message-definition text as ``ros2 bag`` embeds it in an MCAP ``ros2msg`` schema.

The text is the top-level ``.msg`` file, then, for every type it depends on
(transitively, each type once, depth first in field order)::

    <newline>
    ================================================================================
    MSG: package/Type
    <that type's .msg text>

so a reader can decode the bag without the packages that produced it. The
``.msg`` files come from the installed share directories
(``<prefix>/share/<package>/msg/<Type>.msg``): the ament index where one is set
up (a native ROS workspace), else this interpreter's prefix (the PyPI wheels and
``planning_msgs`` install into the virtual environment).
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from planning_common.recording.errors import BagError, UnknownMessageType

SEPARATOR = "=" * 80

#: Field types that are not messages (rosidl's .msg primitives).
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})

# A field's type token: base type, optional string bound (string<=N), optional
# array suffix ([], [N] or [<=N]).
_TYPE_TOKEN = re.compile(r"^(?P<base>[A-Za-z][A-Za-z0-9_]*(?:/[A-Za-z][A-Za-z0-9_]*){0,2})(?:<=\d+)?(?:\[(?:<=)?\d*\])?$")


def split_type(msg_type: str) -> tuple[str, str]:
    """``("package", "Type")`` from ``"package/msg/Type"`` or ``"package/Type"``."""
    parts = msg_type.split("/")
    if len(parts) == 3 and parts[1] == "msg" and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise BagError(f"malformed message type {msg_type!r}: expected package/msg/Type")


def full_type_name(msg_type: str) -> str:
    """The ``package/msg/Type`` spelling rosbag2 uses in metadata and channel schemas."""
    package, name = split_type(msg_type)
    return f"{package}/msg/{name}"


def _share_directories(package: str) -> list[Path]:
    """Candidate share directories of ``package``, the ament index first."""
    candidates = [Path(prefix) / "share" / package
                  for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if prefix]
    candidates.append(Path(sys.prefix) / "share" / package)
    return candidates


def _interface_file(package: str, name: str, suffix: str) -> Path | None:
    for share in _share_directories(package):
        path = share / "msg" / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


@functools.lru_cache(maxsize=None)
def _msg_text(package: str, name: str) -> str:
    path = _interface_file(package, name, ".msg")
    if path is None:
        searched = ", ".join(str(share / "msg" / f"{name}.msg") for share in _share_directories(package))
        raise UnknownMessageType(f"{package}/msg/{name}", f"no .msg file (searched {searched})")
    return path.read_text(encoding="utf-8")


def field_dependencies(text: str, package: str) -> list[str]:
    """The message types (``package/Type``) that the fields of one ``.msg`` text use, each once, in order.

    ``package`` resolves short names: ``TrajectoryPoint[]`` inside planning_msgs is
    planning_msgs/TrajectoryPoint; a bare ``Header`` is std_msgs/Header (the
    ROS 1 convention some old messages still follow).
    """
    dependencies: list[str] = []
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:  # blank, comment-only (constants and fields always have a type and a name)
            continue
        match = _TYPE_TOKEN.match(tokens[0])
        if match is None:
            raise BagError(f"{package}: line {number} of a .msg file has an unparseable type {tokens[0]!r}")
        base = match["base"]
        if base in PRIMITIVE_TYPES:
            continue
        if "/" in base:
            dependency = "/".join(split_type(base))
        elif base == "Header":
            dependency = "std_msgs/Header"
        else:
            dependency = f"{package}/{base}"
        if dependency not in dependencies:
            dependencies.append(dependency)
    return dependencies


@functools.lru_cache(maxsize=None)
def message_definition(msg_type: str) -> str:
    """The full ``ros2msg`` definition of ``msg_type`` with every dependency embedded (see the module doc).

    Raises UnknownMessageType when a ``.msg`` file (of the type or a dependency) is not installed.
    """
    package, name = split_type(msg_type)
    root_text = _msg_text(package, name)
    parts = [root_text]
    seen = {f"{package}/{name}"}

    def embed_dependencies(owner_package: str, text: str) -> None:
        for dependency in field_dependencies(text, owner_package):
            if dependency in seen:
                continue
            seen.add(dependency)
            dependency_package, dependency_name = split_type(dependency)
            dependency_text = _msg_text(dependency_package, dependency_name)
            parts.append(f"\n{SEPARATOR}\nMSG: {dependency}\n{dependency_text}")
            embed_dependencies(dependency_package, dependency_text)

    embed_dependencies(package, root_text)
    return "".join(parts)


@functools.lru_cache(maxsize=None)
def type_description_hash(msg_type: str) -> str:
    """The type's RIHS01 hash from the ``.json`` type description rosidl installs, or "" where there is none.

    rosbag2 stores it as ``type_description_hash``; readers treat an empty one as unknown.
    """
    package, name = split_type(msg_type)
    path = _interface_file(package, name, ".json")
    if path is None:
        return ""
    try:
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
        return next(entry["hash_string"] for entry in hashes if entry["type_name"] == f"{package}/msg/{name}")
    except (ValueError, KeyError, TypeError, StopIteration):
        return ""  # a damaged description only costs the optional hash


def installed_message_class(msg_type: str) -> type:
    """The rclpy class of ``msg_type``; UnknownMessageType naming the type where it is not installed."""
    from planning_common.ros.qos import message_class

    try:
        return message_class(full_type_name(msg_type))
    except (ImportError, AttributeError) as error:
        raise UnknownMessageType(full_type_name(msg_type), f"no Python message class ({error})") from None
