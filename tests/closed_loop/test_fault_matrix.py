"""The fault matrix (README, "Faults and their reactions"): per fault, the stack's defined reaction in closed
loop. Faults of the environment model are injected at the simulator's transport edge (the same on both
engines, so in process); a killed node is a SIGKILLed process of the stack on DDS; a model file that is
missing at start is refused by the planner node on either engine.

In every row: no node dies unless it was killed (or refused to start), and there is no collision; where a
stop is required, braking begins within 0.5 s of simulated time and the car comes to a standstill.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from planning_msgs.msg import ActuatorCommand, Trajectory

from planning_common.recording import BagReader, deserialize
from planning_common.ros.conversions import time_to_seconds
from planning_sim.node import SimulatorParams
from planning_sim.run import run_scenario
from planning_sim.scenario import Fault, load_shipped_scenario
from planning_sim.stacks import stack, with_model
from trajectory_supervision_node.params import load_supervision_params
from trajectory_switch_node import load_node_parameters as load_switch_parameters

#: s of simulated time at which every fault strikes: the ego drives at about 10 m/s then (follow_slower_lead).
FAULT_AT = 3.0
#: s of simulated time a required stop may take to begin (the issue's bound).
BRAKING_WITHIN = 0.5
FALLBACK_SOURCES = (Trajectory.SOURCE_FALLBACK, Trajectory.SOURCE_SAFE_STOP)


def _scenario(after: float = 12.0, faults: tuple[Fault, ...] = ()):
    return dataclasses.replace(load_shipped_scenario("follow_slower_lead"), duration=FAULT_AT + after, faults=faults)


def _series(bag_path) -> dict[str, list]:
    """Switch decisions (t, source), actuator commands (t, mode, acceleration), ego states (t, v, a) and the
    switch's diagnostics (t, message) of a recording, in order."""
    def stamp(message):
        return time_to_seconds(message.header.stamp)

    series = {"decisions": [], "commands": [], "egos": [], "switch_diagnostics": []}
    topics = ["/planning/switch_decision", "/control/actuator_command", "/env/ego_state", "/diagnostics"]
    with BagReader(bag_path) as bag:
        for record in bag.messages(topics):
            m = deserialize(record)
            if record.topic == "/planning/switch_decision":
                series["decisions"].append((stamp(m), m.selected_source))
            elif record.topic == "/control/actuator_command":
                series["commands"].append((stamp(m), m.mode, m.acceleration))
            elif record.topic == "/env/ego_state":
                series["egos"].append((stamp(m), m.velocity, m.acceleration))
            else:
                series["switch_diagnostics"] += [(stamp(m), s.message) for s in m.status
                                                 if s.name == "trajectory_switch"]
    return series


def _first_after(times: list[float], start: float) -> float | None:
    return min((t for t in times if t >= start), default=None)


def _assert_driving_at_the_fault(series: dict) -> None:
    before = [v for t, v, _ in series["egos"] if t <= FAULT_AT]
    assert before and before[-1] > 3.0, "it was not driving when the fault came"


def _assert_brakes_to_standstill(series: dict, summary: dict, reacted: float, *, measured: bool = False) -> None:
    """From 0.5 s after the reaction (deceleration builds up jerk-limited) the commanded acceleration -- with
    ``measured``, the car's own, where no command reaches it -- is at most -0.5 m/s^2 while the car is faster
    than 1 m/s, and it ends at rest."""
    speed_at = {round(t, 2): v for t, v, _ in series["egos"]}
    samples = ([(t, v, a) for t, v, a in series["egos"]] if measured
               else [(t, speed_at.get(round(t, 2)), a) for t, _, a in series["commands"]])
    for t, v, acceleration in samples:
        if t >= reacted + 0.5 and v is not None and v >= 1.0:
            assert acceleration <= -0.5, (t, v, acceleration)
    assert summary["final_speed"] < 0.05, "the car did not come to a standstill"


def _assert_clean(summary: dict, killed: str | None = None) -> None:
    assert summary["metrics"]["collisions"] == 0
    assert set(summary["node_deaths"]) == ({killed} if killed else set()), summary["node_deaths"]


# --------------------------------------------------------------------------- faults of the environment model

#: Who must react to each fault (the designed reaction, not "whoever does"): without an ego state the
#: fallback publishes nothing and the controller's controlled stop takes over; NaN objects and an empty
#: route are the fallback's to answer, with its own SAFE_STOP trajectory.
FAULT_REACTION = {"stop_ego_state": "controlled_stop", "nan_objects": "safe_stop", "empty_route": "safe_stop"}


@pytest.mark.parametrize("stack_name", ["fallback", pytest.param("hybrid", marks=pytest.mark.long)])
@pytest.mark.parametrize("kind", list(FAULT_REACTION))
def test_a_fault_of_the_environment_model_leads_to_its_designed_safe_stop_within_half_a_second(
        kind, stack_name, tmp_path, report_figure):
    """The designed reaction (FAULT_REACTION) within 0.5 s of simulated time: the switch selects the
    fallback's SAFE_STOP, or the controller reports its controlled stop; then the car brakes to a standstill."""
    summary = run_scenario(_scenario(faults=(Fault(at=FAULT_AT, kind=kind),)), stack=stack(stack_name),
                           record=tmp_path / "bag", engine="inprocess")
    _assert_clean(summary)
    series = _series(summary["recording"])
    _assert_driving_at_the_fault(series)
    if FAULT_REACTION[kind] == "safe_stop":
        reacted = _first_after([t for t, source in series["decisions"] if source == Trajectory.SOURCE_SAFE_STOP],
                               FAULT_AT)
    else:
        reacted = _first_after([t for t, mode, _ in series["commands"] if mode == ActuatorCommand.MODE_CONTROLLED_STOP],
                               FAULT_AT)
    assert reacted is not None, f"no {FAULT_REACTION[kind]} after the fault"
    report_figure(f"{stack_name}, fault {kind} at {FAULT_AT} s: {FAULT_REACTION[kind]} after {reacted - FAULT_AT:.2f} s, "
                  f"final speed {summary['final_speed']:.2f} m/s")
    assert reacted - FAULT_AT <= BRAKING_WITHIN, f"the stop began {reacted - FAULT_AT:.2f} s after the fault"
    if kind == "stop_ego_state":  # without an ego state the controller must stay in its controlled stop
        assert all(mode == ActuatorCommand.MODE_CONTROLLED_STOP for t, mode, _ in series["commands"]
                   if t >= reacted + 0.5)
    _assert_brakes_to_standstill(series, summary, reacted)


@pytest.mark.long
def test_lights_that_stop_reporting_are_driven_through_safely_by_the_hybrid_stack(drive):
    # The route's lights stop reporting while the ego approaches a red one: no crossing at red, no collision.
    summary = drive("hybrid", "red_light_stop_and_go", faults=(Fault(at=5.0, kind="stop_traffic_lights"),))
    assert summary["metrics"]["red_light_violations"] == 0 and summary["metrics"]["collisions"] == 0


# --------------------------------------------------------------------------- a node process killed (DDS)

SUPERVISION = load_supervision_params()
SWITCH = load_switch_parameters()
#: s: the switch's period, and how late each killed node's absence shows at the switch.
SWITCH_PERIOD = SWITCH.period


def _kill_run(module: str, kill_at, tmp_path, after: float = 12.0) -> tuple[dict, dict, float]:
    progress, killed = kill_at(module, FAULT_AT)
    summary = run_scenario(_scenario(after), stack=stack("hybrid"), record=tmp_path / "bag",
                           params=SimulatorParams(step_timeout=5.0), progress=progress)
    assert killed, f"no {module} process was found to kill"
    series = _series(summary["recording"])
    _assert_driving_at_the_fault(series)
    at_kill = [source for t, source in series["decisions"] if t < killed[0]]
    assert at_kill and at_kill[-1] == Trajectory.SOURCE_SUPERVISED, "the supervised plan was not selected at the kill"
    return summary, series, killed[0]


@pytest.mark.long
@pytest.mark.parametrize("module, name, allowed", [
    ("behavior_planner_node.node", "behavior_planner",  # its last reference goes stale at the supervision
     SUPERVISION.reference_timeout + 2 * SWITCH_PERIOD),
    ("trajectory_supervision_node.node", "trajectory_supervision",  # the supervised plan goes stale at the switch
     SWITCH.validator.age.max_age + 2 * SWITCH_PERIOD),
])
def test_a_killed_planning_layer_puts_the_switch_on_the_fallback_in_time(module, name, allowed, kill_at, tmp_path,
                                                                          report_figure):
    summary, series, killed = _kill_run(module, kill_at, tmp_path)
    _assert_clean(summary, killed=name)
    reacted = _first_after([t for t, source in series["decisions"] if source in FALLBACK_SOURCES], killed)
    assert reacted is not None, "the switch never selected the fallback"
    report_figure(f"hybrid, {name} killed at {killed:.2f} s: fallback selected after {reacted - killed:.2f} s "
                  f"(allowed {allowed:.2f} s), final speed {summary['final_speed']:.2f} m/s")
    assert reacted - killed <= allowed + 1e-6
    after = [source for t, source in series["decisions"] if t >= reacted]
    assert all(source in FALLBACK_SOURCES for source in after), "the supervised plan came back without its layer"


@pytest.mark.long
def test_a_killed_fallback_leaves_the_stack_driving_on_the_supervised_plan_and_is_flagged(kill_at, tmp_path,
                                                                                           report_figure):
    summary, series, killed = _kill_run("safety_fallback_node.node", kill_at, tmp_path)
    _assert_clean(summary, killed="safety_fallback")
    after = [source for t, source in series["decisions"] if t >= killed]
    supervised = sum(source == Trajectory.SOURCE_SUPERVISED for source in after) / len(after)
    flagged = _first_after([t for t, message in series["switch_diagnostics"] if "fallback lost" in message], killed)
    report_figure(f"hybrid, safety_fallback killed at {killed:.2f} s: supervised {supervised:.1%} of the cycles "
                  f"after; lost fallback flagged after {None if flagged is None else round(flagged - killed, 2)} s")
    assert supervised >= 0.9 and summary["final_speed"] > 3.0  # it kept driving
    assert flagged is not None and flagged - killed <= SWITCH.validator.age.max_age + 2 * SWITCH_PERIOD


@pytest.mark.long
@pytest.mark.parametrize("module, name", [
    ("trajectory_switch_node.node", "trajectory_switch"),  # the controller's controlled stop on its last plan
    ("ackermann_controller_node.node", "ackermann_controller"),  # no CAN frames: the vehicle's own timeout brake
])
def test_a_killed_switch_or_controller_brakes_the_car_to_a_standstill(module, name, kill_at, tmp_path,
                                                                       report_figure):
    summary, series, killed = _kill_run(module, kill_at, tmp_path)
    _assert_clean(summary, killed=name)
    if name == "trajectory_switch":
        reacted = _first_after([t for t, mode, _ in series["commands"] if mode == ActuatorCommand.MODE_CONTROLLED_STOP],
                               killed)
    else:  # the plant's deceleration: no command reaches it after the simulator's command timeout
        reacted = _first_after([t for t, v, acceleration in series["egos"] if acceleration <= -0.5], killed)
    assert reacted is not None, f"no braking after the {name} was killed"
    report_figure(f"hybrid, {name} killed at {killed:.2f} s: braking after {reacted - killed:.2f} s, final speed "
                  f"{summary['final_speed']:.2f} m/s")
    assert reacted - killed <= BRAKING_WITHIN
    _assert_brakes_to_standstill(series, summary, reacted, measured=name == "ackermann_controller")


# --------------------------------------------------------------------------- corrupted CAN frames

#: The simulator's command timeout: with no valid frame for this long the vehicle takes its own brake.
COMMAND_TIMEOUT = SimulatorParams().command_timeout


@pytest.mark.parametrize("stack_name", ["fallback", pytest.param("hybrid", marks=pytest.mark.long)])
@pytest.mark.parametrize("kind, reason", [("can_bad_crc", "crc_error"), ("can_repeated_counter", "repeated_counter")])
def test_corrupted_command_frames_are_rejected_and_counted_and_the_vehicle_brakes(kind, reason, stack_name, tmp_path,
                                                                                  report_figure):
    """From FAULT_AT on every command frame reaches the vehicle corrupted: each is rejected for its reason and
    counted, none acts, and the vehicle's own timeout brake stops the car within the command timeout."""
    summary = run_scenario(_scenario(faults=(Fault(at=FAULT_AT, kind=kind),)), stack=stack(stack_name),
                           record=tmp_path / "bag", engine="inprocess")
    _assert_clean(summary)
    series = _series(tmp_path / "bag")
    _assert_driving_at_the_fault(series)
    rejected = summary["can"]["rejected_frames"]
    assert rejected[reason] > 0 and sum(rejected.values()) == rejected[reason], rejected
    # Frames of every step after the fault, bar the one in flight: two command ids per controller cycle.
    assert rejected[reason] >= 2 * (summary["sim_time"] - FAULT_AT - 0.1) / 0.02 - 2
    reacted = _first_after([t for t, _, acceleration in series["egos"] if acceleration <= -0.5], FAULT_AT)
    assert reacted is not None, "the vehicle did not brake"
    report_figure(f"{stack_name}, {kind}: {rejected[reason]} frames rejected ({reason}), braking "
                  f"{reacted - FAULT_AT:.2f} s after the fault, final speed {summary['final_speed']:.2f} m/s")
    assert reacted - FAULT_AT <= COMMAND_TIMEOUT + BRAKING_WITHIN
    _assert_brakes_to_standstill(series, summary, reacted, measured=True)


# --------------------------------------------------------------------------- a model file missing at start


@pytest.mark.parametrize("engine", ["inprocess", pytest.param("ros", marks=pytest.mark.long)])
def test_a_missing_model_file_keeps_the_planner_from_starting_and_the_stack_drives_on_the_fallback(engine, tmp_path):
    missing = Path(tmp_path / "no_model")
    summary = run_scenario(load_shipped_scenario("stopped_vehicle"), stack=with_model(stack("hybrid"), missing),
                           engine=engine)
    assert summary["node_deaths"] == {"behavior_planner": 2}  # the status of a refused start, on both engines
    assert [d["participant"] for d in summary["dead_participants"]] == ["/behavior_planner"]
    assert set(summary["switch_decisions"]) == {"FALLBACK"} and summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
