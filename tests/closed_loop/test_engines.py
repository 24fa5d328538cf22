"""The in-process engine against the DDS engine: the same scenario, the same stack, identical per-step
actuator commands (the digest of what reached the plant at every step) and identical summaries, apart
from the wall-clock fields. This is what makes the fast engine trustworthy (planning_sim.inprocess)."""

from __future__ import annotations

import dataclasses

import pytest

from planning_sim.run import run_scenario
from planning_sim.scenario import Fault, load_shipped_scenario
from planning_sim.stacks import NodeLaunch, Stack, stack
from planning_sim.suite import WALL_CLOCK_FIELDS

#: What may differ between two engines: the wall-clock figures and the engine's name.
ENGINE_DEPENDENT_FIELDS = (*WALL_CLOCK_FIELDS, "engine")


def _comparable(summary: dict) -> dict:
    return {key: value for key, value in summary.items() if key not in ENGINE_DEPENDENT_FIELDS}


def _differences(first, second, path: str = "") -> list[str]:
    """Where two summaries differ (paths), for a failure message that says what diverged."""
    if isinstance(first, dict) and isinstance(second, dict):
        return [d for key in sorted(set(first) | set(second), key=str)
                for d in _differences(first.get(key), second.get(key), f"{path}/{key}")]
    if isinstance(first, list) and isinstance(second, list) and len(first) == len(second):
        return [d for i, (a, b) in enumerate(zip(first, second)) for d in _differences(a, b, f"{path}[{i}]")]
    return [] if first == second else [f"{path}: {str(first)[:80]} != {str(second)[:80]}"]


def _both_engines(scenario, stack_name: str, report_figure) -> tuple[dict, dict]:
    runs = {engine: run_scenario(scenario, stack=stack(stack_name), engine=engine) for engine in ("ros", "inprocess")}
    ros, inprocess = runs["ros"], runs["inprocess"]
    digests = [summary["actuator_commands"]["sha256"][:12] for summary in (ros, inprocess)]
    report_figure(f"{stack_name}, {scenario.name}: {ros['sim_time']:.1f} s simulated; wall: ros "
                  f"{ros['wall_time_s']:.1f} s, inprocess {inprocess['wall_time_s']:.1f} s "
                  f"({ros['wall_time_s'] / inprocess['wall_time_s']:.1f}x); commands {digests[0]} / {digests[1]}")
    for summary in (ros, inprocess):
        assert summary["node_deaths"] == {} and summary["missed_deadlines"] == []
        assert summary["can"]["late_frames"] == 0
    assert ros["actuator_commands"]["steps"] > 100  # a real drive, not an empty comparison
    differences = _differences(_comparable(ros), _comparable(inprocess))
    assert not differences, differences[:10]
    return ros, inprocess


def test_the_engines_drive_the_stopped_vehicle_alike(report_figure):
    """The deterministic branch (fallback -> switch -> controller -> CAN) on both engines; the slow tier adds
    the supervision (the demo) and the learned planner (a fault)."""
    ros, _ = _both_engines(load_shipped_scenario("stopped_vehicle"), "fallback", report_figure)
    assert ros["success"] and ros["switch_decisions"].get("FALLBACK", 0) > 0


@pytest.mark.long
@pytest.mark.timeout(1500)
def test_the_engines_drive_the_test_track_demo_alike(report_figure):
    ros, _ = _both_engines(load_shipped_scenario("test_track_demo"), "supervised-fallback-ref", report_figure)
    assert ros["success"]


@pytest.mark.long
@pytest.mark.timeout(900)
def test_the_engines_drive_alike_through_a_fault_with_the_learned_planner(report_figure):
    """The hybrid stack (the learned planner's node included) through broken object lists from 3 s on."""
    scenario = dataclasses.replace(load_shipped_scenario("stopped_vehicle"),
                                   faults=(Fault(at=3.0, kind="nan_objects", until=3.5),))
    ros, _ = _both_engines(scenario, "hybrid", report_figure)
    assert ros["metrics"]["collisions"] == 0


def test_a_node_that_raises_ends_alone_and_the_others_drive_on():
    """In process, an exception out of a node's cycle ends that node as it would end its process (exit
    status 1): the simulator answers for it, the nodes ordered after it are released, nobody misses a
    deadline, and the fallback stack still stops behind the vehicle."""
    failing = NodeLaunch("tests.peers.failing_lockstep_node", "failing_node", parameters=(("fail_at", "1.0"),))
    fallback = stack("fallback")
    with_failing = Stack("fallback-and-a-failing-node", "test", (failing, *fallback.nodes))
    summary = run_scenario(load_shipped_scenario("stopped_vehicle"), stack=with_failing, engine="inprocess")
    assert summary["node_deaths"] == {"failing_node": 1}
    assert [d["participant"] for d in summary["dead_participants"]] == ["/failing_node"]
    assert summary["dead_participants"][0]["noticed_at_s"] == pytest.approx(1.0)
    assert summary["missed_deadlines"] == []
    assert summary["success"], summary["failures"]
