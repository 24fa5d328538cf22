"""Write rosbag2 bags (``metadata.yaml`` + one MCAP file) without a ROS graph.

A bag directory holds ``<name>_0.mcap`` and a ``metadata.yaml`` in the layout
Jazzy's rosbag2 reads (bagfile version 8). Every channel carries a ``ros2msg``
schema with the full message definition (``definitions.message_definition``), so
the bag decodes without this project's packages. Messages are CDR bytes:
either given as bytes (a raw subscription) or serialised here from rclpy
message objects.

``BagWriter`` is fed programmatically (the recorder, and later the switch node's
data-collection ring buffer); ``write_bag`` writes a whole bag from records.
Closing always finishes the MCAP (summary, indexes, footer) and then writes
``metadata.yaml``; the context manager closes on errors too, so whatever was
written stays a valid bag.
"""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml
from mcap.writer import CompressionType, Writer

from planning_common.interfaces import TOPICS
from planning_common.recording.definitions import full_type_name, message_definition, type_description_hash
from planning_common.recording.errors import BagError
from planning_common.recording.offered_qos import OfferedQos, offered_qos_yaml

#: rosbag2 bagfile version written: Jazzy reads it, with ``offered_qos_profiles`` as a YAML string.
BAGFILE_VERSION = 8
ROS_DISTRO = "jazzy"
LIBRARY = "hplan planning_common.recording"

#: Interface-table QoS by topic name, for topics written without an explicit offer.
_TABLE_QOS = {topic.name: topic.qos for topic in TOPICS.values()}


def msg_type_of(message: object) -> str:
    """``package/msg/Type`` of an rclpy message object (rosidl classes live in ``package.msg._module``)."""
    cls = type(message)
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


@dataclass
class _Channel:
    id: int
    topic: str
    msg_type: str
    offered_qos: str  # YAML string, identical in metadata.yaml and the MCAP channel
    type_hash: str
    message_count: int = 0


class BagWriter:
    """Writes one rosbag2 directory; feed it with ``write`` and finish with ``close`` (or use ``with``).

    Thread-safe: a recorder's callbacks and a stop request may come from different threads.
    """

    def __init__(self, path: str | os.PathLike, *, custom_data: Mapping[str, str] | None = None,
                 compression: str = "zstd", chunk_size: int = 1 << 20):
        """``path`` is the bag directory: created here, it must not exist or be empty.

        ``custom_data`` goes to metadata.yaml (string values, e.g. why a data-collection event fired).
        ``compression`` is the MCAP chunk compression ("zstd", "lz4" or "none"); chunks carry CRCs
        either way, so damage is detected on reading. ``chunk_size`` is in bytes.
        """
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"{self.path} exists already and is not an empty directory; not overwriting it")
        try:
            compression_type = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                                "none": CompressionType.NONE}[compression]
        except KeyError:
            raise BagError(f"unknown MCAP compression {compression!r}; use zstd, lz4 or none") from None
        self.custom_data = dict(custom_data or {})
        self.storage_file = self.path / f"{self.path.name}_0.mcap"
        self.path.mkdir(parents=True, exist_ok=True)
        self._stream = self.storage_file.open("wb")
        self._mcap = Writer(self._stream, chunk_size=chunk_size, compression=compression_type,
                           enable_data_crcs=True)  # lets `mcap doctor` and similar tools verify the whole file
        self._mcap.start(profile="ros2", library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Channel] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._lock = threading.RLock()  # re-entrant: write() adds a missing topic while holding it
        self.closed = False

    # -- feeding ---------------------------------------------------------------------------------

    def add_topic(self, topic: str, msg_type: str, *, offered_qos: Sequence[OfferedQos] | None = None,
                  definition: str | None = None, type_hash: str | None = None) -> None:
        """Declare a topic before its first message.

        ``offered_qos`` defaults to the interface table's profile for table topics (none otherwise);
        ``definition`` and ``type_hash`` default to the installed ``.msg`` files and type description.
        Raises UnknownMessageType when no definition is given and none is installed.
        """
        msg_type = full_type_name(msg_type)
        with self._lock:
            self._check_open()
            if topic in self._channels:
                raise BagError(f"{self.path}: topic {topic} was added twice")
            if offered_qos is None:
                offered_qos = [OfferedQos.from_spec(_TABLE_QOS[topic])] if topic in _TABLE_QOS else []
            if msg_type not in self._schemas:
                text = definition if definition is not None else message_definition(msg_type)
                self._schemas[msg_type] = self._mcap.register_schema(msg_type, "ros2msg", text.encode())
            qos_text = offered_qos_yaml(offered_qos)
            type_hash = type_description_hash(msg_type) if type_hash is None else type_hash
            channel_id = self._mcap.register_channel(
                topic, "cdr", self._schemas[msg_type],
                {"offered_qos_profiles": qos_text, "topic_type_hash": type_hash})
            self._channels[topic] = _Channel(channel_id, topic, msg_type, qos_text, type_hash)

    def has_topic(self, topic: str) -> bool:
        return topic in self._channels

    def write(self, topic: str, message: bytes | object, log_time_ns: int, *,
              publish_time_ns: int | None = None, msg_type: str | None = None) -> None:
        """Append one message.

        ``message``: CDR bytes or an rclpy message object. ``log_time_ns``: receive time (ns since
        the epoch); ``publish_time_ns``: send time where known (defaults to the receive time).
        A topic not added yet is added with defaults; it then needs ``msg_type`` or a message object.
        """
        if isinstance(message, (bytes, bytearray, memoryview)):
            data = bytes(message)
            given_type = msg_type
        else:
            # Only here: a message object comes from a process that runs rclpy anyway, and the
            # bytes path (the recorder's raw subscriptions, the event capture) stays free of it.
            from rclpy.serialization import serialize_message

            data = serialize_message(message)
            given_type = msg_type or msg_type_of(message)
        for name, value in (("log_time_ns", log_time_ns), ("publish_time_ns", publish_time_ns)):
            if value is not None and not (isinstance(value, int) and 0 <= value < 2**64):
                raise BagError(f"{self.path}: {name} must be an integer number of ns in [0, 2^64), got {value!r}")
        with self._lock:
            if not self.has_topic(topic):
                if given_type is None:
                    raise BagError(f"{self.path}: first message on {topic} is raw bytes; give its msg_type")
                self.add_topic(topic, given_type)
            channel = self._channels[topic]
            if given_type is not None and full_type_name(given_type) != channel.msg_type:
                raise BagError(f"{self.path}: {topic} carries {channel.msg_type}, not {full_type_name(given_type)}")
            self._check_open()
            self._mcap.add_message(channel.id, log_time=log_time_ns, data=data,
                                   publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                                   sequence=channel.message_count)
            channel.message_count += 1
            self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
            self._end_ns = max(self._end_ns, log_time_ns)

    @property
    def message_count(self) -> int:
        return sum(channel.message_count for channel in self._channels.values())

    def topic_counts(self) -> dict[str, int]:
        """Messages written so far, by topic."""
        return {channel.topic: channel.message_count for channel in self._channels.values()}

    # -- finishing -------------------------------------------------------------------------------

    def close(self) -> Path:
        """Finish the MCAP file and write metadata.yaml; returns the bag directory. Idempotent."""
        with self._lock:
            if self.closed:
                return self.path
            self.closed = True
            information = self._bagfile_information()
            # rosbag2's MCAP plugin embeds the metadata too, so the .mcap file alone stays a complete bag.
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": _dump_yaml(information)})
            self._mcap.finish()
            self._stream.close()
            metadata = self.path / "metadata.yaml"
            partial = metadata.with_suffix(".yaml.partial")
            partial.write_text(_dump_yaml({"rosbag2_bagfile_information": information}), encoding="utf-8")
            partial.replace(metadata)  # atomic: a reader never sees half a metadata file
        return self.path

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise BagError(f"{self.path}: the bag is closed")

    def _bagfile_information(self) -> dict[str, Any]:
        """metadata.yaml's ``rosbag2_bagfile_information``, keys in rosbag2's order."""
        start = self._start_ns or 0
        duration = self._end_ns - start if self._start_ns is not None else 0
        count = self.message_count
        return {
            "version": BAGFILE_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": c.topic, "type": c.msg_type, "serialization_format": "cdr",
                                    "offered_qos_profiles": c.offered_qos, "type_description_hash": c.type_hash},
                 "message_count": c.message_count}
                for c in self._channels.values()
            ],
            # rosbag2-level (file/message) compression; MCAP chunk compression is not reported here.
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.storage_file.name],
            "files": [{"path": self.storage_file.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": self.custom_data or None,
            "ros_distro": ROS_DISTRO,
        }


def _dump_yaml(data: object) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=False, allow_unicode=True, width=1 << 16)


def write_bag(path: str | os.PathLike, records: Iterable[tuple[str, str | None, int, bytes | object]], *,
              custom_data: Mapping[str, str] | None = None) -> Path:
    """Write a whole bag from ``(topic, msg_type, log_time_ns, message_or_cdr_bytes)`` records.

    ``msg_type`` may be None for message objects (it is taken from the object). Returns the bag directory.
    """
    with BagWriter(path, custom_data=custom_data) as writer:
        for topic, msg_type, log_time_ns, message in records:
            writer.write(topic, message, log_time_ns, msg_type=msg_type)
    return writer.path
