"""Run every shipped scenario against a stack and tabulate the results (``hplan suite``)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

from planning_sim.run import run_scenario
from planning_sim.scenario import load_shipped_scenario, shipped_scenarios
from planning_sim.stacks import Stack


def result_row(summary: dict) -> dict:
    """The suite's per-scenario record: the issue's fixed keys, then the full summary."""
    metrics = summary["metrics"]
    return {
        "scenario": summary["scenario"],
        "success": summary["success"],
        "collisions": metrics["collisions"],
        "min_ttc_s": metrics["min_ttc"],
        "red_light_violations": metrics["red_light_violations"],
        "progress_m": metrics["progress"],
        "time_to_goal_s": metrics["time_to_goal"],
        "max_abs_long_accel": metrics["max_abs_longitudinal_acceleration"],
        "max_abs_lat_accel": metrics["max_abs_lateral_acceleration"],
        "max_abs_jerk": metrics["max_abs_longitudinal_jerk"],
        "fallback_share": summary["fallback_share"],
        "lateral_error_rms_m": summary["lateral_error_rms"],
        "failures": summary["failures"],
        "missed_deadlines": len(summary["missed_deadlines"]),
        "node_deaths": summary.get("node_deaths", {}),
        "summary": summary,
    }


def run_suite(stack: Stack, *, scenarios: Iterable[str] | None = None, log_dir: Path | None = None,
              on_result: Callable[[dict], None] | None = None) -> dict:
    """``{"stack": name, "results": [row, ...]}`` for the given (default: every shipped) scenario."""
    results = []
    for name in scenarios or shipped_scenarios():
        summary = run_scenario(load_shipped_scenario(name), stack=stack,
                               log_dir=None if log_dir is None else log_dir / name)
        row = result_row(summary)
        results.append(row)
        if on_result is not None:
            on_result(row)
    return {"stack": stack.name, "results": results}
