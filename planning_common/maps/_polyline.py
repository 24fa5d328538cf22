"""Polyline helpers the map package needs beyond ``planning_common.geometry``.

``project_points`` is the many-points counterpart of
``geometry.project_point``, with the same conventions: the nearest segment
wins (the first one on a tie), beyond either end the first or last segment is
extended, and the lateral offset is positive to the left. Corridor queries for
a whole planning horizon then cost one numpy pass instead of a Python loop.
Units are metres; point arrays are ``(N, 2)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planning_common.geometry import DUPLICATE_TOLERANCE, cumulative_arc_length, interpolate_polyline

#: Points x segments handled per numpy pass; bounds each temporary array to a few MiB.
_CHUNK_ELEMENTS = 1 << 18


class PointProjections(NamedTuple):
    """Positions of many points relative to one polyline, each of shape ``(M,)``."""

    s: np.ndarray  # m, arc length of the foot point (< 0 or > length beyond the ends)
    lateral: np.ndarray  # m, signed distance, positive to the left
    segment: np.ndarray  # index of the nearest segment, points[i] -> points[i + 1]


def linestring_xy(linestring) -> np.ndarray:
    """The ``(N, 2)`` map-frame points of a Lanelet2 line string, in its (possibly inverted)
    order, without consecutive duplicates (which carry no direction)."""
    xy = np.array([(p.x, p.y) for p in linestring], dtype=np.float64).reshape(-1, 2)
    if len(xy) > 1:
        keep = np.ones(len(xy), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(xy, axis=0), axis=1) > DUPLICATE_TOLERANCE
        xy = xy[keep]
    return xy


def project_points(points, polyline: np.ndarray, segments: tuple[int, int] | None = None) -> PointProjections:
    """Project points (m, ``(M, 2)``) onto a polyline without consecutive duplicates.

    ``segments`` restricts the search to the segments ``first .. last``
    (inclusive), for example to disambiguate a route that passes the same place
    twice; the window's end segments are then the ones that get extended.
    Arc lengths are always measured from the polyline's first point.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    cum = cumulative_arc_length(polyline)
    first, last = (0, len(polyline) - 2) if segments is None else segments
    starts = polyline[first:last + 1]
    d = polyline[first + 1:last + 2] - starts
    seg_len2 = np.sum(d * d, axis=1)
    n_seg = len(starts)
    s = np.empty(len(pts))
    lateral = np.empty(len(pts))
    segment = np.empty(len(pts), dtype=np.int64)
    chunk = max(1, _CHUNK_ELEMENTS // n_seg)
    for lo in range(0, len(pts), chunk):
        p = pts[lo:lo + chunk]
        rel = p[:, None, :] - starts[None, :, :]
        u_raw = np.sum(rel * d[None], axis=2) / seg_len2
        u = np.clip(u_raw, 0.0, 1.0)
        dist2 = np.sum((rel - u[:, :, None] * d[None]) ** 2, axis=2)
        k = np.argmin(dist2, axis=1)
        rows = np.arange(len(p))
        uk = u[rows, k]
        # Beyond the window's ends stay on the extended end segment, as project_point does.
        beyond = ((k == 0) & (u_raw[rows, k] < 0.0)) | ((k == n_seg - 1) & (u_raw[rows, k] > 1.0))
        uk = np.where(beyond, u_raw[rows, k], uk)
        dk = d[k]
        offset = rel[rows, k] - uk[:, None] * dk
        cross = dk[:, 0] * offset[:, 1] - dk[:, 1] * offset[:, 0]
        s[lo:lo + chunk] = cum[first + k] + uk * np.sqrt(seg_len2[k])
        lateral[lo:lo + chunk] = np.sign(cross) * np.linalg.norm(offset, axis=1)
        segment[lo:lo + chunk] = first + k
    return PointProjections(s, lateral, segment)


def resample(polyline: np.ndarray, count: int) -> np.ndarray:
    """``count`` (>= 2) points at equal arc-length steps along a polyline, both ends kept."""
    length = float(cumulative_arc_length(polyline)[-1])
    return interpolate_polyline(polyline, np.linspace(0.0, length, count))
