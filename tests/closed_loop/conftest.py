"""Closed-loop helpers shared by the stack tests."""

from __future__ import annotations

import dataclasses

import pytest


def supervised_share(summary: dict) -> float:
    """The share of switch cycles that selected the supervised trajectory."""
    decisions = summary["switch_decisions"]
    return decisions.get("SUPERVISED", 0) / max(1, sum(decisions.values()))


@pytest.fixture
def drive(report_figure):
    """``drive(stack_name, scenario_name, *, engine="inprocess", record=None, **scenario_changes) -> summary``:
    run a shipped scenario (with changed fields) against a stack in lock-step, print its figures in the
    report, and assert that no node died and no lock-step deadline was missed. The summary gains
    ``supervised_share``.

    The in-process engine by default: it drives exactly as the DDS engine does (tests/closed_loop/
    test_engines.py) at a fraction of the wall time; tests of the deployed wiring pass ``engine="ros"``."""
    from planning_sim.run import run_scenario
    from planning_sim.scenario import load_shipped_scenario
    from planning_sim.stacks import stack

    def run(stack_name: str, name: str, *, engine: str = "inprocess", record=None, **changes) -> dict:
        scenario = dataclasses.replace(load_shipped_scenario(name), **changes)
        summary = run_scenario(scenario, stack=stack(stack_name), record=record, engine=engine)
        summary["supervised_share"] = supervised_share(summary)
        metrics = summary["metrics"]
        report_figure(f"{stack_name} stack ({engine}), {name}: success {summary['success']} ({summary['failures']}), "
                      f"collisions {metrics['collisions']}, progress {metrics['progress']:.1f} m, time to goal "
                      f"{metrics['time_to_goal']}, lateral RMS {summary['lateral_error_rms']:.3f} m, max speed "
                      f"{summary['max_speed'] * 3.6:.1f} km/h, switch decisions {summary['switch_decisions']} "
                      f"(supervised {summary['supervised_share']:.1%}), missed deadlines "
                      f"{len(summary['missed_deadlines'])}, wall {summary['wall_time_s']:.0f} s")
        assert summary["node_deaths"] == {}, "a node process died"
        assert summary["missed_deadlines"] == []
        return summary

    return run
