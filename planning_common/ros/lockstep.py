"""Node side of the lock-step simulation protocol.

In lock-step, the simulator advances ``/clock`` past a node's next timer
deadline only after the node has answered for it. A node answers with a
``planning_msgs/StepAck`` on ``/sim/step_ack`` at the end of each timer cycle:
"I completed the cycle at ``stamp``; my next cycle is due at ``next_due``".
The announcement is latched (transient-local), so the simulator learns every
node's first deadline even when it starts after the node.

Nodes create one :class:`LockstepAnnouncer` for their cycle timer (only when
their ``lockstep`` parameter is true), after their subscriptions -- the
announcement lists them, and the simulator starts only once its publishers
have matched every listed input, so no first message is lost to discovery --
and call :meth:`cycle_done` as the last thing in the timer callback, also on
cycles that publish nothing, since "nothing to publish" is an answer too.

**Order within a step.** Nodes due at the same simulated time would otherwise race for each
other's output: whether the switch at t sees the fallback's plan of t or of t - 0.1 would depend
on the scheduler. A node therefore names its predecessors (``lockstep_after``, the nodes before it
in the stack: fallback, then supervision, then switch, then controller). Its cycle at t runs only
once every predecessor due at t has answered for t (its StepAck, published after its outputs, has
arrived); one not due at t is not waited for. A predecessor's outputs reach the node before its
answer does (written first, by one process, through one transport), and the executor takes a node's
input callbacks before its answer subscription's, so the cycle sees them. The simulator answers for
a predecessor whose process exited (next deadline: never), so nobody waits for a dead node.

**A predecessor not heard of yet is waited for.** The simulator starts once every participant has
announced itself *to it*; each node discovers the others on its own schedule, and a slow starter
(the behaviour planner loading its model) may be known to the simulator before the nodes after it
know it. A node that ran its first cycles without waiting for such a predecessor -- or before its
subscriptions had matched that predecessor's outputs -- drove differently from the run before
(seen once in CI: the hybrid stack's DDS run against the in-process one). So a cycle waits until
every predecessor has answered at least once. Every predecessor answers in a lock-step run, or the
simulator answers for it when its process exited; one that never does (a name in ``lockstep_after``
that is not part of the run) stalls the node, which says so in its log (``UNHEARD_WARNING_AFTER``).

**Wired before the start.** Hearing a predecessor proves only that this node discovered it, not
that the predecessor's publishers matched this node's subscriptions: DDS makes each side of a match
on its own, and a reliable, volatile sample written before its writer matched a reader never reaches
that reader (seen in CI: the switch's first cycle had no fallback plan). So the announcement carries
the node's wiring -- its input and output topics with the publishers and subscriptions each has
matched -- and until its first cycle the node announces itself again whenever a count changes
(``REWIRING_CHECK_PERIOD``). The simulator, which knows every participant's topics, starts only once
every endpoint has matched everyone it talks to (``planning_sim.lockstep.LockstepBook.unmatched``).

**Inputs first.** The simulator publishes a step's data before its ``/clock``, but the executor
runs a due timer before the subscriptions of the same wait: when the clock's tick and the data
land in two waits, a cycle would run on the step before's data (seen under load: the first
command differed between two runs). So before each cycle the announcer takes whatever waits in
the node's input subscriptions and hands it to their callbacks: the cycle sees everything
delivered so far, whatever the executor's order.
"""

from __future__ import annotations

from dataclasses import dataclass

from planning_msgs.msg import StepAck
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from planning_common.interfaces import T
from planning_common.ros.conversions import time_to_nanoseconds
from planning_common.ros.qos import create_topic_publisher, create_topic_subscription


#: s of wall time a cycle waits for a predecessor never heard of before the node logs whom it waits for.
UNHEARD_WARNING_AFTER = 5.0

#: s of wall time between two looks at the node's match counts before its first cycle.
REWIRING_CHECK_PERIOD = 0.02

#: Topics that are not the node's inputs or outputs: the lock-step answers themselves and ROS's own.
NOT_WIRING = frozenset({T.STEP_ACK.value, "/parameter_events", "/rosout"})

#: A deadline that never comes (the largest whole second a ROS time holds): the simulator's answer for a
#: participant whose process exited.
NEVER_SECONDS = 2**31 - 1


@dataclass(frozen=True)
class LockstepSettings:
    enabled: bool  # answer the simulator's lock-step protocol
    after: tuple[str, ...]  # fully qualified names of the nodes whose cycle at t runs before this one's


def declare_lockstep(node: Node) -> LockstepSettings:
    """Declare ``lockstep`` (bool) and ``lockstep_after`` (string array of node names)."""
    enabled = bool(node.declare_parameter("lockstep", False).value)
    after = node.declare_parameter("lockstep_after", Parameter.Type.STRING_ARRAY).value or []
    return LockstepSettings(enabled, tuple(str(name) for name in after))


class LockstepAnnouncer:
    """Answers for each cycle of ``timer``; with ``after``, runs a cycle only once those nodes have answered
    for the same time (the timer's callback is wrapped for that)."""

    def __init__(self, node: Node, timer: Timer, after: tuple[str, ...] = ()) -> None:
        self._node = node
        self._timer = timer
        self._publisher = create_topic_publisher(node, T.STEP_ACK)
        self._input_endpoints = [s for s in node.subscriptions if s.topic_name not in NOT_WIRING]
        self._input_topics = sorted({subscription.topic_name for subscription in self._input_endpoints})
        # Its outputs: the publishers it created before its announcer (the node adapters create them first).
        self._output_endpoints = [p for p in node.publishers if p.topic_name not in NOT_WIRING]
        self._output_topics = sorted({publisher.topic_name for publisher in self._output_endpoints})
        # The node's own inputs (not the time source's /clock: the simulator does not advance it before every
        # answer is in, and the clock is the time source's business).
        self._inputs = [s for s in node.subscriptions if s.topic_name != T.CLOCK.value]
        # predecessor -> (completed ns, next due ns) from its latest answer; absent: never announced
        self._predecessors: dict[str, tuple[int, int]] = {}
        self._after = tuple(name for name in after if name != node.get_fully_qualified_name())
        self._pending = False
        self._cycle = timer.callback
        timer.callback = self._on_timer
        self._unheard_timer: Timer | None = None
        if self._after:
            # Created after the node's input subscriptions: the executor takes those first.
            create_topic_subscription(node, T.STEP_ACK, self._on_ack, depth=50)
            # On wall time: a node stalled for a predecessor sees no simulated time pass.
            self._unheard_timer = node.create_timer(UNHEARD_WARNING_AFTER, self._warn_if_unheard,
                                                    clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._before_start = True  # no cycle has run yet
        self._announced: StepAck | None = None  # the latest announcement, until the first cycle runs
        self._rewiring_timer: Timer | None = None
        self.cycle_done()  # announces the first deadline before any cycle ran
        self._rewiring_timer = node.create_timer(
            REWIRING_CHECK_PERIOD, self._announce_if_rewired, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _now_ns(self) -> int:
        return self._node.get_clock().now().nanoseconds

    def unheard(self) -> tuple[str, ...]:
        """Predecessors that have not answered yet, not even with their first announcement."""
        return tuple(name for name in self._after if name not in self._predecessors)

    def predecessors_done(self, now_ns: int) -> bool:
        """Whether every predecessor has been heard of and each one due at ``now_ns`` has answered for it."""
        for name in self._after:
            state = self._predecessors.get(name)
            if state is None:
                return False  # not heard of yet: its outputs may not reach this node yet either
            completed, next_due = state
            if completed < now_ns and next_due <= now_ns:
                return False
        return True

    def _on_timer(self) -> None:
        if self.predecessors_done(self._now_ns()):
            self._pending = False
            self._run_cycle()
        else:
            self._pending = True

    def _warn_if_unheard(self) -> None:
        """Once, UNHEARD_WARNING_AFTER s after start: whom the node still waits for, if anyone."""
        self._cancel_unheard_timer()
        if self.unheard():
            self._node.get_logger().warn(
                f"lock-step: waiting {UNHEARD_WARNING_AFTER:.0f} s for the first answer of "
                f"{', '.join(self.unheard())}; no cycle runs before it (does lockstep_after name a node "
                f"that is not part of this run?)")

    def _cancel_unheard_timer(self) -> None:
        if self._unheard_timer is not None:
            self._unheard_timer.cancel()  # (not destroyed: this may run inside its own callback)
            self._unheard_timer = None

    def _run_cycle(self) -> None:
        if self._before_start:  # the run has started: the wiring was complete
            self._before_start = False
            self._announced = None
            if self._rewiring_timer is not None:
                self._rewiring_timer.cancel()  # (not destroyed, as the unheard timer)
        self.take_waiting_inputs()
        self._cycle()

    def matched_counts(self) -> tuple[list[int], list[int]]:
        """Per input topic the publishers, per output topic the subscriptions, its endpoints have matched
        (the fewest where the node has two endpoints on one topic)."""
        inputs = [min(s.get_publisher_count() for s in self._input_endpoints if s.topic_name == topic)
                  for topic in self._input_topics]
        outputs = [min(p.get_subscription_count() for p in self._output_endpoints if p.topic_name == topic)
                   for topic in self._output_topics]
        return inputs, outputs

    def _announce_if_rewired(self) -> None:
        """Before the first cycle: the announcement again, with the same deadline, when a match count moved."""
        if self._announced is None:
            return
        inputs, outputs = self.matched_counts()
        if inputs != list(self._announced.input_matched) or outputs != list(self._announced.output_matched):
            self._announced.input_matched, self._announced.output_matched = inputs, outputs
            self._publisher.publish(self._announced)

    def take_waiting_inputs(self) -> int:
        """Hand every message waiting in the node's input subscriptions to their callbacks; how many."""
        taken = 0
        for subscription in self._inputs:
            while True:
                with subscription.handle:
                    message = subscription.handle.take_message(subscription.msg_type, subscription.raw)
                if message is None:
                    break
                if subscription._callback_type is Subscription.CallbackType.MessageOnly:  # noqa: SLF001
                    subscription.callback(message[0])
                else:
                    subscription.callback(*message)
                taken += 1
        return taken

    def _on_ack(self, message: StepAck) -> None:
        if message.node_name not in self._after:
            return
        completed, next_due = time_to_nanoseconds(message.header.stamp), time_to_nanoseconds(message.next_due)
        previous = self._predecessors.get(message.node_name)
        if previous is not None and completed < previous[0]:
            return  # an older, reordered answer
        self._predecessors[message.node_name] = (completed, next_due)
        if not self.unheard():
            self._cancel_unheard_timer()
        if self._pending and self.predecessors_done(self._now_ns()):
            self._pending = False
            self._run_cycle()

    def cycle_done(self) -> None:
        """Report the cycle that just ran and when the next one is due (both in the node's clock)."""
        now = self._node.get_clock().now()
        until_next = self._timer.time_until_next_call()
        if until_next is None:  # a cancelled timer has no next cycle: nothing to wait for
            return
        message = StepAck()
        message.header.stamp = now.to_msg()
        message.node_name = self._node.get_fully_qualified_name()
        message.next_due = (now + Duration(nanoseconds=max(int(until_next), 0))).to_msg()
        message.input_topics = self._input_topics
        message.output_topics = self._output_topics
        if self._before_start:  # the counts matter before the start only: not asked for in every cycle after it
            message.input_matched, message.output_matched = self.matched_counts()
            self._announced = message
        self._publisher.publish(message)
