"""Closed-loop helpers shared by the stack tests."""

from __future__ import annotations

import dataclasses
import os
import signal
from pathlib import Path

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


def child_pids_running(module: str) -> list[int]:
    """Processes of this test's children whose command line runs ``module`` (the stack's node processes)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            command = (entry / "cmdline").read_bytes().split(b"\0")
            status = (entry / "status").read_text()
        except OSError:
            continue
        parent = int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))
        if module.encode() in command and parent == os.getpid():
            found.append(int(entry.name))
    return found


@pytest.fixture
def kill_at():
    """``kill_at(module, sim_time) -> (progress callback, killed)``: a ``run_scenario`` progress callback that
    SIGKILLs the stack's process running ``module`` once the simulation reaches ``sim_time`` (s); ``killed``
    lists the simulated times at which it did (empty: the process was never found)."""
    def make(module: str, sim_time: float):
        killed: list[float] = []

        def progress(now: float, duration: float) -> None:
            if now >= sim_time and not killed:
                pids = child_pids_running(module)
                for pid in pids:
                    os.kill(pid, signal.SIGKILL)
                if pids:
                    killed.append(now)

        return progress, killed

    return make
