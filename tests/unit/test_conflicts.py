"""Conflict zones of the ego's route and the order of passage through them (the demo's
right-of-way check): the zone where the challenger's turn joins the back straight is found, and
whoever covers it first is reported first."""

from __future__ import annotations

import numpy as np

from planning_common.geometry import OrientedBox
from planning_common.maps import HDMap
from planning_sim.conflicts import PassageLog, conflict_zones

DEMO_ROUTE = (1008, 1010, 1009, 1011, 1012, 1013, 1014, 1015, 1001)  # test_track_demo's ego route


def test_the_demo_route_conflicts_where_the_crossing_road_meets_the_back_straight():
    zones = conflict_zones(HDMap.load_shipped("test_track"), DEMO_ROUTE)
    pairs = {(z.route_lanelet, z.other_lanelet) for z in zones}
    assert (1013, 1019) in pairs  # the challenger's right turn onto the back straight
    assert all(z.route_lanelet in DEMO_ROUTE and z.other_lanelet not in DEMO_ROUTE for z in zones)
    assert all(len(z.points) > 0 for z in zones)


def test_the_first_to_cover_a_zone_is_reported_first():
    zone = next(z for z in conflict_zones(HDMap.load_shipped("test_track"), DEMO_ROUTE) if z.other_lanelet == 1019)
    log = PassageLog([zone])
    x, y = zone.centre
    away = OrientedBox(x - 100.0, y, 0.0, 4.5, 1.8)
    on = OrientedBox(x, y, 0.0, 4.5, 1.8)
    log.update(1.0, away, [(1, on), (2, away)])  # the challenger first
    log.update(2.0, on, [(1, away), (2, away)])  # then the ego
    log.update(3.0, away, [(2, on)])  # a second agent after the ego
    rows = {row["agent_id"]: row for row in log.summary()}
    assert rows[1]["first"] == "agent" and rows[1]["agent_time"] == 1.0 and rows[1]["ego_time"] == 2.0
    assert rows[2]["first"] == "ego" and rows[2]["agent_time"] == 3.0
    assert np.isfinite(zone.radius) and set(rows) == {1, 2}
