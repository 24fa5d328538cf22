"""What the learned planner looked at: the core type of ``planning_msgs/PlannerExplanation``.

The behaviour planner publishes one explanation beside each reference it proposes (same stamp,
``reference_sequence_number`` naming it): the ego token's attention over the scene's agents (by
object id) and map elements (by Lanelet2 id, a lanelet's polylines summed), the network's
auxiliary predictions of the surrounding objects, and its map grounding at each step of the
reference (lateral offset to the route, distance to the drivable corridor). No rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning_common.scene import PredictedPath


@dataclass(frozen=True, eq=False)
class ObjectPrediction:
    object_id: int
    predicted_paths: tuple[PredictedPath, ...]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ObjectPrediction):
            return NotImplemented
        return self.object_id == other.object_id and self.predicted_paths == other.predicted_paths

    __hash__ = None  # type: ignore[assignment]


def _frozen(values, dtype) -> np.ndarray:
    array = np.asarray(values, dtype=dtype).reshape(-1).copy()
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class PlannerExplanation:
    stamp: float  # s, the explained reference's stamp
    reference_sequence_number: int
    agent_ids: np.ndarray  # (A,) object ids
    agent_attention: np.ndarray  # (A,) in [0, 1]
    map_element_ids: np.ndarray  # (M,) Lanelet2 ids
    map_element_attention: np.ndarray  # (M,) in [0, 1]
    object_predictions: tuple[ObjectPrediction, ...]
    grounding_time_step: float  # s: element k of the grounding belongs to k * grounding_time_step
    lateral_offset_to_route: np.ndarray  # (T,) m, positive left of the route
    distance_to_corridor: np.ndarray  # (T,) m, positive inside

    def __post_init__(self) -> None:
        for name, dtype in (("agent_ids", np.int64), ("agent_attention", np.float64), ("map_element_ids", np.int64),
                            ("map_element_attention", np.float64), ("lateral_offset_to_route", np.float64),
                            ("distance_to_corridor", np.float64)):
            object.__setattr__(self, name, _frozen(getattr(self, name), dtype))
        object.__setattr__(self, "object_predictions", tuple(self.object_predictions))
        for ids, weights in (("agent_ids", "agent_attention"), ("map_element_ids", "map_element_attention")):
            if len(getattr(self, ids)) != len(getattr(self, weights)):
                raise ValueError(f"{ids} and {weights} differ in length")
        if len(self.lateral_offset_to_route) != len(self.distance_to_corridor):
            raise ValueError("lateral_offset_to_route and distance_to_corridor differ in length")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PlannerExplanation):
            return NotImplemented
        arrays = ("agent_ids", "agent_attention", "map_element_ids", "map_element_attention",
                  "lateral_offset_to_route", "distance_to_corridor")
        return (self.stamp == other.stamp and self.reference_sequence_number == other.reference_sequence_number
                and self.grounding_time_step == other.grounding_time_step
                and self.object_predictions == other.object_predictions
                and all(np.array_equal(getattr(self, a), getattr(other, a), equal_nan=True) for a in arrays))

    __hash__ = None  # type: ignore[assignment]


__all__ = ["ObjectPrediction", "PlannerExplanation"]
