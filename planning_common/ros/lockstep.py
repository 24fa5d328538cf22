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
"""

from __future__ import annotations

from planning_msgs.msg import StepAck
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.timer import Timer

from planning_common.interfaces import T
from planning_common.ros.qos import create_topic_publisher


class LockstepAnnouncer:
    def __init__(self, node: Node, timer: Timer) -> None:
        self._node = node
        self._timer = timer
        self._publisher = create_topic_publisher(node, T.STEP_ACK)
        self._input_topics = sorted({subscription.topic_name for subscription in node.subscriptions})
        self.cycle_done()  # announces the first deadline before any cycle ran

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
        self._publisher.publish(message)
