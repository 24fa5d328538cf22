"""planning_common.ros.lockstep in-process: the order within a step, and inputs taken before a cycle.

Two nodes on simulated time with 0.1 s timers, both due at the same times; the test plays the
simulator (it publishes /clock and never advances it before both answered). ``downstream`` names
``upstream`` in ``lockstep_after`` and is created first, so the executor would run its timer first."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from planning_msgs.msg import StepAck
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Header

from planning_common.interfaces import T
from planning_common.ros.conversions import ego_state_to_msg, seconds_to_time
from planning_common.ros.lockstep import NEVER_SECONDS, LockstepAnnouncer, declare_lockstep
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription
from planning_common.scene import EgoState, Pose2D

PERIOD = 0.1


class Participant:
    """A lock-step node whose cycle logs (name, sim time) and the latest ego stamp it has seen."""

    def __init__(self, ros, name: str, log: list, after: tuple[str, ...] = ()) -> None:
        overrides = [Parameter("use_sim_time", value=True), Parameter("lockstep", value=True)]
        if after:
            overrides.append(Parameter("lockstep_after", value=list(after)))
        self.node = ros.node(name, parameter_overrides=overrides)
        self.name, self.log, self.ego_stamp = name, log, None
        create_topic_subscription(self.node, T.EGO_STATE, self._on_ego)
        settings = declare_lockstep(self.node)
        self.timer = self.node.create_timer(PERIOD, self.cycle)
        self.lockstep = LockstepAnnouncer(self.node, self.timer, settings.after)

    def _on_ego(self, msg) -> None:
        self.ego_stamp = round(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, 3)

    def cycle(self) -> None:
        self.log.append((self.name, round(self.node.get_clock().now().nanoseconds * 1e-9, 3), self.ego_stamp))
        self.lockstep.cycle_done()


def _simulator(ros):
    node = ros.node("test_simulator")
    return node, create_topic_publisher(node, T.CLOCK), create_topic_publisher(node, T.STEP_ACK)


def test_a_node_runs_its_cycle_after_the_nodes_it_is_ordered_after(ros):
    log: list = []
    downstream = Participant(ros, "downstream", log, after=("/upstream",))
    Participant(ros, "upstream", log)
    _, clock, _ = _simulator(ros)
    assert ros.spin_until(lambda: len(downstream.lockstep._predecessors) == 1, timeout=5.0)  # noqa: SLF001
    for k in range(1, 6):
        t = round(k * PERIOD, 3)
        clock.publish(Clock(clock=seconds_to_time(t)))
        assert ros.spin_until(lambda: sum(1 for _, at, _ in log if at == t) == 2, timeout=5.0), log
    for k in range(1, 6):
        t = round(k * PERIOD, 3)
        assert [name for name, at, _ in log if at == t] == ["upstream", "downstream"], log


def test_a_predecessor_not_heard_of_yet_is_waited_for_and_one_answered_for_as_dead_is_not(ros):
    """The simulator starts once every participant has announced itself to it; a node that has not yet heard
    of its predecessor (discovery is per node, and the behaviour planner starts slowly) must not cycle
    without it: its outputs may not reach the node yet either."""
    log: list = []
    downstream = Participant(ros, "downstream", log, after=("/upstream",))
    _, clock, acks = _simulator(ros)
    clock.publish(Clock(clock=seconds_to_time(PERIOD)))
    ros.spin_for(0.3)
    assert log == [], "the cycle at 0.1 s ran before the node had heard of its predecessor"
    assert downstream.lockstep.unheard() == ("/upstream",)
    # Its first announcement (due at 0.2 s) releases the cycle at 0.1 s, which it is not due for.
    acks.publish(StepAck(header=Header(stamp=seconds_to_time(0.0)), node_name="/upstream",
                         next_due=seconds_to_time(2 * PERIOD)))
    assert ros.spin_until(lambda: len(log) == 1, timeout=5.0)
    assert downstream.lockstep.unheard() == ()
    # Due at 0.2 s, then dead: the simulator's answer for it ("next cycle never") releases the cycle.
    clock.publish(Clock(clock=seconds_to_time(2 * PERIOD)))
    ros.spin_for(0.3)
    assert len(log) == 1, "the cycle at 0.2 s ran before its due predecessor answered"
    acks.publish(StepAck(header=Header(stamp=seconds_to_time(2 * PERIOD)), node_name="/upstream",
                         next_due=Time(sec=NEVER_SECONDS)))
    assert ros.spin_until(lambda: len(log) == 2, timeout=5.0)
    clock.publish(Clock(clock=seconds_to_time(3 * PERIOD)))
    assert ros.spin_until(lambda: len(log) == 3, timeout=5.0), "a dead predecessor is waited for"


def test_a_node_says_whom_it_still_waits_for(ros, monkeypatch):
    """A name in ``lockstep_after`` that never answers stalls the node; its log says whom it waits for."""
    import planning_common.ros.lockstep as lockstep

    monkeypatch.setattr(lockstep, "UNHEARD_WARNING_AFTER", 0.2)
    warnings: list[str] = []
    downstream = Participant(ros, "downstream", [], after=("/nobody",))
    monkeypatch.setattr(downstream.lockstep._node, "get_logger",  # noqa: SLF001
                        lambda: type("Logger", (), {"warn": staticmethod(warnings.append)})())
    assert ros.spin_until(lambda: warnings, timeout=5.0)
    assert "/nobody" in warnings[0] and "lockstep_after" in warnings[0]
    ros.spin_for(0.5)
    assert len(warnings) == 1, "said once"


def test_a_cycle_sees_the_input_that_arrived_with_its_clock_tick(ros):
    """The data of step t is published before /clock(t); the cycle at t must see it even when the executor
    would take the timer first."""
    log: list = []
    Participant(ros, "solo", log)
    sim, clock, _ = _simulator(ros)
    ego = create_topic_publisher(sim, T.EGO_STATE)
    ros.spin_for(0.2)
    for k in range(1, 6):
        t = round(k * PERIOD, 3)
        ego.publish(ego_state_to_msg(EgoState(t, Pose2D(0.0, 0.0, 0.0), 1.0, 0.0, 0.0, 0.0)))
        clock.publish(Clock(clock=seconds_to_time(t)))
        assert ros.spin_until(lambda: len(log) == k, timeout=5.0)
    assert [(at, seen) for _, at, seen in log] == [(round(k * PERIOD, 3), round(k * PERIOD, 3)) for k in range(1, 6)]


def test_before_its_first_cycle_a_node_announces_itself_again_whenever_its_matches_change(ros):
    """The simulator starts only when every endpoint has matched everyone it talks to, and only the node
    sees its own side of a match: so its announcement carries its match counts, again while they change,
    with the same deadline, until its first cycle (CI: a fallback plan written before its publisher had
    matched the switch never reached the switch)."""
    node = ros.node("announcing", parameter_overrides=[Parameter("use_sim_time", value=True)])
    create_topic_publisher(node, T.FALLBACK)
    create_topic_subscription(node, T.EGO_STATE, lambda _: None)
    announcer = LockstepAnnouncer(node, node.create_timer(PERIOD, lambda: announcer.cycle_done()))
    listener = ros.node("listener")
    acks: list = []
    create_topic_subscription(listener, T.STEP_ACK, acks.append)
    assert ros.spin_until(lambda: acks, timeout=5.0)
    first = acks[0]
    # (simulated time: the time source's /clock is an input too)
    assert list(first.input_topics) == [T.CLOCK.value, T.EGO_STATE.value]
    assert list(first.output_topics) == [T.FALLBACK.value]
    assert (list(first.input_matched), list(first.output_matched)) == ([0, 0], [0])

    reader = ros.node("reader")
    create_topic_subscription(reader, T.FALLBACK, lambda _: None)
    clock = create_topic_publisher(reader, T.CLOCK)
    create_topic_publisher(reader, T.EGO_STATE)
    assert ros.spin_until(lambda: list(acks[-1].input_matched) == [1, 1] and list(acks[-1].output_matched) == [1],
                          timeout=5.0), [(list(a.input_matched), list(a.output_matched)) for a in acks]
    assert {(a.header.stamp.sec, a.header.stamp.nanosec, a.next_due.sec, a.next_due.nanosec) for a in acks} == \
        {(first.header.stamp.sec, first.header.stamp.nanosec, first.next_due.sec, first.next_due.nanosec)}

    clock.publish(Clock(clock=seconds_to_time(PERIOD)))
    assert ros.spin_until(lambda: acks[-1].header.stamp == seconds_to_time(PERIOD), timeout=5.0)
    announced = len(acks)
    second_reader = ros.node("second_reader")
    create_topic_subscription(second_reader, T.FALLBACK, lambda _: None)
    ros.spin_for(0.5)
    assert len(acks) == announced, "announced again after the first cycle"
    assert announcer.matched_counts() == ([1, 1], [2])  # the counts did move: only the announcing stopped
