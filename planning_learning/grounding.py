"""Map grounding of ego-frame positions, from a sample's own map arrays (numpy).

For every position of a trajectory (the recorded future while training, the prediction in the
evaluation):

* ``route_offset``: the signed lateral offset (m, positive left) from the nearest route
  centerline polyline; valid where a route centerline lies within ``ROUTE_REACH`` m;
* ``corridor_distance``: how far (m) the point lies inside the drivable lanes: the best, over
  the scene's lane centerlines, of half the lane's width minus the distance to its centerline.
  Positive inside a lane, negative outside every lane (clipped at ``-CORRIDOR_CLIP``); valid
  where the scene has a centerline.

These are the targets of the network's map-grounding heads and the evaluation's off-corridor
test. They use the encoded polylines only, so they need no map and no scene rebuild.
"""

from __future__ import annotations

import numpy as np

from planning_common.scene_encoder import MAP_ATTRIBUTES

ROUTE_REACH = 10.0  # m
CORRIDOR_CLIP = 10.0  # m
_KIND_CENTERLINE = MAP_ATTRIBUTES.index("kind_centerline")
_ON_ROUTE = MAP_ATTRIBUTES.index("on_route")
_WIDTH = MAP_ATTRIBUTES.index("width")
_CHUNK = 256


def _segment_geometry(points: np.ndarray, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance (B, T, M) from each position to each polyline and the signed lateral offset there."""
    a, b = points[:, :, :-1, 0:2], points[:, :, 1:, 0:2]  # (B, M, S, 2)
    seg = b - a
    length_sq = np.maximum(np.sum(seg * seg, axis=-1), 1e-12)  # (B, M, S)
    rel = positions[:, :, None, None, :] - a[:, None]  # (B, T, M, S, 2)
    along = np.clip(np.sum(rel * seg[:, None], axis=-1) / length_sq[:, None], 0.0, 1.0)
    nearest = a[:, None] + along[..., None] * seg[:, None]
    distance = np.linalg.norm(positions[:, :, None, None, :] - nearest, axis=-1)  # (B, T, M, S)
    cross = seg[:, None, ..., 0] * rel[..., 1] - seg[:, None, ..., 1] * rel[..., 0]
    best = np.argmin(distance, axis=-1)[..., None]
    signed = np.where(np.take_along_axis(cross, best, axis=-1) >= 0.0, 1.0, -1.0)[..., 0]
    closest = np.take_along_axis(distance, best, axis=-1)[..., 0]  # (B, T, M)
    return closest, signed * closest


def map_grounding(map_points: np.ndarray, map_attributes: np.ndarray, map_mask: np.ndarray,
                  positions: np.ndarray) -> dict[str, np.ndarray]:
    """``route_offset``, ``route_valid``, ``corridor_distance``, ``corridor_valid``, each (B, T),
    for ``positions`` (B, T, 2) in the frame of the map arrays (B, M, P, 4), (B, M, K), (B, M)."""
    out = {"route_offset": [], "route_valid": [], "corridor_distance": [], "corridor_valid": []}
    for start in range(0, len(positions), _CHUNK):
        part = slice(start, start + _CHUNK)
        points, attributes = map_points[part].astype(np.float64), map_attributes[part]
        centerline = map_mask[part] & (attributes[..., _KIND_CENTERLINE] > 0.5)  # (B, M)
        route = centerline & (attributes[..., _ON_ROUTE] > 0.5)
        distance, offset = _segment_geometry(points, positions[part].astype(np.float64))
        far = np.inf
        route_distance = np.where(route[:, None], distance, far)
        nearest_route = np.argmin(route_distance, axis=-1)[..., None]
        route_offset = np.take_along_axis(offset, nearest_route, axis=-1)[..., 0]
        route_valid = np.take_along_axis(route_distance, nearest_route, axis=-1)[..., 0] <= ROUTE_REACH
        margin = np.where(centerline[:, None], 0.5 * attributes[..., _WIDTH][:, None] - distance, -far)
        corridor = np.max(margin, axis=-1)
        corridor_valid = np.broadcast_to(centerline.any(axis=-1)[:, None], corridor.shape)
        out["route_offset"].append(np.where(route_valid, route_offset, 0.0))
        out["route_valid"].append(route_valid)
        out["corridor_distance"].append(np.where(corridor_valid, np.maximum(corridor, -CORRIDOR_CLIP), 0.0))
        out["corridor_valid"].append(corridor_valid.copy())
    return {key: np.concatenate(values).astype(np.float32 if "valid" not in key else bool)
            for key, values in out.items()}


__all__ = ["CORRIDOR_CLIP", "ROUTE_REACH", "map_grounding"]
