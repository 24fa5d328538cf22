"""A polyline frame for fast arc-length queries (no ROS): the simulator's agents and drivers, and the
right-of-way approaches of ``planning_common.maps.junctions``."""

from __future__ import annotations

import bisect
import math

import numpy as np

from planning_common.geometry import cumulative_arc_length, polyline_heading

_TWO_PI = 2.0 * math.pi


class PathFrame:
    """A polyline (m, ``(K, 2)``) with arc lengths and headings precomputed for fast scalar
    and windowed queries.

    ``Corridor.at``/``frenet`` and ``geometry.project_point`` validate and scan the whole
    line on every call (~0.1 ms); agents query their own path a few times per 20 ms
    step, so this keeps per-step work to the few segments around the agent. Headings
    are the vertex headings of ``geometry.polyline_heading``, unwrapped and interpolated
    by arc length; queries beyond the ends clamp (poses) or extend the end segments
    (projections), as ``project_point`` does.
    """

    def __init__(self, points) -> None:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9  # a duplicate has no direction
        self.points = pts[keep]
        if len(self.points) < 2:
            raise ValueError("a path needs at least two distinct points")
        self.s = cumulative_arc_length(self.points)
        self.headings = np.unwrap(polyline_heading(self.points))
        self.length = float(self.s[-1])
        d = np.diff(self.points, axis=0)
        self._px, self._py = self.points[:-1, 0].copy(), self.points[:-1, 1].copy()
        self._dx, self._dy = d[:, 0].copy(), d[:, 1].copy()
        self._len = np.hypot(self._dx, self._dy)
        self._inv_len2 = 1.0 / (self._len * self._len)
        # Plain lists: scalar look-ups in Python are several times faster than on numpy arrays.
        self._s_list = self.s.tolist()
        self._xy_list = self.points.tolist()
        self._heading_list = self.headings.tolist()

    def _segment(self, s: float) -> int:
        return min(max(bisect.bisect_right(self._s_list, s) - 1, 0), len(self._s_list) - 2)

    def pose_at(self, s: float) -> tuple[float, float, float]:
        """(x, y, heading) at arc length ``s`` (m), clamped to the path."""
        s = min(max(s, 0.0), self.length)
        i = self._segment(s)
        u = (s - self._s_list[i]) / (self._s_list[i + 1] - self._s_list[i])
        (x0, y0), (x1, y1) = self._xy_list[i], self._xy_list[i + 1]
        h0, h1 = self._heading_list[i], self._heading_list[i + 1]
        # wrap_angle's interval (-pi, pi] in float arithmetic: numpy costs more than the rest here.
        return x0 + u * (x1 - x0), y0 + u * (y1 - y0), math.pi - (math.pi - (h0 + u * (h1 - h0))) % _TWO_PI

    def heading_at(self, s) -> np.ndarray:
        """Headings (rad, unwrapped) at arc lengths ``s`` (m, array)."""
        return np.interp(s, self.s, self.headings)

    def project(self, points, s_lo: float = -math.inf, s_hi: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """Arc length and signed lateral offset (m, positive left) of points (m, ``(M, 2)``),
        searching only the segments that overlap ``[s_lo, s_hi]``."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        last = len(self._len) - 1
        first = min(max(bisect.bisect_right(self._s_list, s_lo) - 1, 0), last)
        end = min(max(bisect.bisect_left(self._s_list, s_hi), first), last) + 1
        # Components kept separate: a handful of ufunc calls on (M, K) arrays, no axis
        # reductions, which is what makes this several times cheaper than project_points.
        dx, dy = self._dx[first:end], self._dy[first:end]
        rx = pts[:, :1] - self._px[first:end]
        ry = pts[:, 1:] - self._py[first:end]
        u_raw = (rx * dx + ry * dy) * self._inv_len2[first:end]
        u = np.clip(u_raw, 0.0, 1.0)
        ex, ey = rx - u * dx, ry - u * dy
        k = np.argmin(ex * ex + ey * ey, axis=1)
        rows = np.arange(len(pts))
        uk = u[rows, k]
        raw = u_raw[rows, k]
        beyond = ((k == 0) & (raw < 0.0)) | ((k == end - first - 1) & (raw > 1.0))
        uk[beyond] = raw[beyond]
        dxk, dyk = dx[k], dy[k]
        ox, oy = rx[rows, k] - uk * dxk, ry[rows, k] - uk * dyk
        lateral = np.copysign(np.sqrt(ox * ox + oy * oy), dxk * oy - dyk * ox)
        return self.s[first:end][k] + uk * self._len[first:end][k], lateral


__all__ = ["PathFrame"]
