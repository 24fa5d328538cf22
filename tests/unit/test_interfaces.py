"""The interface table: one QoS per topic, consistent wiring, remapping rules."""

from __future__ import annotations

import collections

import pytest

from planning_common.interfaces import LATCHED, NODE_PORTS, TOPICS, Durability, QosSpec, T, port, remappings, ros_remap_args


def test_every_topic_has_exactly_one_qos_profile():
    by_name = collections.defaultdict(set)
    for topic in TOPICS.values():
        assert isinstance(topic.qos, QosSpec)
        assert topic.qos.depth >= 1
        by_name[topic.name].add(topic.qos)
    assert all(len(profiles) == 1 for profiles in by_name.values())
    assert len(by_name) == len(TOPICS), "a topic name is listed twice"


def test_table_covers_every_key_with_its_own_name():
    assert set(TOPICS) == set(T)
    assert all(TOPICS[key].name == key.value for key in T)


def test_required_topics_and_rates():
    expected_rates = {T.EGO_STATE: 50.0, T.OBJECTS: 10.0, T.TRAFFIC_LIGHTS: 10.0}
    for key, rate in expected_rates.items():
        assert TOPICS[key].rate_hz == rate
    for name in ("/planning/reference", "/planning/supervised", "/planning/supervision_status", "/planning/fallback",
                 "/planning/selected", "/planning/switch_decision", "/control/actuator_command", "/diagnostics"):
        assert any(t.name == name for t in TOPICS.values()), name


def test_only_route_and_lockstep_acks_are_latched():
    latched = [t.name for t in TOPICS.values() if t.qos.durability is Durability.TRANSIENT_LOCAL]
    assert latched == ["/env/route", "/sim/step_ack"]
    assert TOPICS[T.ROUTE].qos == LATCHED


def test_ports_are_private_and_typed_like_their_topic():
    for node, ports in NODE_PORTS.items():
        names = [p.name for p in ports]
        assert len(names) == len(set(names)), node
        for p in ports:
            assert p.name.startswith(("~/input/", "~/output/")), (node, p.name)
            assert p.topic in TOPICS


def test_each_planning_topic_has_exactly_one_producer():
    producers = collections.Counter(p.topic for ports in NODE_PORTS.values() for p in ports if not p.is_input)
    assert all(count == 1 for count in producers.values()), producers
    # the controller follows what the switch selects
    assert port("trajectory_switch", "~/output/trajectory").topic is port("ackermann_controller", "~/input/trajectory").topic


def test_remapping_rules():
    assert "~/input/ego_state:=/env/ego_state" in remappings("safety_fallback")
    assert "~/output/trajectory:=/planning/fallback" in remappings("safety_fallback")
    args = ros_remap_args("ackermann_controller")
    assert args[0] == "--ros-args" and args[1::2][1:] == ["-r"] * (len(args[1::2]) - 1)
    with pytest.raises(KeyError, match="no port"):
        port("safety_fallback", "~/input/reference")
