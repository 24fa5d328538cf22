"""The node-test harness and the interface QoS in a live graph."""

from __future__ import annotations

import time

from std_msgs.msg import String

from planning_common.interfaces import T
from planning_common.ros.conversions import route_to_msg
from planning_common.ros.qos import create_port_publisher, create_port_subscription, create_topic_publisher, create_topic_subscription
from planning_common.scene import Pose2D, Route


def test_spin_until_returns_when_the_condition_holds(ros):
    node = ros.node("talker")
    publisher = node.create_publisher(String, "chatter", 10)
    heard = []
    node.create_subscription(String, "chatter", heard.append, 10)
    node.create_timer(0.01, lambda: publisher.publish(String(data="hi")))
    started = time.monotonic()
    assert ros.spin_until(lambda: len(heard) >= 3, timeout=5.0)
    assert time.monotonic() - started < 5.0
    assert heard[0].data == "hi"


def test_spin_until_gives_up_after_its_timeout(ros):
    ros.node("idle")
    started = time.monotonic()
    assert not ros.spin_until(lambda: False, timeout=0.3)
    assert time.monotonic() - started >= 0.3  # it waited its timeout (how much longer depends on the load)


def test_each_test_has_its_own_context(ros):
    assert ros.context.ok()
    assert ros.nodes == []


def test_latched_route_reaches_a_late_subscriber(ros):
    """/env/route is transient-local: a subscriber that joins after publication still gets it."""
    publisher_node = ros.node("route_source")
    create_topic_publisher(publisher_node, T.ROUTE).publish(
        route_to_msg(Route(stamp=1.0, map_id="m", lanelet_ids=(1, 2), goal=Pose2D(0.0, 0.0, 0.0))))
    ros.spin_for(0.2)
    late = ros.node("late_listener")
    got = []
    create_topic_subscription(late, T.ROUTE, got.append)
    assert ros.spin_until(lambda: got, timeout=5.0)
    assert list(got[0].lanelet_ids) == [1, 2]


def test_private_ports_are_remapped_onto_the_global_topics(ros):
    from planning_common.interfaces import ros_remap_args

    producer = ros.node("safety_fallback", cli_args=ros_remap_args("safety_fallback"))
    consumer = ros.node("trajectory_switch", cli_args=ros_remap_args("trajectory_switch"))
    publisher = create_port_publisher(producer, "safety_fallback", "~/output/trajectory")
    got = []
    create_port_subscription(consumer, "trajectory_switch", "~/input/fallback", got.append)
    assert publisher.topic_name == "/planning/fallback"
    assert ros.spin_until(lambda: publisher.get_subscription_count() == 1, timeout=5.0)
    from planning_msgs.msg import Trajectory

    publisher.publish(Trajectory(source=Trajectory.SOURCE_FALLBACK, sequence_number=3))
    assert ros.spin_until(lambda: got, timeout=5.0)
    assert got[0].sequence_number == 3
