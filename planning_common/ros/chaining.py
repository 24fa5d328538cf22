"""Cycles chained on arrival, for nodes that run on their own clocks (on the car; not in lock-step).

On its own 10 Hz timer a node lets a new input wait up to a whole period before it acts on it, and a
plan passes three such nodes (supervision, switch, controller) on its way to the actuators: measured
with ``hplan bench stack``, each hop then cost about 100 ms at the median. A node with a
:class:`CycleOnArrival` runs its cycle as soon as one of its *trigger* inputs brings a message (the
supervision on a new reference, the switch on a new supervision status or fallback plan). Its timer
stays, as the watchdog for inputs that stop coming: a tick runs the cycle only when no cycle ran for
a whole period, so a node whose triggers went quiet still cycles, and says what is missing, at least
every two periods.

In lock-step the order of the cycles within a step is the protocol's (``planning_common.ros.lockstep``)
and chaining stays off; ``chain_on_arrival: false`` turns it off elsewhere too.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.timer import Timer


def declare_chain_on_arrival(node: Node) -> bool:
    """Declare ``chain_on_arrival`` (bool, default true): outside lock-step, cycle when a trigger input arrives."""
    return bool(node.declare_parameter("chain_on_arrival", True).value)


class CycleOnArrival:
    """Wraps ``timer``'s callback: call :meth:`arrived` from a trigger input's callback (after storing the
    message); the timer's tick runs the cycle only when none ran within the last period."""

    def __init__(self, node: Node, timer: Timer, period: float) -> None:
        self._node = node
        self._period_ns = round(period * 1e9)
        self._cycle = timer.callback
        timer.callback = self._on_tick
        self._last_ns: int | None = None  # node clock of the last cycle
        self.chained_cycles = 0  # cycles run on an arrival
        self.watchdog_cycles = 0  # cycles run by the timer

    def _now_ns(self) -> int:
        return self._node.get_clock().now().nanoseconds

    def arrived(self) -> None:
        self.chained_cycles += 1
        self._run()

    def _on_tick(self) -> None:
        if self._last_ns is not None and self._now_ns() - self._last_ns < self._period_ns:
            return
        self.watchdog_cycles += 1
        self._run()

    def _run(self) -> None:
        self._last_ns = self._now_ns()
        self._cycle()


__all__ = ["CycleOnArrival", "declare_chain_on_arrival"]
