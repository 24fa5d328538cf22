"""rosbag2-compatible recording and replay (MCAP storage; MCAP and sqlite3 reading).

* ``BagWriter`` / ``write_bag``: write a bag from messages or CDR bytes, no ROS graph needed.
* ``BagReader``: read a bag directory or a single .mcap/.db3 file; damage is a ``BagError``.
* ``recorder.Recorder`` and ``replay.Replayer``: the ROS side (record a live graph, replay a bag
  with its timing and a /clock); import those modules explicitly, they need an rclpy node.
* ``definitions.message_definition``: the full ``ros2msg`` text ros2 bag embeds per channel.
* ``map_note``: the ``custom_data`` entries that name the map a bag's ids refer to, which
  ``hplan data import`` reads (simulator recordings, the switch's event bags, ``hplan data to-bag``).
"""

import math

from planning_common.recording.definitions import message_definition
from planning_common.recording.errors import BagError, UnknownMessageType
from planning_common.recording.offered_qos import OfferedQos
from planning_common.recording.reader import BagMessage, BagReader, BagTopic, deserialize
from planning_common.recording.writer import BagWriter, write_bag

#: custom_data keys: the map (a shipped name or an .osm path) and its projection origin "lat,lon".
MAP_KEY = "hplan.map"
MAP_ORIGIN_KEY = "hplan.map_origin"


def map_note(map_ref: str, origin: tuple[float, float] | None = None) -> dict[str, str]:
    """The custom_data naming ``map_ref`` (and its origin, where it is not the nodes' default)."""
    note = {MAP_KEY: str(map_ref)}
    if origin is not None:
        note[MAP_ORIGIN_KEY] = f"{origin[0]!r},{origin[1]!r}"
    return note


def read_map_note(custom_data: dict[str, str]) -> tuple[str | None, tuple[float, float] | None]:
    """The map a bag names (None: none) and its origin (None: the nodes' default), from its custom_data;
    ValueError for an origin that is not a "lat,lon" position."""
    origin = None
    if MAP_ORIGIN_KEY in custom_data:
        text = custom_data[MAP_ORIGIN_KEY]
        try:
            lat, lon = (float(value) for value in text.split(","))
        except ValueError:
            raise ValueError(f"{MAP_ORIGIN_KEY} {text!r} is not 'lat,lon'") from None
        if not (math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"{MAP_ORIGIN_KEY} {text!r} is no position")
        origin = (lat, lon)
    return custom_data.get(MAP_KEY) or None, origin


__all__ = ["BagError", "BagMessage", "BagReader", "BagTopic", "BagWriter", "OfferedQos", "UnknownMessageType",
           "MAP_KEY", "MAP_ORIGIN_KEY", "deserialize", "map_note", "message_definition", "read_map_note", "write_bag"]
