"""Where the wall time of a closed-loop run goes (``hplan bench sim --stack NAME [--engine E]``).

One run of a scenario with a stack, in lock-step, watched by an observer node of the run: it counts
every interface topic's messages and reads each node's cycle time from its ``/diagnostics``
(``cycle_time_ms`` of the planning nodes and the switch; the controller's mean over its diagnostics
period, ``processing_time_mean_ms``, times its cycles, counted from its lock-step answers). Beside it,
the simulator's own split of each step (``Simulator.wall_breakdown``). On DDS, what the nodes' cycles
do not explain of the wait for their answers is transport and scheduling: publication, DDS transit,
executor wake-ups, the answer's way back.

The observer subscribes to every topic, so on DDS it adds one more reader of each: the figures are
those of a slightly heavier run than ``hplan sim``'s.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

from planning_common.interfaces import TOPICS, T
from planning_common.ros.qos import create_topic_subscription, message_class, qos_profile
from planning_sim.run import run_scenario
from planning_sim.scenario import Scenario
from planning_sim.stacks import Stack


@dataclass
class RunObserver:
    """Counts messages per topic and sums the nodes' cycle times (call :meth:`attach` with a node of the run)."""

    messages: Counter = field(default_factory=Counter)  # topic -> messages received
    cycle_seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))  # node -> s
    cycles: Counter = field(default_factory=Counter)  # node (lock-step name) -> cycles answered
    _controller_mean: dict[str, float] = field(default_factory=dict)  # node -> s, latest period's mean
    _controller_counted: Counter = field(default_factory=Counter)  # node -> cycles already multiplied in

    def attach(self, node: Any) -> None:
        for key, topic in TOPICS.items():
            if key in (T.DIAGNOSTICS, T.STEP_ACK):
                continue
            node.create_subscription(message_class(topic.msg_type), topic.name,
                                     lambda data, name=topic.name: self._count(name), qos_profile(topic.qos), raw=True)
        create_topic_subscription(node, T.DIAGNOSTICS, self._on_diagnostics, depth=100)
        create_topic_subscription(node, T.STEP_ACK, self._on_ack, depth=100)

    def _count(self, topic: str) -> None:
        self.messages[topic] += 1

    def _on_ack(self, message: Any) -> None:
        self.messages[TOPICS[T.STEP_ACK].name] += 1
        stamp = message.header.stamp
        if stamp.sec or stamp.nanosec:  # not the announcement at start, which answers for no cycle
            self.cycles[message.node_name] += 1

    def _on_diagnostics(self, message: Any) -> None:
        self.messages[TOPICS[T.DIAGNOSTICS].name] += 1
        for status in message.status:
            values = {kv.key: kv.value for kv in status.values}
            name = status.name.lstrip("/")
            if "cycle_time_ms" in values:  # one status per cycle
                self.cycle_seconds[name] += float(values["cycle_time_ms"]) * 1e-3
            elif "processing_time_mean_ms" in values:  # the controller: a mean over its diagnostics period
                answered = self.cycles.get(f"/{name}", 0)
                self.cycle_seconds[name] += float(values["processing_time_mean_ms"]) * 1e-3 * (
                    answered - self._controller_counted[name])
                self._controller_counted[name] = answered


def measure_run(scenario: Scenario, stack: Stack, engine: str) -> dict:
    """The run's summary with ``bench``: messages per simulated second per topic, per-node cycle seconds."""
    observer = RunObserver()
    summary = run_scenario(scenario, stack=stack, engine=engine, observer=observer.attach)
    sim_time = summary["sim_time"]
    summary["bench"] = {
        "messages_per_sim_second": {topic: n / sim_time for topic, n in sorted(observer.messages.items())},
        "node_cycle_s": dict(sorted(observer.cycle_seconds.items())),
        "node_cycles": {name.lstrip("/"): n for name, n in sorted(observer.cycles.items())},
    }
    return summary


def report_lines(summary: dict) -> list[str]:
    """The figures ``hplan bench sim --stack`` prints."""
    sim, wall = summary["sim_time"], summary["wall_time_s"]
    steps = summary["actuator_commands"]["steps"]
    bench, phases = summary["bench"], summary["wall_breakdown_s"]
    lines = [f"{summary['scenario']}, engine {summary['engine']}: {sim:.1f} s simulated in {wall:.1f} s wall "
             f"({sim / wall:.2f}x real time), {steps} steps, {1e3 * wall / steps:.1f} ms wall per step",
             "  per step (ms):    " + ", ".join(f"{phase} {1e3 * seconds / steps:.2f}"
                                               for phase, seconds in phases.items())]
    node_total = sum(bench["node_cycle_s"].values())
    for name, seconds in bench["node_cycle_s"].items():
        cycles = bench["node_cycles"].get(name, 0)
        lines.append(f"  node {name:24} {cycles:6d} cycles, {1e3 * seconds / max(cycles, 1):6.2f} ms per cycle, "
                     f"{1e3 * seconds / steps:6.2f} ms per step")
    unexplained = phases["answers"] - node_total
    lines.append(f"  answers minus the nodes' cycles: {1e3 * unexplained / steps:.2f} ms per step "
                 + ("(DDS: publication, transit, wake-ups, the answers' way back)" if summary["engine"] == "ros"
                    else "(in process: handing messages over, the conversions in the subscriptions)"))
    lines.append("  messages per simulated second: " + ", ".join(
        f"{topic} {rate:.0f}" for topic, rate in bench["messages_per_sim_second"].items()))
    return lines
