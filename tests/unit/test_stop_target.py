"""The network's stop target (NetworkConfig.stop_target): the envelope that keeps a chosen
distance, which tokens may be chosen and how far they are, the decoder that never passes a
chosen line or standing car, the labels taken from where the expert stopped, the loss term, and
the light rule that stops for a route light saying stop whatever the head chooses."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from behavior_planner_node.model_file import INPUT_NAMES, load_model, save_model
from behavior_planner_node.network import (DEFAULT_CONFIG, NetworkConfig, PlannerNetwork, StopTargetConfig,
                                           braking_distance, check_limits, dummy_inputs, envelope_speed,
                                           light_rule_targets, load_network_config, outputs_by_name, stop_candidates)
from planning_common.braking import stopping_distance
from planning_common.scene_encoder import MAP_ATTRIBUTES, load_encoder_params
from planning_common.vehicle import load_vehicle
from planning_learning.loss import IGNORE, LossWeights, imitation_loss, stop_target_labels

STOP = StopTargetConfig(enabled=True)
SMALL = NetworkConfig(d_model=32, heads=2, encoder_layers=1, feedforward=64, dropout=0.0, standstill_margin=1.0,
                      stop_target=STOP)
LINE_ROW, CAR_ROW = 3, 2  # the map row of the stop line, the agent row of the standing car


def _scene(line_x: float | None = 30.0, car_x: float | None = None, car_speed: float = 0.0, line_y: float = 0.0,
           ego_speed: float = 10.0):
    """One frame: the ego at ``ego_speed`` along x, a route centerline, a stop line across the lane
    at ``line_x`` (centred at ``line_y``) and a 4.5 m car centred at ``car_x`` driving ``car_speed``."""
    scene = load_encoder_params()
    agents, agent_mask, agent_class, points, attributes, map_mask, goal = dummy_inputs(scene, 1)
    agents[0, 0, :, 2] = 1.0
    agents[0, 0, -1, 4] = ego_speed
    agents[0, 0, :, 6:8] = torch.tensor([4.8, 1.9])
    count = scene.points_per_polyline
    points[0, 0, :, 0] = torch.linspace(0.0, 60.0, count)
    points[0, 0, :, 2] = 1.0
    attributes[0, 0, MAP_ATTRIBUTES.index("kind_centerline")] = 1.0
    attributes[0, 0, MAP_ATTRIBUTES.index("on_route")] = 1.0
    map_mask[0, 0] = True
    if line_x is not None:
        points[0, LINE_ROW, :, 0] = line_x
        points[0, LINE_ROW, :, 1] = line_y + torch.linspace(-1.75, 1.75, count)
        points[0, LINE_ROW, :, 3] = 1.0
        attributes[0, LINE_ROW, MAP_ATTRIBUTES.index("kind_stop_line")] = 1.0
        attributes[0, LINE_ROW, MAP_ATTRIBUTES.index("light_red")] = 1.0
        map_mask[0, LINE_ROW] = True
    if car_x is not None:
        agents[0, CAR_ROW, :, 0] = car_x
        agents[0, CAR_ROW, :, 2] = 1.0
        agents[0, CAR_ROW, :, 4] = car_speed
        agents[0, CAR_ROW, :, 6:9] = torch.tensor([4.5, 1.8, 1.0])
        agent_mask[0, CAR_ROW] = True
        agent_class[0, CAR_ROW] = 1
    return agents, agent_mask, agent_class, points, attributes, map_mask, goal


def _future(stop_x: float | None, speed: float = 10.0) -> torch.Tensor:
    """An expert's future along x: at ``speed`` throughout, or braking evenly to stand at ``stop_x``."""
    t = 0.5 * torch.arange(1, 17, dtype=torch.float32)
    if stop_x is None:
        x, v = speed * t, torch.full_like(t, speed)
    else:
        duration = 2.0 * stop_x / speed
        braking = speed / duration
        tc = t.clamp(max=duration)
        x, v = speed * tc - 0.5 * braking * tc ** 2, (speed - braking * t).clamp(min=0.0)
    return torch.stack((x, torch.zeros_like(t), torch.zeros_like(t), v), dim=-1)[None]


def _network(choose: str) -> PlannerNetwork:
    """A small network that wants full speed and chooses a candidate (``candidate``) or nothing."""
    torch.manual_seed(0)
    network = PlannerNetwork(SMALL, load_encoder_params()).eval()
    with torch.no_grad():
        network.control_head[-1].weight.zero_()
        network.control_head[-1].bias.copy_(torch.tensor([5.0, 0.0]))  # tanh(5): top speed, straight on
        network.stop_head[-1].bias.fill_(50.0 if choose == "candidate" else -50.0)
        network.stop_none.bias.fill_(0.0)
    return network


def test_the_envelope_stops_within_the_distance_from_any_speed_and_is_the_braking_curve_far_away():
    dt, braking = 0.5, 3.0
    for v0, distance in ((10.0, 20.0), (14.0, 40.0), (2.0, 1.0), (0.0, 5.0)):
        speed, travelled = torch.tensor([v0]), 0.0
        for _ in range(40):
            new = envelope_speed(torch.tensor([distance - travelled]), speed, braking, dt)
            travelled += float(0.5 * (speed + new)) * dt
            speed = new
        assert travelled <= distance + 1e-4 and float(speed) < 0.05, (v0, distance)
        assert travelled > distance - 0.3  # it stops at the distance, not short of it
    far = envelope_speed(torch.tensor([200.0]), torch.tensor([10.0]), braking, dt)
    v = float(far)  # far away: the braking curve, less the two steps' travel
    assert v * v / (2 * braking) + 0.5 * (v + 10.0) * dt + braking * dt * dt / 8 == pytest.approx(200.0, abs=1e-3)
    assert v == pytest.approx(math.sqrt(2 * braking * 200.0), rel=0.05)
    assert float(envelope_speed(torch.tensor([0.5]), torch.tensor([10.0]), braking, dt)) == 0.0  # too late


def _pick(inputs):
    """The inputs ``stop_candidates`` reads, from the network's seven."""
    agents, agent_mask, _, points, attributes, map_mask, _ = inputs
    return agents, agent_mask, points, attributes, map_mask


def test_candidates_are_stop_lines_ahead_and_standing_agents_ahead_measured_from_the_front_bumper():
    inputs = _scene(line_x=30.0, car_x=20.0)
    nearest, distances, caps, candidate = stop_candidates(*_pick(inputs), STOP)
    a = inputs[0].shape[1]
    assert candidate[0].nonzero().flatten().tolist() == [CAR_ROW, a + LINE_ROW]  # not the ego, the lane, padding
    assert float(distances[0, a + LINE_ROW]) == pytest.approx(30.0 - STOP.front, abs=0.05)
    assert float(caps[0, a + LINE_ROW]) == pytest.approx(30.0 - STOP.front - STOP.line_margin, abs=0.05)
    assert float(distances[0, CAR_ROW]) == pytest.approx(20.0 - 2.25 - STOP.front, abs=1e-4)  # to its rear
    assert float(caps[0, CAR_ROW]) == pytest.approx(20.0 - 2.25 - STOP.front - STOP.vehicle_gap, abs=1e-4)
    assert abs(float(nearest[0, a + LINE_ROW, 1])) < 0.2  # the line's point in front of the bumper
    moving = stop_candidates(*_pick(_scene(line_x=2.0, car_x=20.0, car_speed=5.0)), STOP)[3]
    assert not moving[0, CAR_ROW] and not moving[0, a + LINE_ROW]  # a driving car; a line 1.8 m behind the bumper
    behind = stop_candidates(*_pick(_scene(line_x=None, car_x=-10.0)), STOP)[3]
    assert not behind.any()


@pytest.mark.parametrize("scene, limit", [({"line_x": 30.0}, 30.0), ({"line_x": None, "car_x": 25.0}, 25.0 - 2.25)])
def test_a_chosen_target_is_never_passed_and_without_one_the_network_drives_on(scene, limit):
    inputs = _scene(**scene)
    with torch.no_grad():
        chosen = outputs_by_name(_network("candidate")(*inputs))
        free = outputs_by_name(_network("none")(*inputs))
    gap = STOP.line_margin if scene["line_x"] is not None else STOP.vehicle_gap
    front = chosen["positions"][0, :, 0] + STOP.front
    assert float(front.max()) <= limit - gap + 0.05  # the bumper keeps the margin (the midpoint rule's slack)
    assert float(front.max()) >= limit - gap - 0.5  # and it stops there, not anywhere short of it
    assert float(chosen["velocity"][0, -1]) == 0.0
    assert float(free["positions"][0, -1, 0]) > 100.0  # nothing chosen: full speed through


def test_while_training_the_choice_is_straight_through_so_its_scores_learn_from_the_trajectory():
    network = _network("none").train()
    inputs = _scene(line_x=30.0)
    out = outputs_by_name(network(*inputs, stop_logits=True))
    assert out["stop_logits"].shape == (1, inputs[0].shape[1] + inputs[3].shape[1] + 1)
    out["positions"][..., 0].sum().backward()  # driving farther: the line's score should fall
    assert network.stop_head[-1].bias.grad is not None and float(network.stop_head[-1].bias.grad) != 0.0
    with torch.no_grad():
        assert len(network(*inputs)) == len(outputs_by_name(network(*inputs)))  # no logits unless asked


def test_labels_name_what_the_expert_stopped_before_and_nothing_else():
    a = load_encoder_params().max_agents
    none = a + load_encoder_params().max_polylines
    before_line = 30.0 - STOP.front - 0.15  # the rear axle where the bumper stands 0.15 m before the line
    cases = [(_scene(line_x=30.0), _future(before_line), a + LINE_ROW),
             (_scene(line_x=30.0), _future(None), none),  # drives through (green, say): nothing
             (_scene(line_x=30.0), _future(before_line - 6.0), IGNORE),  # stopped well before it: undecided
             (_scene(line_x=30.0, ego_speed=3.0), _future(None, speed=3.0), IGNORE),  # at the line after 8 s: undecided
             (_scene(line_x=30.0, line_y=3.5), _future(before_line), none),  # the next lane's line
             (_scene(line_x=30.0, car_x=25.0), _future(25.0 - 2.25 - STOP.front - 2.0), CAR_ROW),  # the car first
             (_scene(line_x=None, car_x=25.0, car_speed=5.0), _future(15.0), none)]  # a driving car is no target
    for inputs, future, expected in cases:
        assert int(stop_target_labels(inputs, future, STOP)[0]) == expected


def test_the_loss_adds_the_choices_cross_entropy_only_for_a_network_that_chooses():
    network = _network("none").train()
    inputs = _scene(line_x=30.0)
    future = _future(30.0 - STOP.front - 0.15)
    targets = {"future": future, "stop_target": stop_target_labels(inputs, future, STOP)}
    weights = dataclasses.replace(LossWeights(), agent_prediction=0.0, route_offset=0.0, corridor_distance=0.0)
    out = outputs_by_name(network(*inputs, stop_logits=True))
    total, terms = imitation_loss(out, targets, weights)
    expected = float(torch.nn.functional.cross_entropy(out["stop_logits"].detach(), targets["stop_target"]))
    assert terms["stop_target"] == pytest.approx(expected, rel=1e-5) and expected > 10.0  # 'none' was scored far up
    without = {k: v for k, v in out.items() if k != "stop_logits"}
    assert "stop_target" not in imitation_loss(without, targets, weights)[1]


def test_the_shipped_stop_target_config_loads_checks_against_the_vehicle_and_round_trips_a_model_file(tmp_path):
    config = load_network_config(DEFAULT_CONFIG.with_name("network_stop_target.yaml"))
    assert config.stop_target.enabled and config.standstill_margin == 1.0
    vehicle = load_vehicle()
    assert check_limits(config.limits, vehicle, config.stop_target) == []
    short = dataclasses.replace(config.stop_target, front=vehicle.dimensions.rear_axle_to_front_bumper - 0.5)
    assert "behind the vehicle's front bumper" in check_limits(config.limits, vehicle, short)[0]
    network = _network("candidate")
    path = tmp_path / "model.safetensors"
    save_model(path, network, name="stop", version="1")
    loaded = load_model(path)
    assert loaded.network.config == SMALL
    inputs = _scene(line_x=30.0)
    with torch.no_grad():
        assert all(torch.equal(x, y) for x, y in zip(network(*inputs), loaded.network(*inputs)))


# ---------------------------------------------------------------------- the light rule
RULED = dataclasses.replace(STOP, light_rule=True)
ROUTE_RULES = dataclasses.replace(load_encoder_params(), route_rules=True)


def _light(inputs, state: str = "red", on_route: bool = True):
    """``inputs`` with the stop line a traffic light's in ``state``, of the route or not."""
    attributes = inputs[4]
    for name in ("light_red", "light_red_yellow", "light_yellow", "light_green"):
        attributes[0, LINE_ROW, MAP_ATTRIBUTES.index(name)] = 0.0
    attributes[0, LINE_ROW, MAP_ATTRIBUTES.index(f"light_{state}")] = 1.0
    attributes[0, LINE_ROW, MAP_ATTRIBUTES.index("rule_traffic_light")] = 1.0
    attributes[0, LINE_ROW, MAP_ATTRIBUTES.index("on_route")] = float(on_route)
    return inputs


def _rule_targets(inputs, config: StopTargetConfig = RULED) -> torch.Tensor:
    """(K,) what the light rule makes the ego's targets, over the candidates' rows."""
    agents, agent_mask, points, attributes, map_mask = _pick(inputs)
    nearest, distances, _, candidate = stop_candidates(agents, agent_mask, points, attributes, map_mask, config)
    return light_rule_targets(agents, points, attributes, map_mask, nearest, distances, candidate, config,
                              history_step=ROUTE_RULES.history_step)[0]


def _ruled(inputs, config: StopTargetConfig = RULED) -> bool:
    """Whether the light rule makes the scene's stop line the ego's target."""
    targets = _rule_targets(inputs, config)
    assert not targets[:inputs[0].shape[1]].any()  # no agent in these scenes
    return bool(targets[inputs[0].shape[1] + LINE_ROW])


def test_the_light_rule_takes_a_route_light_that_says_stop_while_the_ego_can_still_stop_for_it():
    # at 10 m/s: 26.2 m to the line needs 1.9 m/s^2, 21.2 m 2.4 and 6.2 m 8.1
    assert _ruled(_light(_scene(line_x=30.0), "red")) and _ruled(_light(_scene(line_x=30.0), "red_yellow"))
    assert _ruled(_light(_scene(line_x=30.0), "yellow"))  # within yellow_braking (2)
    assert not _ruled(_light(_scene(line_x=25.0), "yellow"))  # 2.4 m/s^2: a yellow it drives through
    assert _ruled(_light(_scene(line_x=25.0), "red"))  # within red_braking (6)
    assert not _ruled(_light(_scene(line_x=10.0), "red"))  # too close to stop for: through, as the expert
    assert not _ruled(_light(_scene(line_x=30.0), "green"))
    assert not _ruled(_light(_scene(line_x=30.0), "red", on_route=False))  # the next lane's light
    far_side = _light(_scene(line_x=30.0), "red")
    far_side[3][0, 0, :, 2] = -1.0  # the route's lane there runs towards the ego: a lanelet driven later, the other way
    assert not _ruled(far_side)
    plain_line = _scene(line_x=30.0)  # a stop line of no light (the scene's default marks it red, no rule)
    assert not _ruled(plain_line)
    # standing, or rolling at 0.4 m/s 0.2 m before the line (inside line_margin): held
    assert _ruled(_light(_scene(line_x=STOP.front + 0.05, ego_speed=0.0), "red"))
    assert _ruled(_light(_scene(line_x=STOP.front + 0.2, ego_speed=0.4), "red"))


BUILT_UP = dataclasses.replace(RULED, yellow_braking=4.0, yellow_jerk=2.0)  # the stop-line rule's judgement


def test_the_tensor_braking_distance_is_the_stop_line_rules():
    speeds = torch.tensor([0.0, 0.5, 3.0, 8.0, 11.7, 16.0])
    for acceleration in (-4.0, -3.0, -1.0, 0.0, 0.7, 2.0):
        got = braking_distance(speeds, torch.full_like(speeds, acceleration), 4.0, 2.0)
        want = [stopping_distance(float(v), acceleration, 4.0, 2.0) for v in speeds]
        assert got.tolist() == pytest.approx(want, abs=1e-4)
    harder = braking_distance(torch.tensor([10.0]), torch.tensor([-6.0]), 4.0, 2.0)  # taken at 4: the longer stop
    assert float(harder) == pytest.approx(12.5) and float(harder) >= stopping_distance(10.0, -6.0, 4.0, 2.0)


def _moving(inputs, previous_speed: float):
    """``inputs`` with the ego's previous history sample at ``previous_speed`` (its acceleration)."""
    inputs[0][0, 0, -2, 4] = previous_speed
    return inputs


def test_with_yellow_jerk_a_yellow_line_is_judged_as_the_stop_line_rule_judges_it():
    # at 10 m/s, 4 m/s^2 built up at 2 m/s^3 stops in 23.2 m from a steady speed, 27.8 m accelerating
    # at 1 m/s^2 and 14.8 m braking at 2 m/s^2; the line 21.2 m (x = 25) or 26.2 m (x = 30) ahead
    steady, accelerating, braking = 10.0, 9.5, 11.0  # the previous sample, 0.5 s before
    assert _ruled(_moving(_light(_scene(line_x=30.0), "yellow"), steady), BUILT_UP)
    assert not _ruled(_moving(_light(_scene(line_x=25.0), "yellow"), steady), BUILT_UP)
    assert not _ruled(_moving(_light(_scene(line_x=30.0), "yellow"), accelerating), BUILT_UP)
    assert _ruled(_moving(_light(_scene(line_x=25.0), "yellow"), braking), BUILT_UP)  # once braking: kept
    assert not _ruled(_moving(_light(_scene(line_x=25.0), "yellow"), braking))  # 2 m/s^2 at once lets it go
    assert not _ruled(_moving(_light(_scene(line_x=10.0), "red"), braking), BUILT_UP)  # red: red_braking as before
    no_history = _moving(_light(_scene(line_x=30.0), "yellow"), 0.0)
    no_history[0][0, 0, -2, 8] = 0.0  # the previous sample missing: no acceleration is read
    assert _ruled(no_history, BUILT_UP)
    with pytest.raises(ValueError, match="history step"):
        agents, agent_mask, points, attributes, map_mask = _pick(no_history)
        nearest, distances, _, candidate = stop_candidates(agents, agent_mask, points, attributes, map_mask, BUILT_UP)
        light_rule_targets(agents, points, attributes, map_mask, nearest, distances, candidate, BUILT_UP)
    with pytest.raises(ValueError, match="yellow_jerk"):
        PlannerNetwork(dataclasses.replace(SMALL, stop_target=dataclasses.replace(STOP, yellow_jerk=2.0)),
                       ROUTE_RULES)


class _ScoresByDistance(torch.nn.Module):
    """A stop head preferring near candidates (``sign`` 1) or far ones (-1), all above 'none'."""

    def __init__(self, sign: float) -> None:
        super().__init__()
        self.sign = sign

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return 50.0 - self.sign * features[..., -4:-3]  # the geometry's first column: distance / scale


def _ruled_network(choose: str, rule: StopTargetConfig = RULED) -> PlannerNetwork:
    """``_network(choose)`` with the light rule (``rule``), on an encoder with route rules."""
    torch.manual_seed(0)
    network = PlannerNetwork(dataclasses.replace(SMALL, stop_target=rule), ROUTE_RULES).eval()
    network.load_state_dict(_network(choose).state_dict())
    return network


def test_with_the_light_rule_a_red_route_line_is_kept_whatever_the_head_says_and_green_is_driven_through():
    network = _ruled_network("none")  # the head says 'none' by 50
    with torch.no_grad():
        red = outputs_by_name(network(*_light(_scene(line_x=30.0), "red")))
        green = outputs_by_name(network(*_light(_scene(line_x=30.0), "green")))
        unruled = outputs_by_name(_network("none")(*_light(_scene(line_x=30.0), "red")))
    front = red["positions"][0, :, 0] + STOP.front
    assert float(front.max()) <= 30.0 - STOP.line_margin + 0.05 and float(red["velocity"][0, -1]) == 0.0
    assert float(green["positions"][0, -1, 0]) > 100.0 and float(unruled["positions"][0, -1, 0]) > 100.0


@pytest.mark.parametrize("car_x, prefers, stop_before", [(20.0, 1.0, 20.0 - 2.25 - STOP.vehicle_gap),
                                                        (45.0, -1.0, 30.0 - STOP.line_margin)])
def test_the_light_rule_keeps_a_nearer_target_the_head_chose_and_overrules_a_farther_one(car_x, prefers, stop_before):
    network = _ruled_network("candidate")
    network.stop_head = _ScoresByDistance(prefers)  # the head chooses the car: the nearest at 20 m, the farthest at 45
    with torch.no_grad():
        out = outputs_by_name(network(*_light(_scene(line_x=30.0, car_x=car_x), "red")))
    front = out["positions"][0, :, 0] + STOP.front
    assert stop_before - 0.5 <= float(front.max()) <= stop_before + 0.05


QUEUED = dataclasses.replace(RULED, stop_behind_queue=True)


def test_the_light_rule_stops_behind_a_car_standing_on_the_route_before_its_line():
    line = _scene(line_x=30.0)[0].shape[1] + LINE_ROW  # the stop line's row among the candidates
    queue = _light(_scene(line_x=30.0, car_x=20.0), "red")
    assert _rule_targets(queue, QUEUED)[CAR_ROW] and _rule_targets(queue, QUEUED)[line]  # the queue, and the light
    assert not _rule_targets(queue)[CAR_ROW] and _rule_targets(queue)[line]  # without stop_behind_queue: the line
    beside = _light(_scene(line_x=30.0, car_x=20.0), "red")
    beside[0][0, CAR_ROW, :, 1] = 3.5  # in the next lane
    assert not _rule_targets(beside, QUEUED)[CAR_ROW] and _rule_targets(beside, QUEUED)[line]
    for scene in (_light(_scene(line_x=30.0, car_x=40.0), "red"),  # beyond the line
                  _light(_scene(line_x=30.0, car_x=20.0), "green"),  # no light that says stop
                  _light(_scene(line_x=30.0, car_x=20.0), "red", on_route=False)):  # the next lane's light
        assert not _rule_targets(scene, QUEUED)[CAR_ROW]
    network = _ruled_network("none", QUEUED)  # the head says 'none' by 50: the rule stops it behind the car
    with torch.no_grad():
        queued = outputs_by_name(network(*queue))
        at_line = outputs_by_name(_ruled_network("none")(*queue))
    front = queued["positions"][0, :, 0] + STOP.front
    assert 20.0 - 2.25 - STOP.vehicle_gap - 0.5 <= float(front.max()) <= 20.0 - 2.25 - STOP.vehicle_gap + 0.05
    assert float(at_line["positions"][0, :, 0].max()) + STOP.front > 27.0  # the line's rule alone: into the car


HOLD = dataclasses.replace(RULED, hold_behind_standing=True)


def test_a_standing_ego_keeps_behind_a_car_standing_in_its_lane_until_it_moves():
    waiting = _scene(line_x=None, car_x=9.0, ego_speed=0.0)  # the car's rear 3 m before the bumper
    assert _rule_targets(waiting, HOLD)[CAR_ROW]
    assert not _rule_targets(waiting)[CAR_ROW]  # off: the head alone decides
    rolling = _scene(line_x=None, car_x=9.0, ego_speed=2.0)  # a moving ego: the head decides
    started = _scene(line_x=None, car_x=9.0, car_speed=1.5, ego_speed=0.0)  # the car moves: no candidate
    beside = _scene(line_x=None, car_x=9.0, ego_speed=0.0)
    beside[0][0, CAR_ROW, :, 1] = 3.5  # in the next lane
    for scene in (rolling, started, beside):
        assert not _rule_targets(scene, HOLD)[CAR_ROW]
    network = _ruled_network("none", HOLD)  # the head says 'none' by 50: the rule holds it
    with torch.no_grad():
        held = outputs_by_name(network(*waiting))
        free = outputs_by_name(_ruled_network("none")(*waiting))
    front = held["positions"][0, :, 0] + STOP.front
    assert float(front.max()) <= 9.0 - 2.25 - STOP.vehicle_gap + 0.05  # up to the gap, never into it
    assert float(free["positions"][0, -1, 0]) > 20.0  # without the rule it drives off through the car


HOLD_GAP = dataclasses.replace(HOLD, hold_gap=4.0)


def test_a_moving_ego_nearer_than_the_hold_gap_keeps_behind_a_car_standing_in_its_lane():
    near = _scene(line_x=None, car_x=9.0, ego_speed=2.0)  # rolling, the car's rear 2.95 m before the bumper
    assert _rule_targets(near, HOLD_GAP)[CAR_ROW] and not _rule_targets(near, HOLD)[CAR_ROW]
    farther = _scene(line_x=None, car_x=12.0, ego_speed=2.0)  # 5.95 m: beyond the gap, the head decides
    started = _scene(line_x=None, car_x=9.0, car_speed=1.5, ego_speed=2.0)  # the car moves: no candidate
    beside = _scene(line_x=None, car_x=9.0, ego_speed=2.0)
    beside[0][0, CAR_ROW, :, 1] = 3.5  # in the next lane
    for scene in (farther, started, beside):
        assert not _rule_targets(scene, HOLD_GAP)[CAR_ROW]
    with torch.no_grad():
        held = outputs_by_name(_ruled_network("none", HOLD_GAP)(*near))
        free = outputs_by_name(_ruled_network("none", HOLD)(*near))
    front = held["positions"][0, :, 0] + STOP.front
    assert float(front.max()) <= 9.0 - 2.25 - STOP.vehicle_gap + 0.05 and float(held["velocity"][0, -1]) == 0.0
    assert float(free["positions"][0, -1, 0]) > 20.0  # the standing-ego hold alone: through the car
    with pytest.raises(ValueError, match="hold_gap extends hold_behind_standing"):
        PlannerNetwork(dataclasses.replace(SMALL, stop_target=dataclasses.replace(RULED, hold_gap=4.0)), ROUTE_RULES)


def test_the_light_rule_needs_route_rules_and_exports_to_onnx(tmp_path):
    from planning_learning.export import PARITY_TOLERANCE, export_onnx

    with pytest.raises(ValueError, match="route_rules"):
        PlannerNetwork(dataclasses.replace(SMALL, stop_target=RULED), load_encoder_params())
    # the queue and the waiting ego are the light rule's: without it they are refused, not ignored
    with pytest.raises(ValueError, match="stop_target.stop_behind_queue and hold_behind_standing belong to the light"):
        PlannerNetwork(dataclasses.replace(SMALL, stop_target=dataclasses.replace(
            STOP, stop_behind_queue=True, hold_behind_standing=True)), ROUTE_RULES)
    config = load_network_config(DEFAULT_CONFIG.with_name("network_light_rule.yaml"))
    assert config.stop_target == dataclasses.replace(
        load_network_config(DEFAULT_CONFIG.with_name("network_stop_target.yaml")).stop_target, light_rule=True)
    network = _ruled_network("none")
    path = tmp_path / "model.safetensors"
    save_model(path, network, name="rule", version="1")
    scenes = [_light(_scene(line_x=30.0), "red"), _light(_scene(line_x=30.0), "green"),
              _light(_scene(line_x=25.0, car_x=20.0), "red_yellow")]
    arrays = {name: torch.cat([s[k] for s in scenes]).numpy() for k, name in enumerate(INPUT_NAMES)}
    report = export_onnx(path, tmp_path / "model.onnx", arrays)
    assert report["max_abs_difference"] <= PARITY_TOLERANCE
    # the queue before the line, a standing ego held behind a standing car, and a moving one within the gap
    scenes += [_scene(line_x=None, car_x=9.0, ego_speed=0.0), _scene(line_x=None, car_x=9.0, ego_speed=2.0)]
    arrays = {name: torch.cat([s[k] for s in scenes]).numpy() for k, name in enumerate(INPUT_NAMES)}
    save_model(path, _ruled_network("none", dataclasses.replace(QUEUED, hold_behind_standing=True, hold_gap=4.0)),
               name="queue", version="1")
    assert export_onnx(path, tmp_path / "queue.onnx", arrays)["max_abs_difference"] <= PARITY_TOLERANCE
    # yellow lights judged with the braking built up, steady, accelerating and braking
    scenes += [_moving(_light(_scene(line_x=line_x), "yellow"), previous)
               for line_x in (25.0, 30.0) for previous in (9.5, 10.0, 11.0)]
    arrays = {name: torch.cat([s[k] for s in scenes]).numpy() for k, name in enumerate(INPUT_NAMES)}
    save_model(path, _ruled_network("none", BUILT_UP), name="yellow", version="1")
    assert export_onnx(path, tmp_path / "yellow.onnx", arrays)["max_abs_difference"] <= PARITY_TOLERANCE
