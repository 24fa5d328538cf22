"""A second process that echoes serialized messages back, byte for byte.

Run as ``python -m planning_common.ros.echo_peer TOPIC=TYPE ...``. For each
pair it subscribes to TOPIC (raw, without deserializing) and republishes the
bytes unchanged on ``/hplan/echo`` + TOPIC. The sender compares what comes
back with what it sent, which proves the message crossed two processes and
two DDS participants intact. It exits on SIGTERM/SIGINT.
"""

from __future__ import annotations

import sys

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from planning_common.ros.qos import message_class
from planning_common.ros.runner import run_node

ECHO_PREFIX = "/hplan/echo"
#: Transient-local on both ends: a writer that matches a reader only after it wrote (each side of a match is
#: made by its own participant, so neither end can see that the other is ready) still delivers what it wrote.
#: Volatile, the first echo of every type was lost once.
ECHO_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def echo_matched(publishers, subscriptions) -> bool:
    """Whether each sender publisher has matched the peer's subscription and each echo subscription the
    peer's publisher (matched, not merely seen in the graph)."""
    return all(p.get_subscription_count() >= 1 for p in publishers) and \
        all(s.get_publisher_count() >= 1 for s in subscriptions)


def parse_pairs(arguments: list[str]) -> list[tuple[str, str]]:
    pairs = []
    for argument in arguments:
        topic, sep, msg_type = argument.partition("=")
        if not sep or not topic.startswith("/") or msg_type.count("/") != 2:
            raise SystemExit(f"echo_peer: expected TOPIC=package/msg/Type, got {argument!r}")
        pairs.append((topic, msg_type))
    return pairs


class EchoPeer:
    def __init__(self, node, pairs: list[tuple[str, str]]) -> None:
        self.endpoints = []
        for topic, msg_type in pairs:
            cls = message_class(msg_type)
            publisher = node.create_publisher(cls, ECHO_PREFIX + topic, ECHO_QOS)
            self.endpoints.append(node.create_subscription(cls, topic, publisher.publish, ECHO_QOS, raw=True))
        node.get_logger().info(f"echoing {len(pairs)} topics")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    pairs = parse_pairs(remove_ros_args(argv)[1:])
    return run_node("hplan_echo_peer", lambda node: EchoPeer(node, pairs), argv)


if __name__ == "__main__":
    sys.exit(main())
