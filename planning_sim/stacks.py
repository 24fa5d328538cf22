"""Stacks the simulator can run a scenario against, and their process launcher.

A stack is a list of nodes, each started as its own process (as in the
per-node containers on the car), with simulated time, lock-step answers,
the interface table's remappings and its parameter file. ``hplan sim`` and
``hplan suite`` pick a stack by name; later issues add theirs to ``STACKS``.

The list is also the order within a lock-step: each node's cycle at time t runs after those of
the nodes listed before it (``lockstep_after``, see ``planning_common.ros.lockstep``), so the
producer of a plan always answers before its consumer, and two runs see the same messages.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from planning_common.interfaces import NODE_PORTS, T, remappings
from planning_sim.scenario import Scenario


@dataclass(frozen=True)
class NodeLaunch:
    module: str  # python -m MODULE runs the node
    name: str  # ROS node name, also its key in interfaces.NODE_PORTS when it has ports there
    parameters: tuple[tuple[str, str], ...] = ()  # extra -p name:=value
    scenario_parameters: tuple[str, ...] = ()  # "scenario" (its file) and/or "map" (shipped name or path)
    #: (port name, topic) pairs that override the interface table's wiring of those ports, e.g.
    #: ``(("~/input/reference", "/planning/fallback"),)`` while the port's usual producer does not exist.
    remaps: tuple[tuple[str, str], ...] = ()
    #: The node talks to the vehicle over CAN (``can_interface``, ``can_channel`` parameters): the in-process
    #: engine puts it on an in-process bus shared with the simulator.
    can_bus: bool = False

    def __post_init__(self) -> None:
        ports = {p.name for p in NODE_PORTS.get(self.name, ())}
        unknown = [name for name, _ in self.remaps if name not in ports]
        if unknown:
            raise KeyError(f"node {self.name!r} has no port(s) {unknown} to remap; ports: {sorted(ports)}")

    def remap_rules(self) -> list[str]:
        """``port:=topic`` for every port of the interface table, with ``remaps`` overriding."""
        rules = dict(rule.split(":=", 1) for rule in remappings(self.name)) if self.name in NODE_PORTS else {}
        rules.update(self.remaps)
        return [f"{name}:={topic}" for name, topic in rules.items()]

    @property
    def fully_qualified_name(self) -> str:
        return f"/{self.name}"

    def command(self, *, scenario: Scenario | None = None, extra: tuple[str, ...] = (),
                after: tuple[str, ...] = (), lockstep: bool = True, sim_time: bool = True) -> list[str]:
        """The node's command line (see :meth:`ros_arguments`)."""
        return [sys.executable, "-m", self.module,
                *self.ros_arguments(scenario=scenario, extra=extra, after=after, lockstep=lockstep, sim_time=sim_time)]

    def ros_arguments(self, *, scenario: Scenario | None = None, extra: tuple[str, ...] = (),
                      after: tuple[str, ...] = (), lockstep: bool = True, sim_time: bool = True) -> list[str]:
        """``--ros-args ...``: the interface table's remappings, simulated time and lock-step (or, with
        ``lockstep=False``, cycles on their own timers against the simulator's ``/clock``; with ``sim_time=False``
        as well, on the system clock, as on the car: the simulator's ``wall_stamps``); nodes
        declaring ``map`` or ``scenario`` parameters take them from the scenario (a node on the car is given its
        map the same way); ``after`` are the nodes whose cycle at the same time runs first (lock-step only)."""
        args = ["--ros-args"]
        for rule in self.remap_rules():
            args += ["-r", rule]
        if not sim_time and lockstep:
            raise ValueError("lock-step runs on the simulator's clock: sim_time=False needs lockstep=False")
        args += ["-r", f"__node:={self.name}", "-p", f"use_sim_time:={str(sim_time).lower()}",
                 "-p", f"lockstep:={str(lockstep).lower()}"]
        if scenario is not None:
            if "scenario" in self.scenario_parameters:
                args += ["-p", f"scenario:={scenario.source}"]
            if "map" in self.scenario_parameters:
                args += ["-p", f"map:={scenario.map.label}"]
        if after and lockstep:
            args += ["-p", "lockstep_after:=[" + ", ".join(f"'{name}'" for name in after) + "]"]
        for name, value in self.parameters:
            args += ["-p", f"{name}:={value}"]
        return args + list(extra)


@dataclass(frozen=True)
class Stack:
    name: str
    description: str
    nodes: tuple[NodeLaunch, ...] = field(default_factory=tuple)

    @property
    def participants(self) -> tuple[str, ...]:
        return tuple(node.fully_qualified_name for node in self.nodes)

    def predecessors(self, node: NodeLaunch) -> tuple[str, ...]:
        """The nodes listed before ``node``: its cycle at t runs after theirs."""
        return self.participants[:self.nodes.index(node)]


STACKS: dict[str, Stack] = {
    "reference-driver": Stack(
        "reference-driver",
        "a pure-pursuit driver that stands in for the planning stack (simulator checks, benchmarks)",
        (NodeLaunch("planning_sim.reference_driver_node", "reference_driver", scenario_parameters=("scenario",),
                    can_bus=True),),
    ),
    "fallback": Stack(
        "fallback",
        "the deterministic branch alone: safety fallback -> trajectory switch -> Ackermann controller -> CAN",
        (NodeLaunch("safety_fallback_node.node", "safety_fallback", scenario_parameters=("map",)),
         NodeLaunch("trajectory_switch_node.node", "trajectory_switch", scenario_parameters=("map",)),
         NodeLaunch("ackermann_controller_node.node", "ackermann_controller", can_bus=True)),
    ),
    "supervised-fallback-ref": Stack(
        "supervised-fallback-ref",
        "the supervision on the fallback's trajectory as its reference (no learned planner yet): safety fallback "
        "-> trajectory supervision -> trajectory switch (supervised, else fallback) -> Ackermann controller -> CAN",
        (NodeLaunch("safety_fallback_node.node", "safety_fallback", scenario_parameters=("map",)),
         NodeLaunch("trajectory_supervision_node.node", "trajectory_supervision", scenario_parameters=("map",),
                    remaps=(("~/input/reference", T.FALLBACK.value),)),
         NodeLaunch("trajectory_switch_node.node", "trajectory_switch", scenario_parameters=("map",)),
         NodeLaunch("ackermann_controller_node.node", "ackermann_controller", can_bus=True)),
    ),
    "hybrid": Stack(
        "hybrid",
        "the paper's stack: learned behaviour planner -> trajectory supervision -> trajectory switch (supervised, "
        "else fallback), safety fallback in parallel -> Ackermann controller -> CAN",
        (NodeLaunch("behavior_planner_node.node", "behavior_planner", scenario_parameters=("map",)),
         NodeLaunch("safety_fallback_node.node", "safety_fallback", scenario_parameters=("map",)),
         NodeLaunch("trajectory_supervision_node.node", "trajectory_supervision", scenario_parameters=("map",)),
         NodeLaunch("trajectory_switch_node.node", "trajectory_switch", scenario_parameters=("map",)),
         NodeLaunch("ackermann_controller_node.node", "ackermann_controller", can_bus=True)),
    ),
    "learned-unsupervised": Stack(
        "learned-unsupervised",
        "simulation only, to show what supervision buys: learned behaviour planner -> its reference resampled to "
        "0.1 s -> trajectory switch (no supervision, no SupervisionStatus required), safety fallback in parallel "
        "-> Ackermann controller -> CAN",
        (NodeLaunch("behavior_planner_node.node", "behavior_planner", scenario_parameters=("map",)),
         NodeLaunch("safety_fallback_node.node", "safety_fallback", scenario_parameters=("map",)),
         NodeLaunch("planning_sim.reference_resampler_node", "reference_resampler", scenario_parameters=("map",)),
         NodeLaunch("trajectory_switch_node.node", "trajectory_switch", scenario_parameters=("map",),
                    parameters=(("switch.require_supervision_status", "false"),),
                    remaps=(("~/input/supervised", T.RESAMPLED_REFERENCE.value),)),
         NodeLaunch("ackermann_controller_node.node", "ackermann_controller", can_bus=True)),
    ),
}


def stack(name: str) -> Stack:
    if name not in STACKS:
        raise KeyError(f"unknown stack {name!r}; known: {', '.join(sorted(STACKS))}")
    return STACKS[name]


#: The node whose fallback-event bags ``with_events_folder`` redirects, and the one ``with_model`` gives a model.
SWITCH_NODE = "trajectory_switch"
PLANNER_NODE = "behavior_planner"


def with_node_parameters(selected: Stack, node_name: str, parameters: tuple[tuple[str, str], ...],
                         why: str) -> Stack:
    """``selected`` with ``parameters`` (``-p name:=value``) added to its node ``node_name``; a stack
    without that node is refused (``why``: what the parameters were for)."""
    if node_name not in {node.name for node in selected.nodes}:
        raise ValueError(f"stack {selected.name!r} has no {node_name} node: {why}")
    nodes = tuple(dataclasses.replace(node, parameters=(*node.parameters, *parameters))
                  if node.name == node_name else node for node in selected.nodes)
    return dataclasses.replace(selected, nodes=nodes)


def with_events_folder(selected: Stack, folder: Path) -> Stack:
    """``selected`` with its switch writing the fallback-event bags into ``folder`` (``events.folder``),
    instead of the shipped parameters' folder relative to the working directory."""
    return with_node_parameters(selected, SWITCH_NODE, (("events.folder", str(folder)),),
                                "it records no fallback events")


def with_model(selected: Stack, model: Path) -> Stack:
    """``selected`` with its behaviour planner running ``model`` (a models/<name>/ folder or a model file)."""
    return with_node_parameters(selected, PLANNER_NODE, (("model", str(model)),), "it runs no learned model")


class StackProcesses:
    """The running processes of a stack; a context manager that always stops them."""

    def __init__(self, selected: Stack, *, scenario: Scenario | None = None, log_dir: Path | None = None,
                 env: dict | None = None, lockstep: bool = True, sim_time: bool = True) -> None:
        self.stack = selected
        self._lockstep, self._sim_time = lockstep, sim_time
        self._scenario = scenario
        self._log_dir = log_dir
        self._env = dict(os.environ if env is None else env)
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}

    def __enter__(self) -> "StackProcesses":
        for node in self.stack.nodes:
            if self._log_dir is not None:
                self._log_dir.mkdir(parents=True, exist_ok=True)
                log = open(self._log_dir / f"{node.name}.log", "w")  # noqa: SIM115 -- closed in stop()
            else:
                log = subprocess.DEVNULL
            self._logs[node.name] = log
            command = node.command(scenario=self._scenario, after=self.stack.predecessors(node),
                                   lockstep=self._lockstep, sim_time=self._sim_time)
            self.processes[node.name] = subprocess.Popen(command, env=self._env,
                                                         stdout=log, stderr=subprocess.STDOUT)
        return self

    def dead(self) -> dict[str, int]:
        """Nodes whose process has exited, with the exit status."""
        return {name: p.returncode for name, p in self.processes.items() if p.poll() is not None}

    def exited_participants(self) -> list[str]:
        """The lock-step names (``/safety_fallback``) of the nodes whose process has exited."""
        names = {node.name: node.fully_qualified_name for node in self.stack.nodes}
        return [names[name] for name in self.dead()]

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
        """Terminate every process; returns the exit status of each (0 or -15 is a clean stop)."""
        for process in self.processes.values():
            if process.poll() is None:
                process.terminate()
        deadline = time.monotonic() + timeout
        for process in self.processes.values():
            try:
                process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for log in self._logs.values():
            if hasattr(log, "close"):
                log.close()
        return {name: p.returncode for name, p in self.processes.items()}

    def __exit__(self, *exc) -> None:
        self.stop()
