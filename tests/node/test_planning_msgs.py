"""planning_msgs in the real ROS 2 environment: import, construct, serialize, and cross processes over Fast DDS."""

from __future__ import annotations

import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from planning_common.ros.echo_peer import ECHO_PREFIX, ECHO_QOS, echo_matched
from planning_common.ros.samples import PLANNING_MSG_TYPES, planning_message_classes, populated, same_message

CLASSES = planning_message_classes()


def test_every_msg_file_is_a_generated_type():
    from pathlib import Path

    msg_dir = Path(__file__).resolve().parents[2] / "planning_msgs" / "msg"
    assert sorted(p.stem for p in msg_dir.glob("*.msg")) == sorted(PLANNING_MSG_TYPES)


@pytest.mark.parametrize("name", PLANNING_MSG_TYPES)
@pytest.mark.parametrize("extreme", [False, True], ids=["ordinary", "nan-and-extremes"])
def test_round_trip_through_rclpy_serialization(name, extreme):
    cls = CLASSES[name]
    original = populated(cls, extreme=extreme)
    back = deserialize_message(serialize_message(original), cls)
    assert same_message(back, original)
    assert not same_message(back, cls()) or not cls.get_fields_and_field_types()


def test_same_message_sees_a_changed_float_bit():
    a = populated(CLASSES["Trajectory"], extreme=True)
    b = populated(CLASSES["Trajectory"], extreme=True)
    assert same_message(a, b)
    b.points[0].x = -b.points[0].x if not math.isnan(b.points[0].x) else 0.0
    assert not same_message(a, b)


def test_constants_match_the_core_enums():
    from planning_common.scene import LightState, ObjectClass
    from planning_common.trajectory import TrajectorySource

    pm = CLASSES
    for source in TrajectorySource:
        assert getattr(pm["Trajectory"], f"SOURCE_{source.name}") == source.value
    for state in LightState:
        assert getattr(pm["TrafficLightState"], state.name) == state.value
    for object_class in ObjectClass:
        assert getattr(pm["Object"], f"CLASS_{object_class.name}") == object_class.value


def test_every_type_crosses_to_another_process_intact(ros, ros_process):
    """Each type goes to a second process (its own DDS participant) and comes back unchanged."""
    topics = {name: f"/hplan_test/{name}" for name in PLANNING_MSG_TYPES}
    peer = ros_process("planning_common.ros.echo_peer", *(f"{topics[n]}=planning_msgs/msg/{n}" for n in topics))
    node = ros.node("sender")
    received = {name: [] for name in topics}
    publishers, subscriptions = {}, {}
    for name, topic in topics.items():
        publishers[name] = node.create_publisher(CLASSES[name], topic, ECHO_QOS)
        subscriptions[name] = node.create_subscription(CLASSES[name], ECHO_PREFIX + topic, received[name].append,
                                                       ECHO_QOS)
    assert ros.spin_until(lambda: echo_matched(publishers.values(), subscriptions.values()), timeout=30.0), \
        "peer never matched"
    sent = {name: [populated(CLASSES[name]), populated(CLASSES[name], extreme=True)] for name in topics}
    for name, messages in sent.items():
        for message in messages:
            publishers[name].publish(message)
    assert ros.spin_until(lambda: all(len(received[n]) == 2 for n in topics), timeout=20.0), \
        {n: len(v) for n, v in received.items()}
    assert peer.alive()
    for name in topics:
        assert all(map(same_message, received[name], sent[name])), name
