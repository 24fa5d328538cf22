"""The supervised branch in closed loop, with the fallback's trajectory as the reference:
safety fallback -> trajectory supervision -> switch -> controller -> CAN -> simulator, in lock-step (stack
``supervised-fallback-ref``): one process per node over DDS for the stopped vehicle, the in-process engine
for the long drives (test_engines.py drives the demo on both and requires the same commands)."""

from __future__ import annotations

import numpy as np
import pytest

STACK = "supervised-fallback-ref"
#: The supervised trajectory must be the one selected in at least this share of switch cycles.
MIN_SUPERVISED_SHARE = 0.9


def test_stops_behind_a_stopped_vehicle(drive):
    summary = drive(STACK, "stopped_vehicle", engine="ros")  # the deployed wiring: one process per node, DDS
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
    assert summary["supervised_share"] >= MIN_SUPERVISED_SHARE


@pytest.mark.long
def test_test_track_lap(drive):
    summary = drive(STACK, "test_track_lap")
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
    assert summary["supervised_share"] >= MIN_SUPERVISED_SHARE


@pytest.mark.long
@pytest.mark.timeout(600)
def test_test_track_demo_outputs_pass_the_independent_check(drive, report_figure, tmp_path):
    """The demo drive completes, and over its first 500 supervision cycles at least 95 % of the solves
    succeed and every successful output, read back from the recording, satisfies every constraint
    group within 1e-4 by the independent checker."""
    summary = drive(STACK, "test_track_demo", record=tmp_path / "bag")
    assert summary["success"], summary["failures"]
    assert summary["metrics"]["collisions"] == 0
    assert summary["supervised_share"] >= MIN_SUPERVISED_SHARE
    cycles, successes, worst = check_recorded_outputs(summary["recording"], cycles=500)
    report_figure(f"{STACK}, test_track_demo: {successes}/{cycles} solves succeeded; worst re-checked "
                  f"violation of a successful output {max(worst.values()):.2e} ({max(worst, key=worst.get)})")
    assert cycles == 500
    assert successes >= 0.95 * cycles
    assert max(worst.values()) <= 1e-4, worst


def check_recorded_outputs(bag_path, *, cycles: int) -> tuple[int, int, dict[str, float]]:
    """Status count, success count and the worst violation per group over the first ``cycles``
    statuses of a recording, each successful output re-checked against the objects it was planned
    with (the latest objects message at its stamp) and the route's corridor."""
    from planning_common.interfaces import T
    from planning_common.maps import HDMap
    from planning_common.recording import BagReader, deserialize
    from planning_common.ros.conversions import object_list_from_msg, route_from_msg, trajectory_from_msg
    from planning_common.vehicle import load_vehicle
    from trajectory_supervision_node.checker import CONSTRAINT_GROUPS, check_trajectory
    from planning_common.maps.route_tracker import route_corridor
    from trajectory_supervision_node.params import load_supervision_params

    vehicle, params = load_vehicle(), load_supervision_params()
    hdmap = HDMap.load_shipped("test_track")
    route, object_lists, outputs, statuses = None, [], {}, []
    topics = [T.ROUTE.value, T.OBJECTS.value, T.SUPERVISED.value, T.SUPERVISION_STATUS.value]
    with BagReader(bag_path) as bag:
        for record in bag.messages(topics):
            message = deserialize(record)
            if record.topic == T.ROUTE.value:
                route = route or route_from_msg(message)
            elif record.topic == T.OBJECTS.value:
                object_lists.append(object_list_from_msg(message))
            elif record.topic == T.SUPERVISED.value:
                outputs[message.sequence_number] = trajectory_from_msg(message)
            else:
                statuses.append(message)
    statuses = sorted(statuses, key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec))[:cycles]
    corridor = route_corridor(hdmap, route, vehicle)
    object_stamps = np.array([o.stamp for o in object_lists])
    worst, s_hint = {group: 0.0 for group in CONSTRAINT_GROUPS}, None
    for status in statuses:
        if not status.success:
            continue
        trajectory = outputs[status.output_sequence_number]
        planned_with = object_lists[int(np.searchsorted(object_stamps, trajectory.stamp + 1e-9)) - 1]
        window = None if s_hint is None else (s_hint - 10.0, s_hint + 60.0)
        s_hint = float(corridor.frenet((trajectory.x[0], trajectory.y[0]), s_range=window).s[0])
        report = check_trajectory(trajectory, vehicle=vehicle, params=params, corridor=corridor,
                                  objects=planned_with, first_point=1, corridor_s_hint=s_hint)
        for group, value in report.max_violation.items():
            worst[group] = max(worst[group], value)
    return len(statuses), sum(1 for s in statuses if s.success), worst
