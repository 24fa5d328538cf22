"""Spatial matching of the reference and the per-stage parameters of the OCP (numpy only).

The reference is matched in space, not in time: each predicted position (the
initial guess of the OCP's stages) is matched to the reference polyline by its
nearest sample, then the closer of that sample's two neighbours, then the
projection onto the segment between them. Heading and velocity are
interpolated at the foot point. Only the first segment may be extrapolated
(a predicted position behind the reference's start); everywhere else the foot
point is clamped to the segment, so a position beyond the reference's end
matches its last sample -- a reference that stops keeps the plan stopping there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning_common.trajectory import Trajectory


@dataclass(frozen=True)
class MatchedReference:
    """The reference at the foot points of ``M`` query positions, arrays ``(M,)``."""

    x: np.ndarray  # m
    y: np.ndarray  # m
    heading: np.ndarray  # rad, continuous (unwrapped along the reference)
    velocity: np.ndarray  # m/s
    acceleration: np.ndarray  # m/s^2
    lateral_acceleration: np.ndarray  # m/s^2, v^2 kappa of the reference
    segment: np.ndarray  # int, index of the segment's first sample
    fraction: np.ndarray  # position on the segment, < 0 only on the first one


def match_reference(reference: Trajectory, positions: np.ndarray) -> MatchedReference:
    """Match ``positions`` (m, ``(M, 2)``) to the reference (at least two samples).

    Heading, velocity, acceleration and lateral acceleration are interpolated at the foot point
    and not extrapolated (the first segment's backward extension keeps its start values).
    """
    points = np.column_stack((reference.x, reference.y))
    count = len(points)
    if count < 2:
        raise ValueError("a reference needs at least two samples to be matched")
    queries = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    distances = np.linalg.norm(queries[:, None, :] - points[None, :, :], axis=2)
    nearest = np.argmin(distances, axis=1)
    rows = np.arange(len(queries))
    before = np.where(nearest > 0, distances[rows, np.maximum(nearest - 1, 0)], np.inf)
    after = np.where(nearest < count - 1, distances[rows, np.minimum(nearest + 1, count - 1)], np.inf)
    start = np.where(before < after, nearest - 1, nearest)
    start = np.clip(start, 0, count - 2)
    a, b = points[start], points[start + 1]
    direction = b - a
    length_sq = np.einsum("ij,ij->i", direction, direction)
    degenerate = length_sq < 1e-12  # standing still: the samples coincide
    fraction = np.where(degenerate, 0.0,
                        np.einsum("ij,ij->i", queries - a, direction) / np.where(degenerate, 1.0, length_sq))
    lower = np.where(start == 0, -np.inf, 0.0)
    fraction = np.clip(fraction, lower, 1.0)
    heading = np.unwrap(reference.heading)
    velocity = np.asarray(reference.velocity, dtype=np.float64)
    acceleration = np.asarray(reference.acceleration, dtype=np.float64)
    lateral = velocity ** 2 * np.asarray(reference.curvature, dtype=np.float64)
    foot = a + fraction[:, None] * direction
    weight = np.clip(fraction, 0.0, 1.0)
    return MatchedReference(x=foot[:, 0], y=foot[:, 1],
                            heading=heading[start] + weight * (heading[start + 1] - heading[start]),
                            velocity=velocity[start] + weight * (velocity[start + 1] - velocity[start]),
                            acceleration=acceleration[start] + weight * (acceleration[start + 1] - acceleration[start]),
                            lateral_acceleration=lateral[start] + weight * (lateral[start + 1] - lateral[start]),
                            segment=start, fraction=fraction)


def circle_centres(states: np.ndarray, offsets) -> np.ndarray:
    """Ego circle centres ``(K, n, 2)`` for rear-axle states ``(K, >=6)`` ([x, y, s, v, a, psi, ...])."""
    offsets = np.asarray(offsets, dtype=np.float64)
    x, y, psi = states[:, 0], states[:, 1], states[:, 5]
    return np.stack((x[:, None] + offsets[None, :] * np.cos(psi)[:, None],
                     y[:, None] + offsets[None, :] * np.sin(psi)[:, None]), axis=2)
