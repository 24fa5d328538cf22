"""rclpy QoS profiles and endpoint helpers built from the interface table."""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from planning_common.interfaces import TOPICS, Durability, NODE_PORTS, QosSpec, Reliability, T, Topic, port

_RELIABILITY = {Reliability.RELIABLE: ReliabilityPolicy.RELIABLE, Reliability.BEST_EFFORT: ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {Durability.VOLATILE: DurabilityPolicy.VOLATILE, Durability.TRANSIENT_LOCAL: DurabilityPolicy.TRANSIENT_LOCAL}


def qos_profile(spec: QosSpec) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
                      reliability=_RELIABILITY[spec.reliability], durability=_DURABILITY[spec.durability])


def message_class(msg_type: str) -> type:
    """The Python class for "package/msg/Type"."""
    package, kind, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _endpoint(node: Node, node_key: str, port_name: str) -> tuple[str, Topic]:
    if node_key not in NODE_PORTS:
        raise KeyError(f"unknown node {node_key!r}; known: {sorted(NODE_PORTS)}")
    return port_name, TOPICS[port(node_key, port_name).topic]


def create_port_publisher(node: Node, node_key: str, port_name: str) -> Any:
    """A publisher on a node's private output port, with the topic's type and QoS."""
    name, topic = _endpoint(node, node_key, port_name)
    return node.create_publisher(message_class(topic.msg_type), name, qos_profile(topic.qos))


def create_port_subscription(node: Node, node_key: str, port_name: str, callback: Callable, **kwargs: Any) -> Any:
    """A subscription on a node's private input port, with the topic's type and QoS."""
    name, topic = _endpoint(node, node_key, port_name)
    return node.create_subscription(message_class(topic.msg_type), name, callback, qos_profile(topic.qos), **kwargs)


def create_topic_publisher(node: Node, key: T) -> Any:
    """A publisher on a global topic (for the simulator, tools and tests)."""
    topic = TOPICS[key]
    return node.create_publisher(message_class(topic.msg_type), topic.name, qos_profile(topic.qos))


def create_topic_subscription(node: Node, key: T, callback: Callable, *, depth: int | None = None,
                              **kwargs: Any) -> Any:
    """A subscription on a global topic (for the simulator, tools and tests). ``depth`` deepens the
    topic's queue for a subscriber that must see every message (a test collecting them while a node
    in the same executor blocks it for a solve), not just the latest."""
    topic = TOPICS[key]
    qos = qos_profile(topic.qos if depth is None else dataclasses.replace(topic.qos, depth=depth))
    return node.create_subscription(message_class(topic.msg_type), topic.name, callback, qos, **kwargs)
