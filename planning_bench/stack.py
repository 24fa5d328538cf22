"""Wall-time latency of the whole stack, as on the car (``hplan bench stack``).

The simulator runs free at real time and stamps every message with system time (``wall_stamps``);
every node of the stack runs in its own process on the system clock (``use_sim_time`` false, no
lock-step), on its own timers. An observer in its own context and thread -- not the simulator's
executor, which is busy stepping -- notes when each plan arrives:

* the reference (``/planning/reference``, stamped with the EgoState it was planned from);
* the supervision's status (which reference it answered, which supervised trajectory it made);
* the supervised trajectory and the fallback;
* the switch's decision (which plan it selected, by source and sequence number);
* the controller's ``ActuatorCommand``, whose trace (``selected_stamp``, ``selected_source``,
  ``selected_sequence_number``) names the plan it follows and whose stamp is its publication time.
  The CAN frames of that cycle go out right after it, in the same call.

End to end is the first command that follows a plan, minus the stamp of that plan's EgoState; the
hops split it (for a supervised plan: ego state -> reference -> supervised -> selected -> command;
for the fallback's: ego state -> fallback -> selected -> command). Receive times are the observer's,
so each hop includes one DDS delivery. Beside them: each planning node's cycle start times (the stamps
of its diagnostics), and how many started within 10 ms of their 100 ms slot; the controller's rate and
compute time. Nothing is asserted: a slow machine is a figure, not a failure.
"""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from planning_common.interfaces import T
from planning_common.ros.conversions import time_to_seconds
from planning_common.trajectory import TrajectorySource

#: The planning nodes' cycle (s) and how late a cycle may start and still count as on time (s).
PLANNING_PERIOD = 0.1
ON_TIME = 0.010
#: The diagnostics names of the nodes whose cycles are timed.
PLANNING_NODES = ("behavior_planner", "safety_fallback", "trajectory_supervision", "trajectory_switch")

_Key = tuple[int, int]  # (source, sequence number) of a plan


@dataclass
class LatencyLog:
    """What the observer saw, with its receive times (s, system time)."""

    references: dict[int, tuple[float, float]] = field(default_factory=dict)  # seq -> (ego stamp, received)
    supervision: dict[int, int] = field(default_factory=dict)  # supervised seq -> reference seq
    plans: dict[_Key, tuple[float, float]] = field(default_factory=dict)  # (source, seq) -> (ego stamp, received)
    selected: dict[_Key, float] = field(default_factory=dict)  # (source, seq) -> first decision received
    commands: dict[_Key, float] = field(default_factory=dict)  # (source, seq) -> first command's stamp
    command_stamps: list[float] = field(default_factory=list)  # every command's stamp
    cycle_starts: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))  # node -> stamps
    controller_compute_ms: list[float] = field(default_factory=list)  # per diagnostics period: its longest cycle

    def on_reference(self, message: Any, received: float) -> None:
        self.references.setdefault(int(message.sequence_number), (time_to_seconds(message.header.stamp), received))

    def on_plan(self, message: Any, received: float) -> None:
        key = (int(message.source), int(message.sequence_number))
        self.plans.setdefault(key, (time_to_seconds(message.header.stamp), received))

    def on_status(self, message: Any, received: float) -> None:
        if message.success:
            self.supervision.setdefault(int(message.output_sequence_number), int(message.reference_sequence_number))

    def on_decision(self, message: Any, received: float) -> None:
        if message.selected_source != TrajectorySource.UNKNOWN:
            self.selected.setdefault((int(message.selected_source), int(message.selected_sequence_number)), received)

    def on_command(self, message: Any, received: float) -> None:
        stamp = time_to_seconds(message.header.stamp)
        self.command_stamps.append(stamp)
        if message.selected_source != TrajectorySource.UNKNOWN:
            self.commands.setdefault((int(message.selected_source), int(message.selected_sequence_number)), stamp)

    def on_diagnostics(self, message: Any, received: float) -> None:
        stamp = time_to_seconds(message.header.stamp)
        for status in message.status:
            name = status.name.lstrip("/")
            if name in PLANNING_NODES:
                self.cycle_starts[name].append(stamp)
            elif name == "ackermann_controller":
                values = {kv.key: kv.value for kv in status.values}
                try:
                    self.controller_compute_ms.append(float(values["processing_time_max_ms"]))
                except (KeyError, ValueError):
                    pass


def _stats(values: list[float]) -> dict[str, float] | None:
    """p50, p99 and max in ms of values in s; None without values."""
    if not values:
        return None
    array = np.asarray(values) * 1e3
    return {"p50_ms": float(np.percentile(array, 50)), "p99_ms": float(np.percentile(array, 99)),
            "max_ms": float(array.max()), "count": len(values)}


def on_time_share(starts: list[float], period: float = PLANNING_PERIOD, tolerance: float = ON_TIME) -> float | None:
    """The share of cycles that started within ``tolerance`` of their slot: slots are ``period`` apart at the
    phase most cycles keep (the median offset from the first cycle's, on the circle of one period)."""
    if len(starts) < 2:
        return None
    t = np.asarray(sorted(starts))
    offsets = (t - t[0] + 0.5 * period) % period - 0.5 * period  # in [-period/2, period/2)
    phase = float(np.median(offsets))
    late = (offsets - phase + 0.5 * period) % period - 0.5 * period
    return float(np.mean(np.abs(late) <= tolerance))


def latency_report(log: LatencyLog) -> dict:
    """End-to-end and per-hop latencies (p50/p99/max), cycle punctuality and the controller's figures."""
    supervised, fallback = int(TrajectorySource.SUPERVISED), int(TrajectorySource.FALLBACK)
    hops: dict[str, list[float]] = defaultdict(list)
    for key, command in log.commands.items():
        plan = log.plans.get(key)
        selected = log.selected.get(key)
        if plan is None or selected is None:
            continue
        ego_stamp, plan_received = plan
        hops["end_to_end"].append(command - ego_stamp)
        hops["selected_to_command"].append(command - selected)
        if key[0] == supervised:
            hops["supervised_to_selected"].append(selected - plan_received)
            reference = log.references.get(log.supervision.get(key[1], -1))
            if reference is not None:
                reference_ego, reference_received = reference
                hops["ego_to_reference"].append(reference_received - reference_ego)
                hops["reference_to_supervised"].append(plan_received - reference_received)
                hops["end_to_end_from_reference_ego"].append(command - reference_ego)
        elif key[0] == fallback:
            hops["ego_to_fallback"].append(plan_received - ego_stamp)
            hops["fallback_to_selected"].append(selected - plan_received)
    commands = sorted(log.command_stamps)
    rate = (len(commands) - 1) / (commands[-1] - commands[0]) if len(commands) > 1 and commands[-1] > commands[0] else None
    return {
        "latency": {name: _stats(values) for name, values in sorted(hops.items())},
        "plans_followed": {TrajectorySource(source).name: sum(1 for s, _ in log.commands if s == source)
                           for source in sorted({s for s, _ in log.commands})},
        "on_time_share": {name: on_time_share(starts) for name, starts in sorted(log.cycle_starts.items())},
        "cycle_interval": {name: _stats(list(np.diff(sorted(starts)))) for name, starts in sorted(log.cycle_starts.items())},
        "controller": {"rate_hz": rate,
                       "compute_max_per_period_ms": (None if not log.controller_compute_ms else
                                                     {"p50": float(np.median(log.controller_compute_ms)),
                                                      "max": float(max(log.controller_compute_ms)),
                                                      "periods": len(log.controller_compute_ms)})},
    }


class _Observer:
    """The observer's node in a context of its own, spun in a thread of its own."""

    def __init__(self, log: LatencyLog) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from planning_common.ros.qos import create_topic_subscription

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("stack_latency_observer", context=self.context)
        for key, callback, depth in ((T.REFERENCE, log.on_reference, 20), (T.SUPERVISED, log.on_plan, 20),
                                     (T.FALLBACK, log.on_plan, 20), (T.SUPERVISION_STATUS, log.on_status, 20),
                                     (T.SWITCH_DECISION, log.on_decision, 20),
                                     (T.ACTUATOR_COMMAND, log.on_command, 100), (T.DIAGNOSTICS, log.on_diagnostics, 100)):
            create_topic_subscription(self.node, key, _received(callback), depth=depth)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name="stack-latency-observer", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        import rclpy

        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _received(callback: Callable[[Any, float], None]) -> Callable[[Any], None]:
    return lambda message: callback(message, time.time())


def run_stack_benchmark(scenario, stack, *, settle_s: float = 3.0) -> tuple[dict, dict]:
    """One free-running, real-time run of ``scenario`` with ``stack`` (every node its own process, on the system
    clock); (the latency report, the run's summary)."""
    from planning_sim.node import SimulatorParams
    from planning_sim.run import run_scenario

    log = LatencyLog()
    observer = _Observer(log)
    try:
        params = SimulatorParams(lockstep=False, realtime_factor=1.0, wall_stamps=True, node_statistics=True)
        summary = run_scenario(scenario, stack=stack, params=params, settle_s=settle_s)
    finally:
        observer.close()
    return latency_report(log), summary


def report_lines(report: dict, summary: dict) -> list[str]:
    """The figures, one per line."""
    lines = [f"{summary['scenario']}: {summary['sim_time']:.1f} s at real time, nodes on the system clock "
             f"(wall {summary['wall_time_s']:.1f} s); plans followed by commands: {report['plans_followed']}"]
    for name, stats in report["latency"].items():
        if stats is not None:
            lines.append(f"  {name:32s} p50 {stats['p50_ms']:7.1f} ms  p99 {stats['p99_ms']:7.1f} ms  "
                         f"max {stats['max_ms']:7.1f} ms  ({stats['count']} plans)")
    for name, share in report["on_time_share"].items():
        interval = report["cycle_interval"].get(name)
        text = "-" if share is None else f"{100 * share:.1f} %"
        extra = "" if interval is None else (f"; interval p50 {interval['p50_ms']:.1f} ms, p99 {interval['p99_ms']:.1f} "
                                             f"ms ({interval['count'] + 1} cycles)")
        lines.append(f"  {name:32s} cycles on time (within {ON_TIME * 1e3:.0f} ms of their slot): {text}{extra}")
    controller = report["controller"]
    rate = "-" if controller["rate_hz"] is None else f"{controller['rate_hz']:.1f} Hz"
    compute = controller["compute_max_per_period_ms"]
    lines.append(f"  ackermann_controller             commands at {rate}; longest cycle per diagnostics period "
                 + ("-" if compute is None else f"p50 {compute['p50']:.2f} ms, max {compute['max']:.2f} ms "
                                               f"({compute['periods']} periods)"))
    return lines


__all__ = ["LatencyLog", "latency_report", "on_time_share", "report_lines", "run_stack_benchmark"]
