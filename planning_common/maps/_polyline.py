"""Polyline helpers the map package needs beyond ``planning_common.geometry``.

``project_points`` is the many-points counterpart of
``geometry.project_point``, with the same conventions: the nearest segment
wins (the first one on a tie), beyond either end the first or last segment is
extended, and the lateral offset is positive to the left. Corridor queries for
a whole planning horizon then cost one numpy pass instead of a Python loop.
The rest samples lane geometry: centre lines between boundaries and
side-by-side samples of neighbouring lanes. Units are metres; point arrays
are ``(N, 2)``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from planning_common.geometry import DUPLICATE_TOLERANCE, cumulative_arc_length, interpolate_polyline, polyline_heading

#: Points x segments handled per numpy pass; bounds each temporary array to a few MiB.
_CHUNK_ELEMENTS = 1 << 18

#: Paired samples of two polylines closer than this (m) merge into one.
_PAIR_GAP = 0.01

#: Largest along-track offset, per metre across, of vertices that count as abreast (~1 deg).
_ABREAST_SLOPE = 0.02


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


def densify(polyline: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline with every segment longer than ``spacing`` (m) split evenly.

    The original vertices stay, so a sampled curve keeps its exact points (and
    its curvature estimate); the new points lie on straight segments only.
    """
    steps = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    parts = np.maximum(1, np.ceil(steps / spacing - 1e-9).astype(int))
    pieces = [polyline[i] + np.arange(n)[:, None] / n * (polyline[i + 1] - polyline[i])
              for i, n in enumerate(parts)]
    return np.vstack(pieces + [polyline[-1:]])


def fractions(polyline: np.ndarray) -> np.ndarray:
    """Each vertex's arc length as a fraction of the polyline's length, ``(N,)`` from 0 to 1."""
    cum = cumulative_arc_length(polyline)
    return cum / cum[-1]


def at_fractions(polyline: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Points (m, ``(M, 2)``) at fractions ``t`` in [0, 1] of the polyline's length."""
    cum = cumulative_arc_length(polyline)
    return interpolate_polyline(polyline, np.clip(t, 0.0, 1.0) * cum[-1])


def _paired_fractions(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The vertex fractions of two polylines merged; fractions closer than
    ``_PAIR_GAP`` m of the longer line merge, so no vanishingly short segments arise."""
    t = np.union1d(fractions(a), fractions(b))
    length = max(cumulative_arc_length(a)[-1], cumulative_arc_length(b)[-1])
    keep = np.concatenate(([True], np.diff(t) * length > _PAIR_GAP))
    t = t[keep]
    t[-1] = 1.0  # the merge may have dropped the exact end
    return t


def _vertices_abreast(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether vertex i of ``b`` lies straight across from vertex i of ``a`` for all i.

    Only interior vertices are tested: the end points of a lane's boundaries
    (or of neighbouring lanes) are across from each other by definition, and
    an end vertex has no tangent estimate better than its chord.
    """
    if len(a) != len(b):
        return False
    heading = polyline_heading(a)[1:-1]
    across = (b - a)[1:-1]
    along = np.abs(across[:, 0] * np.cos(heading) + across[:, 1] * np.sin(heading))
    return bool(np.all(along <= _ABREAST_SLOPE * np.linalg.norm(across, axis=1) + _PAIR_GAP))


def abreast(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples of two polylines that run alongside each other (a lane's two
    boundaries, two neighbouring lanes), pairwise side by side.

    Lines sampled together (as offsets of one curve, vertex for vertex) are
    used as they are, which is exact however the curvature varies. Otherwise
    both are sampled at equal fractions of their lengths, at every vertex of
    either; that is exact for lines and circular arcs and close elsewhere.
    """
    if _vertices_abreast(a, b):
        return a, b
    t = _paired_fractions(a, b)
    return at_fractions(a, t), at_fractions(b, t)


def midline(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The centre line between two boundaries: the midpoints of their abreast samples."""
    a, b = abreast(left, right)
    return 0.5 * (a + b)
