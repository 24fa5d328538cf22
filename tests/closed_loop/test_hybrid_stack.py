"""The paper's stack in closed loop with the shipped model: behaviour planner -> supervision ->
switch, the fallback in parallel -> controller -> CAN -> simulator, in lock-step (stack ``hybrid``): one
process per node over DDS for the stopped vehicle, the in-process engine for the demo; and the
learned-unsupervised ablation (simulation only)."""

from __future__ import annotations

import pytest

#: The issue's bar: the fallback is selected in at most 10 % of switch cycles on these scenarios.
MIN_SUPERVISED_SHARE = 0.9


def test_hybrid_stops_behind_a_stopped_vehicle(drive):
    summary = drive("hybrid", "stopped_vehicle", engine="ros")  # the deployed wiring: one process per node, DDS
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0 and not summary["node_deaths"]
    assert summary["supervised_share"] >= MIN_SUPERVISED_SHARE


@pytest.mark.long
@pytest.mark.timeout(600)
def test_hybrid_drives_the_demo_and_gives_the_challenger_priority(drive):
    summary = drive("hybrid", "test_track_demo")
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
    assert summary["supervised_share"] >= MIN_SUPERVISED_SHARE
    passages = [p for p in summary["metrics"]["conflict_passages"] if p["agent_id"] == 1]
    assert passages and all(p["first"] == "agent" for p in passages), passages


@pytest.mark.long
def test_the_learned_unsupervised_ablation_runs_without_supervision(drive):
    summary = drive("learned-unsupervised", "stopped_vehicle")
    assert not summary["node_deaths"] and summary["missed_deadlines"] == []
    assert summary["switch_decisions"].get("LEARNED_REFERENCE", 0) > 0  # the learned reference itself was driven
