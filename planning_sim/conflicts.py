"""Who passed first through each conflict zone of the ego's route: the right-of-way check of a run.

A conflict zone is where a lanelet of the ego's route and a lanelet the map's routing graph
calls conflicting with it (crossing or merging) share the road: the points of a 0.5 m grid over
the other lanelet that lie inside the route lanelet, or -- for a merge whose lanes only touch --
the first ``MERGE_DEPTH`` m of the lanelet both lead into. ``PassageLog.update`` records the first
time the ego's box and each agent's box cover a point of a zone; ``summary()`` lists, per zone and
agent that reached it, who was first (``"agent"`` also when the ego never came).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from planning_common.geometry import OrientedBox, points_in_polygon
from planning_common.maps import HDMap

GRID = 0.5  # m
MERGE_DEPTH = 6.0  # m of the common successor that make a merge's zone


@dataclass(frozen=True)
class ConflictZone:
    route_lanelet: int
    other_lanelet: int
    points: np.ndarray  # (K, 2) m, map frame

    @functools.cached_property
    def centre(self) -> np.ndarray:
        return self.points.mean(axis=0)

    @functools.cached_property
    def radius(self) -> float:
        return float(np.max(np.hypot(*(self.points - self.centre).T)))


def _outline(hdmap: HDMap, lanelet_id: int) -> np.ndarray:
    lane = hdmap.lane(lanelet_id)
    return np.vstack((lane.left.points, lane.right.points[::-1]))


def _grid(outline: np.ndarray) -> np.ndarray:
    low, high = outline.min(axis=0), outline.max(axis=0)
    xs, ys = np.arange(low[0], high[0] + GRID, GRID), np.arange(low[1], high[1] + GRID, GRID)
    points = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    return points[points_in_polygon(points, outline)]


def conflict_zones(hdmap: HDMap, route: Sequence[int]) -> list[ConflictZone]:
    zones = []
    for lanelet in dict.fromkeys(route):
        inside = _outline(hdmap, lanelet)
        for other in hdmap.conflicting(lanelet):
            if other in route:
                continue
            points = _grid(_outline(hdmap, other))
            points = points[points_in_polygon(points, inside)] if len(points) else points
            if not len(points):  # a merge whose lanes only touch: the start of the lane both lead into
                common = set(hdmap.successors(lanelet)) & set(hdmap.successors(other))
                if common:
                    successor = min(common)
                    points = _grid(_outline(hdmap, successor))
                    start = hdmap.lane(successor).centerline[0]
                    points = points[np.hypot(*(points - start).T) <= MERGE_DEPTH]
            if len(points):
                zones.append(ConflictZone(lanelet, other, points))
    return zones


def _covers(box: OrientedBox, zone: ConflictZone) -> bool:
    if np.hypot(box.x - zone.centre[0], box.y - zone.centre[1]) > zone.radius + 0.5 * np.hypot(box.length, box.width):
        return False  # far: no need to look at the points
    points = zone.points
    c, s = np.cos(box.heading), np.sin(box.heading)
    d = points - (box.x, box.y)
    along, across = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    return bool(np.any((np.abs(along) <= box.length / 2.0) & (np.abs(across) <= box.width / 2.0)))


@dataclass
class PassageLog:
    zones: list[ConflictZone]
    ego_times: dict[int, float] = field(default_factory=dict)  # zone index -> first time the ego covered it
    agent_times: dict[tuple[int, int], float] = field(default_factory=dict)  # (zone, agent id) -> first time

    def update(self, t: float, ego: OrientedBox, agents: Iterable[tuple[int, OrientedBox]]) -> None:
        agents = list(agents)
        for k, zone in enumerate(self.zones):
            if k not in self.ego_times and _covers(ego, zone):
                self.ego_times[k] = t
            for agent_id, box in agents:
                if (k, agent_id) not in self.agent_times and _covers(box, zone):
                    self.agent_times[(k, agent_id)] = t

    def summary(self) -> list[dict]:
        rows = []
        for (k, agent_id), agent_time in sorted(self.agent_times.items(), key=lambda item: item[1]):
            zone, ego_time = self.zones[k], self.ego_times.get(k)
            rows.append({"route_lanelet": zone.route_lanelet, "other_lanelet": zone.other_lanelet,
                         "agent_id": agent_id, "agent_time": agent_time, "ego_time": ego_time,
                         "first": "agent" if ego_time is None or agent_time < ego_time else "ego"})
        return rows


__all__ = ["ConflictZone", "PassageLog", "conflict_zones"]
