"""trajectory_supervision_node.markers: a DELETEALL first, then the output's covering circles at a few
stages and the corridor edges on success, or only the reason as text on failure."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from visualization_msgs.msg import Marker

from planning_common.trajectory import TrajectorySource

from trajectory_supervision_node.markers import CIRCLE_STAGES, circle_stages, supervision_markers

STAMP = Time(sec=12, nanosec=500_000_000)


def _result(success: bool, **changes):
    from trajectory_supervision_node.core import Initialization, SupervisionReport, SupervisionResult

    report = SupervisionReport(stamp=12.5, reference_sequence_number=3, reference_source=TrajectorySource.FALLBACK,
                               output_sequence_number=9 if success else 0,
                               success=success, solver_status="Solve_Succeeded" if success else "Infeasible",
                               iterations=12, solve_time=0.02, realtime_budget_exceeded=False,
                               initialization=Initialization.VEHICLE_STATE, max_violation={}, max_slack={},
                               reason="" if success else "corridor infeasible at stage 7")
    n = 51
    xs = np.linspace(0.0, 50.0, n)
    circles = np.stack([np.column_stack((xs + offset, np.full(n, 2.0))) for offset in (-1.0, 0.5, 2.0)], axis=1)
    values = dict(trajectory=None, report=report, ego_circles=circles if success else None, ego_radius=1.25,
                  corridor_left=np.column_stack((xs, np.full(n, 4.0))) if success else None,
                  corridor_right=np.column_stack((xs, np.full(n, -1.5))) if success else None)
    values.update(changes)
    return SupervisionResult(**values)


def test_success_draws_circles_at_a_few_stages_and_both_corridor_edges():
    result = _result(True)
    markers = supervision_markers(result, STAMP).markers
    assert markers[0].action == Marker.DELETEALL and markers[0].header.frame_id == "map"
    circles = [m for m in markers if m.ns == "ego_circles"]
    stages = circle_stages(51)
    assert list(stages) == [0, 10, 20, 30, 40, 50] and len(stages) == CIRCLE_STAGES
    assert len(circles) == len(stages) * 3 and len({m.id for m in circles}) == len(circles)
    assert all(m.type == Marker.CYLINDER and m.scale.x == m.scale.y == 2.5 for m in circles)
    np.testing.assert_allclose([[m.pose.position.x, m.pose.position.y] for m in circles],
                               result.ego_circles[stages].reshape(-1, 2))
    corridor = [m for m in markers if m.ns == "corridor"]
    assert [(m.id, m.type) for m in corridor] == [(0, Marker.LINE_STRIP), (1, Marker.LINE_STRIP)]
    assert len(corridor[0].points) == 51 and corridor[0].points[-1].x == 50.0 and corridor[0].points[0].y == 4.0
    assert corridor[1].points[3].y == -1.5
    assert len(markers) == 1 + len(circles) + 2 and not any(m.ns == "reason" for m in markers)
    assert all(m.header.stamp == STAMP and m.header.frame_id == "map" for m in markers)


def test_failure_clears_and_shows_only_the_reason():
    markers = supervision_markers(_result(False), STAMP, "odom", text_position=(3.0, -2.0)).markers
    assert [m.action for m in markers] == [Marker.DELETEALL, Marker.ADD]
    text = markers[1]
    assert text.type == Marker.TEXT_VIEW_FACING and text.ns == "reason" and "corridor infeasible at stage 7" in text.text
    assert (text.pose.position.x, text.pose.position.y) == (3.0, -2.0) and text.header.frame_id == "odom"


def test_missing_corridor_and_short_outputs():
    result = _result(True, corridor_left=None, corridor_right=np.zeros((0, 2)), ego_circles=np.zeros((2, 1, 2)))
    markers = supervision_markers(result, STAMP).markers
    assert [m.ns for m in markers[1:]] == ["ego_circles", "ego_circles"]  # both stages, no corridor
    assert list(circle_stages(0)) == [] and list(circle_stages(1)) == [0]


@pytest.mark.parametrize("n", [2, 5, 6, 7, 101])
def test_drawn_stages_include_first_and_last(n):
    stages = circle_stages(n)
    assert stages[0] == 0 and stages[-1] == n - 1 and len(stages) == min(n, CIRCLE_STAGES)
