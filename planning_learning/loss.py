"""The imitation loss of the learned planner (torch).

``L = w_p·L_pos + w_v·L_vel + w_ψ·L_ψ + w_Δψ·L_Δψ + L_aux``

* ``L_pos``, ``L_vel``: L1 of the ego-frame positions (m, both coordinates) and of the speed
  (m/s), averaged over the T steps (and the batch);
* ``L_ψ``, ``L_Δψ``: |wrap(·)| (into (−π, π]) of the heading and of the heading change per
  step (the target's first change is from the current heading, 0 in the ego frame), averaged
  only over moving steps (target speed above ``MOVING_SPEED``);
* ``L_aux = w_a·L_agents + w_r·L_route + w_c·L_corridor``: masked L1 of the auxiliary agent
  prediction (valid future positions of present agents), of the route offset and of the
  corridor distance (where ``planning_learning.grounding`` finds them valid).

Every term is a sum divided by a count. ``count_reduce`` (data-parallel training) sums those
counts over all processes, so a data-parallel step takes the same gradient as one process on
the whole batch (the trainer scales by the world size, because DDP averages the gradients).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping

import torch

from planning_common.params import parameter

MOVING_SPEED = 0.5  # m/s


@dataclass(frozen=True)
class LossWeights:
    position: float = parameter(1.0, unit="1/m", low=0.0, high=100.0, description="w_p")
    velocity: float = parameter(2.0, unit="s/m", low=0.0, high=100.0, description="w_v")
    heading: float = parameter(1.0, unit="1/rad", low=0.0, high=100.0, description="w_ψ")
    heading_change: float = parameter(10.0, unit="1/rad", low=0.0, high=1000.0, description="w_Δψ")
    agent_prediction: float = parameter(0.1, unit="1/m", low=0.0, high=100.0,
                                        description="w_a, auxiliary agent prediction (0: no auxiliary task)")
    route_offset: float = parameter(0.1, unit="1/m", low=0.0, high=100.0, description="w_r, auxiliary")
    corridor_distance: float = parameter(0.1, unit="1/m", low=0.0, high=100.0, description="w_c, auxiliary")

    def check(self) -> None:
        if not (self.velocity > max(self.position, self.heading)
                and self.heading_change > max(self.position, self.heading)):
            raise ValueError("the velocity and heading-change weights must exceed the position and heading weights")

    @property
    def auxiliary(self) -> bool:
        return (self.agent_prediction + self.route_offset + self.corridor_distance) > 0.0


def wrap(angle: torch.Tensor) -> torch.Tensor:
    """Into (−π, π]."""
    return math.pi - torch.remainder(math.pi - angle, 2.0 * math.pi)


def _identity(count: torch.Tensor) -> torch.Tensor:
    return count


def imitation_loss(outputs: Mapping[str, torch.Tensor], targets: Mapping[str, torch.Tensor], weights: LossWeights,
                   count_reduce: Callable[[torch.Tensor], torch.Tensor] = _identity):
    """The total loss and its terms (detached floats). ``targets``: ``future`` (B, T, 4: x, y,
    heading, speed), ``agent_future`` (B, A, S', 2), ``agent_future_valid``, ``agent_mask``,
    ``route_offset``/``route_valid`` and ``corridor_distance``/``corridor_valid`` (B, T)."""
    future = targets["future"]
    dtype = future.dtype

    def mean(total: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
        return total / count_reduce(count.detach().to(dtype)).clamp(min=1.0)

    steps = future.shape[1]
    ones = future.new_ones(future.shape[0] * steps)
    position = mean((outputs["positions"] - future[..., 0:2]).abs().sum(-1).sum(), ones.sum())
    velocity = mean((outputs["velocity"] - future[..., 3]).abs().sum(), ones.sum())
    moving = (future[..., 3] > MOVING_SPEED).to(dtype)
    heading = mean((wrap(outputs["heading"] - future[..., 2]).abs() * moving).sum(), moving.sum())
    previous = torch.cat((torch.zeros_like(future[:, :1, 2]), future[:, :-1, 2]), dim=1)
    target_change = wrap(future[..., 2] - previous)
    heading_change = mean((wrap(outputs["heading_change"] - target_change).abs() * moving).sum(), moving.sum())
    terms = {"position": position, "velocity": velocity, "heading": heading, "heading_change": heading_change}
    total = (weights.position * position + weights.velocity * velocity + weights.heading * heading
             + weights.heading_change * heading_change)
    if weights.auxiliary:
        horizon = outputs["agent_prediction"].shape[2]
        valid = (targets["agent_future_valid"][:, :, :horizon] & targets["agent_mask"][:, :, None]).to(dtype)
        error = (outputs["agent_prediction"] - targets["agent_future"][:, :, :horizon]).abs().sum(-1)
        terms["agent_prediction"] = mean((error * valid).sum(), valid.sum())
        for name, flag in (("route_offset", "route_valid"), ("corridor_distance", "corridor_valid")):
            valid = targets[flag].to(dtype)
            terms[name] = mean(((outputs[name] - targets[name]).abs() * valid).sum(), valid.sum())
        total = total + (weights.agent_prediction * terms["agent_prediction"]
                         + weights.route_offset * terms["route_offset"]
                         + weights.corridor_distance * terms["corridor_distance"])
    return total, {name: float(value.detach()) for name, value in terms.items()}


__all__ = ["LossWeights", "MOVING_SPEED", "imitation_loss", "wrap"]
