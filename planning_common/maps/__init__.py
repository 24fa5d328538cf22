"""Lanelet2 map access for the planners, the simulator and the scenarios (no ROS).

* ``HDMap``: a loaded map (``HDMap.load(path, origin)``, ``HDMap.load_shipped(name)``)
  with lanes, lane graph, regulatory elements, speed limits, pose matching,
  route planning (``plan_route`` -> ``RoutePlan``) and corridors.
* ``Corridor``: reference line, Frenet queries, lateral bounds, speed limits
  and stop points along a route.
* ``builder``: generates the shipped maps (``build_all(output_dir)``).

Conventions: ``map`` frame, metres, radians (counter-clockwise from x), m/s;
lateral offsets positive to the left; Lanelet2 ids throughout.
"""

from planning_common.maps.corridor import (
    Corridor,
    CorridorProfile,
    FrenetPoints,
    LaneChange,
    StopKind,
    StopPoint,
)
from planning_common.maps.hdmap import (
    DEFAULT_ORIGIN,
    SHIPPED_MAPS,
    HDMap,
    Lane,
    LaneBoundary,
    MapLoadError,
    shipped_map_path,
    shipped_maps_dir,
)
from planning_common.maps.stop_lines import LineObservation, RouteStopLines, StopLineRule, StopLineRuleParams
from planning_common.maps.regulatory import AllWayStopRule, RegulatoryRule, RightOfWayRule, TrafficLightRule
from planning_common.maps.routing import (
    LaneletMatch,
    OffMapError,
    RouteError,
    RoutePlan,
    UnreachableGoalError,
    orient_path,
)

__all__ = [
    "DEFAULT_ORIGIN", "SHIPPED_MAPS", "AllWayStopRule", "Corridor", "CorridorProfile", "FrenetPoints", "HDMap",
    "Lane", "LaneBoundary", "LaneChange", "LaneletMatch", "MapLoadError", "OffMapError", "RegulatoryRule",
    "LineObservation", "RightOfWayRule", "RouteError", "RoutePlan", "RouteStopLines", "StopKind", "StopLineRule", "StopLineRuleParams",
    "StopPoint", "TrafficLightRule",
    "UnreachableGoalError", "orient_path", "shipped_map_path", "shipped_maps_dir",
]
