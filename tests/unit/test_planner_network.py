"""The learned planner's network and model file: kinematic decoder, bounds, padding, attention,
limits against the vehicle file, and a model file that refuses what it cannot use."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from behavior_planner_node.model_file import ModelFileError, load_model, save_model
from behavior_planner_node.network import (DecoderLimits, NetworkConfig, PlannerNetwork, check_limits, dummy_inputs,
                                           hold_history_back, load_network_config, outputs_by_name)
from planning_common.scene_encoder import MAP_ATTRIBUTES, load_encoder_params
from planning_common.vehicle import load_vehicle

SMALL = NetworkConfig(d_model=32, heads=2, encoder_layers=1, feedforward=64, dropout=0.0)


def _busy_inputs(seed: int = 0, batch: int = 3):
    """Random but well-formed scenes: some agents and polylines present, the rest padded."""
    scene = load_encoder_params()
    g = torch.Generator().manual_seed(seed)
    agents, agent_mask, agent_class, points, attributes, map_mask, goal = dummy_inputs(scene, batch)
    agents[:, :5] = torch.randn(batch, 5, scene.history_steps, agents.shape[-1], generator=g) * 5.0
    agents[:, :5, :, 8] = 1.0
    agents[:, 0, -1, 4:6] = torch.tensor([8.0, 0.0])  # the ego drives at 8 m/s
    agent_mask[:, :5] = True
    agent_class[:, :5] = 1
    points[:, :10] = torch.randn(batch, 10, scene.points_per_polyline, 4, generator=g) * 10.0
    attributes[:, :10, MAP_ATTRIBUTES.index("kind_centerline")] = 1.0
    attributes[:, :10, MAP_ATTRIBUTES.index("width")] = 3.5
    map_mask[:, :10] = True
    goal[:] = torch.tensor([80.0, 5.0, 1.0, 0.0, 1.0])
    return agents, agent_mask, agent_class, points, attributes, map_mask, goal


@pytest.fixture(scope="module")
def network():
    torch.manual_seed(0)
    return PlannerNetwork(SMALL, load_encoder_params()).eval()


def test_positions_are_the_kinematic_integral_of_the_bounded_velocity_and_heading_change(network):
    with torch.no_grad():
        out = outputs_by_name(network(*_busy_inputs()))
    limits, dt = SMALL.limits, SMALL.step
    v = out["velocity"]
    assert v.shape == (3, SMALL.steps) and torch.all(v >= limits.velocity[0]) and torch.all(v <= limits.velocity[1])
    previous = torch.cat((torch.full_like(v[:, :1], 8.0), v[:, :-1]), dim=1)
    mean_speed = 0.5 * (previous + v)
    bound = torch.clamp(limits.lateral_acceleration / mean_speed.square().clamp(min=1e-3), max=limits.curvature)
    assert torch.all(out["heading_change"].abs() <= bound * mean_speed * dt + 1e-6)
    heading = torch.cumsum(out["heading_change"], dim=1)
    assert torch.allclose(out["heading"], heading, atol=1e-5)
    mid = heading - 0.5 * out["heading_change"]
    xy = torch.cumsum(torch.stack((mean_speed * dt * torch.cos(mid), mean_speed * dt * torch.sin(mid)), -1), dim=1)
    assert torch.allclose(out["positions"], xy, atol=1e-4)


def test_a_standstill_margin_makes_zero_speed_an_ordinary_output_still_pulled_up_while_training():
    scene = load_encoder_params()
    plain = PlannerNetwork(SMALL, scene).eval()
    margin = PlannerNetwork(dataclasses.replace(SMALL, standstill_margin=1.0), scene).eval()
    v_low, v_high = SMALL.limits.velocity
    control = torch.tensor([-6.0, -1.6, 0.0, 3.0], requires_grad=True)
    assert torch.all(plain._bounded_speed(control, v_low, v_high) > v_low)  # tanh's asymptote: never standing
    speed = margin._bounded_speed(control, v_low, v_high)
    assert torch.all(speed[:2] == v_low) and torch.all(speed[2:] > v_low) and torch.all(speed <= v_high)
    speed.sum().backward()
    assert torch.all(control.grad[:2] == 0.0)  # at inference a clamp
    margin.train()
    control.grad = None
    trained = margin._bounded_speed(control, v_low, v_high)
    assert torch.equal(trained.detach(), speed.detach())  # the same values ...
    trained.sum().backward()
    assert control.grad[1] > 0.5  # ... but a clamped step below a moving target still gets its gradient


def test_padded_slots_neither_change_the_output_nor_receive_attention(network):
    inputs = _busy_inputs()
    garbage = [t.clone() for t in inputs]
    garbage[0][:, 5:] = 1e3  # padded agent rows
    garbage[3][:, 10:] = -1e3  # padded polylines
    garbage[4][:, 10:] = 7.0
    with torch.no_grad():
        clean, noisy = outputs_by_name(network(*inputs)), outputs_by_name(network(*garbage))
    for name in ("positions", "velocity", "route_offset", "corridor_distance"):
        assert torch.allclose(clean[name], noisy[name], atol=1e-5), name
    agents = inputs[0].shape[1]
    padded = torch.cat((~inputs[1], ~inputs[5], inputs[6][:, 4:5] < 0.5), dim=1)
    assert torch.all(clean["fusion_attention"][padded] == 0.0)
    assert torch.all(clean["decoder_attention"].permute(0, 2, 1)[padded] == 0.0)
    assert torch.allclose(clean["decoder_attention"].sum(-1), torch.ones(3, SMALL.steps), atol=1e-5)
    assert clean["agent_prediction"].shape == (3, agents, SMALL.agent_prediction_steps, 2)


def test_held_history_gives_steps_before_a_track_began_its_first_state_and_ignores_their_padding():
    inputs = _busy_inputs(seed=4)
    agents = inputs[0].clone()
    agents[:, 2, :2] = 0.0  # agent 2's track began at the third of five steps: the encoder's zeros before
    agents[:, 3, :4] = 0.0  # agent 3's at the last
    held = hold_history_back(agents)
    assert torch.equal(held[:, 2, :2, 0:8], agents[:, 2, 2:3, 0:8].expand(-1, 2, -1))
    assert torch.equal(held[:, 3, :4, 0:8], agents[:, 3, 4:5, 0:8].expand(-1, 4, -1))
    assert torch.equal(held[..., 8], agents[..., 8])  # the valid flags as they were
    assert torch.equal(held[:, [0, 1, 4]], agents[:, [0, 1, 4]])  # whole tracks untouched
    assert torch.equal(held[:, 5:], agents[:, 5:])  # padded rows stay zero
    torch.manual_seed(0)
    for hold in (False, True):
        net = PlannerNetwork(dataclasses.replace(SMALL, hold_history=hold), load_encoder_params()).eval()
        noisy = agents.clone()
        noisy[:, 2, :2, 0:8] = 7.0  # whatever an invalid step holds
        with torch.no_grad():
            a = net(agents, *inputs[1:])[0]
            b = net(noisy, *inputs[1:])[0]
        # held: the steps before a track began no longer reach the network; as encoded, they do
        assert torch.equal(a, b) if hold else not torch.allclose(a, b)


def test_a_scene_with_nothing_but_the_ego_is_finite(network):
    with torch.no_grad():
        out = network(*dummy_inputs(load_encoder_params(), 2))
    assert all(torch.isfinite(value).all() for value in out)


def test_the_shipped_decoder_ranges_follow_the_vehicle_file_and_a_wider_one_is_named():
    vehicle = load_vehicle()
    assert check_limits(load_network_config().limits, vehicle) == []
    wide = DecoderLimits(velocity=(0.0, 30.0), curvature=0.3, lateral_acceleration=3.0)
    problems = check_limits(wide, vehicle)
    assert len(problems) == 2 and "velocity" in problems[0] and "curvature" in problems[1]
    with pytest.raises(ValueError, match="not divisible"):
        NetworkConfig(d_model=30, heads=4)


def test_the_same_weights_and_metadata_give_the_same_file(network, tmp_path):
    # the card names the weights by the file's hash: it may not depend on the order safetensors writes
    extra = {f"key_{k}": str(k) for k in range(12)}
    digests = {save_model(tmp_path / f"{k}.safetensors", network, name="unit", version="1", extra=extra)
               for k in range(5)}
    assert len(digests) == 1
    assert load_model(tmp_path / "0.safetensors").metadata["key_11"] == "11"


def test_a_model_file_round_trips_and_refuses_what_it_cannot_use(network, tmp_path):
    path = tmp_path / "model.safetensors"
    digest = save_model(path, network, name="unit", version="1")
    loaded = load_model(path, load_encoder_params())
    assert loaded.sha256 == digest and loaded.name == "unit" and loaded.network.config == SMALL
    inputs = _busy_inputs(1)
    with torch.no_grad():
        for a, b in zip(network(*inputs), loaded.network(*inputs)):
            assert torch.equal(a, b)
    other = dataclasses.replace(load_encoder_params(), max_agents=16)
    with pytest.raises(ModelFileError, match=r"model.safetensors: trained with another scene-encoder.*max_agents 32"):
        load_model(path, other)
    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(ModelFileError, match="truncated.safetensors: not a readable safetensors file"):
        load_model(truncated)
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model(tmp_path / "missing.safetensors")
    from safetensors.torch import save_file

    foreign = tmp_path / "foreign.safetensors"
    save_file({"w": torch.zeros(2)}, str(foreign), metadata={"format": "something-else"})
    with pytest.raises(ModelFileError, match="format 'something-else'"):
        load_model(foreign)
    assert np.isfinite(loaded.network.config.step)
