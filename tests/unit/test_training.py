"""Training the learned planner: the loss as specified, a resumed run equal to an uninterrupted
one, checkpoints that load with weights_only and refuse another config, data-parallel gradients
equal to one process's, and the ONNX export matching PyTorch on real scenes."""

from __future__ import annotations

import dataclasses
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from safetensors.torch import load_file

from behavior_planner_node.model_file import INPUT_NAMES
from planning_learning.loss import LossWeights, imitation_loss
from planning_learning.train import CHECKPOINT, MODEL, Trainer, free_loopback_port, load_train_config, \
    torchrun_command
from tests.fixtures.driving_logs.make_logs import lap_log, small_dataset

ROOT = Path(__file__).resolve().parents[2]
SMALL_NETWORK = {"d_model": 32, "heads": 2, "encoder_layers": 1, "feedforward": 64, "dropout": 0.1, "steps": 16,
                 "step": 0.5, "agent_prediction_steps": 6}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("training")
    small_dataset(root / "logs", root / "dataset")
    return root


def _config(root: Path, name: str, **overrides) -> Path:
    network = root / "network.yaml"
    network.write_text(yaml.safe_dump({"/**": {"ros__parameters": {**SMALL_NETWORK, **overrides.pop("network", {})}}}))
    values = {"name": name, "out": str(root / name), "seed": 5, "threads": 1, "network": str(network),
              "data": {"datasets": [str(root / "dataset")]}, "validation_samples": 64,
              "optimisation": {"batch_size": 16, "epochs": 2, "warmup_steps": 2}, "checkpoint_every": 1000,
              "log_every": 1, **overrides}
    path = root / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
    return path


def test_the_loss_is_the_specified_weighted_sum_with_wrapped_headings_over_moving_steps():
    future = torch.zeros(1, 2, 4)
    future[0, :, 0] = torch.tensor([1.0, 2.0])
    future[0, :, 2] = torch.tensor([-3.1, 0.0])  # step 0 near -pi
    future[0, :, 3] = torch.tensor([2.0, 0.2])  # step 1 stands: no heading terms there
    outputs = {"positions": torch.tensor([[[1.5, 0.0], [2.0, 1.0]]]), "velocity": torch.tensor([[2.0, 0.7]]),
               "heading": torch.tensor([[3.1, 2.0]]), "heading_change": torch.tensor([[3.1, 0.0]])}
    weights = LossWeights(position=1.0, velocity=2.0, heading=1.0, heading_change=10.0, agent_prediction=0.0,
                          route_offset=0.0, corridor_distance=0.0)
    total, terms = imitation_loss(outputs, {"future": future}, weights)
    wrapped = 2 * math.pi - 6.2  # |wrap(3.1 - (-3.1))|
    assert terms["position"] == pytest.approx((0.5 + 1.0) / 2)
    assert terms["velocity"] == pytest.approx(0.5 / 2)
    assert terms["heading"] == pytest.approx(wrapped, rel=1e-5)
    assert terms["heading_change"] == pytest.approx(wrapped, rel=1e-5)  # the target's change is from 0
    assert float(total) == pytest.approx(0.75 + 2 * 0.25 + wrapped + 10 * wrapped, rel=1e-5)
    with pytest.raises(ValueError, match="must exceed"):
        LossWeights(position=1.0, velocity=1.0).check()


def test_a_resumed_run_ends_exactly_where_an_uninterrupted_one_does(dataset):
    whole = Trainer(load_train_config(_config(dataset, "whole")), echo=lambda _: None)
    state = whole.run()
    assert state["finished"] and (dataset / "whole" / MODEL).is_file()
    card = (dataset / "whole" / "model_card.md").read_text()
    assert "Apache-2.0" in card and "sim/test_track/unit" in card  # generated data only
    first = Trainer(load_train_config(_config(dataset, "split")), echo=lambda _: None)
    interrupted = first.run(max_steps=3)
    assert interrupted["step"] == 3 and not interrupted["finished"] and not (dataset / "split" / MODEL).exists()
    torch.load(dataset / "split" / CHECKPOINT, weights_only=True)  # plain tensors and built-ins only
    second = Trainer(load_train_config(_config(dataset, "split")), echo=lambda _: None)
    assert second.run()["finished"] and second.step == whole.step
    a, b = load_file(str(dataset / "whole" / MODEL)), load_file(str(dataset / "split" / MODEL))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    steps = [entry["step"] for entry in map(yaml.safe_load, (dataset / "split" / "history.jsonl").read_text()
                                            .splitlines()) if "loss" in entry and "epoch" not in entry]
    assert steps == list(range(1, whole.total_steps + 1))  # the resumed steps are logged once


def test_training_lowers_the_loss(dataset):
    trainer = Trainer(load_train_config(_config(dataset, "learns", optimisation={
        "batch_size": 16, "epochs": 6, "warmup_steps": 2, "learning_rate": 3e-3})), echo=lambda _: None)
    losses = []
    while trainer.step < trainer.total_steps:
        losses.append(trainer.train_step()[0])
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_a_checkpoint_of_another_config_is_refused_with_what_differs(dataset):
    Trainer(load_train_config(_config(dataset, "changed")), echo=lambda _: None).run(max_steps=1)
    other = Trainer(load_train_config(_config(dataset, "changed", seed=6)), echo=lambda _: None)
    with pytest.raises(ValueError, match=r"checkpoint.pt: a checkpoint of another config \(differs in seed\)"):
        other.run()
    (dataset / "changed" / CHECKPOINT).write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="unreadable checkpoint"):
        Trainer(load_train_config(_config(dataset, "changed")), echo=lambda _: None).run()


def test_fine_tuning_starts_from_the_parents_weights_and_refuses_another_network(dataset, tmp_path):
    from behavior_planner_node.model_file import save_model

    parent_network = Trainer(load_train_config(_config(dataset, "parent")), echo=lambda _: None).network
    parent = tmp_path / "parent.safetensors"
    save_model(parent, parent_network, name="parent", version="0")
    child = Trainer(load_train_config(_config(dataset, "child", init_from=str(parent))), echo=lambda _: None)
    assert all(torch.equal(a, b) for a, b in zip(child.network.state_dict().values(),
                                                 parent_network.state_dict().values()))
    # a standstill margin may be added in fine-tuning: the same weights, the velocity range starts lower
    margin = Trainer(load_train_config(_config(dataset, "margin", init_from=str(parent),
                                               network={"standstill_margin": 1.0})), echo=lambda _: None)
    assert margin.network.config.standstill_margin == 1.0
    assert all(torch.equal(a, b) for a, b in zip(margin.network.state_dict().values(),
                                                 parent_network.state_dict().values()))
    # so may held history (no weights), with tracks that begin within the history drawn in training
    held = Trainer(load_train_config(_config(dataset, "held", init_from=str(parent), network={"hold_history": True},
                                             augmentation={"track_starts": 0.5})), echo=lambda _: None)
    assert held.network.config.hold_history and all(torch.equal(a, b) for a, b in zip(
        held.network.state_dict().values(), parent_network.state_dict().values()))
    inputs, _ = held.batch(0)
    present = inputs[1][..., None] & (torch.arange(inputs[0].shape[1]) > 0)[:, None]
    assert (present & (inputs[0][..., 8] < 0.5)).any()  # some of the other agents' tracks begin late
    with pytest.raises(ValueError, match=r"parent.safetensors: its network differs from .* in d_model, feedforward"):
        Trainer(load_train_config(_config(dataset, "wider", init_from=str(parent),
                                          network={"d_model": 64, "feedforward": 128})), echo=lambda _: None)
    # data encoded with route-marked stop lines, the route's farther ones kept: the same weights learn
    # to read the new attribute; another encoder shape is refused
    from planning_common.scene_encoder import ROUTE_RULES_CONFIG, load_encoder_params
    from planning_learning.samples import build_dataset

    route_stops = dataclasses.replace(load_encoder_params(ROUTE_RULES_CONFIG), route_stop_radius=120.0)
    for name, encoder in (("route_rules", route_stops),
                          ("wider_view", dataclasses.replace(load_encoder_params(), radius=80.0))):
        build_dataset([dataset / "logs"], tmp_path / name, stride=2.0, encoder=encoder, echo=lambda _: None)
    marked_data = {"datasets": [str(tmp_path / "route_rules")]}
    marked = Trainer(load_train_config(_config(dataset, "marked", init_from=str(parent), data=marked_data)),
                     echo=lambda _: None)
    assert marked.network.scene == route_stops and all(torch.equal(a, b) for a, b in zip(
        marked.network.state_dict().values(), parent_network.state_dict().values()))
    # the light rule has no weights: a stop-target parent's child may follow it; the stop target itself
    # (a head of its own) may not be added
    chooser = {"standstill_margin": 1.0, "stop_target": {"enabled": True}}
    stop_parent = tmp_path / "stop_parent.safetensors"
    save_model(stop_parent, Trainer(load_train_config(_config(dataset, "stop", network=chooser)),
                                    echo=lambda _: None).network, name="stop", version="0")
    ruled = Trainer(load_train_config(_config(
        dataset, "ruled", init_from=str(stop_parent), data=marked_data,
        network={**chooser, "stop_target": {"enabled": True, "light_rule": True}})), echo=lambda _: None)
    assert ruled.network.config.stop_target.light_rule
    with pytest.raises(ValueError, match=r"its network differs from .* in stop_target"):
        Trainer(load_train_config(_config(dataset, "chooser", init_from=str(parent), network=chooser)),
                echo=lambda _: None)
    with pytest.raises(ValueError, match=r"another scene encoder than the data's, differing in radius"):
        Trainer(load_train_config(_config(dataset, "wide", init_from=str(parent),
                                          data={"datasets": [str(tmp_path / "wider_view")]})), echo=lambda _: None)


@pytest.mark.parametrize("variant", ["plain", "stop_target"])
def test_two_data_parallel_processes_take_the_gradient_of_one_process_on_the_same_batch(dataset, tmp_path, variant):
    # no dropout: each process draws its own masks; augmentation is drawn for the whole batch
    network, extra = {"dropout": 0.0}, {}
    if variant == "stop_target":  # its labels and its cross entropy's count over both processes' shares
        network.update(standstill_margin=1.0, stop_target={"enabled": True})
        extra = {"augmentation": {"parked_cars": 0.5}}  # standing cars: candidates on the lap, which has none
    config = _config(dataset, f"ddp_{variant}", network=network, **extra)
    single = Trainer(load_train_config(config), echo=lambda _: None)
    single.backward(0)
    if variant == "stop_target":
        assert float(single.network.stop_none.weight.grad.abs().max()) > 0.0  # the choice was trained
    out = tmp_path / "gradients.safetensors"
    command, env = torchrun_command(2, free_loopback_port(),
                                    [str(ROOT / "tests/fixtures/driving_logs/ddp_gradients.py"), str(config), str(out)])
    done = subprocess.run(command, env=env, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    parallel = load_file(str(out))
    for name, parameter in single.network.named_parameters():
        assert torch.allclose(parallel[name], parameter.grad, rtol=1e-4, atol=1e-6), name
    assert any(float(g.abs().max()) > 0 for g in parallel.values())


def test_the_data_licence_follows_the_training_domains():
    from planning_learning.train import data_licence

    assert data_licence(["sim/urban/traffic", "sim/test_track/lead"]).startswith("Apache-2.0")
    mixed = data_licence(["sim/urban/lead", "nuscenes_mini", "av2/sensor_logs"])
    assert mixed.startswith("non-commercial, share-alike: the model inherits CC BY-NC-SA 4.0")
    assert "nuScenes" in mixed and "Argoverse 2" in mixed
    assert "own data, its owner's terms: fleet/berlin" in data_licence(["fleet/berlin", "sim/urban"])


def test_braking_frames_are_the_recorded_stops_and_red_lights_on_the_route():
    from planning_common.scene_encoder import MAP_ATTRIBUTES
    from planning_learning.training_data import braking_frames

    a = {name: k for k, name in enumerate(MAP_ATTRIBUTES)}
    n, m = 4, 3
    arrays = {"agents": np.zeros((n, 2, 5, 9), np.float32), "future": np.zeros((n, 16, 4), np.float32),
              "map_attributes": np.zeros((n, m, len(MAP_ATTRIBUTES)), np.float32), "map_mask": np.ones((n, m), bool),
              "map_points": np.zeros((n, m, 10, 4), np.float32), "map_lanelet_id": np.full((n, m), 7)}
    arrays["agents"][:, 0, -1, 4] = 10.0  # every ego at 10 m/s
    arrays["future"][:, :, 3] = 10.0  # keeps its speed ...
    arrays["future"][0, 8:, 3] = 2.0  # ... but frame 0 brakes to 2 m/s
    arrays["map_points"][..., 0] = 30.0  # every polyline 30 m ahead
    arrays["map_attributes"][:, 0, a["on_route"]] = 1.0  # row 0: the route's centerline (lanelet 7)
    for k in (1, 2):  # row 1: a red light's stop line, on lanelet 7 (frame 1) or off the route (frame 2)
        arrays["map_attributes"][k, 1, a["kind_stop_line"]] = arrays["map_attributes"][k, 1, a["light_red"]] = 1.0
    arrays["map_lanelet_id"][2, 1] = 99
    assert braking_frames(arrays).tolist() == [True, True, False, False]


def test_the_promotion_rule_refuses_a_seeded_worse_candidate_and_promotes_a_better_one(dataset, tmp_path):
    import torch

    from behavior_planner_node.model_file import load_model, save_model
    from planning_learning.evaluate import evaluate
    from planning_learning.promotion import judge

    trainer = Trainer(load_train_config(_config(dataset, "promotion", optimisation={
        "batch_size": 16, "epochs": 6, "warmup_steps": 2, "learning_rate": 3e-3})), echo=lambda _: None)
    trainer.run()
    trained = dataset / "promotion" / "model.safetensors"
    network = load_model(trained).network
    generator = torch.Generator().manual_seed(11)
    with torch.no_grad():  # the seeded worse candidate: the trained weights with noise
        for parameter in network.parameters():
            parameter.add_(0.5 * torch.randn(parameter.shape, generator=generator))
    worse = tmp_path / "worse.safetensors"
    save_model(worse, network, name="worse", version="0")
    reports = {name: evaluate(path, [dataset / "dataset"], split=None, stride=1.0, domain_depth=3,
                              echo=lambda _: None) for name, path in (("trained", trained), ("worse", worse))}
    refused = judge(reports["trained"], reports["worse"])
    assert not refused.promote and any("pos_ade_8s" in reason for reason in refused.reasons)
    promoted = judge(reports["worse"], reports["trained"])
    assert promoted.promote, promoted.table()
    assert "Verdict: promoted" in promoted.table() and "| worse |" not in promoted.table()
    with pytest.raises(ValueError, match="not the same samples"):
        other = {**reports["worse"], "domains": {d: {**e, "samples": e["samples"] + 1}
                                                 for d, e in reports["worse"]["domains"].items()}}
        judge(reports["trained"], other)


def test_counterfactual_augmentation_edits_a_share_of_each_batch_and_leaves_the_rest_as_drawn(tmp_path):
    from planning_learning.samples import build_dataset

    for k in range(6):  # a clear road: every frame can take a stopped car ahead
        lap_log(tmp_path / "logs" / f"log{k}", f"{k:03d}", speed=6.0 + k, lead=False)
    build_dataset([tmp_path / "logs"], tmp_path / "dataset", stride=0.5, echo=lambda _: None)
    plain = Trainer(load_train_config(_config(tmp_path, "plain")), echo=lambda _: None)
    edited = Trainer(load_train_config(_config(tmp_path, "edited", augmentation={"counterfactual": 0.5})),
                     echo=lambda _: None)
    (inputs, before), (edited_inputs, after) = plain.batch(0), edited.batch(0)
    map_mask = INPUT_NAMES.index("map_mask")
    added_agents = after["agent_mask"].sum(dim=1) - before["agent_mask"].sum(dim=1)
    added_lines = edited_inputs[map_mask].sum(dim=1) - inputs[map_mask].sum(dim=1)
    changed = (added_agents + added_lines > 0).numpy()
    assert 0 < changed.sum() < len(changed) and torch.all(added_agents + added_lines <= 1)
    stops = (after["future"][:, -1, 3] == 0.0).numpy()
    assert not (before["future"][:, -1, 3] == 0.0).any() and stops.any() and not (stops & ~changed).any()
    for name in ("future", "agent_mask", "agent_future"):  # the other frames: the same draw as without
        assert torch.equal(after[name][~changed], before[name][~changed]), name


def test_parked_cars_and_goal_dropout_are_drawn_per_step_and_leave_the_targets_as_recorded(tmp_path):
    from planning_learning.samples import build_dataset

    for k in range(4):
        lap_log(tmp_path / "logs" / f"log{k}", f"{k:03d}", speed=6.0 + k, lead=False)
    build_dataset([tmp_path / "logs"], tmp_path / "dataset", stride=0.5, echo=lambda _: None)
    plain = Trainer(load_train_config(_config(tmp_path, "plain")), echo=lambda _: None)
    parked = Trainer(load_train_config(_config(tmp_path, "parked", augmentation={"parked_cars": 1.0,
                                                                                "goal_dropout": 1.0})),
                     echo=lambda _: None)
    (inputs, before), (parked_inputs, after) = plain.batch(0), parked.batch(0)
    assert torch.all(after["agent_mask"].sum(dim=1) > before["agent_mask"].sum(dim=1))
    assert torch.equal(after["future"], before["future"])
    goal = INPUT_NAMES.index("goal")
    far = torch.hypot(inputs[goal][:, 0], inputs[goal][:, 1]) > 120.0
    assert far.all()  # the laps' goal lies 400 m from their start (near goals: test_counterfactual_augmentation)
    assert torch.all(parked_inputs[goal] == 0.0) and torch.all(inputs[goal][:, 4] == 1.0)
    assert not torch.equal(parked.batch(1)[1]["agent_mask"], after["agent_mask"])  # each step its own draw
    assert torch.equal(parked.batch(0)[1]["agent_mask"], after["agent_mask"])  # seeded
