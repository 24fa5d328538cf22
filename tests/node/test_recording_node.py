"""Recording a live graph and replaying bags onto it: contents, timing, /clock, QoS, filters, the CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from planning_common.ros.conversions import time_to_nanoseconds
from planning_common.interfaces import TOPICS, T
from planning_common.recording import BagError, BagReader, BagWriter, deserialize, write_bag
from planning_common.recording.definitions import type_description_hash
from planning_common.recording.recorder import Recorder
from planning_common.recording.replay import ReplayOptions, Replayer
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription, message_class, qos_profile
from planning_common.ros.samples import populated, same_message

T0 = 1_767_225_600_000_000_000  # 2026-01-01 in ns since the epoch
MS = 1_000_000
PROJECT_ROOT = Path(__file__).resolve().parents[2]
RECORDED = (T.EGO_STATE, T.OBJECTS, T.ROUTE, T.SELECTED, T.SWITCH_DECISION, T.SUPERVISION_STATUS)


def _sample(key: T, number: int):
    """A populated message for a topic, made distinct per ``number`` through its header stamp."""
    message = populated(message_class(TOPICS[key].msg_type))
    message.header.stamp.sec = number
    return message


def _ego_bag(path, stamps_ms, topic=T.EGO_STATE.value):
    """EgoState messages logged at ``stamps_ms`` after T0, each with header.stamp.nanosec = its offset in ms."""
    records = []
    for offset in stamps_ms:
        message = populated(message_class(TOPICS[T.EGO_STATE].msg_type))
        message.header.stamp.nanosec = offset
        records.append((topic, None, T0 + offset * MS, message))
    return write_bag(path, records)


def _replay(ros, bag_path, options: ReplayOptions, done, *, timeout=15.0, clock_listener=False):
    """Replay in a thread while the test spins its subscribers, until ``done()`` after the replay ended.

    Waits for every replayed topic (and, with ``clock_listener``, /clock) to have a subscriber first.
    """
    node = ros.node("replayer")
    with BagReader(bag_path) as bag:
        replayer = Replayer(node, bag, options)
        assert ros.spin_until(lambda: all(p.get_subscription_count() for p in replayer.publishers.values()), 5.0)
        if clock_listener:
            assert ros.spin_until(lambda: replayer.clock_publisher.get_subscription_count(), 5.0)
        ros.spin_for(0.25)  # let the subscribers discover the replayer too
        result = {}
        thread = threading.Thread(target=lambda: result.update(stats=replayer.run()))
        thread.start()
        try:
            assert ros.spin_until(lambda: not thread.is_alive(), timeout)
        finally:
            thread.join()
        assert ros.spin_until(done, 5.0), result
    return result["stats"]


def _received(node, topic, msg_type, qos, store):
    node.create_subscription(message_class(msg_type), topic,
                             lambda message, info: store.append((message, info["received_timestamp"])), qos)


# -- recording -------------------------------------------------------------------------------------

def test_recorded_messages_replay_identically(ros, tmp_path):
    """Record publishers of six planning_msgs types (discovered by default), replay into fresh subscribers."""
    source = ros.node("source")
    publishers = {key: create_topic_publisher(source, key) for key in RECORDED}
    recorder = Recorder(ros.node("recorder"), tmp_path / "bag", discovery_period_s=0.1)
    assert ros.spin_until(lambda: set(recorder.types) >= {key.value for key in RECORDED}, 5.0), recorder.types
    assert ros.spin_until(lambda: all(p.get_subscription_count() for p in publishers.values()), 5.0)
    sent = {key.value: [_sample(key, n) for n in range(3)] for key in RECORDED}
    for n in range(3):
        for key, publisher in publishers.items():
            publisher.publish(sent[key.value][n])
            ros.spin_for(0.002)  # the recorder's queue outlasts this, but keep log times distinct
    total = sum(map(len, sent.values()))
    assert ros.spin_until(lambda: recorder.message_count == total, 5.0), recorder.writer.topic_counts()
    bag_path = recorder.stop()

    with BagReader(bag_path) as bag:
        route = bag.topics[T.ROUTE.value]
        assert route.offered_qos and all(o.transient_local for o in route.offered_qos)  # the live offer, from the graph
        assert route.type_hash == type_description_hash(TOPICS[T.ROUTE].msg_type)  # the graph's hash, as installed
    for publisher in publishers.values():
        source.destroy_publisher(publisher)  # else the live latched route would reach the listener too
    listener = ros.node("listener")
    got = {key.value: [] for key in RECORDED}
    for key in RECORDED:
        # The table's reliability and durability, a deeper queue: a rate-0 replay outpaces this test's spinning.
        qos = qos_profile(TOPICS[key].qos)
        qos.depth = 20
        listener.create_subscription(message_class(TOPICS[key].msg_type), key.value, got[key.value].append, qos)
    _replay(ros, bag_path, ReplayOptions(rate=0.0), lambda: sum(map(len, got.values())) == total)
    for topic, messages in sent.items():
        assert len(got[topic]) == len(messages), topic
        assert all(same_message(a, b) for a, b in zip(messages, got[topic])), topic


def test_an_explicit_topic_outside_the_table_is_recorded_with_its_graph_type(ros, tmp_path):
    source = ros.node("chatter_source")
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    publisher = source.create_publisher(String, "/chatter", best_effort)
    recorder = Recorder(ros.node("recorder"), tmp_path / "bag", ["/chatter"], discovery_period_s=0.1)
    assert ros.spin_until(lambda: "/chatter" in recorder.types and publisher.get_subscription_count(), 5.0)
    for word in ("one", "two"):
        publisher.publish(String(data=word))
    assert ros.spin_until(lambda: recorder.message_count == 2, 5.0)
    with BagReader(recorder.stop()) as bag:
        assert bag.topics["/chatter"].msg_type == "std_msgs/msg/String"
        assert not bag.topics["/chatter"].offered_qos[0].reliable
        assert [deserialize(m).data for m in bag.messages()] == ["one", "two"]


# -- replay ------------------------------------------------------------------------------------------

def test_rate_factor_scales_the_timing(ros, tmp_path):
    bag_path = _ego_bag(tmp_path / "bag", range(0, 1001, 100))  # 11 messages over 1 s of bag time
    arrivals = []
    _received(ros.node("listener"), T.EGO_STATE.value, TOPICS[T.EGO_STATE].msg_type,
              QoSProfile(depth=100), arrivals)
    stats = _replay(ros, bag_path, ReplayOptions(rate=2.0), lambda: len(arrivals) == 11)
    span_s = (arrivals[-1][1] - arrivals[0][1]) / 1e9
    assert stats.bag_span_s == pytest.approx(1.0)
    assert span_s == pytest.approx(0.5, abs=0.08)  # twice as fast
    gaps_s = [(b[1] - a[1]) / 1e9 for a, b in zip(arrivals, arrivals[1:])]
    assert all(gap == pytest.approx(0.05, abs=0.03) for gap in gaps_s), gaps_s
    assert [m.header.stamp.nanosec for m, _ in arrivals] == list(range(0, 1001, 100))


def test_rate_zero_replays_without_sleeping_and_loses_nothing(ros, tmp_path):
    bag_path = _ego_bag(tmp_path / "bag", range(0, 4000, 20))  # 200 messages over 4 s of bag time
    arrivals = []
    _received(ros.node("listener"), T.EGO_STATE.value, TOPICS[T.EGO_STATE].msg_type, QoSProfile(depth=500), arrivals)
    stats = _replay(ros, bag_path, ReplayOptions(rate=0.0), lambda: len(arrivals) == 200)
    assert stats.wall_time_s < 1.0 and stats.unacknowledged == 0
    assert [m.header.stamp.nanosec for m, _ in arrivals] == list(range(0, 4000, 20))


def test_window_filter_and_remapping_decide_what_is_published(ros, tmp_path):
    records = [(T.EGO_STATE.value, None, T0 + ms * MS, _sample(T.EGO_STATE, ms)) for ms in range(0, 1001, 100)]
    records += [(T.OBJECTS.value, None, T0 + ms * MS, _sample(T.OBJECTS, ms)) for ms in range(50, 1001, 100)]
    bag_path = write_bag(tmp_path / "bag", sorted(records, key=lambda record: record[2]))
    listener = ros.node("listener")
    remapped, original, objects = [], [], []
    listener.create_subscription(message_class(TOPICS[T.EGO_STATE].msg_type), "/replayed/ego_state",
                                 remapped.append, QoSProfile(depth=50))
    create_topic_subscription(listener, T.EGO_STATE, original.append)
    create_topic_subscription(listener, T.OBJECTS, objects.append)
    options = ReplayOptions(rate=4.0, start_offset_s=0.3, end_offset_s=0.7, topics=(T.EGO_STATE.value,),
                            remap={T.EGO_STATE.value: "/replayed/ego_state"})
    stats = _replay(ros, bag_path, options, lambda: len(remapped) == 5)
    ros.spin_for(0.2)  # anything wrongly published elsewhere would arrive by now
    assert [m.header.stamp.sec for m in remapped] == [300, 400, 500, 600, 700]
    assert original == [] and objects == []
    assert stats.per_topic == {"/replayed/ego_state": 5}


def test_clock_follows_the_bag_log_time_and_replaces_a_recorded_clock(ros, tmp_path):
    recorded_clock = Clock()
    recorded_clock.clock.sec = 42  # a stale simulation clock that must not be replayed
    records = [(T.EGO_STATE.value, None, T0 + ms * MS, _sample(T.EGO_STATE, ms)) for ms in (0, 100, 200)]
    records.insert(1, (T.CLOCK.value, None, T0 + 50 * MS, recorded_clock))
    bag_path = write_bag(tmp_path / "bag", records)
    listener = ros.node("listener")
    clocks, egos = [], []
    listener.create_subscription(Clock, T.CLOCK.value, clocks.append, QoSProfile(depth=1000))
    create_topic_subscription(listener, T.EGO_STATE, egos.append)
    stamp = lambda c: time_to_nanoseconds(c.clock)  # noqa: E731
    _replay(ros, bag_path, ReplayOptions(rate=1.0, clock_interval_s=0.01),
            lambda: len(egos) == 3 and clocks and stamp(clocks[-1]) == T0 + 200 * MS, clock_listener=True)
    stamps = [stamp(c) for c in clocks]
    assert 42 not in [c.clock.sec for c in clocks]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # strictly advancing
    assert stamps[0] == T0 and stamps[-1] == T0 + 200 * MS  # from the first to the last message's log time
    assert len(stamps) >= 10  # advanced while waiting (every ~10 ms over 200 ms), not only at messages
    # while waiting for the message at 100 ms, the clock approached but did not reach it before it was sent
    assert T0 + 100 * MS - 1 in stamps or any(T0 < t < T0 + 100 * MS for t in stamps)


def test_latched_topics_are_republished_transient_local(ros, tmp_path):
    route = populated(message_class(TOPICS[T.ROUTE].msg_type))
    bag_path = write_bag(tmp_path / "bag", [(T.ROUTE.value, None, T0, route)])
    node = ros.node("replayer")
    with BagReader(bag_path) as bag:
        replayer = Replayer(node, bag, ReplayOptions(rate=0.0, publish_clock=False))
        assert replayer.publishers[T.ROUTE.value].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        replayer.run()
    late = ros.node("late_listener")  # subscribes only after the replay finished
    got = []
    create_topic_subscription(late, T.ROUTE, got.append)
    assert ros.spin_until(lambda: got, 5.0)
    assert same_message(got[0], route)


@pytest.mark.timeout(20)
def test_replay_names_a_type_it_cannot_publish(ros, tmp_path):
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/widget", "acme_msgs/msg/Widget", definition="int32 size\n")
        writer.write("/widget", b"\x00\x01\x00\x00\x07\x00\x00\x00", T0)
        writer.write(T.EGO_STATE.value, _sample(T.EGO_STATE, 1), T0 + MS)
    node = ros.node("replayer")
    with BagReader(tmp_path / "bag") as bag:
        with pytest.raises(BagError, match=r"cannot publish /widget \(message type acme_msgs/msg/Widget is not available"):
            Replayer(node, bag)
        assert Replayer(node, bag, ReplayOptions(topics=(T.EGO_STATE.value,))).publishers.keys() == {T.EGO_STATE.value}
        with pytest.raises(ValueError, match="no topic /nowhere"):
            Replayer(node, bag, ReplayOptions(topics=("/nowhere",)))


# -- the command line in its own process ---------------------------------------------------------------

def _hplan(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hplan_cli.main", *args], cwd=PROJECT_ROOT, env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGTERM, None], ids=["SIGINT", "SIGTERM", "duration"])
def test_hplan_record_always_leaves_a_complete_bag(ros, tmp_path, stop):
    source = ros.node("source")
    publisher = create_topic_publisher(source, T.EGO_STATE)
    source.create_timer(0.02, lambda: publisher.publish(_sample(T.EGO_STATE, 1)))
    args = ["record", str(tmp_path / "bag"), "--topic", T.EGO_STATE.value]
    # --duration counts from the recorder's start, not from its match with the source: after other
    # tests' processes left the domain, discovery took over 1.5 s here, and the recorder came and went
    # unseen. 5 s leaves room for that; the bag must still hold at least 10 samples.
    process = _hplan(*args, *(["--duration", "5"] if stop is None else []))
    try:
        assert ros.spin_until(lambda: publisher.get_subscription_count() > 0 or process.poll() is not None,
                              20.0), "hplan record did not subscribe"
        # 1.5 s at 50 Hz: the first samples after the match can be lost while the recorder's reader comes up
        # (0.5 s left 8 recorded once, on a loaded machine)
        ros.spin_for(1.5)
        if stop is not None:
            process.send_signal(stop)
        assert ros.spin_until(lambda: process.poll() is not None, 20.0)
    finally:
        if process.poll() is None:
            process.kill()
        output = process.stdout.read()
    assert process.returncode == 0, output
    assert "wrote" in output and "recording /env/ego_state (planning_msgs/msg/EgoState)" in output
    [mcap_file] = (tmp_path / "bag").glob("*.mcap")
    with open(mcap_file, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics.message_count >= 10
    with BagReader(tmp_path / "bag") as bag:
        assert bag.message_count == summary.statistics.message_count
        assert all(same_message(deserialize(m), _sample(T.EGO_STATE, 1)) for m in bag.messages())


@pytest.mark.timeout(60)
def test_hplan_replay_publishes_a_bag(ros, tmp_path):
    bag_path = _ego_bag(tmp_path / "bag", range(0, 200, 20))
    got = []
    create_topic_subscription(ros.node("listener"), T.EGO_STATE, got.append)
    # Discovery can take longer than the default 2 s --wait after other tests' processes left the domain.
    process = _hplan("replay", str(bag_path), "--rate", "0", "--wait", "20")
    try:
        assert ros.spin_until(lambda: process.poll() is not None and len(got) == 10, 40.0)
    finally:
        if process.poll() is None:
            process.kill()
        output = process.stdout.read()
    assert process.returncode == 0, output
    assert "replayed 10 messages on 1 topic in" in output
    assert [m.header.stamp.nanosec for m in got] == list(range(0, 200, 20))


def test_hplan_replay_rejects_a_topic_the_bag_lacks(tmp_path, capsys):
    from hplan_cli.main import main

    bag_path = _ego_bag(tmp_path / "bag", [0, 20])
    assert main(["replay", str(bag_path), "--topic", "/nowhere", "--wait", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no topic /nowhere" in err and "it has /env/ego_state" in err


@pytest.mark.timeout(60)
def test_hplan_record_logs_the_frames_on_the_vehicle_bus(ros, tmp_path):
    """--can-interface: every frame another process sends on the bus lands in OUTPUT_DIR/can.log, in
    order, with its id and data (the container test's proof that frames crossed between containers)."""
    import can

    from planning_common.vehicle_interface.transport import open_bus

    source = ros.node("source")
    publisher = create_topic_publisher(source, T.EGO_STATE)
    source.create_timer(0.05, lambda: publisher.publish(_sample(T.EGO_STATE, 1)))
    process = _hplan("record", str(tmp_path / "bag"), "--topic", T.EGO_STATE.value, "--can-interface", "udp_multicast")
    bus = open_bus("udp_multicast")
    sent = [can.Message(arbitration_id=0x100 + i % 3, data=bytes([i, 255 - i, 7]), is_extended_id=False)
            for i in range(30)]
    try:
        assert ros.spin_until(lambda: publisher.get_subscription_count() > 0 or process.poll() is not None,
                              20.0), "hplan record did not subscribe"
        ros.spin_for(0.5)  # its bus was opened before its subscriptions
        for message in sent:
            bus.send(message)
            ros.spin_for(0.01)
        ros.spin_for(0.5)
        process.send_signal(signal.SIGINT)
        assert ros.spin_until(lambda: process.poll() is not None, 20.0)
    finally:
        bus.shutdown()
        if process.poll() is None:
            process.kill()
        output = process.stdout.read()
    assert process.returncode == 0, output
    logged = [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(tmp_path / "bag" / "can.log"))]
    assert logged == [(m.arbitration_id, bytes(m.data)) for m in sent]
    assert f"{len(sent)} CAN frames to" in output


def test_hplan_record_refuses_a_can_channel_without_an_interface(tmp_path):
    process = _hplan("record", str(tmp_path / "bag"), "--can-channel", "can0")
    output, _ = process.communicate(timeout=30)
    assert process.returncode != 0 and "--can-channel needs --can-interface" in output
