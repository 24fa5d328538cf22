"""Run every shipped scenario, or scenario files, against a stack and tabulate the results (``hplan suite``)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from planning_sim.run import run_scenario
from planning_sim.scenario import MissingDataError, ScenarioError, load_scenario, load_shipped_scenario, shipped_scenarios
from planning_sim.stacks import Stack, with_events_folder, with_model


def result_row(summary: dict) -> dict:
    """The suite's per-scenario record: the issue's fixed keys, then the full summary."""
    metrics = summary["metrics"]
    return {
        "scenario": summary["scenario"],
        "success": summary["success"],
        "collisions": metrics["collisions"],
        "at_fault_collisions": metrics["at_fault_collisions"],
        "not_at_fault_collisions": metrics["not_at_fault_collisions"],
        "min_ttc_s": metrics["min_ttc"],
        "red_light_violations": metrics["red_light_violations"],
        "progress_m": metrics["progress"],
        "time_to_goal_s": metrics["time_to_goal"],
        "max_abs_long_accel": metrics["max_abs_longitudinal_acceleration"],
        "max_abs_lat_accel": metrics["max_abs_lateral_acceleration"],
        "max_abs_jerk": metrics["max_abs_longitudinal_jerk"],
        "standstills": len(metrics["standstills"]),
        "max_abs_stopping_error_m": metrics["max_abs_stopping_error"],
        "unplanned_standstills": metrics["unplanned_standstills"],
        "min_stop_line_gap_m": min((s["stop_line_gap"] for s in metrics["standstills"]
                                    if s["stop_line_gap"] is not None), default=None),
        "max_creep_at_standstill_m": metrics["max_creep_at_standstill"],
        "fallback_share": summary["fallback_share"],
        "lateral_error_rms_m": summary["lateral_error_rms"],
        # the learned reference vs the supervised trajectory (stacks with a learned planner and a supervision)
        "reference_deviation_median_m": (summary.get("reference_deviation") or {}).get("median_m"),
        "failures": summary["failures"],
        "missed_deadlines": len(summary["missed_deadlines"]),
        "node_deaths": summary.get("node_deaths", {}),
        "summary": summary,
    }


def stopping_figures(rows: Iterable[dict]) -> dict:
    """The stopping error (m, where the ego came to rest minus where its plan said, along the plan) over
    every standstill of the suite: count, median, p99 and max of its magnitude, and the standstills
    without a plan to compare with."""
    standstills = [s for row in rows for s in row["summary"]["metrics"]["standstills"]]
    errors = np.abs([s["planned_error"] for s in standstills if s["planned_error"] is not None])
    figures = {"standstills": len(standstills), "compared": int(errors.size),
               "unplanned": len(standstills) - int(errors.size)}
    if errors.size:
        figures.update(median=float(np.median(errors)), p99=float(np.percentile(errors, 99)), max=float(errors.max()))
    return figures


def scenario_files(paths: Iterable[str | Path]) -> list[Path]:
    """Scenario files: each path that is a file, and the ``*.yaml`` files below each folder (recursively,
    sorted), e.g. what ``hplan data import`` or ``hplan data expert`` wrote. ValueError for a path
    that does not exist or a folder without any."""
    found: list[Path] = []
    for path in map(Path, paths):
        if path.is_file():
            found.append(path)
        elif path.is_dir():
            below = sorted(path.rglob("*.yaml"))
            if not below:
                raise ValueError(f"{path}: no scenario files (*.yaml) below it")
            found += below
        else:
            raise ValueError(f"{path}: no such file or folder")
    return list(dict.fromkeys(found))


def run_suite(stack: Stack, *, scenarios: Iterable[str | Path] | None = None, log_dir: Path | None = None,
              on_result: Callable[[dict], None] | None = None,
              on_skip: Callable[[dict], None] | None = None, engine: str = "ros",
              events: Path | None = None, record: Path | None = None, model: Path | None = None) -> dict:
    """``{"stack": name, "engine": engine, "results": [row, ...], "skipped": [{"scenario", "reason"}, ...],
    "stopping_error": {...}}`` for the given scenarios (shipped names or scenario files, ``Path``; default: every
    shipped one). A scenario whose data is absent (a real map beside the project, ``MissingDataError``), or a
    file that is no valid scenario, is skipped with the reason, never silently, and the rest runs.

    ``events``: the switch writes each scenario's fallback-event bags into ``events/<scenario>/`` (the
    retraining loop's input, ``hplan retrain --events``); a stack without a switch is refused.
    ``record``: each scenario's drive is recorded into ``record/<scenario>/`` (``hplan retrain --recordings``).
    ``model``: the behaviour planner runs this model instead of its parameter file's (a stack without
    one is refused)."""
    if model is not None:
        stack = with_model(stack, model)
    if events is not None:
        with_events_folder(stack, events)  # refuses a stack without a switch before the first drive
    results, skipped = [], []
    for name in scenarios or shipped_scenarios():
        try:
            scenario = load_scenario(name) if isinstance(name, Path) else load_shipped_scenario(name)
        except (MissingDataError, ScenarioError, OSError) as error:  # absent data, a malformed or unreadable file
            skipped.append({"scenario": name, "reason": str(error)})
            if on_skip is not None:
                on_skip(skipped[-1])
            continue
        selected = stack if events is None else with_events_folder(stack, events / scenario.name)
        summary = run_scenario(scenario, stack=selected, log_dir=None if log_dir is None else log_dir / scenario.name,
                               engine=engine, record=None if record is None else record / scenario.name)
        row = result_row(summary)
        results.append(row)
        if on_result is not None:
            on_result(row)
    return {"stack": stack.name, "engine": engine, "results": results, "skipped": skipped,
            "stopping_error": stopping_figures(results)}
