"""Slow tier: every shipped scenario, simulated to its end in lock-step with the reference-driver stack
(in process: the engines drive alike, tests/closed_loop/test_engines.py)."""

from __future__ import annotations

import json

import pytest

from planning_sim.run import run_scenario
from planning_sim.scenario import MissingDataError, load_shipped_scenario, shipped_scenarios
from planning_sim.stacks import stack


@pytest.mark.long
@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", shipped_scenarios())
def test_shipped_scenario_runs_to_its_end(name):
    try:
        scenario = load_shipped_scenario(name)
    except MissingDataError as error:  # a scenario on a real map, where ../shared/data is absent
        pytest.skip(str(error))
    summary = run_scenario(scenario, stack=stack("reference-driver"), engine="inprocess")
    print(f"{name}: finished by {summary['finished']} at {summary['sim_time']:.1f} s, success {summary['success']}, "
          f"failures {summary['failures']}, wall {summary['wall_time_s']:.1f} s")
    json.dumps(summary, allow_nan=False)  # the summary file is strict JSON
    assert summary["node_deaths"] == {}
    assert summary["missed_deadlines"] == []
    assert summary["finished"] in ("goal", "duration")
    assert summary["metrics"]["collisions"] == 0
    assert sum(summary["can"]["rejected_frames"].values()) == 0
