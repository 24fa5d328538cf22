"""Run one scenario: simulator, the stack's nodes (processes, or in this process), optional recording.

Used by ``hplan sim``, ``hplan bench sim`` and the closed-loop tests. The
caller's environment must already be isolated (``hplan isolate`` or the test
session): the stack's processes inherit it.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

import rclpy
from rclpy.node import Node

from planning_common.interfaces import TOPICS, T
from planning_sim.inprocess import InProcessEngine, InProcessStack, check_engine
from planning_sim.node import Simulator, SimulatorParams
from planning_sim.scenario import Scenario
from planning_sim.stacks import Stack, StackProcesses
from planning_sim.world import World

#: What ``--record`` records by default: every topic of the stack's interface, /clock included.
RECORDED_TOPICS: tuple[str, ...] = tuple(t.name for key, t in TOPICS.items() if key is not T.STEP_ACK)


def run_scenario(scenario: Scenario, *, stack: Stack | None = None, participants: tuple[str, ...] = (),
                 params: SimulatorParams = SimulatorParams(), record: Path | None = None,
                 log_dir: Path | None = None, progress: Callable[[float, float], None] | None = None,
                 settle_s: float = 0.5, engine: str = "ros", observer: Callable[[Node], Any] | None = None,
                 world: Any = None) -> dict:
    """Simulate ``scenario`` against ``stack`` and/or the already running ``participants``; returns the
    summary (see ``Simulator.summary``), plus ``node_deaths``, ``engine`` and, with ``record``, the bag's path.

    ``engine``: ``ros`` starts one process per node and runs the lock-step over DDS; ``inprocess`` builds
    the same nodes in this process and steps them directly (``planning_sim.inprocess``; needs ``stack``,
    no ``participants``; ``log_dir`` is not used: the nodes log to this process's output).

    ``observer(node)`` is given a node of the run (spun with the simulator's, or on the in-process
    engine) before the first step, to subscribe to what it wants to watch (``hplan bench sim``).

    ``world`` replaces the simulated ``World(scenario)`` (a recording played through the stack:
    ``planning_sim.replay_stack``); ``scenario`` then only names the map and the length.
    """
    check_engine(engine)
    if engine == "inprocess" and (stack is None or participants):
        raise ValueError("the in-process engine runs a stack's nodes; it cannot wait for other processes")
    if (engine == "ros" and params.can_interface == "virtual" and stack is not None
            and any(n.can_bus for n in stack.nodes)):
        raise ValueError("python-can's virtual bus does not cross processes: the stack's CAN nodes would never be "
                         "heard (use udp_multicast, or the in-process engine)")
    if stack is not None:
        participants = tuple(dict.fromkeys(stack.participants + participants))
    if params.lockstep or participants:  # without lock-step they are waited for before the start only
        senders = (tuple(n.fully_qualified_name for n in stack.nodes if n.can_bus)
                   if stack is not None and params.lockstep else ())
        params = dataclasses.replace(params, participants=participants, can_senders=params.can_senders or senders)
    context = rclpy.Context()
    rclpy.init(context=context)
    processes = in_process = simulator = recorder = None
    try:
        if engine == "inprocess":
            in_process = InProcessStack(stack, InProcessEngine(context), scenario=scenario)
            params = dataclasses.replace(params, can_interface="virtual", can_channel=in_process.can_channel)
            simulator = Simulator(world or World(scenario), params, context=context,
                                  exited=in_process.exited_participants, in_process=in_process)
        else:
            processes = (StackProcesses(stack, scenario=scenario, log_dir=log_dir, lockstep=params.lockstep,
                                        sim_time=not params.wall_stamps) if stack is not None else None)
            simulator = Simulator(world or World(scenario), params, context=context,
                                  exited=processes.exited_participants if processes is not None else None)
        if record is not None:
            from planning_common.recording import map_note
            from planning_common.recording.recorder import Recorder, stamp_or

            recorder_node = _watching_node("simulation_recorder", simulator, in_process, context)
            # Log time is simulated time: the bag replays on the time line it was simulated on.
            recorder = Recorder(recorder_node, record, RECORDED_TOPICS,
                                log_time=stamp_or(lambda: simulator.world.time_ns),
                                custom_data={"hplan.scenario": scenario.name,
                                             **map_note(scenario.map.label, scenario.map.origin)})
        if observer is not None:
            observer(_watching_node("simulation_observer", simulator, in_process, context))
        if processes is not None:
            processes.__enter__()
        summary = simulator.run(progress=progress)
        if processes is not None:
            # Let the last answers of the nodes reach the recorder before it closes the bag.
            deadline = time.monotonic() + settle_s
            while time.monotonic() < deadline:
                simulator.executor.spin_once(timeout_sec=0.02)
        summary["engine"] = engine
        summary["node_deaths"] = (processes.dead() if processes is not None
                                  else in_process.dead() if in_process is not None else {})
        if recorder is not None:
            summary["recording"] = str(recorder.stop())
        return summary
    finally:
        if processes is not None:
            processes.stop()
        if simulator is not None:
            simulator.close()
        if in_process is not None:
            in_process.close()
        rclpy.try_shutdown(context=context)


def _watching_node(name: str, simulator: Simulator, in_process: InProcessStack | None, context: Any) -> Node:
    """A node beside the simulator's that watches the run: spun with it on DDS, on the engine in process."""
    node = rclpy.create_node(name, context=context) if in_process is None else in_process.engine.create_node(name)
    simulator.executor.add_node(node)
    return node
