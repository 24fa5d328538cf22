"""planning_sim.stacks: the node command lines, the interface table's wiring and per-stack remaps."""

from __future__ import annotations

import pytest

from planning_common.interfaces import T, remappings
from planning_sim.scenario import load_shipped_scenario, shipped_scenarios
from planning_sim.stacks import STACKS, NodeLaunch, stack


def _rules(command: list[str]) -> dict[str, str]:
    """port -> topic of every ``-r port:=topic`` in a command line (the node-name rule left out)."""
    rules = [command[i + 1] for i, arg in enumerate(command) if arg == "-r"]
    return dict(rule.split(":=", 1) for rule in rules if not rule.startswith("__node"))


def test_supervised_fallback_ref_wires_the_fallback_in_as_the_reference():
    selected = stack("supervised-fallback-ref")
    assert [node.name for node in selected.nodes] == ["safety_fallback", "trajectory_supervision",
                                                      "trajectory_switch", "ackermann_controller"]
    supervision = selected.nodes[1]
    scenario = load_shipped_scenario(shipped_scenarios()[0])
    command = supervision.command(scenario=scenario)
    assert command[1:3] == ["-m", "trajectory_supervision_node.node"]
    rules = _rules(command)
    expected = dict(rule.split(":=", 1) for rule in remappings("trajectory_supervision"))
    assert rules.pop("~/input/reference") == T.FALLBACK.value == "/planning/fallback"
    assert expected.pop("~/input/reference") == T.REFERENCE.value
    assert rules == expected  # every other port as in the interface table
    assert rules["~/output/trajectory"] == T.SUPERVISED.value and rules["~/output/status"] == T.SUPERVISION_STATUS.value
    assert f"map:={scenario.map.label}" in command and "lockstep:=true" in command
    assert command.count("-r") == len(remappings("trajectory_supervision")) + 1  # one rule per port, plus __node
    # The switch still gets the fallback directly, and the supervised trajectory and status from the supervision.
    switch = _rules(selected.nodes[2].command())
    assert switch["~/input/fallback"] == T.FALLBACK.value and switch["~/input/supervised"] == T.SUPERVISED.value
    assert switch["~/input/supervision_status"] == T.SUPERVISION_STATUS.value


def test_nodes_without_remaps_keep_the_interface_table():
    for selected in STACKS.values():
        for node in selected.nodes:
            if not node.remaps and node.name != "reference_driver":
                assert _rules(node.command()) == dict(r.split(":=", 1) for r in remappings(node.name))


def test_a_remap_of_an_unknown_port_is_refused():
    with pytest.raises(KeyError, match="no port"):
        NodeLaunch("trajectory_supervision_node.node", "trajectory_supervision", remaps=(("~/input/refrence", "/x"),))

