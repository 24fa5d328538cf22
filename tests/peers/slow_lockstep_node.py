"""A deliberately slow lock-step participant, for the simulator's missed-deadline test.

A 10 Hz timer on simulated time; in the cycles whose stamps are listed in
``slow_at`` (s) it sleeps ``sleep`` seconds of wall time before answering.
Run: python -m tests.peers.slow_lockstep_node --ros-args -p slow_at:=[0.5] -p sleep:=1.5
"""

from __future__ import annotations

import sys
import time

from rclpy.parameter import Parameter

from planning_common.ros.lockstep import LockstepAnnouncer
from planning_common.ros.runner import run_node


class SlowNode:
    def __init__(self, node) -> None:
        self.node = node
        self.slow_at = {round(t * 1e9) for t in node.declare_parameter("slow_at", [0.5]).value}
        self.sleep = node.declare_parameter("sleep", 1.5).value
        timer = node.create_timer(0.1, self.cycle)
        self.announcer = LockstepAnnouncer(node, timer)

    def cycle(self) -> None:
        if self.node.get_clock().now().nanoseconds in self.slow_at:
            time.sleep(self.sleep)
        self.announcer.cycle_done()


if __name__ == "__main__":
    sys.exit(run_node("slow_node", SlowNode, parameter_overrides=[Parameter("use_sim_time", value=True)]))
