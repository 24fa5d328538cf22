"""The learned planner's network: an encoded scene in, an 8 s reference out (PyTorch).

In the spirit of vectorised planners (VectorNet, PlanTF, Wayformer), on the arrays of
``planning_common.scene_encoder`` (ego-centric, x along the ego's heading, rear axle at the
origin):

Encoders
    * agents (the ego in row 0): each agent's whole history (``history_steps`` samples of
      ``AGENT_FEATURES``, invalid samples zero with their flag 0) through an MLP, plus a class
      embedding and a type embedding (ego or other);
    * map and route polylines: a PointNet (per-point MLP, max over the points) joined with the
      polyline's attributes (kind, width, speed limit, route flag and order, goal lanelet,
      boundary and rule kinds, light state), plus a type embedding per polyline kind;
    * the goal as one token (direction, log distance, heading), masked where there is none.

Fusion
    A pre-norm transformer encoder over all tokens. Padded tokens are zeroed after every block
    (a fully padded polyline must not spread anything); the ego token is never padded, so no
    attention row is empty.

Decoder (stepwise)
    A GRU cell runs ``steps`` times. At each step it reads its kinematic state and attends to
    the fused tokens (that attention is the decoder's interpretability output), then predicts a
    velocity and a heading change, both bounded by tanh scaling:
    ``v = v_low + (v_high - v_low) (tanh(a) + 1) / 2`` (with ``standstill_margin`` m > 0 the range
    starts m below v_low and is clamped at v_low, so that a standstill is reached exactly) and
    ``Δψ = tanh(b) · min(κ_max, a_lat,max / v̄²) · v̄ · dt`` with ``v̄`` the step's mean speed,
    i.e. the curvature within the vehicle's curvature and lateral-acceleration limits
    (``DecoderLimits``, checked against the vehicle file's validator limits by
    ``check_limits``). A kinematic model (midpoint rule) integrates them into positions;
    positions are never regressed.

Stop target (``NetworkConfig.stop_target``, off unless enabled)
    Before the decoder runs, a head on the fused tokens chooses what, if anything, the ego stops
    for within the horizon: one of the stop lines in view, one of the standing agents, or
    nothing. It stops when the candidates' probabilities together outweigh 'none's, before the
    likeliest of them. The choice is learned: a classification over those tokens from the ego's
    and the candidate's fused tokens, the candidate's position and its distance to the route's
    centerlines, trained on where the expert stopped. Its distance is geometry: from the front
    bumper to the line's nearest point, less ``line_margin``, or to the agent's rear, less
    ``vehicle_gap``. The decoder reads the choice (a flag and the distance left) with its
    kinematic state at every step, so that its own speed profile follows it (slowing for a line
    it does not stop at was the paired frames' failure), and its velocity is never above the
    speed from which the ego still stops before that distance with ``braking``
    (``envelope_speed``): a chosen stop is never passed, where a regressed speed profile stopped
    up to a metre past the line. While training the choice is straight-through (the chosen one
    forward, the probabilities' gradient backward).

Light rule (``StopTargetConfig.light_rule``, off unless enabled)
    The road rules, not the head, decide a light that says stop: a route stop line the route
    approaches, whose light is red or red-yellow while stopping before it takes at most
    ``red_braking``, or yellow while it takes at most ``yellow_braking`` (``light_rule_targets``;
    the expert's own rule), is the stop target -- the nearest such line, unless the head chose a
    nearer target. The head still decides standing agents, yield and all-way-stop lines, and a
    light too close to stop for. Measured before it: the head gave a red route line 3-5 m ahead
    0.41-0.49 against 'none', and the ego crept past it. With ``stop_behind_queue`` a car
    standing in the route's lane before that line (the queue at the light) is the target instead:
    measured before it, run h's head chose the red line with a car standing 5 m before it, and
    drove into the queue. With ``hold_behind_standing`` a standing ego keeps behind the standing
    cars in the route's lane ahead until they move: measured before it, run q started from
    standstill into the car standing ahead of it on the test track. With ``hold_gap`` a moving
    ego keeps behind those nearer than that too: measured before it, run s in the stack, 2.5 m
    behind the stopped vehicle at 1.2 m/s (nearer than the expert's 3 m stop gap, which it never
    comes within while moving), gave 'none' and asked for 3.9 m/s through the car. With
    ``yellow_jerk`` a yellow line is judged as the stop-line rule judges it (``yellow_braking``
    built up at that jerk from the ego's acceleration): measured before it, run s in the stack
    chose a yellow line for 3 cycles while still accelerating, then let it go as the constant
    2 m/s^2 no longer sufficed, and the stop-line rule, which by then judged the line committed,
    let it cross just after red. Once braking, the built-up judgement only gets easier.

Held history (``NetworkConfig.hold_history``, off unless enabled)
    The encoder pads an agent's history steps from before its track began with zeros (``valid``
    0), which the agent encoder reads as a car standing at the ego's rear axle 2 s ago. Simulated
    tracks exist from the start and rarely show one; real tracks begin wherever a car comes into
    view. With it, those steps take the track's first valid state (``hold_history_back``), the flag
    kept 0. Measured before it: run e slowed from 8.5 to 3-4 m/s on the nuScenes validation scene
    (7 % of its agent steps padded), 9.40 m ADE 8 s; the same weights with the steps held: 3.71 m.

Auxiliary heads
    (a) a separate decoder on the fused agent tokens predicts each agent's next
    ``agent_prediction_steps`` positions; (b) from the ego decoder's per-step state, the lateral
    offset to the route and the distance to the drivable corridor at each step.

Outputs (``OUTPUT_NAMES``, in this order also from ONNX): ``positions`` (B, T, 2), ``heading``
(B, T), ``velocity`` (B, T), ``heading_change`` (B, T), ``agent_prediction`` (B, A, S, 2),
``route_offset`` (B, T), ``corridor_distance`` (B, T), ``fusion_attention`` (B, N): the ego
token's attention over all tokens in the last fusion block, and ``decoder_attention`` (B, T, N);
tokens are the agent rows, then the map rows, then the goal.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from behavior_planner_node.model_file import INPUT_NAMES, OUTPUT_NAMES
from planning_common.params import load_parameters, parameter
from planning_common.scene_encoder import AGENT_FEATURES, MAP_ATTRIBUTES, POINT_FEATURES, SceneEncoderParams
from planning_common.vehicle import VehicleParams

DEFAULT_CONFIG = Path(__file__).resolve().parent / "config" / "network.yaml"

OBJECT_CLASSES = 8  # planning_common.scene.ObjectClass values 0..7
POLYLINE_KIND_COLUMNS = slice(0, 4)  # MAP_ATTRIBUTES starts with the kind one-hot
_KIND_STOP_LINE = MAP_ATTRIBUTES.index("kind_stop_line")
_KIND_CENTERLINE = MAP_ATTRIBUTES.index("kind_centerline")
_ON_ROUTE = MAP_ATTRIBUTES.index("on_route")
ROUTE_SCALE = 2.0  # m: a stop candidate's distance to the route's centerlines, as a feature
ROUTE_FAR = 1.0e3  # m: no route in view
_RULE_LIGHT = MAP_ATTRIBUTES.index("rule_traffic_light")
_LIGHT_RED = MAP_ATTRIBUTES.index("light_red")
_LIGHT_RED_YELLOW = MAP_ATTRIBUTES.index("light_red_yellow")
_LIGHT_YELLOW = MAP_ATTRIBUTES.index("light_yellow")
APPROACH_RADIUS = 5.0  # m: a route centerline point this near a stop line tells the route's direction there
QUEUE_LATERAL = 2.0  # m: a standing agent's rear this near the route's centerline points stands in the ego's lane
STANDING_EGO = 0.1  # m/s: an ego this slow stands, and the light rule holds it at any distance
LIGHT_RULE_SETTINGS = ("light_rule", "red_braking", "yellow_braking", "yellow_jerk", "stop_behind_queue",
                       "hold_behind_standing", "hold_gap")  # StopTargetConfig's rules, with no weights of their own
# Input scales: positions in tens of metres and speeds in m/s become O(1) features.
POSITION_SCALE = 20.0  # m
SPEED_SCALE = 10.0  # m/s
SIZE_SCALE = 5.0  # m


@dataclass(frozen=True)
class DecoderLimits:
    velocity: tuple[float, float] = parameter((0.0, 20.8), unit="m/s", low=0.0, high=60.0,
                                              description="range of the predicted velocity")
    curvature: float = parameter(0.2, unit="1/m", low=0.01, high=1.0,
                                 description="largest curvature a heading change may imply")
    lateral_acceleration: float = parameter(3.0, unit="m/s^2", low=0.1, high=20.0,
                                            description="largest lateral acceleration a heading change may imply")


@dataclass(frozen=True)
class StopTargetConfig:
    enabled: bool = parameter(False, unit="-", description="choose a stop line or standing agent to stop before "
                                                          "(the module docstring's 'Stop target'); off: none")
    front: float = parameter(3.8, unit="m", low=0.5, high=20.0,
                             description="rear axle to front bumper, where the targets' distances start; at least "
                                         "the vehicle file's (checked)")
    line_margin: float = parameter(0.3, unit="m", low=0.0, high=5.0,
                                   description="kept between the front bumper and a chosen stop line")
    vehicle_gap: float = parameter(1.5, unit="m", low=0.0, high=20.0,
                                   description="kept between the front bumper and a chosen agent's rear")
    standing_speed: float = parameter(1.0, unit="m/s", low=0.0, high=5.0,
                                      description="an agent slower than this may be chosen")
    braking: float = parameter(3.0, unit="m/s^2", low=0.5, high=10.0,
                               description="the deceleration of the envelope below a chosen target")
    light_rule: bool = parameter(False, unit="-",
                                 description="a route stop line whose light says stop is chosen by rule, whatever "
                                             "the head says (the module docstring's 'Light rule'; needs an encoder "
                                             "with route_rules); off: the head alone chooses")
    red_braking: float = parameter(6.0, unit="m/s^2", low=0.5, high=10.0,
                                   description="light rule: a red or red-yellow line is chosen while stopping "
                                               "before it takes at most this")
    yellow_braking: float = parameter(2.0, unit="m/s^2", low=0.5, high=10.0,
                                      description="light rule: a yellow line is chosen while stopping before it "
                                                  "takes at most this")
    yellow_jerk: float = parameter(0.0, unit="m/s^3", low=0.0, high=50.0,
                                   description="light rule: yellow_braking builds up at this jerk from the ego's "
                                               "acceleration (its last two history samples), as the stop-line "
                                               "rule judges (planning_common.braking.stopping_distance), so a "
                                               "yellow line is chosen until that braking cannot stop before it; "
                                               "0: yellow_braking at once, from the speed alone")
    stop_behind_queue: bool = parameter(False, unit="-",
                                        description="light rule: the standing agents in the route's lane before a "
                                                    "line it chose (the queue at the light) are chosen too, the "
                                                    "nearest first; off: the line alone, whatever stands before it")
    hold_behind_standing: bool = parameter(False, unit="-",
                                           description="light rule: a standing ego (below 0.1 m/s) keeps behind the "
                                                       "standing agents in the route's lane ahead, the nearest first, "
                                                       "until they move; off: the head alone decides when it starts")
    hold_gap: float = parameter(0.0, unit="m", low=0.0, high=20.0,
                                description="light rule, with hold_behind_standing: a moving ego keeps behind the "
                                            "standing agents in the route's lane whose rear is nearer than this to "
                                            "its front bumper as well (the expert stops 3 m behind them and never "
                                            "comes nearer while moving); 0: a standing ego only")


@dataclass(frozen=True)
class NetworkConfig:
    d_model: int = parameter(128, unit="-", low=8, high=1024, description="token width")
    heads: int = parameter(4, unit="-", low=1, high=32, description="attention heads (divide d_model)")
    encoder_layers: int = parameter(3, unit="-", low=1, high=16, description="fusion transformer blocks")
    feedforward: int = parameter(256, unit="-", low=8, high=8192, description="fusion feed-forward width")
    dropout: float = parameter(0.1, unit="-", low=0.0, high=0.9, description="dropout while training")
    steps: int = parameter(16, unit="-", low=1, high=100, description="trajectory steps")
    step: float = parameter(0.5, unit="s", low=0.05, high=2.0, description="time between trajectory steps")
    agent_prediction_steps: int = parameter(6, unit="-", low=1, high=100,
                                            description="steps of the auxiliary agent prediction (at step)")
    limits: DecoderLimits = field(default_factory=DecoderLimits)
    standstill_margin: float = parameter(
        0.0, unit="m/s", low=0.0, high=5.0,
        description="the velocity's tanh range starts this far below limits.velocity's low end and is clamped "
                    "there (straight-through while training): a standstill is then an ordinary output, not "
                    "tanh's asymptote, which the plain range's model 3 approaches only to about 0.14 m/s; "
                    "0: the plain range")
    stop_target: StopTargetConfig = field(default_factory=StopTargetConfig)
    hold_history: bool = parameter(
        False, unit="-",
        description="an agent's history steps before its track began (valid 0) take the state of its first "
                    "valid step, the valid flag kept 0 (hold_history_back), instead of the encoder's zeros: a "
                    "zero row reads as a car at the ego's rear axle, and simulated tracks, which exist from "
                    "the start, rarely show one (7 % of the agent steps on the nuScenes validation scene); "
                    "no weights; off: the zeros as encoded")

    def __post_init__(self) -> None:
        if self.d_model % self.heads:
            raise ValueError(f"d_model {self.d_model} is not divisible by heads {self.heads}")
        low, high = self.limits.velocity
        if not low < high:
            raise ValueError(f"limits.velocity [{low}, {high}] is empty")


#: NetworkConfig's settings with no weights of their own (besides the stop target's
#: ``LIGHT_RULE_SETTINGS``): the same weights run with any value of them
WEIGHTLESS_SETTINGS = ("standstill_margin", "hold_history")


def weighted_settings(config: NetworkConfig) -> dict:
    """``config`` as a dict without the settings that have no weights of their own
    (``WEIGHTLESS_SETTINGS``, ``LIGHT_RULE_SETTINGS``): two configs with the same one give weights
    that mean the same (fine-tuning may change the rest)."""
    settings = dataclasses.asdict(config)
    for name in WEIGHTLESS_SETTINGS:
        settings.pop(name)
    for name in LIGHT_RULE_SETTINGS:
        settings["stop_target"].pop(name)
    return settings


def load_network_config(path: str | Path = DEFAULT_CONFIG) -> NetworkConfig:
    return load_parameters(NetworkConfig, path)


def check_limits(limits: DecoderLimits, vehicle: VehicleParams,
                 stop_target: StopTargetConfig | None = None) -> list[str]:
    """Where the decoder's ranges exceed what the trajectory validator accepts, or the stop target
    measures from behind the vehicle's front bumper (empty: none)."""
    v = vehicle.limits.validator
    problems = []
    if stop_target is not None and stop_target.enabled \
            and stop_target.front < vehicle.dimensions.rear_axle_to_front_bumper:
        problems.append(f"stop_target.front {stop_target.front} m is behind the vehicle's front bumper "
                        f"({vehicle.dimensions.rear_axle_to_front_bumper} m from the rear axle)")
    if limits.velocity[0] < v.velocity[0] or limits.velocity[1] > v.velocity[1]:
        problems.append(f"velocity {list(limits.velocity)} is not inside the validator's {list(v.velocity)}")
    if limits.curvature > min(-v.curvature[0], v.curvature[1]):
        problems.append(f"curvature {limits.curvature} exceeds the validator's {list(v.curvature)}")
    if limits.lateral_acceleration > min(-v.lateral_acceleration[0], v.lateral_acceleration[1]):
        problems.append(f"lateral_acceleration {limits.lateral_acceleration} exceeds the validator's "
                        f"{list(v.lateral_acceleration)}")
    return problems


def _mlp(width_in: int, width: int, width_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width_in, width), nn.GELU(), nn.Linear(width, width_out))


class _Attention(nn.Module):
    """Multi-head scaled dot-product attention that also returns its weights (averaged over the
    heads). Keys and values are projected by ``memory`` once, so a decoder that queries the same
    memory at every step does not project it again; written out (not ``nn.MultiheadAttention``,
    whose fused inference kernel has no ONNX export)."""

    def __init__(self, d: int, heads: int) -> None:
        super().__init__()
        self.heads, self.head_width = heads, d // heads
        self.query = nn.Linear(d, d)
        self.key_value = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def memory(self, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        batch, tokens, _ = memory.shape
        keys, values = self.key_value(memory).reshape(batch, tokens, 2, self.heads, self.head_width).unbind(2)
        return keys.transpose(1, 2), values.transpose(1, 2)  # (B, heads, N, w)

    def forward(self, query: torch.Tensor, keys: torch.Tensor, values: torch.Tensor, padded: torch.Tensor):
        """``query`` (B, Q, d) over the memory, ``padded`` (B, N) keys left out -> (B, Q, d), (B, Q, N)."""
        batch, queries, _ = query.shape
        q = self.query(query).reshape(batch, queries, self.heads, self.head_width).transpose(1, 2)
        scores = (q @ keys.transpose(-1, -2)) / self.head_width ** 0.5  # (B, heads, Q, N)
        scores = scores.masked_fill(padded[:, None, None, :], float("-inf"))
        weights = torch.softmax(scores, dim=-1)
        context = (weights @ values).transpose(1, 2).reshape(batch, queries, -1)
        return self.out(context), weights.mean(dim=1)


def stop_candidates(agents: torch.Tensor, agent_mask: torch.Tensor, map_points: torch.Tensor,
                    map_attributes: torch.Tensor, map_mask: torch.Tensor, config: StopTargetConfig,
                    bumper: torch.Tensor | None = None):
    """What the ego may stop before, over the agent rows then the map rows: ``points`` (B, K, 2)
    (a stop line's point nearest the front bumper, an agent's rear centre, ego frame),
    ``distances`` (B, K) from the front bumper to there (m, negative behind it), ``caps`` (B, K)
    the rear axle's travel that keeps the margin or the gap (m, at least 0) and ``candidate``
    (B, K): a standing agent ahead (not the ego) or a stop line at most 1 m behind the bumper.
    ``bumper`` (B, 2): measure from there instead of the ego's front bumper now (the training
    labels measure from where the expert stopped)."""
    if bumper is None:
        bumper = agents.new_tensor([config.front, 0.0]).expand(agents.shape[0], 2)
    front = bumper[:, None, :]  # (B, 1, 2)
    last = agents[:, :, -1]
    rear = last[..., 0:2] - 0.5 * last[..., 6:7] * last[..., 2:4]
    standing = torch.linalg.vector_norm(last[..., 4:6], dim=-1) < config.standing_speed
    not_ego = torch.arange(agents.shape[1], device=agents.device) > 0
    offsets = map_points[..., 0:2] - front[:, :, None, :]  # (B, M, P, 2)
    nearest = torch.linalg.vector_norm(offsets, dim=-1).argmin(dim=-1, keepdim=True)  # (B, M, 1)
    line_points = torch.gather(map_points[..., 0:2], 2, nearest[..., None].expand(-1, -1, 1, 2)).squeeze(2)
    points = torch.cat((rear, line_points), dim=1)
    relative = points - front
    distances = torch.linalg.vector_norm(relative, dim=-1) * torch.where(relative[..., 0] >= 0.0, 1.0, -1.0)
    margins = torch.cat((torch.full_like(rear[..., 0], config.vehicle_gap),
                         torch.full_like(line_points[..., 0], config.line_margin)), dim=1)
    caps = (distances - margins).clamp(min=0.0)
    is_line = map_attributes[..., _KIND_STOP_LINE] > 0.5
    rows = agents.shape[1]
    candidate = torch.cat((agent_mask & (last[..., 8] > 0.5) & standing & not_ego & (distances[:, :rows] > 0.0),
                           map_mask & is_line & (distances[:, rows:] > -1.0)), dim=1)
    return points, distances, caps, candidate


def _route_centerline_points(map_points: torch.Tensor, map_attributes: torch.Tensor,
                             map_mask: torch.Tensor) -> torch.Tensor:
    """(B, M * P, 2): the points of the route's centerlines in view, every other point ``ROUTE_FAR``
    away (their directions are ``map_points[..., 2:4]`` in the same flattened order)."""
    route = map_mask & (map_attributes[..., _KIND_CENTERLINE] > 0.5) & (map_attributes[..., _ON_ROUTE] > 0.5)
    return map_points[..., 0:2].masked_fill(~route[..., None, None], ROUTE_FAR).flatten(1, 2)


def _nearest_route_point(points: torch.Tensor, map_points: torch.Tensor, map_attributes: torch.Tensor,
                         map_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each of ``points`` (B, K, 2): the distance to the route's nearest centerline point in
    view (B, K; about ``ROUTE_FAR`` where none is), that point (B, K, 2) and its direction (B, K, 2)."""
    route = _route_centerline_points(map_points, map_attributes, map_mask)
    gaps = torch.cdist(points, route)  # (B, K, M * P)
    nearest = gaps.argmin(dim=-1, keepdim=True).expand(-1, -1, 2)
    return (gaps.min(dim=-1).values, torch.gather(route, 1, nearest),
            torch.gather(map_points[..., 2:4].flatten(1, 2), 1, nearest))


def _approached(line_points: torch.Tensor, gap: torch.Tensor, direction: torch.Tensor, front: float) -> torch.Tensor:
    """(B, M): whether the route runs away from the ego's front bumper at each line point
    (B, M, 2): its centerline point nearest the line (``gap`` away, heading ``direction``: the
    ``_nearest_route_point`` of the line points), within ``APPROACH_RADIUS``, heads away from the
    bumper. A line of a route lanelet driven later the other way (a route around a block) is seen
    from its far side and is not approached. True where no route centerline is that near."""
    ahead = ((line_points - line_points.new_tensor([front, 0.0])) * direction).sum(dim=-1) > 0.0
    return ahead | (gap > APPROACH_RADIUS)


def _in_route_lane(points: torch.Tensor, gap: torch.Tensor, nearest: torch.Tensor,
                   direction: torch.Tensor) -> torch.Tensor:
    """(B, K): whether each of ``points`` (B, K, 2) lies within ``QUEUE_LATERAL`` of the route's
    centerline, sideways from its nearest point (``nearest``, ``gap`` away, heading ``direction``:
    their ``_nearest_route_point``) along that point's direction (the points' spacing does not
    count), and within ``APPROACH_RADIUS`` of it."""
    offset = points - nearest
    lateral = (offset[..., 0] * direction[..., 1] - offset[..., 1] * direction[..., 0]).abs()
    return (lateral < QUEUE_LATERAL * torch.linalg.vector_norm(direction, dim=-1)) & (gap <= APPROACH_RADIUS)


def braking_distance(speed: torch.Tensor, acceleration: torch.Tensor, deceleration: float,
                     jerk: float) -> torch.Tensor:
    """``planning_common.braking.stopping_distance`` over tensors: the distance (m) to rest from
    ``speed`` (m/s, >= 0) and ``acceleration`` (m/s^2) with the braking built up at ``jerk``
    (m/s^3, > 0) to ``deceleration`` (m/s^2, > 0) and then held. An ego already braking harder
    is taken at ``deceleration`` (the longer distance of the two: the safe side for the rule)."""
    start = acceleration.clamp(min=-deceleration)
    ramp = (start + deceleration) / jerk  # s until the braking is built up
    # v0 + a0 t - j t^2/2 = 0; a standing ego is at rest now, as the stop-line rule takes it
    at_rest = torch.where(speed > 0.0, (start + torch.sqrt(start.square() + 2.0 * jerk * speed)) / jerk,
                          torch.zeros_like(speed))
    in_ramp = at_rest <= ramp
    t = torch.minimum(at_rest, ramp)
    travelled = speed * t + 0.5 * start * t.square() - jerk * t.pow(3) / 6.0
    left = (speed + start * t - 0.5 * jerk * t.square()).clamp(min=0.0)
    return travelled + torch.where(in_ramp, torch.zeros_like(left), left.square() / (2.0 * deceleration))


def _yellow_stops(agents: torch.Tensor, speed: torch.Tensor, line_distances: torch.Tensor, needed: torch.Tensor,
                  config: StopTargetConfig, history_step: float | None) -> torch.Tensor:
    """(B, M): whether the ego can still stop before each line as the light rule judges a yellow
    light: ``needed`` (the constant braking to each line) within ``yellow_braking``, or, where
    ``yellow_jerk`` is set, ``yellow_braking`` built up at that jerk."""
    if config.yellow_jerk == 0.0:
        return needed <= config.yellow_braking
    if history_step is None:
        raise ValueError("stop_target.yellow_jerk needs the history step the ego's acceleration is read over")
    previous = agents[:, 0, -2]
    previous_speed = torch.linalg.vector_norm(previous[:, 4:6], dim=-1, keepdim=True)
    acceleration = torch.where(previous[:, 8:9] > 0.5, (speed - previous_speed) / history_step,
                               torch.zeros_like(speed))
    stopping = braking_distance(speed, acceleration, config.yellow_braking, config.yellow_jerk)  # (B, 1)
    return stopping <= line_distances


def light_rule_targets(agents: torch.Tensor, map_points: torch.Tensor, map_attributes: torch.Tensor,
                       map_mask: torch.Tensor, points: torch.Tensor, distances: torch.Tensor,
                       candidate: torch.Tensor, config: StopTargetConfig,
                       route: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
                       history_step: float | None = None) -> torch.Tensor:
    """(B, K) over ``stop_candidates``' rows (``points``, ``distances``, ``candidate`` its
    outputs): the stop lines the road rules make the ego stop before -- of a traffic light, on the
    route and approached by it (``_approached``), whose light forbids entering (red, red-yellow)
    while stopping before it takes at most ``red_braking``, or is yellow while that takes at most
    ``yellow_braking`` (with ``yellow_jerk``, built up from the ego's acceleration over its last
    ``history_step``), or the ego stands. A light it is too close to stop for it drives through,
    as the expert does. With ``stop_behind_queue``, where such a line is, the standing agents
    before the nearest one whose rear is in the route's lane (``_in_route_lane``: the queue at the
    light) are targets too: the ego stops behind the queue, not at the line through it. With
    ``hold_behind_standing``, a standing ego has every standing agent ahead in the route's lane as
    a target: it starts when they do, not before; with ``hold_gap`` a moving ego has those nearer
    than that as well. ``route``: the ``_nearest_route_point`` of
    ``points``, where the caller has it (the stop head does)."""
    rows = agents.shape[1]
    gap, nearest, direction = route if route is not None else _nearest_route_point(points, map_points,
                                                                                   map_attributes, map_mask)
    speed = torch.linalg.vector_norm(agents[:, 0, -1, 4:6], dim=-1, keepdim=True)
    # to the line itself: a stop inside line_margin is still a stop before the line
    needed = speed.square() / (2.0 * distances[:, rows:].clamp(min=1e-3))  # (B, M) m/s^2
    standing = speed < STANDING_EGO
    route_light = (map_attributes[..., _ON_ROUTE] > 0.5) & (map_attributes[..., _RULE_LIGHT] > 0.5)
    says_stop = (map_attributes[..., _LIGHT_RED] > 0.5) | (map_attributes[..., _LIGHT_RED_YELLOW] > 0.5)
    yellow = map_attributes[..., _LIGHT_YELLOW] > 0.5
    yellow_stops = _yellow_stops(agents, speed, distances[:, rows:], needed, config, history_step)
    lines = route_light & candidate[:, rows:] \
        & _approached(points[:, rows:], gap[:, rows:], direction[:, rows:], config.front) & (
            (says_stop & (standing | (needed <= config.red_braking)))
            | (yellow & (standing | yellow_stops)))
    in_lane = candidate[:, :rows] & _in_route_lane(points[:, :rows], gap[:, :rows], nearest[:, :rows],
                                                   direction[:, :rows])
    wanted = torch.zeros_like(in_lane)
    if config.stop_behind_queue:  # before the nearest line the rule chose (inf, and no line, where it chose none)
        nearest_line = torch.where(lines, distances[:, rows:], torch.full_like(distances[:, rows:], float("inf")))
        wanted = wanted | ((distances[:, :rows] < nearest_line.min(dim=-1, keepdim=True).values)
                           & lines.any(dim=-1, keepdim=True))
    if config.hold_behind_standing:
        wanted = wanted | standing | (distances[:, :rows] < config.hold_gap)
    return torch.cat((in_lane & wanted, lines), dim=1)


def hold_history_back(agents: torch.Tensor) -> torch.Tensor:
    """``agents`` (B, A, H, 9) with each invalid history step (``valid`` 0) before a valid one given
    that step's state (its first valid one, held back in time), the ``valid`` column as it was.
    A row with no valid step stays as it is (zeros)."""
    steps = agents.shape[2]
    held = [agents[:, :, -1]]
    for k in range(steps - 2, -1, -1):  # from the newest back: a step takes the next one's held state
        row = agents[:, :, k]
        valid = row[..., 8:9] > 0.5
        state = torch.where(valid, row[..., 0:8], held[0][..., 0:8])
        held.insert(0, torch.cat((state, row[..., 8:9]), dim=-1))
    return torch.stack(held, dim=2)


def envelope_speed(remaining: torch.Tensor, speed: torch.Tensor, braking: float, dt: float) -> torch.Tensor:
    """The highest speed at the end of a step (midpoint rule from ``speed``) after which the ego
    still stops within ``remaining`` m with ``braking``: ``v²/(2a) + a·dt²/8 + (v + v₀)·dt/2 =
    remaining`` solved for v; 0 where even stopping now runs past. The a·dt²/8 is the most the
    last, partial step of a stop covers beyond v²/(2a) (its speed below a·dt): with it, a stop
    that starts inside the envelope never passes ``remaining``, since
    ``v²/(2a) + a·dt²/8 - v·dt/2 = (v - a·dt/2)²/(2a) ≥ 0`` (it stands at most a·dt²/8 short)."""
    half = 0.5 * braking * dt
    headroom = (remaining - 0.5 * dt * speed - braking * dt * dt / 8.0).clamp(min=0.0)
    return torch.sqrt(half * half + 2.0 * braking * headroom) - half


class _GRUCell(nn.Module):
    """A GRU cell written out: ``nn.GRUCell`` does not export to ONNX with a dynamic batch."""

    def __init__(self, width_in: int, d: int) -> None:
        super().__init__()
        self.d = d
        self.input = nn.Linear(width_in, 3 * d)
        self.hidden = nn.Linear(d, 3 * d)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        d = self.d
        gi, gh = self.input(x), self.hidden(h)
        reset = torch.sigmoid(gi[:, :d] + gh[:, :d])
        update = torch.sigmoid(gi[:, d:2 * d] + gh[:, d:2 * d])
        candidate = torch.tanh(gi[:, 2 * d:] + reset * gh[:, 2 * d:])
        return (1.0 - update) * candidate + update * h


class _FusionBlock(nn.Module):
    def __init__(self, config: NetworkConfig) -> None:
        super().__init__()
        d = config.d_model
        self.norm_attention = nn.LayerNorm(d)
        self.attention = _Attention(d, config.heads)
        self.norm_feedforward = nn.LayerNorm(d)
        self.feedforward = nn.Sequential(nn.Linear(d, config.feedforward), nn.GELU(), nn.Dropout(config.dropout),
                                         nn.Linear(config.feedforward, d))
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, tokens: torch.Tensor, padded: torch.Tensor, keep: torch.Tensor):
        h = self.norm_attention(tokens)
        attended, weights = self.attention(h, *self.attention.memory(h), padded)
        tokens = tokens + self.dropout(attended)
        tokens = tokens + self.dropout(self.feedforward(self.norm_feedforward(tokens)))
        return tokens * keep, weights


class PlannerNetwork(nn.Module):
    def __init__(self, config: NetworkConfig, scene: SceneEncoderParams) -> None:
        super().__init__()
        if config.stop_target.enabled and config.stop_target.light_rule and not scene.route_rules:
            raise ValueError("stop_target.light_rule needs a scene encoder with route_rules: without it no stop "
                             "line is marked on the route, and the rule would never hold")
        rules = [name for name in ("stop_behind_queue", "hold_behind_standing", "yellow_jerk")
                 if getattr(config.stop_target, name)]
        if config.stop_target.hold_gap > 0.0 and not config.stop_target.hold_behind_standing:
            raise ValueError("stop_target.hold_gap extends hold_behind_standing: it needs it, else it would never act")
        if rules and not (config.stop_target.enabled and config.stop_target.light_rule):
            raise ValueError(f"stop_target.{' and '.join(rules)} belong to the light rule: they need stop_target."
                             f"enabled and stop_target.light_rule, else they would never act")
        self.config, self.scene = config, scene
        d = config.d_model
        self.agent_encoder = _mlp(scene.history_steps * len(AGENT_FEATURES), d, d)
        self.agent_class = nn.Embedding(OBJECT_CLASSES, d)
        self.agent_type = nn.Embedding(2, d)  # 0: the ego, 1: another agent
        self.point_encoder = _mlp(len(POINT_FEATURES), d // 2, d)
        self.polyline_encoder = _mlp(d + len(MAP_ATTRIBUTES), d, d)
        self.polyline_type = nn.Linear(POLYLINE_KIND_COLUMNS.stop - POLYLINE_KIND_COLUMNS.start, d, bias=False)
        self.goal_encoder = _mlp(6, d, d)
        self.token_norm = nn.LayerNorm(d)
        self.fusion = nn.ModuleList(_FusionBlock(config) for _ in range(config.encoder_layers))
        self.memory_norm = nn.LayerNorm(d)
        # the stepwise ego decoder
        self.decoder_start = nn.Linear(d, d)
        state_width = 6 + (2 if config.stop_target.enabled else 0)  # + the chosen target's flag and distance left
        self.decoder_query = nn.Linear(state_width, d)
        self.decoder_attention = _Attention(d, config.heads)
        self.decoder_cell = _GRUCell(d + state_width, d)
        self.control_head = _mlp(d, d, 2)  # velocity and heading-change pre-activations
        self.grounding_head = _mlp(d, d // 2, 2)  # route offset and corridor distance (m)
        # the auxiliary agent-prediction decoder
        self.agent_decoder = _mlp(d, d, config.agent_prediction_steps * 2)
        if config.stop_target.enabled:  # scores each candidate from the ego's and its token and its geometry
            self.stop_head = _mlp(2 * d + 4, d, 1)
            self.stop_none = nn.Linear(d, 1)

    def _stop_choice(self, memory, agents, agent_mask, map_points, map_attributes, map_mask):
        """The stop target's logits (B, K + 1: the candidates, then 'none'), the chosen one-hot
        over the candidates (B, K; straight-through while training) and their caps (B, K)."""
        points, distances, caps, candidate = stop_candidates(agents, agent_mask, map_points, map_attributes, map_mask,
                                                             self.config.stop_target)
        tokens = memory[:, :candidate.shape[1]]
        ego = memory[:, :1].expand_as(tokens)
        # the route's lane against the one beside it or the kerb is metres, not tens of metres: its own feature
        route = _nearest_route_point(points, map_points, map_attributes, map_mask)  # the light rule's too
        off_route = route[0].clamp(max=ROUTE_FAR)
        geometry = torch.cat((distances.unsqueeze(-1) / POSITION_SCALE, points / POSITION_SCALE,
                              off_route.unsqueeze(-1) / ROUTE_SCALE), dim=-1)
        scores = self.stop_head(torch.cat((ego, tokens, geometry), dim=-1)).squeeze(-1)
        scores = scores.masked_fill(~candidate, float("-inf"))
        none = self.stop_none(memory[:, 0])
        logits = torch.cat((scores, none), dim=-1)
        # stop when the candidates together outweigh 'none' (the route's line and the next lane's, side
        # by side on one stop bar, split one decision between them), then before the likeliest of them
        stop = torch.logsumexp(scores, dim=-1, keepdim=True) > none
        likeliest = (scores >= scores.max(dim=-1, keepdim=True).values) & stop
        if self.config.stop_target.light_rule:
            # the nearest target the rule asks for (a line, or the queue before it), unless the head
            # chose something nearer
            ruled = light_rule_targets(agents, map_points, map_attributes, map_mask, points, distances, candidate,
                                       self.config.stop_target, route, self.scene.history_step)
            far = torch.full_like(caps, float("inf"))
            ruled_cap = torch.where(ruled, caps, far)
            nearest = torch.arange(caps.shape[1], device=caps.device) == ruled_cap.argmin(dim=-1, keepdim=True)
            chosen_cap = torch.where(likeliest, caps, far).min(dim=-1, keepdim=True).values
            overrule = ruled.any(dim=-1, keepdim=True) & (ruled_cap.min(dim=-1, keepdim=True).values < chosen_cap)
            # in logic, not Where: ONNX Runtime has no Where over booleans
            likeliest = (overrule & nearest) | (~overrule & likeliest)
            stop = stop | overrule
        chosen = torch.cat((likeliest, ~stop), dim=-1).to(logits.dtype)
        if self.training:
            probabilities = torch.softmax(logits, dim=-1)
            chosen = chosen + probabilities - probabilities.detach()
        return logits, chosen[:, :-1], caps

    def _bounded_speed(self, control: torch.Tensor, v_low: float, v_high: float) -> torch.Tensor:
        """The step's velocity from its control: tanh-scaled into [v_low - margin, v_high], then
        clamped at v_low. While training the clamp passes its gradient straight through, so that a
        step predicted below a moving target is still pulled up."""
        margin = self.config.standstill_margin
        speed = (v_low - margin) + (v_high - v_low + margin) * 0.5 * (torch.tanh(control) + 1.0)
        if margin == 0.0:
            return speed
        clamped = speed.clamp(min=v_low)
        return speed + (clamped - speed).detach() if self.training else clamped

    def forward(self, agents, agent_mask, agent_class, map_points, map_attributes, map_mask, goal,
                stop_logits: bool = False):
        """The outputs in ``OUTPUT_NAMES``' order; with ``stop_logits`` (training) the stop target's
        logits (B, K + 1) after them (None without a stop target)."""
        config, limits = self.config, self.config.limits
        batch, agent_rows = agents.shape[0], agents.shape[1]
        # ------------------------------------------------------------------ tokens
        scale = agents.new_tensor([POSITION_SCALE, POSITION_SCALE, 1.0, 1.0, SPEED_SCALE, SPEED_SCALE,
                                   SIZE_SCALE, SIZE_SCALE, 1.0])
        history = hold_history_back(agents) if config.hold_history else agents
        agent_tokens = self.agent_encoder((history / scale).reshape(batch, agent_rows, -1))
        is_other = (torch.arange(agent_rows, device=agents.device) > 0).long().expand(batch, agent_rows)
        agent_tokens = agent_tokens + self.agent_class(agent_class.clamp(0, OBJECT_CLASSES - 1)) \
            + self.agent_type(is_other)
        point_scale = map_points.new_tensor([POSITION_SCALE, POSITION_SCALE, 1.0, 1.0])
        per_point = self.point_encoder(map_points / point_scale)
        polyline = torch.cat((per_point.max(dim=2).values, map_attributes), dim=-1)
        map_tokens = self.polyline_encoder(polyline) + self.polyline_type(map_attributes[..., POLYLINE_KIND_COLUMNS])
        distance = torch.linalg.vector_norm(goal[:, 0:2], dim=-1, keepdim=True)
        direction = goal[:, 0:2] / distance.clamp(min=1.0)
        goal_features = torch.cat((direction, torch.log1p(distance) / 3.0, goal[:, 2:5]), dim=-1)
        goal_token = self.goal_encoder(goal_features).unsqueeze(1)
        tokens = self.token_norm(torch.cat((agent_tokens, map_tokens, goal_token), dim=1))
        valid = torch.cat((agent_mask, map_mask, goal[:, 4:5] > 0.5), dim=1)
        valid = valid | (torch.arange(valid.shape[1], device=valid.device) == 0)  # the ego token is always there
        padded = ~valid
        keep = valid.unsqueeze(-1).to(tokens.dtype)
        tokens = tokens * keep
        # ------------------------------------------------------------------ fusion
        weights = tokens.new_zeros(batch, tokens.shape[1], tokens.shape[1])
        for block in self.fusion:
            tokens, weights = block(tokens, padded, keep)
        memory = self.memory_norm(tokens) * keep
        fusion_attention = weights[:, 0, :]
        # ------------------------------------------------------------------ stepwise ego decoder
        v_low, v_high = limits.velocity
        dt = config.step
        hidden = torch.tanh(self.decoder_start(memory[:, 0]))
        keys, values = self.decoder_attention.memory(memory)
        x = agents.new_zeros(batch)
        y = agents.new_zeros(batch)
        psi = agents.new_zeros(batch)
        speed = torch.linalg.vector_norm(agents[:, 0, -1, 4:6], dim=-1).clamp(v_low, v_high)
        logits = None
        if config.stop_target.enabled:
            logits, chosen, caps = self._stop_choice(memory, agents, agent_mask, map_points, map_attributes, map_mask)
            travelled = agents.new_zeros(batch, 1)
        outputs = {name: [] for name in ("positions", "heading", "velocity", "heading_change", "hidden",
                                         "decoder_attention")}
        for k in range(config.steps):
            state = torch.stack((x / POSITION_SCALE, y / POSITION_SCALE, torch.cos(psi), torch.sin(psi),
                                 speed / SPEED_SCALE, torch.full_like(x, (k + 1) / config.steps)), dim=-1)
            if logits is not None:  # the decoder knows what it stops for: its own braking follows the choice
                left = (chosen * (caps - travelled)).sum(dim=-1, keepdim=True)
                state = torch.cat((state, chosen.sum(dim=-1, keepdim=True), left / POSITION_SCALE), dim=-1)
            query = (self.decoder_query(state) + hidden).unsqueeze(1)
            context, attention = self.decoder_attention(query, keys, values, padded)
            hidden = self.decoder_cell(torch.cat((context.squeeze(1), state), dim=-1), hidden)
            control = self.control_head(hidden)
            new_speed = self._bounded_speed(control[:, 0], v_low, v_high)
            if logits is not None:  # never above the envelope of the chosen target
                envelope = envelope_speed(caps - travelled, speed.unsqueeze(-1), config.stop_target.braking, dt)
                new_speed = new_speed - (chosen * torch.relu(new_speed.unsqueeze(-1) - envelope)).sum(dim=-1)
            mean_speed = 0.5 * (speed + new_speed)
            curvature_bound = torch.clamp(limits.lateral_acceleration / mean_speed.square().clamp(min=1e-3),
                                          max=limits.curvature)
            turn = torch.tanh(control[:, 1]) * curvature_bound * mean_speed * dt
            heading_mid = psi + 0.5 * turn
            x = x + mean_speed * dt * torch.cos(heading_mid)
            y = y + mean_speed * dt * torch.sin(heading_mid)
            psi = psi + turn
            speed = new_speed
            if logits is not None:
                travelled = travelled + (mean_speed * dt).unsqueeze(-1)
            outputs["positions"].append(torch.stack((x, y), dim=-1))
            outputs["heading"].append(psi)
            outputs["velocity"].append(speed)
            outputs["heading_change"].append(turn)
            outputs["hidden"].append(hidden)
            outputs["decoder_attention"].append(attention.squeeze(1))
        result = {name: torch.stack(values, dim=1) for name, values in outputs.items()}
        grounding = self.grounding_head(result.pop("hidden"))  # from each step's decoder state, at once
        result["route_offset"], result["corridor_distance"] = grounding[..., 0], grounding[..., 1]
        # ------------------------------------------------------------------ auxiliary agent prediction
        now = agents[:, :, -1, 0:2].unsqueeze(2)  # (B, A, 1, 2)
        offsets = self.agent_decoder(memory[:, :agent_rows]).reshape(batch, agent_rows,
                                                                     config.agent_prediction_steps, 2)
        result["agent_prediction"] = now + offsets * POSITION_SCALE
        result["fusion_attention"] = fusion_attention
        outputs = tuple(result[name] for name in OUTPUT_NAMES)
        return outputs + (logits,) if stop_logits else outputs


def outputs_by_name(outputs) -> dict[str, torch.Tensor]:
    """By name; a trailing stop-target logits output (``forward(stop_logits=True)``) as ``stop_logits``."""
    named = dict(zip(OUTPUT_NAMES, outputs))
    if len(outputs) > len(OUTPUT_NAMES):
        named["stop_logits"] = outputs[len(OUTPUT_NAMES)]
    return named


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def dummy_inputs(scene: SceneEncoderParams, batch: int = 1) -> tuple[torch.Tensor, ...]:
    """Zero inputs of the right shapes (the ego present, nothing else): for export and benchmarks."""
    agents = torch.zeros(batch, scene.max_agents, scene.history_steps, len(AGENT_FEATURES))
    agents[:, 0, :, 8] = 1.0
    agent_mask = torch.zeros(batch, scene.max_agents, dtype=torch.bool)
    agent_mask[:, 0] = True
    return (agents, agent_mask, torch.zeros(batch, scene.max_agents, dtype=torch.int64),
            torch.zeros(batch, scene.max_polylines, scene.points_per_polyline, len(POINT_FEATURES)),
            torch.zeros(batch, scene.max_polylines, len(MAP_ATTRIBUTES)),
            torch.zeros(batch, scene.max_polylines, dtype=torch.bool), torch.zeros(batch, 5))


__all__ = ["DecoderLimits", "INPUT_NAMES", "LIGHT_RULE_SETTINGS", "NetworkConfig", "OUTPUT_NAMES", "PlannerNetwork",
           "StopTargetConfig", "WEIGHTLESS_SETTINGS", "braking_distance", "check_limits", "dummy_inputs",
           "envelope_speed", "hold_history_back", "light_rule_targets", "load_network_config", "outputs_by_name",
           "parameter_count", "stop_candidates", "weighted_settings"]
