"""Planar geometry for the planners: angles, frames, polylines and vehicle boxes.

Pure numpy, no ROS. Units are SI throughout: metres, radians, radians per metre.
Angles are counter-clockwise from the map x-axis; lateral offsets and
curvatures are positive to the left. Point arrays are ``(N, 2)`` of ``x, y``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from planning_common.scene import Pose2D

#: Consecutive polyline points closer than this (m) count as one point. Far
#: below any map or sensor resolution, far above float rounding of map coordinates.
DUPLICATE_TOLERANCE = 1e-9

#: Slack (m) for geometric comparisons: touching boxes, arc lengths at polyline ends.
GEOMETRIC_TOLERANCE = 1e-9

_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------- angles


def wrap_angle(angle):
    """Wrap angles (rad) to ``(-pi, pi]``; a scalar gives a float, an array an array."""
    a = np.asarray(angle, dtype=np.float64)
    wrapped = math.pi - np.mod(math.pi - a, _TWO_PI)
    # np.mod can round up to exactly 2*pi for tiny negative arguments, which would
    # give -pi, the one value excluded from the interval.
    wrapped = np.where(wrapped <= -math.pi, wrapped + _TWO_PI, wrapped)
    # The arithmetic above may move an angle by an ulp; angles already in range
    # pass through bit-exact, so wrapping twice or wrapping stored headings is lossless.
    wrapped = np.where((a > -math.pi) & (a <= math.pi), a, wrapped)
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def angle_difference(a, b):
    """The signed smallest rotation (rad) from ``b`` to ``a``, in ``(-pi, pi]``."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def yaw_to_quaternion(yaw):
    """A rotation by ``yaw`` (rad) about z as a unit quaternion ``(x, y, z, w)``."""
    if type(yaw) is float:  # one pose of a message: math, several times faster than numpy
        if not math.isfinite(yaw):
            return 0.0, 0.0, math.nan, math.nan  # a non-finite yaw gives a NaN quaternion, as below
        return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)
    half = np.asarray(yaw, dtype=np.float64) / 2.0
    with np.errstate(invalid="ignore"):  # a non-finite yaw gives a NaN quaternion, as it should
        z, w = np.sin(half), np.cos(half)
    if z.ndim == 0:
        return 0.0, 0.0, float(z), float(w)
    return np.zeros_like(z), np.zeros_like(z), z, w


def quaternion_to_yaw(x, y, z, w):
    """The yaw (rad, in ``(-pi, pi]``) of a quaternion, which need not be normalised.

    Raises ValueError for a zero or non-finite quaternion, which has no rotation.
    """
    if all(type(c) is float for c in (x, y, z, w)):  # one message's quaternion: math, ~10x faster than numpy
        if not all(math.isfinite(c) for c in (x, y, z, w)):
            raise ValueError("quaternion holds NaN or infinity")
        if x * x + y * y + z * z + w * w == 0.0:
            raise ValueError("zero quaternion has no orientation")
        yaw = math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)
        return math.pi if yaw == -math.pi else yaw  # atan2 lies in [-pi, pi]: only -pi needs wrapping
    q = np.stack(np.broadcast_arrays(*(np.asarray(c, dtype=np.float64) for c in (x, y, z, w))))
    if not np.all(np.isfinite(q)):
        raise ValueError("quaternion holds NaN or infinity")
    if np.any(np.sum(q * q, axis=0) == 0.0):
        raise ValueError("zero quaternion has no orientation")
    x, y, z, w = q
    # w^2 + x^2 - y^2 - z^2 instead of 1 - 2(y^2 + z^2): scale-invariant, so a
    # slightly denormalised quaternion from a message still gives the right yaw.
    return wrap_angle(np.arctan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


# --------------------------------------------------------------------------- frames


def _rotation(heading: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s], [s, c]])


def _as_points(points) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {array.shape}")
    return array


def to_local(points, pose: Pose2D) -> np.ndarray:
    """Map-frame points (m, shape ``(..., 2)``) expressed in the frame of ``pose``.

    The local frame has its origin at the pose, x along the heading, y to the left.
    """
    rel = _as_points(points) - (pose.x, pose.y)
    # Row vectors: p_local = R^T p, i.e. p @ R.
    return rel @ _rotation(pose.heading)


def to_global(points, pose: Pose2D) -> np.ndarray:
    """Points given in the frame of ``pose`` (m, shape ``(..., 2)``) in the map frame."""
    return _as_points(points) @ _rotation(pose.heading).T + (pose.x, pose.y)


# --------------------------------------------------------------------------- polylines


class Projection(NamedTuple):
    """A point's position relative to a polyline."""

    s: float  # m, arc length of the foot point; < 0 before the start, > length past the end
    lateral: float  # m, signed distance, positive to the left of the direction of travel
    segment_index: int  # index i of the segment points[i] -> points[i + 1] (input indexing)
    heading: float  # rad, heading of that segment


def _finite_points(points) -> np.ndarray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"polyline must have shape (N, 2), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("polyline holds NaN or infinity")
    return array


def _distinct(points) -> tuple[np.ndarray, np.ndarray]:
    """Validated polyline without consecutive duplicates.

    Returns the distinct points and, for every input point, the index of the
    distinct point it collapsed into, so per-point results can be mapped back.
    """
    array = _finite_points(points)
    keep = np.ones(len(array), dtype=bool)
    if len(array) > 1:
        # Compare with the previous point only: a path may legitimately revisit a place.
        keep[1:] = np.linalg.norm(np.diff(array, axis=0), axis=1) > DUPLICATE_TOLERANCE
    distinct = array[keep]
    if len(distinct) < 2:
        raise ValueError(f"polyline needs at least 2 distinct points, got {len(distinct)}")
    return distinct, np.cumsum(keep) - 1


def cumulative_arc_length(points) -> np.ndarray:
    """Arc length (m) from the first point to every point, shape ``(N,)``.

    Accepts any finite ``(N, 2)`` array with N >= 1: duplicates simply add zero,
    so a standing vehicle's positions are a valid input.
    """
    array = _finite_points(points)
    if len(array) == 0:
        raise ValueError("polyline is empty")
    steps = np.linalg.norm(np.diff(array, axis=0), axis=1)
    return np.concatenate(([0.0], np.cumsum(steps)))


def _segment_headings(distinct: np.ndarray) -> np.ndarray:
    d = np.diff(distinct, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def polyline_heading(points) -> np.ndarray:
    """Heading (rad, in ``(-pi, pi]``) at every point of a polyline, shape ``(N,)``.

    An interior vertex gets the tangent of the circle through it and its two
    neighbours, which is exact for samples of a line or a circle at any spacing;
    the end points get the heading of their segment. Duplicate points get the
    heading of the point they duplicate. Raises ValueError for fewer than two
    distinct points or non-finite input.
    """
    distinct, group = _distinct(points)
    seg = _segment_headings(distinct)
    heading = np.empty(len(distinct))
    heading[:-1] = seg
    heading[-1] = seg[-1]
    if len(distinct) > 2:
        a = distinct[1:-1] - distinct[:-2]
        b = distinct[2:] - distinct[1:-1]
        la2 = np.sum(a * a, axis=1)[:, None]
        lb2 = np.sum(b * b, axis=1)[:, None]
        # |b|^2 a + |a|^2 b is the circumcircle tangent at the middle vertex (the
        # derivative of the chord-length quadratic through the three points).
        tangent = lb2 * a + la2 * b
        norm = np.linalg.norm(tangent, axis=1)
        # An exact reversal of equal-length segments has no tangent; keep the
        # outgoing segment heading there.
        ok = norm > 0.0
        heading[1:-1][ok] = np.arctan2(tangent[ok, 1], tangent[ok, 0])
    return wrap_angle(heading[group])


def polyline_curvature(points) -> np.ndarray:
    """Signed curvature (1/m, positive to the left) at every point, shape ``(N,)``.

    Interior vertices get the Menger curvature, 1/radius of the circle through
    the vertex and its neighbours (exact for samples of a circle at any
    spacing); the end points copy their neighbour, and a two-point polyline is
    straight. An exact reversal (the neighbours coincide) has no such circle and
    gets the turning-angle estimate pi / mean segment length. Duplicate points
    get the value of the point they duplicate. Raises ValueError for fewer than
    two distinct points or non-finite input.
    """
    distinct, group = _distinct(points)
    curvature = np.zeros(len(distinct))
    if len(distinct) > 2:
        a = distinct[1:-1] - distinct[:-2]
        b = distinct[2:] - distinct[1:-1]
        la, lb = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
        lc = np.linalg.norm(a + b, axis=1)
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        reversal = lc <= DUPLICATE_TOLERANCE
        inner = np.empty(len(a))
        inner[~reversal] = 2.0 * cross[~reversal] / (la * lb * lc)[~reversal]
        inner[reversal] = math.pi / (0.5 * (la + lb)[reversal])
        curvature[1:-1] = inner
        curvature[0], curvature[-1] = inner[0], inner[-1]
    return curvature[group]


def _segment_parameters(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Unclipped foot-point parameter of every point on every segment's line, ``(M, K)``."""
    d = ends - starts  # (K, 2)
    rel = points[:, None, :] - starts[None, :, :]  # (M, K, 2)
    return np.sum(rel * d, axis=2) / np.sum(d * d, axis=1)


def _point_segment_distances(points: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Euclidean distance of every point to every segment, ``(M, K)``."""
    u = np.clip(_segment_parameters(points, starts, ends), 0.0, 1.0)
    foot = starts[None, :, :] + u[:, :, None] * (ends - starts)[None, :, :]
    return np.linalg.norm(points[:, None, :] - foot, axis=2)


def project_point(point, polyline) -> Projection:
    """Project a point (m) onto a polyline (m, ``(N, 2)``).

    The nearest segment wins (the first one on a tie). A point before the start
    or past the end of the polyline is projected onto the extension of the
    first or last segment, so ``s`` is negative or exceeds the length and
    ``lateral`` is the perpendicular offset from that extended line; this keeps
    Frenet coordinates continuous for a vehicle just behind a reference path.
    Raises ValueError for fewer than two distinct points or non-finite input.
    """
    p = np.asarray(point, dtype=np.float64).reshape(2)
    if not np.all(np.isfinite(p)):
        raise ValueError("point holds NaN or infinity")
    distinct, group = _distinct(polyline)
    starts, ends = distinct[:-1], distinct[1:]
    raw = _segment_parameters(p[None, :], starts, ends)[0]
    distances = _point_segment_distances(p[None, :], starts, ends)[0]
    i = int(np.argmin(distances))
    u = float(np.clip(raw[i], 0.0, 1.0))
    if (i == 0 and raw[i] < 0.0) or (i == len(starts) - 1 and raw[i] > 1.0):
        u = float(raw[i])  # beyond an end: stay on the extended segment line
    d = ends[i] - starts[i]
    length = float(np.hypot(*d))
    foot = starts[i] + u * d
    offset = p - foot
    lateral_sign = d[0] * offset[1] - d[1] * offset[0]  # cross(d, offset): > 0 on the left
    lateral = math.copysign(float(np.hypot(*offset)), lateral_sign) if lateral_sign != 0.0 else 0.0
    s_start = float(cumulative_arc_length(distinct)[i])
    # Distinct segment i ends at the first input point of distinct point i + 1;
    # the input segment leading into it has index one less.
    first_of_next = int(np.searchsorted(group, i + 1, side="left"))
    return Projection(s=s_start + u * length, lateral=lateral, segment_index=first_of_next - 1,
                      heading=float(math.atan2(d[1], d[0])))


def interpolate_polyline(polyline, s, *, extrapolate: bool = False) -> np.ndarray:
    """Points (m) at arc lengths ``s`` (m, scalar or ``(M,)``) along a polyline.

    Returns shape ``(2,)`` for a scalar ``s`` and ``(M, 2)`` otherwise. Arc
    lengths outside ``[0, length]`` raise ValueError unless ``extrapolate``,
    which continues along the first or last segment.
    """
    distinct, _ = _distinct(polyline)
    s_arr = np.asarray(s, dtype=np.float64)
    if not np.all(np.isfinite(s_arr)):
        raise ValueError("arc lengths hold NaN or infinity")
    cum = cumulative_arc_length(distinct)
    q = np.atleast_1d(s_arr)
    if not extrapolate:
        if np.any(q < -GEOMETRIC_TOLERANCE) or np.any(q > cum[-1] + GEOMETRIC_TOLERANCE):
            raise ValueError(f"arc length outside [0, {cum[-1]}] m without extrapolate")
        q = np.clip(q, 0.0, cum[-1])
    # Bracket by segment and interpolate linearly; clipping the segment index to
    # the first/last segment makes out-of-range queries extend the end segments.
    i = np.clip(np.searchsorted(cum, q, side="right") - 1, 0, len(distinct) - 2)
    u = (q - cum[i]) / (cum[i + 1] - cum[i])
    result = distinct[i] + u[:, None] * (distinct[i + 1] - distinct[i])
    return result[0] if s_arr.ndim == 0 else result


# --------------------------------------------------------------------------- boxes


@dataclass(frozen=True)
class OrientedBox:
    """A rectangle in the map frame: centre, heading of its length axis, extents."""

    x: float  # m, centre
    y: float  # m, centre
    heading: float  # rad, direction of the length axis
    length: float  # m, extent along the heading
    width: float  # m, extent across the heading

    def __post_init__(self) -> None:
        values = (self.x, self.y, self.heading, self.length, self.width)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"box holds NaN or infinity: {values}")
        if self.length <= 0.0 or self.width <= 0.0:
            raise ValueError(f"box extents must be positive, got length={self.length}, width={self.width}")

    @property
    def pose(self) -> Pose2D:
        """The centre pose."""
        return Pose2D(self.x, self.y, self.heading)


def box_corners(box: OrientedBox) -> np.ndarray:
    """The four corners (m, ``(4, 2)``), counter-clockwise from front-left."""
    hl, hw = box.length / 2.0, box.width / 2.0
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    return to_global(local, box.pose)


def _box_axes(box: OrientedBox) -> np.ndarray:
    c, s = math.cos(box.heading), math.sin(box.heading)
    return np.array([[c, s], [-s, c]])


def boxes_overlap(a: OrientedBox, b: OrientedBox) -> bool:
    """Whether two boxes intersect, by the separating-axis theorem.

    Touching boxes (a gap up to ``GEOMETRIC_TOLERANCE``) count as overlapping:
    for collision checks the conservative answer is the safe one.
    """
    corners_a, corners_b = box_corners(a), box_corners(b)
    # For two rectangles the only candidate separating axes are their edge normals.
    axes = np.vstack((_box_axes(a), _box_axes(b)))  # (4, 2)
    proj_a, proj_b = corners_a @ axes.T, corners_b @ axes.T  # (4 corners, 4 axes)
    gap = np.maximum(proj_b.min(axis=0) - proj_a.max(axis=0), proj_a.min(axis=0) - proj_b.max(axis=0))
    return bool(np.all(gap <= GEOMETRIC_TOLERANCE))


def box_distance(a: OrientedBox, b: OrientedBox) -> float:
    """The smallest distance (m) between two boxes; 0 when they overlap or touch."""
    if boxes_overlap(a, b):
        return 0.0
    corners_a, corners_b = box_corners(a), box_corners(b)
    # Disjoint convex polygons are closest between a corner of one and an edge of the other.
    dist_ab = _point_segment_distances(corners_a, corners_b, np.roll(corners_b, -1, axis=0))
    dist_ba = _point_segment_distances(corners_b, corners_a, np.roll(corners_a, -1, axis=0))
    return float(min(dist_ab.min(), dist_ba.min()))


def vehicle_box(rear_axle_pose: Pose2D, rear_axle_to_front: float, rear_axle_to_rear: float,
                width: float) -> OrientedBox:
    """The body box of a vehicle whose pose is given at the rear-axle centre.

    ``rear_axle_to_front`` and ``rear_axle_to_rear`` (m) are the distances from
    the rear axle to the front and rear bumpers, both positive; the box length
    is their sum and its centre lies ``(front - rear) / 2`` ahead of the axle.
    """
    if rear_axle_to_front < 0.0 or rear_axle_to_rear < 0.0:
        raise ValueError("rear-axle-to-bumper distances must be non-negative")
    length = rear_axle_to_front + rear_axle_to_rear
    ahead = (rear_axle_to_front - rear_axle_to_rear) / 2.0
    cx, cy = to_global(np.array([ahead, 0.0]), rear_axle_pose)
    return OrientedBox(float(cx), float(cy), rear_axle_pose.heading, length, width)


def covering_circles_local(length: float, width: float) -> tuple[np.ndarray, float]:
    """Circles that together cover a ``length`` x ``width`` box (m), in the box frame.

    The box is cut into ``n = ceil(length / width)`` (at least 1) equal slices
    along its length and each slice gets its circumcircle, radius
    ``sqrt((length / (2 n))^2 + (width / 2)^2)``. Returns the centres
    (``(n, 2)``, on the length axis, rear to front) and the radius.
    """
    if not (math.isfinite(length) and math.isfinite(width)) or length <= 0.0 or width <= 0.0:
        raise ValueError(f"box extents must be positive and finite, got {length} x {width}")
    # The slack keeps an exact ratio such as 4.5 / 1.5 from rounding up to an extra circle.
    n = max(1, math.ceil(length / width - 1e-9))
    half_slice = length / (2.0 * n)
    xs = -length / 2.0 + half_slice * (2.0 * np.arange(n) + 1.0)
    return np.column_stack((xs, np.zeros(n))), math.hypot(half_slice, width / 2.0)


def covering_circles(box: OrientedBox) -> tuple[np.ndarray, float]:
    """Covering circles of a box (see ``covering_circles_local``) with centres in the map frame."""
    centres, radius = covering_circles_local(box.length, box.width)
    return to_global(centres, box.pose), radius


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Which points (m, ``(N, 2)``) lie inside a simple polygon (m, ``(M, 2)``), by ray casting."""
    x, y = points[:, 0:1], points[:, 1:2]
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.sum(crosses & (x < x_cross), axis=1) % 2) == 1


__all__ = [
    "DUPLICATE_TOLERANCE", "GEOMETRIC_TOLERANCE", "OrientedBox", "Projection", "angle_difference",
    "box_corners", "box_distance", "boxes_overlap", "covering_circles", "covering_circles_local",
    "cumulative_arc_length", "interpolate_polyline", "points_in_polygon", "polyline_curvature", "polyline_heading",
    "project_point", "quaternion_to_yaw", "to_global", "to_local", "vehicle_box", "wrap_angle",
    "yaw_to_quaternion",
]
