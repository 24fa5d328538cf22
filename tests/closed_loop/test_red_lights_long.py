"""Slow tier: the red-light regressions with both deterministic stacks. The vehicle stops with its front
bumper at least 0.1 m before the line, within 0.1 m of where its plan said, holds 0.0 m/s until green, and
never jerks beyond the nuPlan comfort limit.

``red_light_stop_and_go`` is where the overrun was seen (the bumper crept over the line and the planner
then treated the red as passed); ``red_light_end_of_yellow`` turns the light yellow so that, driving on,
the vehicle would reach the line as it turns red."""

from __future__ import annotations

import pytest

#: nuPlan's comfort limit on |longitudinal jerk| (m/s^3).
COMFORT_JERK = 4.13
#: The front bumper stops at least this far before the line (m).
LINE_CLEARANCE = 0.1
#: Where the car stops against where the plan of its final approach said (m).
STOPPING_ERROR = 0.1


@pytest.mark.long
@pytest.mark.timeout(600)
@pytest.mark.parametrize("stack_name", ["fallback", "supervised-fallback-ref"])
@pytest.mark.parametrize("scenario", ["red_light_stop_and_go", "red_light_end_of_yellow"])
def test_stops_before_the_red_line_and_goes_on_green(drive, report_figure, stack_name, scenario):
    summary = drive(stack_name, scenario)
    metrics = summary["metrics"]
    at_line = [s for s in metrics["standstills"] if s["stop_line"] is not None]
    report_figure(f"{stack_name}, {scenario}: stop-line gaps "
                  f"{[round(s['stop_line_gap'], 3) for s in at_line]} m, stopping errors "
                  f"{[None if s['planned_error'] is None else round(s['planned_error'], 4) for s in at_line]} m, "
                  f"peak jerk {metrics['max_abs_longitudinal_jerk']:.2f} m/s^3, held "
                  f"{[round(s['held'], 2) for s in at_line]} s")
    assert summary["success"], summary["failures"]
    assert metrics["red_light_violations"] == 0
    assert at_line, "the vehicle never stood at the light"
    assert all(s["stop_line_gap"] >= LINE_CLEARANCE for s in at_line)
    assert all(s["planned_error"] is not None and abs(s["planned_error"]) <= STOPPING_ERROR for s in at_line)
    # It stands still until the light turns green (RED_YELLOW ends at 17 s, or 22 s in the yellow variant):
    # at exactly 0.0 m/s, with no creep, for the rest of the red.
    green = {"red_light_stop_and_go": 17.0, "red_light_end_of_yellow": 22.0}[scenario]
    first = at_line[0]
    assert first["time"] + first["held"] >= green - 0.2 and first["creep"] <= 0.01
    assert metrics["max_abs_longitudinal_jerk"] <= COMFORT_JERK
