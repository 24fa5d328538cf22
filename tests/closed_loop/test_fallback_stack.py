"""The deterministic branch in closed loop: safety fallback -> switch -> controller -> CAN -> simulator, in
lock-step, on the in-process engine: test_engines.py drives the stopped vehicle on DDS too and requires the
same commands. Its reactions to faults: test_fault_matrix.py."""

from __future__ import annotations

import pytest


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
