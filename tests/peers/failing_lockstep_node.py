"""A lock-step participant whose cycle raises at a given simulated time, for the in-process engine's test
that a node ending (as its process would, on an exception out of ``rclpy.spin``) ends only that node.

A 10 Hz timer on simulated time; the cycle stamped ``fail_at`` (s) raises instead of answering.
"""

from __future__ import annotations

import sys

from planning_common.ros.lockstep import LockstepAnnouncer, declare_lockstep
from planning_common.ros.runner import run_node


class FailingNode:
    def __init__(self, node) -> None:
        self.node = node
        self.fail_at = round(node.declare_parameter("fail_at", 1.0).value * 1e9)
        settings = declare_lockstep(node)
        timer = node.create_timer(0.1, self.cycle)
        self.announcer = LockstepAnnouncer(node, timer, settings.after)

    def cycle(self) -> None:
        if self.node.get_clock().now().nanoseconds >= self.fail_at:
            raise RuntimeError("the failing test node fails, as asked")
        self.announcer.cycle_done()


ADAPTER = FailingNode

if __name__ == "__main__":
    sys.exit(run_node("failing_node", ADAPTER))
