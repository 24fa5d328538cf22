"""Bird's-eye views of a recorded drive in the paper's style: snapshots and an animation.

``render_drive(recording, hdmap, out)`` reads a simulator recording (``hplan sim --record``) and
draws, around the ego, the map's lanes (grey), the route (green), the objects (blue boxes), the
ego (black box), the learned reference as an orange area (the ego's width swept along it), the
supervised trajectory as a blue line and the fallback's as a red line -- each the latest message
at that moment -- and the switch's choice in the title. Snapshots at ``moments`` evenly spaced
times (PNG), and a GIF of the whole drive at ``animation_step`` s per frame. matplotlib's file
backend; reading needs the planning_msgs types (rclpy), drawing does not.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from planning_common.interfaces import T
from planning_common.maps import HDMap

ROUTE, LANES, OBJECTS, REFERENCE, SUPERVISED, FALLBACK = "#2ca02c", "#9a9a9a", "#1f77b4", "#ff7f0e", "#0b3d91", \
    "#d62728"
VIEW = 45.0  # m around the ego
TOPICS = (T.EGO_STATE, T.OBJECTS, T.ROUTE, T.REFERENCE, T.SUPERVISED, T.FALLBACK, T.SWITCH_DECISION)


@dataclass
class _Series:
    """One topic's messages in receive order: times (s) and the converted values."""

    times: list[float] = field(default_factory=list)
    values: list = field(default_factory=list)

    def at(self, t: float):
        k = bisect.bisect_right(self.times, t) - 1
        return self.values[k] if k >= 0 else None


def read_drive(recording: str | Path) -> dict[T, _Series]:
    from planning_common.recording import BagReader, deserialize
    from planning_common.ros.conversions import (ego_state_from_msg, object_list_from_msg, route_from_msg,
                                                 trajectory_from_msg)

    convert = {T.EGO_STATE: ego_state_from_msg, T.OBJECTS: object_list_from_msg, T.ROUTE: route_from_msg,
               T.REFERENCE: trajectory_from_msg, T.SUPERVISED: trajectory_from_msg, T.FALLBACK: trajectory_from_msg,
               T.SWITCH_DECISION: lambda msg: msg}
    series = {key: _Series() for key in TOPICS}
    names = {key.value: key for key in TOPICS}
    with BagReader(recording) as bag:
        present = [name for name in names if name in bag.topics]  # a stack without a planner lacks some
        for message in bag.messages(topics=present) if present else ():
            key = names[message.topic]
            series[key].times.append(message.log_time_ns * 1e-9)
            series[key].values.append(convert[key](deserialize(message)))
    if not series[T.EGO_STATE].times:
        raise ValueError(f"{recording}: no {T.EGO_STATE.value} messages: not a drive")
    return series


def _box(x: float, y: float, heading: float, length: float, width: float, back: float = 0.5) -> np.ndarray:
    """Corners of a box whose reference point lies ``back`` of its length from the rear."""
    c, s = math.cos(heading), math.sin(heading)
    along = np.array([-back, 1.0 - back, 1.0 - back, -back, -back]) * length
    across = np.array([-0.5, -0.5, 0.5, 0.5, -0.5]) * width
    return np.column_stack((x + c * along - s * across, y + s * along + c * across))


def _swept(trajectory, width: float) -> np.ndarray:
    """The area the ego's width sweeps along a trajectory: a closed polygon."""
    normal = np.column_stack((-np.sin(trajectory.heading), np.cos(trajectory.heading))) * width / 2.0
    xy = np.column_stack((trajectory.x, trajectory.y))
    return np.vstack((xy + normal, (xy - normal)[::-1], (xy + normal)[:1]))


class DriveFigure:
    def __init__(self, hdmap: HDMap, series: dict[T, _Series], vehicle_length: float, vehicle_width: float,
                 rear_overhang: float) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt, self.hdmap, self.series = plt, hdmap, series
        self.length, self.width, self.overhang = vehicle_length, vehicle_width, rear_overhang
        self.lanes = [hdmap.lane(i) for i in hdmap.lanelet_ids()]

    def draw(self, axes, t: float) -> None:
        ego = self.series[T.EGO_STATE].at(t)
        axes.clear()
        x0, y0 = ego.pose.x, ego.pose.y
        route = self.series[T.ROUTE].at(t)
        on_route = set(route.lanelet_ids) if route is not None else set()
        for lane in self.lanes:
            if np.min(np.hypot(lane.centerline[:, 0] - x0, lane.centerline[:, 1] - y0)) > 2 * VIEW:
                continue
            if lane.id in on_route:
                outline = np.vstack((lane.left.points, lane.right.points[::-1]))
                axes.fill(outline[:, 0], outline[:, 1], color=ROUTE, alpha=0.25, lw=0)
            for bound in (lane.left, lane.right):
                axes.plot(bound.points[:, 0], bound.points[:, 1], color=LANES, lw=0.8)
        reference = self.series[T.REFERENCE].at(t)
        if reference is not None and t - reference.stamp < 1.0:
            area = _swept(reference, self.width)
            axes.fill(area[:, 0], area[:, 1], color=REFERENCE, alpha=0.45, lw=0, label="learned reference")
        for key, colour, label in ((T.SUPERVISED, SUPERVISED, "supervised"), (T.FALLBACK, FALLBACK, "fallback")):
            trajectory = self.series[key].at(t)
            if trajectory is not None and t - trajectory.stamp < 1.0:
                axes.plot(trajectory.x, trajectory.y, color=colour, lw=1.6, label=label)
        objects = self.series[T.OBJECTS].at(t)
        for obj in objects.objects if objects is not None else ():
            corners = _box(obj.pose.x, obj.pose.y, obj.pose.heading, obj.length, obj.width)
            axes.fill(corners[:, 0], corners[:, 1], color=OBJECTS, alpha=0.8)
        corners = _box(x0, y0, ego.pose.heading, self.length, self.width, back=self.overhang / self.length)
        axes.plot(corners[:, 0], corners[:, 1], color="black", lw=1.5)
        decision = self.series[T.SWITCH_DECISION].at(t)
        chosen = f", switch: {decision.reason}" if decision is not None else ""
        axes.set_title(f"t = {t - self.series[T.EGO_STATE].times[0]:.1f} s, {ego.velocity * 3.6:.0f} km/h{chosen}",
                       fontsize=8)
        axes.set_xlim(x0 - VIEW, x0 + VIEW)
        axes.set_ylim(y0 - VIEW, y0 + VIEW)
        axes.set_aspect("equal")
        axes.tick_params(labelsize=7)
        handles, labels = axes.get_legend_handles_labels()
        if handles:
            axes.legend(handles, labels, loc="lower left", fontsize=7)


def render_drive(recording: str | Path, hdmap: HDMap, out: str | Path, *, moments: int = 6,
                 animation_step: float = 0.5, vehicle=None) -> dict[str, list[Path] | Path]:
    """Snapshots (``out/bev_<k>.png``) and the animation (``out/drive.gif``); returns their paths."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    from planning_common.vehicle import load_vehicle

    dimensions = (vehicle or load_vehicle()).dimensions
    series = read_drive(recording)
    figure = DriveFigure(hdmap, series, dimensions.length, dimensions.width, dimensions.rear_axle_to_rear_bumper)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start, end = series[T.EGO_STATE].times[0], series[T.EGO_STATE].times[-1]
    plt = figure.plt
    snapshots = []
    for k, t in enumerate(np.linspace(start + 1.0, end, moments)):
        fig, axes = plt.subplots(figsize=(6, 6))
        figure.draw(axes, float(t))
        path = out / f"bev_{k}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        snapshots.append(path)
    fig, axes = plt.subplots(figsize=(5, 5))
    times = np.arange(start + 1.0, end, animation_step)
    animation = FuncAnimation(fig, lambda t: figure.draw(axes, float(t)), frames=times)
    gif = out / "drive.gif"
    animation.save(gif, writer=PillowWriter(fps=max(1, round(1.0 / animation_step))), dpi=60)
    plt.close(fig)
    return {"snapshots": snapshots, "animation": gif}


__all__ = ["render_drive", "read_drive"]
