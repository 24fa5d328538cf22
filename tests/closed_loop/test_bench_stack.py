"""``hplan bench stack``'s run: the stack as on the car (nodes on the system clock, no lock-step, the
simulator free at real time with system-time stamps), watched for the latency from an EgoState to the
first command that follows a plan made from it. The figures themselves are the benchmark's to print;
this checks that the run is the one described and that every figure is there and plausible."""

from __future__ import annotations

import dataclasses
import time

import pytest

from planning_bench.stack import run_stack_benchmark
from planning_sim.node import Simulator, SimulatorParams
from planning_sim.scenario import load_shipped_scenario
from planning_sim.stacks import stack
from planning_sim.world import World


def test_a_free_running_stack_on_the_system_clock_is_traced_from_ego_state_to_command():
    scenario = dataclasses.replace(load_shipped_scenario("stopped_vehicle"), duration=4.0)
    started = time.time()
    report, summary = run_stack_benchmark(scenario, stack("fallback"), settle_s=1.0)
    assert summary["node_deaths"] == {} and summary["metrics"]["collisions"] == 0
    latency = report["latency"]
    # Commands followed the fallback's plans, traced back to the ego states they were planned from.
    assert report["plans_followed"].get("FALLBACK", 0) >= 10, report["plans_followed"]
    for hop in ("end_to_end", "ego_to_fallback", "fallback_to_selected", "selected_to_command"):
        assert latency[hop]["count"] >= 10, (hop, latency)
        assert 0.0 <= latency[hop]["p50_ms"] <= latency[hop]["max_ms"] < 5000.0, (hop, latency[hop])
    # On the system clock: the nodes stamp their cycles with system time, not with simulated seconds from 0.
    assert report["on_time_share"]["safety_fallback"] is not None
    assert report["cycle_interval"]["safety_fallback"]["p50_ms"] == pytest.approx(100.0, abs=20.0)
    assert 8.0 <= report["controller"]["rate_hz"] <= 120.0
    assert time.time() - started < 120.0


def test_system_time_stamps_need_a_free_running_real_time_simulator():
    world = World(dataclasses.replace(load_shipped_scenario("stopped_vehicle"), duration=1.0))
    with pytest.raises(ValueError, match="wall_stamps needs free running at real time"):
        Simulator(world, SimulatorParams(lockstep=True, participants=("/x",), wall_stamps=True,
                                         can_interface="virtual"))
    with pytest.raises(ValueError, match="lock-step runs on the simulator's clock"):
        stack("fallback").nodes[0].ros_arguments(lockstep=True, sim_time=False)
