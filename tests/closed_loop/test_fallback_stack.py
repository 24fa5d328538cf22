"""The deterministic branch in closed loop: safety fallback -> switch -> controller -> CAN -> simulator, in
lock-step, on the in-process engine: test_engines.py drives the stopped vehicle on DDS too and requires the
same commands; the faults are injected at the simulator's transport edge, the same on both engines."""

from __future__ import annotations

import dataclasses

import pytest

from planning_sim.run import run_scenario
from planning_sim.scenario import Fault, load_shipped_scenario
from planning_sim.stacks import stack


def test_stops_behind_a_stopped_vehicle(drive):
    # In process: test_engines.py drives this very scene on DDS too and requires the same commands.
    summary = drive("fallback", "stopped_vehicle")
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0


@pytest.mark.long
def test_test_track_lap_tracks_the_centerline_at_speed(drive):
    summary = drive("fallback", "test_track_lap")
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
    assert summary["lateral_error_rms"] < 0.3
    assert summary["max_speed"] * 3.6 >= 45.0


@pytest.mark.long
@pytest.mark.parametrize("name", ["urban_lane_following", "red_light_stop_and_go", "follow_slower_lead",
                                  "yield_at_junction"])
def test_reaches_the_success_criteria(name, drive):
    summary = drive("fallback", name)
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0 and summary["metrics"]["red_light_violations"] == 0


@pytest.mark.long
@pytest.mark.parametrize("name", ["test_track_demo", "cut_in", "unprotected_left_turn", "pedestrian_crosswalk"])
def test_other_scenarios_end_without_collision(name, drive):
    assert drive("fallback", name)["metrics"]["collisions"] == 0


FAULT_AT = 3.0


def _series(bag_path):
    from planning_common.recording import BagReader, deserialize
    from planning_common.ros.conversions import time_to_seconds

    def stamp(message):
        return time_to_seconds(message.header.stamp)

    series = {"decisions": [], "commands": [], "egos": []}
    with BagReader(bag_path) as bag:
        for record in bag.messages(["/planning/switch_decision", "/control/actuator_command", "/env/ego_state"]):
            m = deserialize(record)
            if record.topic == "/planning/switch_decision":
                series["decisions"].append((stamp(m), m.selected_source))
            elif record.topic == "/control/actuator_command":
                series["commands"].append((stamp(m), m.mode, m.acceleration))
            else:
                series["egos"].append((stamp(m), m.velocity, m.acceleration))
    return series


#: Who must react to each fault (the designed reaction, not "whoever does"): without an ego state the
#: fallback publishes nothing and the controller's controlled stop takes over; NaN objects and an empty
#: route are the fallback's to answer, with its own SAFE_STOP trajectory.
FAULT_REACTION = {"stop_ego_state": "controlled_stop", "nan_objects": "safe_stop", "empty_route": "safe_stop"}


@pytest.mark.parametrize("kind", list(FAULT_REACTION))
def test_a_fault_leads_to_its_designed_safe_stop_within_half_a_second(kind, tmp_path, report_figure):
    """The designed reaction (FAULT_REACTION) within 0.5 s of simulated time: the switch selects the
    fallback's SAFE_STOP, or the controller reports its controlled stop; then the commanded deceleration
    stays at least 0.5 m/s^2 until the car is slow, and the car comes to a standstill. No node dies."""
    from planning_msgs.msg import ActuatorCommand, Trajectory

    scenario = dataclasses.replace(load_shipped_scenario("follow_slower_lead"), duration=FAULT_AT + 12.0,
                                   faults=(Fault(at=FAULT_AT, kind=kind),))
    summary = run_scenario(scenario, stack=stack("fallback"), record=tmp_path / "bag", engine="inprocess")
    assert summary["node_deaths"] == {}, "a node process died"
    assert summary["metrics"]["collisions"] == 0
    series = _series(summary["recording"])
    if FAULT_REACTION[kind] == "safe_stop":
        reactions = [t for t, source in series["decisions"]
                     if t >= FAULT_AT and source == Trajectory.SOURCE_SAFE_STOP]
    else:
        reactions = [t for t, mode, _ in series["commands"]
                     if t >= FAULT_AT and mode == ActuatorCommand.MODE_CONTROLLED_STOP]
    assert reactions, f"no {FAULT_REACTION[kind]} after the fault"
    reacted = min(reactions)
    report_figure(f"fault {kind} at {FAULT_AT} s: safe stop after {reacted - FAULT_AT:.2f} s, "
                  f"final speed {summary['final_speed']:.2f} m/s, collisions {summary['metrics']['collisions']}")
    assert reacted - FAULT_AT <= 0.5, f"safe stop began {reacted - FAULT_AT:.2f} s after the fault"
    speed_at = dict((round(t, 2), v) for t, v, _ in series["egos"])
    before = [v for t, v, _ in series["egos"] if t <= FAULT_AT]
    assert before and before[-1] > 3.0  # it was driving when the fault came
    # From 0.5 s after the reaction (deceleration builds up jerk-limited) the commands keep braking.
    for t, mode, acceleration in series["commands"]:
        if t < reacted + 0.5:
            continue
        v = speed_at.get(round(t, 2))
        if v is None:  # no ego state (the fault itself): the controller must be in its controlled stop
            assert mode == ActuatorCommand.MODE_CONTROLLED_STOP, t
        elif v >= 1.0:
            assert acceleration <= -0.5, (t, v, acceleration)
    # Both stops brake at least 1 m/s^2 down to rest and then hold the brake.
    assert summary["final_speed"] < 0.05, "the car did not come to a standstill"
