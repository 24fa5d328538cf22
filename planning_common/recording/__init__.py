"""rosbag2-compatible recording and replay (MCAP storage; MCAP and sqlite3 reading).

* ``BagWriter`` / ``write_bag``: write a bag from messages or CDR bytes, no ROS graph needed.
* ``BagReader``: read a bag directory or a single .mcap/.db3 file; damage is a ``BagError``.
* ``recorder.Recorder`` and ``replay.Replayer``: the ROS side (record a live graph, replay a bag
  with its timing and a /clock); import those modules explicitly, they need an rclpy node.
* ``definitions.message_definition``: the full ``ros2msg`` text ros2 bag embeds per channel.
"""

from planning_common.recording.definitions import message_definition
from planning_common.recording.errors import BagError, UnknownMessageType
from planning_common.recording.offered_qos import OfferedQos
from planning_common.recording.reader import BagMessage, BagReader, BagTopic, deserialize
from planning_common.recording.writer import BagWriter, write_bag

__all__ = ["BagError", "BagMessage", "BagReader", "BagTopic", "BagWriter", "OfferedQos", "UnknownMessageType",
           "deserialize", "message_definition", "write_bag"]
