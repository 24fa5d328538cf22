"""A deliberately slow lock-step participant, for the simulator's missed-deadline test.

A 10 Hz timer on simulated time; in the cycles whose stamps are listed in
``slow_at`` (s) it sleeps ``sleep`` seconds of wall time before answering.
Run: python -m tests.peers.slow_lockstep_node --ros-args -p slow_at:=[0.5] -p sleep:=1.5
"""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter

from planning_common.ros.lockstep import LockstepAnnouncer


def main() -> int:
    rclpy.init(args=sys.argv)
    node = rclpy.create_node("slow_node", parameter_overrides=[Parameter("use_sim_time", value=True)])
    slow_at = {round(t * 1e9) for t in node.declare_parameter("slow_at", [0.5]).value}
    sleep = node.declare_parameter("sleep", 1.5).value

    def cycle() -> None:
        if node.get_clock().now().nanoseconds in slow_at:
            time.sleep(sleep)
        announcer.cycle_done()

    timer = node.create_timer(0.1, cycle)
    announcer = LockstepAnnouncer(node, timer)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
