"""The simulator in lock-step with nodes in other processes: determinism and missed deadlines."""

from __future__ import annotations

import dataclasses

import pytest

from planning_common.recording import BagReader, deserialize
from planning_common.ros.samples import same_message
from planning_sim.node import SimulatorParams
from planning_sim.run import run_scenario
from planning_sim.scenario import load_shipped_scenario
from planning_sim.stacks import stack


def _recorded(bag_path) -> dict[str, list]:
    """Every recorded message by topic, in order; log times are left out. /clock's repeats are dropped:
    while it waits for an answer the simulator re-sends the same time every 50 ms of wall time (a guard
    against a lost best-effort tick), so how often depends on the machine, and a repeat carries nothing
    new -- every distinct time, in order, must still match."""
    by_topic: dict[str, list] = {}
    with BagReader(bag_path) as bag:
        for message in bag.messages():
            decoded = deserialize(message)
            kept = by_topic.setdefault(message.topic, [])
            if message.topic == "/clock" and kept and same_message(kept[-1], decoded):
                continue
            kept.append(decoded)
    return by_topic


def _two_runs(tmp_path, stack_name: str, duration: float) -> tuple[dict, dict]:
    """The recordings of two runs of the test-track demo with one stack; neither missed a deadline."""
    scenario = dataclasses.replace(load_shipped_scenario("test_track_demo"), duration=duration)
    runs = []
    for name in ("first", "second"):
        summary = run_scenario(scenario, stack=stack(stack_name), record=tmp_path / name,
                               log_dir=tmp_path / f"{name}-logs")
        assert summary["missed_deadlines"] == [] and summary["node_deaths"] == {}
        assert summary["can"]["late_frames"] == 0  # every command acted at its step (else the runs may differ)
        runs.append(_recorded(tmp_path / name))
    return runs[0], runs[1]


def test_two_runs_record_identical_messages_and_sim_stamps(tmp_path):
    first, second = _two_runs(tmp_path, "reference-driver", 6.0)
    assert set(first) == set(second)
    for topic in ("/env/ego_state", "/env/objects", "/env/traffic_lights", "/env/route", "/clock",
                  "/control/actuator_command"):
        assert first.get(topic), f"nothing recorded on {topic}"
    assert len(first["/env/ego_state"]) == 300  # steps at 0, 0.02, ..., 5.98 s
    assert len(first["/control/actuator_command"]) >= 290  # the driver answered (nearly) every step
    for topic in first:
        assert len(first[topic]) == len(second[topic]), topic
        for index, (a, b) in enumerate(zip(first[topic], second[topic])):
            assert same_message(a, b), f"{topic}[{index}] differs between the runs"
    # the ego really drove, under the driver's commands: the runs are not trivially identical
    start, end = first["/env/ego_state"][0].pose.position, first["/env/ego_state"][-1].pose.position
    assert ((end.x - start.x) ** 2 + (end.y - start.y) ** 2) ** 0.5 > 40.0
    assert len({round(c.steering_angle, 6) for c in first["/control/actuator_command"]}) > 10


#: The chained stack's topics compared between runs, and the fields that are wall-clock figures (the
#: solver's time and whether it exceeded the real-time budget), which lock-step leaves free to differ.
CHAINED_TOPICS = ("/env/ego_state", "/env/objects", "/clock", "/planning/fallback", "/planning/supervised",
                  "/planning/supervision_status", "/planning/selected", "/planning/switch_decision",
                  "/control/actuator_command")
WALL_CLOCK_FIELDS = {"/planning/supervision_status": ("solve_time", "realtime_budget_exceeded")}


def _without_wall_clock(topic: str, message):
    for field in WALL_CLOCK_FIELDS.get(topic, ()):
        setattr(message, field, type(getattr(message, field))())
    return message


def test_two_runs_of_the_chained_stack_see_the_same_messages_in_the_same_order(tmp_path):
    """Fallback, supervision, switch and controller are due at the same simulated times; the stack's order
    (planning_common.ros.lockstep) decides who runs first, so the switch sees the same plans in both runs."""
    first, second = _two_runs(tmp_path, "supervised-fallback-ref", 4.0)
    for topic in CHAINED_TOPICS:
        assert first.get(topic), f"nothing recorded on {topic}"
        assert len(first[topic]) == len(second[topic]), topic
        for index, (a, b) in enumerate(zip(first[topic], second[topic])):
            assert same_message(_without_wall_clock(topic, a), _without_wall_clock(topic, b)), \
                f"{topic}[{index}] differs between the runs"
    assert len(first["/planning/selected"]) >= 35  # the switch selected (nearly) every cycle of 4 s
    sources = {m.selected_source for m in first["/planning/switch_decision"]}
    assert 2 in sources  # SOURCE_SUPERVISED: the chain really ran through the supervision


def test_a_slow_node_misses_exactly_the_deadlines_it_sleeps_through(ros_process):
    slow = ros_process("tests.peers.slow_lockstep_node", "--ros-args", "-p", "slow_at:=[0.5, 1.2]", "-p", "sleep:=1.5")
    scenario = dataclasses.replace(load_shipped_scenario("test_track_lap"), duration=2.0)
    summary = run_scenario(scenario, participants=("/slow_node",),
                           params=SimulatorParams(step_timeout=1.0, can_interface="virtual"))
    assert slow.alive()
    assert [(m["participant"], m["due_s"]) for m in summary["missed_deadlines"]] == \
        [("/slow_node", 0.5), ("/slow_node", 1.2)]
    assert summary["sim_time"] == pytest.approx(2.0)


def test_a_node_killed_mid_run_is_no_longer_waited_for_and_the_summary_names_it(kill_at):
    scenario = dataclasses.replace(load_shipped_scenario("test_track_demo"), duration=6.0)
    kill_the_fallback_at_2_s, killed = kill_at("safety_fallback_node.node", 2.0)
    summary = run_scenario(scenario, stack=stack("fallback"), params=SimulatorParams(step_timeout=5.0),
                           progress=kill_the_fallback_at_2_s)
    assert killed, "the fallback was never found to kill"
    assert summary["sim_time"] == pytest.approx(6.0)
    assert [d["participant"] for d in summary["dead_participants"]] == ["/safety_fallback"]
    assert 2.0 <= summary["dead_participants"][0]["noticed_at_s"] <= 2.5
    assert "safety_fallback" in summary["node_deaths"]
    # No step waited out its 5 s patience for the dead node: at most the deadline it died owing.
    assert [m for m in summary["missed_deadlines"] if m["participant"] == "/safety_fallback"] == []
