"""RViz markers of one supervision cycle (``~/output/markers``, a ``visualization_msgs/MarkerArray``).

Every array starts with a ``DELETEALL``, so markers of an earlier cycle never linger.
On success it then holds the output's covering circles at a few stages (flat
``CYLINDER`` markers, namespace ``ego_circles``) and the corridor's left and right
edges over the output's extent (``LINE_STRIP``, namespace ``corridor``, ids 0 and 1).
On failure it holds only a ``TEXT_VIEW_FACING`` marker with the reason (namespace ``reason``).
Pure: no node, no clock; the caller passes the header stamp.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

#: How many stages (first and last included, spread evenly) show their covering circles.
CIRCLE_STAGES = 6
CIRCLE_HEIGHT = 0.05  # m, thickness of the flat cylinders
LINE_WIDTH = 0.1  # m
TEXT_HEIGHT = 1.0  # m
TEXT_Z = 2.0  # m above the ground

_CIRCLE_COLOR = ColorRGBA(r=0.1, g=0.6, b=1.0, a=0.35)
_CORRIDOR_COLOR = ColorRGBA(r=1.0, g=0.8, b=0.0, a=0.9)
_FAILURE_COLOR = ColorRGBA(r=1.0, g=0.2, b=0.2, a=1.0)


def _marker(kind: int, ns: str, marker_id: int, stamp_msg, frame_id: str) -> Marker:
    marker = Marker(type=kind, ns=ns, id=marker_id, action=Marker.ADD)
    marker.header.stamp = stamp_msg
    marker.header.frame_id = frame_id
    marker.pose.orientation.w = 1.0
    return marker


def circle_stages(n_points: int, count: int = CIRCLE_STAGES) -> np.ndarray:
    """Indices of the stages drawn among ``n_points`` (evenly spread, first and last included)."""
    if n_points <= 0:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, n_points - 1, min(count, n_points)).round().astype(int))


def _line(points: np.ndarray, ns: str, marker_id: int, stamp_msg, frame_id: str) -> Marker:
    marker = _marker(Marker.LINE_STRIP, ns, marker_id, stamp_msg, frame_id)
    marker.scale.x = LINE_WIDTH
    marker.color = _CORRIDOR_COLOR
    marker.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in np.asarray(points, dtype=float).reshape(-1, 2)]
    return marker


def supervision_markers(result, stamp_msg, frame_id: str = "map", *,
                        text_position: tuple[float, float] | None = None) -> MarkerArray:
    """The markers of a ``trajectory_supervision_node.core.SupervisionResult`` (see the module docstring).

    ``text_position`` places the failure text (e.g. at the ego position); the frame origin without it.
    """
    clear = Marker(action=Marker.DELETEALL)
    clear.header.stamp = stamp_msg
    clear.header.frame_id = frame_id
    markers = [clear]
    if not result.report.success:
        text = _marker(Marker.TEXT_VIEW_FACING, "reason", 0, stamp_msg, frame_id)
        x, y = text_position if text_position is not None else (0.0, 0.0)
        text.pose.position.x, text.pose.position.y, text.pose.position.z = float(x), float(y), TEXT_Z
        text.scale.z = TEXT_HEIGHT
        text.color = _FAILURE_COLOR
        text.text = f"supervision failed: {result.report.reason}"
        markers.append(text)
        return MarkerArray(markers=markers)
    if result.ego_circles is not None:
        circles = np.asarray(result.ego_circles, dtype=float)
        diameter = 2.0 * float(result.ego_radius)
        marker_id = 0
        for stage in circle_stages(len(circles)):
            for cx, cy in circles[stage]:
                marker = _marker(Marker.CYLINDER, "ego_circles", marker_id, stamp_msg, frame_id)
                marker.pose.position.x, marker.pose.position.y = float(cx), float(cy)
                marker.scale.x = marker.scale.y = diameter
                marker.scale.z = CIRCLE_HEIGHT
                marker.color = _CIRCLE_COLOR
                markers.append(marker)
                marker_id += 1
    for marker_id, edge in enumerate((result.corridor_left, result.corridor_right)):
        if edge is not None and len(edge):
            markers.append(_line(edge, "corridor", marker_id, stamp_msg, frame_id))
    return MarkerArray(markers=markers)
