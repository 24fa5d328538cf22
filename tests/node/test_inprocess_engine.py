"""The in-process engine's message exchange (planning_sim.inprocess): endpoints match as DDS matches them
(reliability and durability; rcl itself refuses two types on one topic),
messages cross serialized (float32 fields round as on DDS), transient-local history reaches a later
subscription, and an exception in a stack node's callback ends that node only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float32, String

from planning_sim.inprocess import InProcessEngine

RELIABLE = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
BEST_EFFORT = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
LATCHED = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_a_message_reaches_every_matching_subscription_at_once_and_serialized(ros):
    engine = InProcessEngine(ros.context)
    sender, receiver = engine.create_node("sender"), engine.create_node("receiver")
    got = {"reliable": [], "best_effort": [], "other_topic": [], "raw": []}
    receiver.create_subscription(Float32, "/value", got["reliable"].append, RELIABLE)
    receiver.create_subscription(Float32, "/value", got["best_effort"].append, BEST_EFFORT)
    receiver.create_subscription(Float32, "/other", got["other_topic"].append, RELIABLE)
    receiver.create_subscription(Float32, "/value", got["raw"].append, RELIABLE, raw=True)
    publisher = sender.create_publisher(Float32, "/value", RELIABLE)
    publisher.publish(Float32(data=0.1))
    assert [m.data for m in got["reliable"]] == [m.data for m in got["best_effort"]] == [float(np.float32(0.1))]
    assert got["reliable"][0].data != 0.1  # float32 on the wire, as DDS delivers it: 0.10000000149...
    assert got["other_topic"] == [] and isinstance(got["raw"][0], bytes)
    assert engine.published["/value"] == 1


def test_a_best_effort_offer_does_not_reach_a_reliable_request(ros):
    engine = InProcessEngine(ros.context)
    node = engine.create_node("node")
    reliable, best_effort = [], []
    node.create_subscription(Float32, "/value", reliable.append, RELIABLE)
    node.create_subscription(Float32, "/value", best_effort.append, BEST_EFFORT)
    node.create_publisher(Float32, "/value", BEST_EFFORT).publish(Float32(data=1.0))
    assert reliable == [] and [m.data for m in best_effort] == [1.0]


def test_a_late_transient_local_subscription_gets_the_kept_history_before_the_next_step(ros):
    engine = InProcessEngine(ros.context)
    node = engine.create_node("node")
    publisher = node.create_publisher(String, "/latched", LATCHED)
    for text in ("first", "second", "third"):
        publisher.publish(String(data=text))
    late_latched, late_volatile = [], []
    node.create_subscription(String, "/latched", late_latched.append, LATCHED)
    node.create_subscription(String, "/latched", late_volatile.append, RELIABLE)
    assert late_latched == []  # delivered with the step, as DDS delivers on matching, not inside creation
    engine.deliver_history()
    assert [m.data for m in late_latched] == ["second", "third"]  # the offer's depth
    assert late_volatile == []
    engine.deliver_history()
    assert len(late_latched) == 2  # once


def test_an_exception_in_a_stack_nodes_callback_ends_that_node_only(ros):
    engine = InProcessEngine(ros.context)
    stack_node = engine.create_node("stack_node", contain_failures=True)
    other = engine.create_node("other", contain_failures=True)
    seen = []

    def fail(message):
        raise RuntimeError("broken callback")

    stack_node.create_subscription(String, "/topic", fail, RELIABLE)
    other.create_subscription(String, "/topic", seen.append, RELIABLE)
    publisher = engine.create_node("simulator").create_publisher(String, "/topic", RELIABLE)
    publisher.publish(String(data="a"))
    publisher.publish(String(data="b"))
    assert stack_node.ended == 1 and other.ended is None
    assert [m.data for m in seen] == ["a", "b"]  # the others go on; the ended node receives nothing more


def test_a_stack_with_an_events_folder_starts_its_switch_writing_event_bags_there(ros, tmp_path):
    from planning_sim.inprocess import InProcessStack
    from planning_sim.scenario import load_shipped_scenario
    from planning_sim.stacks import stack, with_events_folder
    from planning_sim.suite import run_suite

    selected = with_events_folder(stack("fallback"), tmp_path / "events")
    running = InProcessStack(selected, InProcessEngine(ros.context), scenario=load_shipped_scenario("stopped_vehicle"))
    try:
        switch = next(m.adapter for m in running.members if m.launch.name == "trajectory_switch")
        assert switch.params.events.folder == str(tmp_path / "events")
        others = [m.launch.parameters for m in running.members if m.launch.name != "trajectory_switch"]
        assert all(("events.folder", str(tmp_path / "events")) not in p for p in others)
    finally:
        running.close()
    with pytest.raises(ValueError, match="no trajectory_switch"):  # refused before the first drive
        run_suite([stack("reference-driver")], scenarios=["stopped_vehicle"], events=tmp_path / "x")
    with pytest.raises(ValueError, match="no behavior_planner"):
        run_suite([stack("fallback")], scenarios=["stopped_vehicle"], model=tmp_path / "model")


def test_a_stack_given_a_model_starts_its_planner_on_that_model(ros, tmp_path):
    import shutil

    from behavior_planner_node.core import SHIPPED_MODEL
    from planning_sim.inprocess import InProcessStack
    from planning_sim.scenario import load_shipped_scenario
    from planning_sim.stacks import stack, with_model

    copy = tmp_path / "candidate"
    shutil.copytree(SHIPPED_MODEL, copy)
    running = InProcessStack(with_model(stack("hybrid"), copy), InProcessEngine(ros.context),
                             scenario=load_shipped_scenario("stopped_vehicle"))
    try:
        planner = next(m.adapter for m in running.members if m.launch.name == "behavior_planner")
        assert Path(planner.planner.backend.info.path).parent == copy
    finally:
        running.close()
