"""The imitation loss of the learned planner (torch).

``L = w_p·L_pos + w_v·L_vel + w_ψ·L_ψ + w_Δψ·L_Δψ + L_aux``

* ``L_pos``, ``L_vel``: L1 of the ego-frame positions (m, both coordinates) and of the speed
  (m/s), averaged over the T steps (and the batch);
* ``L_ψ``, ``L_Δψ``: |wrap(·)| (into (−π, π]) of the heading and of the heading change per
  step (the target's first change is from the current heading, 0 in the ego frame), averaged
  only over moving steps (target speed above ``MOVING_SPEED``);
* ``L_aux = w_a·L_agents + w_r·L_route + w_c·L_corridor``: masked L1 of the auxiliary agent
  prediction (valid future positions of present agents), of the route offset and of the
  corridor distance (where ``planning_learning.grounding`` finds them valid);
* with a network that chooses a stop target (``StopTargetConfig``), ``+ w_s·L_stop``: the cross
  entropy of that choice against what the expert stopped before (``stop_target_labels``).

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
    stop_target: float = parameter(1.0, unit="-", low=0.0, high=100.0,
                                   description="w_s, the stop target's cross entropy (networks with one only)")

    def check(self) -> None:
        if not (self.velocity > max(self.position, self.heading)
                and self.heading_change > max(self.position, self.heading)):
            raise ValueError("the velocity and heading-change weights must exceed the position and heading weights")

    @property
    def auxiliary(self) -> bool:
        return (self.agent_prediction + self.route_offset + self.corridor_distance) > 0.0


# Where a stop of the expert (its last step slower than MOVING_SPEED) counts as a stop before a
# candidate: the candidate's point lies this far ahead of the stopped front bumper, at most this
# far to its side. A stop line's point is the one nearest that bumper (the line the path meets,
# not the next lane's line beside it); an agent's is its rear centre.
LINE_WINDOW = (-0.5, 4.0)  # m
LINE_LATERAL = 1.0  # m
VEHICLE_WINDOW = (-0.5, 8.0)  # m
VEHICLE_LATERAL = 1.5  # m
ENVELOPE_SLACK = 1.0  # m: an expert this close to a candidate's envelope still counts as below it
IGNORE = -100  # the label of a frame that teaches the choice nothing (cross entropy's ignore_index)


def stop_target_labels(inputs, future: torch.Tensor, config) -> torch.Tensor:
    """What the expert's ``future`` (B, T, 4) stopped before, as the stop target's class (B,):
    the index of the nearest candidate of ``stop_candidates`` (agent rows, then map rows) whose
    point lies within the window ahead of the stopped front bumper; ``IGNORE`` where no candidate
    does but the expert stayed below some candidate's envelope all along (a red line it will stop
    at after the horizon, a green one still far: choosing it would change nothing, choosing none
    neither, so the frame teaches the choice nothing); else K ('none'). ``inputs``: the
    network's inputs, ``config``: its ``StopTargetConfig``."""
    from behavior_planner_node.network import stop_candidates

    agents, agent_mask, _, map_points, map_attributes, map_mask, _ = inputs
    scene = (agents, agent_mask, map_points, map_attributes, map_mask, config)
    _, _, caps, candidate = stop_candidates(*scene)
    final = future[:, -1]
    heading = torch.stack((torch.cos(final[:, 2]), torch.sin(final[:, 2])), dim=-1)
    bumper = final[:, 0:2] + config.front * heading  # (B, 2)
    points = stop_candidates(*scene, bumper=bumper)[0]  # a line's point nearest the stopped bumper
    relative = points - bumper[:, None]
    ahead = (relative * heading[:, None]).sum(-1)
    side = (relative[..., 1] * heading[:, None, 0] - relative[..., 0] * heading[:, None, 1]).abs()
    is_agent = torch.arange(candidate.shape[1], device=future.device) < agents.shape[1]
    low = torch.where(is_agent, VEHICLE_WINDOW[0], LINE_WINDOW[0])
    high = torch.where(is_agent, VEHICLE_WINDOW[1], LINE_WINDOW[1])
    lateral = torch.where(is_agent, VEHICLE_LATERAL, LINE_LATERAL)
    stopped = (final[:, 3] < MOVING_SPEED)[:, None]
    positive = candidate & stopped & (ahead > low) & (ahead < high) & (side < lateral)
    best = torch.where(positive, ahead, torch.full_like(ahead, float("inf"))).argmin(dim=-1)
    path = torch.cat((future.new_zeros(future.shape[0], 1, 2), future[..., 0:2]), dim=1)
    travelled = torch.cumsum(torch.linalg.vector_norm(path.diff(dim=1), dim=-1), dim=1)  # (B, T)
    stopping = future[..., 3].square() / (2.0 * config.braking)
    below = (stopping[:, None, :] <= caps[..., None] - travelled[:, None, :] + ENVELOPE_SLACK).all(dim=-1)
    undecided = (candidate & below & (side < lateral)).any(dim=-1)
    labels = torch.where(undecided, torch.full_like(best, IGNORE), torch.full_like(best, candidate.shape[1]))
    return torch.where(positive.any(dim=-1), best, labels)


def wrap(angle: torch.Tensor) -> torch.Tensor:
    """Into (−π, π]."""
    return math.pi - torch.remainder(math.pi - angle, 2.0 * math.pi)


def _identity(count: torch.Tensor) -> torch.Tensor:
    return count


def imitation_loss(outputs: Mapping[str, torch.Tensor], targets: Mapping[str, torch.Tensor], weights: LossWeights,
                   count_reduce: Callable[[torch.Tensor], torch.Tensor] = _identity):
    """The total loss and its terms (detached floats). ``targets``: ``future`` (B, T, 4: x, y,
    heading, speed), ``agent_future`` (B, A, S', 2), ``agent_future_valid``, ``agent_mask``,
    ``route_offset``/``route_valid`` and ``corridor_distance``/``corridor_valid`` (B, T); with
    ``stop_logits`` among the outputs, ``stop_target`` (B,) (``stop_target_labels``)."""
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
    if outputs.get("stop_logits") is not None:
        labels = targets["stop_target"]
        entropy = torch.nn.functional.cross_entropy(outputs["stop_logits"], labels, reduction="sum",
                                                    ignore_index=IGNORE)
        terms["stop_target"] = mean(entropy, (labels != IGNORE).to(dtype).sum())
        total = total + weights.stop_target * terms["stop_target"]
    return total, {name: float(value.detach()) for name, value in terms.items()}


__all__ = ["ENVELOPE_SLACK", "IGNORE", "LINE_LATERAL", "LINE_WINDOW", "LossWeights", "MOVING_SPEED",
           "VEHICLE_LATERAL", "VEHICLE_WINDOW", "imitation_loss", "stop_target_labels", "wrap"]
