"""The one route tracker of the stack: the latched route's corridor and where the ego is on it.

The fallback and the supervision both follow the route's corridor; they must agree on its shape,
above all on how long a lane change is, or the supervision would bound the fallback's own
lane change with a corridor that ends before the blend does. So both build it here, by one rule:
a lane change blends over ``max(2 vehicle lengths, lane_change_time x the route's top speed
limit)``, and its reference line is smoothed within the lanes where the map's centerline turns
tighter than the vehicle can (``line_limits``). A planner that drives like a human (the expert) may
also cut corners within its lane (``CornerCutting``); the fallback and the supervision keep to the
lane's line. The tracker builds the corridor once per route (a ``Route`` is latched and compared by
value), finds the goal on the route's last lanelet, and locates the ego with a search window
around its last arc length, so a route that passes near itself (a loop, a hairpin) does not make
it jump between the two branches. How far beside the corridor the ego may be is each planner's
own judgement: it gets the Frenet position and decides.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from planning_common.maps.corridor import Corridor
from planning_common.maps.hdmap import HDMap
from planning_common.maps.smoothing import LineLimits
from planning_common.params import parameter
from planning_common.scene import EgoState, Route
from planning_common.vehicle import VehicleParams

#: Default lane-change blend time per m/s of the route's top speed limit, s.
LANE_CHANGE_TIME = 6.0
#: The ego is searched this far behind and ahead of its last arc length, m.
SEARCH_BEHIND, SEARCH_AHEAD = 10.0, 60.0
#: m: at the first search, the route's first lanelet is preferred over a place at most this much nearer.
START_PREFERENCE = 1.0
#: The smoothed line turns at most this share of the supervision OCP's curvature limit: the rest is
#: left to tracking (the OCP and the controller correct lateral errors by turning harder).
CURVATURE_SHARE = 0.95
#: d curvature / ds (1/m^2) of the smoothed line: a 6 m-radius roundabout is entered over 3.3 m. At
#: the 3.2 m/s a 0.17 1/m curve allows (2 m/s^2 lateral), that is a lateral jerk of 1.6 m/s^3 and a
#: steering rate of 0.43 rad/s, inside the validator's 5 m/s^3 and 0.75 rad/s.
MAX_CURVATURE_RATE = 0.05
#: Kept between the smoothed line and each corridor edge beyond half the vehicle's width, m.
EDGE_MARGIN = 0.1


@dataclass(frozen=True)
class CornerCutting:
    """A human driver's line through curves: from the outside of its lane towards the inside and out
    again, entering and leaving each curve gently, so it is driven faster (Corridor.along's
    ``corner_cutting``). Off, the reference line is the lane's centerline (smoothed only where it turns
    too tight for the vehicle). On, building a route's corridor takes longer, once per route: 0.3-0.5 s
    for routes of 170-1,200 m here (0.2 s without), which a 10 Hz node would spend in one cycle."""

    enabled: bool = parameter(False, unit="-", description="cut corners within the lane")
    target_curvature: float = parameter(0.01, unit="1/m", low=0.001, high=0.05,
                                        description="curves tighter than this are straightened as far as the lane allows")
    edge_margin: float = parameter(0.5, unit="m", low=0.1, high=1.0,
                                   description="kept between the car's side and its lane's edge where it cuts")
    max_offset: float = parameter(0.5, unit="m", low=0.1, high=2.0,
                                  description="farthest the line moves off the lane's own line, however wide the lane")


def line_limits(vehicle: VehicleParams) -> LineLimits:
    """What a route's reference line must respect for ``vehicle`` (``smoothing.smooth_line``): where it
    turns tighter than the OCP's curvature limit even after smoothing, no drivable path exists."""
    limit = min(abs(v) for v in vehicle.limits.ocp.curvature)
    return LineLimits(max_curvature=CURVATURE_SHARE * limit, passable_curvature=limit,
                      max_curvature_rate=MAX_CURVATURE_RATE,
                      clearance=0.5 * vehicle.dimensions.width + EDGE_MARGIN)


def corner_cutting_limits(vehicle: VehicleParams, cutting: CornerCutting) -> LineLimits | None:
    """What a corner-cutting line must respect for ``vehicle`` (None when ``cutting`` is off): the
    vehicle's limits of ``line_limits``, and every curve tighter than ``target_curvature`` straightened
    (least squares of curvature, ``smoothing``) within the lane minus ``edge_margin`` beside the car."""
    if not cutting.enabled:
        return None
    limits = line_limits(vehicle)
    return dataclasses.replace(limits, clearance=0.5 * vehicle.dimensions.width + cutting.edge_margin,
                               cut_curvature=cutting.target_curvature,
                               max_offset=cutting.max_offset, min_segment=0.5 * limits.spacing)


def route_corridor(hdmap: HDMap, route: Route, vehicle: VehicleParams,
                   lane_change_time: float = LANE_CHANGE_TIME, cutting: CornerCutting | None = None) -> Corridor:
    """The drivable corridor of a route (lanes beside it where it changes lanes), its line cutting
    corners where ``cutting`` is on.

    Raises KeyError or ValueError when the route is not drivable on this map.
    """
    top = max(hdmap.speed_limit(i) for i in route.lanelet_ids)
    return hdmap.corridor(route.lanelet_ids,
                          lane_change_length=max(2.0 * vehicle.dimensions.length, lane_change_time * top),
                          line_limits=line_limits(vehicle),
                          corner_cutting=corner_cutting_limits(vehicle, cutting or CornerCutting()))


@dataclass(frozen=True)
class EgoOnRoute:
    s: float  # m, rear axle's arc length on the corridor
    lateral: float  # m, left of the reference line
    left_bound: float  # m, the corridor's bounds at s
    right_bound: float


class RouteTracker:
    """The corridor of the latest route and the ego's place on it, for one planner."""

    def __init__(self, hdmap: HDMap, vehicle: VehicleParams, lane_change_time: float = LANE_CHANGE_TIME,
                 cutting: CornerCutting | None = None) -> None:
        self.hdmap = hdmap
        self.vehicle = vehicle
        self.lane_change_time = lane_change_time
        self.cutting = cutting or CornerCutting()
        self.route: Route | None = None
        self.corridor: Corridor | None = None
        self.goal_s: float | None = None  # m, rear axle at the goal (clamped so the front stays on the corridor)
        self._s: float | None = None  # m, the ego's last arc length

    def update(self, route: Route) -> tuple[bool, str | None]:
        """Follow ``route``: (whether it is a new route, why it cannot be followed or None).
        The corridor is built only when the route changed; an unusable route leaves no corridor."""
        if self.route is not None and self.corridor is not None and self.route == route:
            return False, None
        self.route, self.corridor, self.goal_s, self._s = route, None, None, None
        if route.map_id != self.hdmap.map_id:
            return True, f"route for map {route.map_id!r}, this is {self.hdmap.map_id!r}"
        try:
            corridor = route_corridor(self.hdmap, route, self.vehicle, self.lane_change_time, self.cutting)
            # The goal lies on the route's last lanelet: search only there, or on a loop (goal just behind
            # the start) it would project onto the start and the plan would stop at once.
            last_lanelet = self.hdmap.lane(route.lanelet_ids[-1]).length
            window = (max(0.0, corridor.length - last_lanelet - 1.0), corridor.length)
            goal_s = float(corridor.frenet((route.goal.x, route.goal.y), s_range=window).s[0])
        except (KeyError, ValueError) as error:
            return True, f"route not drivable: {error}"
        self.corridor = corridor
        self.goal_s = min(goal_s, corridor.length - self.vehicle.dimensions.rear_axle_to_front_bumper)
        return True, None

    def locate(self, ego: EgoState) -> EgoOnRoute:
        """The ego's Frenet position, searched around its last arc length (whole corridor at first).

        At first, a place within the corridor on the route's first lanelet wins over one up to
        ``START_PREFERENCE`` m nearer elsewhere: a route starts where the ego is, and on a loop the
        start and the end lie on the same lane, where a line that cuts corners near one of them is a
        few cm nearer."""
        if self.corridor is None:
            raise RuntimeError("locate() before a route was followed")
        point = (ego.pose.x, ego.pose.y)
        if self._s is None:
            frenet = self.corridor.frenet(point)
            first = self.hdmap.lane(self.route.lanelet_ids[0]).length
            at_start = self.corridor.frenet(point, s_range=(0.0, first))
            on_first = (0.0 <= at_start.s[0] <= first
                        and at_start.right_bound[0] <= at_start.lateral[0] <= at_start.left_bound[0])
            if on_first and abs(at_start.lateral[0]) <= abs(frenet.lateral[0]) + START_PREFERENCE:
                frenet = at_start
        else:
            frenet = self.corridor.frenet(point, s_range=(self._s - SEARCH_BEHIND, self._s + SEARCH_AHEAD))
        return EgoOnRoute(float(frenet.s[0]), float(frenet.lateral[0]), float(frenet.left_bound[0]),
                          float(frenet.right_bound[0]))

    def accept(self, position: EgoOnRoute | None) -> None:
        """Keep ``position`` as the ego's last place (the planner found it on the route), or forget it
        (None: the next search covers the whole corridor)."""
        self._s = None if position is None else position.s

    @property
    def last_s(self) -> float | None:
        """m, the ego's last accepted arc length; None before one (or after ``forget``)."""
        return self._s

    def forget(self) -> None:
        """Search the whole corridor next time (a new start)."""
        self._s = None


__all__ = ["CornerCutting", "EgoOnRoute", "LANE_CHANGE_TIME", "RouteTracker", "corner_cutting_limits", "line_limits",
           "route_corridor"]
