"""``hplan train CONFIG``: imitation training of the learned planner, resumable and data-parallel.

A run is a config file (``TrainConfig``; examples in ``planning_learning/configs/``). Its folder
(``out``) receives:

* ``checkpoint.pt``: weights, optimiser state, the step, the config, the network and encoder
  configurations and the data manifest -- written every ``checkpoint_every`` steps, at the end
  of every epoch, and when a time limit stops the run; plain tensors and built-in types only,
  read back with ``torch.load(weights_only=True)``;
* ``model.safetensors`` when the run is complete (``behavior_planner_node.model_file``);
* ``manifest.json`` (the exact logs of the training and validation splits), ``history.jsonl``
  (losses and validation figures) and ``tensorboard/``.

Starting a run whose folder holds a checkpoint of the same config resumes it. The result equals
an uninterrupted run of the same seed: the model starts from ``seed``, each epoch's sample
order and each step's augmentation and dropout are drawn from generators seeded by (seed,
epoch) and (seed, step), and the learning rate is a function of the step.

Data-parallel: under ``torchrun`` (``WORLD_SIZE`` > 1) every process takes its share of each
global batch (``gloo`` on CPU, ``nccl`` with CUDA). ``hplan train --processes N`` launches
torchrun itself, with its rendezvous on loopback (``MASTER_ADDR=127.0.0.1``,
``GLOO_SOCKET_IFNAME=lo``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from planning_common.params import flatten, load_parameters, parameter
from planning_learning.counterfactual import augment_counterfactual, augment_parked_cars, drop_far_goals
from planning_learning.loss import LossWeights, imitation_loss, stop_target_labels
from planning_learning.samples import augment
from planning_learning.training_data import SampleSet, braking_frames, manifest_hash, tensors, with_grounding

CHECKPOINT = "checkpoint.pt"
MODEL = "model.safetensors"


@dataclass(frozen=True)
class DataSelection:
    datasets: tuple[str, ...] = parameter(unit="-", description="hplan data build folders (relative: to the "
                                                                "working directory)")
    domains: tuple[str, ...] = parameter((), unit="-", description="domain prefixes to train on; empty: all")
    pseudo_ego: bool = parameter(False, unit="-", description="also train on pseudo-ego windows")
    max_samples: int = parameter(0, unit="-", low=0, high=10**9,
                                 description="at most this many training samples (a seeded choice); 0: all")
    repeat_domains: tuple[str, ...] = parameter((), unit="-",
                                                description="domain prefixes whose samples come repeat_factor times "
                                                            "per epoch (a small real set beside a large simulated one)")
    repeat_factor: int = parameter(1, unit="-", low=1, high=1000, description="see repeat_domains")
    repeat_braking: int = parameter(1, unit="-", low=1, high=1000,
                                    description="frames in which the recorded driver brakes or faces a red or yellow "
                                                "light on the route (training_data.braking_frames) come this many "
                                                "times per epoch")


@dataclass(frozen=True)
class Optimisation:
    batch_size: int = parameter(64, unit="-", low=1, high=65536, description="global batch")
    epochs: int = parameter(10, unit="-", low=1, high=10000, description="passes over the training samples")
    learning_rate: float = parameter(1e-3, unit="-", low=1e-7, high=1.0, description="peak AdamW learning rate")
    weight_decay: float = parameter(1e-4, unit="-", low=0.0, high=1.0, description="AdamW weight decay")
    warmup_steps: int = parameter(200, unit="-", low=0, high=10**7, description="linear warm-up, then cosine")
    grad_clip: float = parameter(5.0, unit="-", low=0.0, high=1e6, description="gradient norm clip; 0: none")


@dataclass(frozen=True)
class Augmentation:
    enable: bool = parameter(True, unit="-", description="seeded noise and dropout of non-interacting agents")
    position_noise: float = parameter(0.2, unit="m", low=0.0, high=10.0, description="history position noise")
    heading_noise: float = parameter(0.03, unit="rad", low=0.0, high=1.0, description="history heading noise")
    speed_noise: float = parameter(0.3, unit="m/s", low=0.0, high=10.0, description="history velocity noise")
    dropout: float = parameter(0.1, unit="-", low=0.0, high=1.0, description="share of non-interacting agents dropped")
    counterfactual: float = parameter(0.0, unit="-", low=0.0, high=1.0,
                                      description="share of each batch's frames edited to a red light (of the map, "
                                                  "or a stop line drawn across the route) or a stopped car ahead, "
                                                  "the target stopping before it "
                                                  "(counterfactual.augment_counterfactual); 0: none")
    counterfactual_braking: float = parameter(3.5, unit="m/s^2", low=0.5, high=10.0,
                                              description="the most braking an edited frame's stop may need")
    parked_cars: float = parameter(0.0, unit="-", low=0.0, high=1.0,
                                   description="share of each batch's frames given standing cars beside the road, "
                                               "clear of the ego's path and route, the target as recorded "
                                               "(counterfactual.augment_parked_cars); 0: none")
    parked_cars_most: int = parameter(12, unit="-", low=1, high=64,
                                      description="the most standing cars one frame is given (drawn from 1 to it, "
                                                  "the free agent rows permitting); a real street parked full "
                                                  "shows 20-30 (nuScenes' Boston and Singapore)")
    track_starts: float = parameter(0.0, unit="-", low=0.0, high=1.0,
                                    description="share of the other agents whose track begins within the history "
                                                "(their first 1 to H - 1 steps invalid, as where a real car comes "
                                                "into view; samples.augment); 0: every simulated track as recorded")
    goal_dropout: float = parameter(0.0, unit="-", low=0.0, high=1.0,
                                    description="share of the frames with a goal beyond any 8 s reach that lose it, "
                                                "as real logs have none (counterfactual.drop_far_goals); 0: none")


@dataclass(frozen=True)
class TrainConfig:
    name: str = parameter(unit="-", description="the model's name")
    out: str = parameter(unit="-", description="run folder (relative: to the working directory)")
    seed: int = parameter(0, unit="-", low=0, high=2**31 - 1, description="seeds the whole run")
    threads: int = parameter(2, unit="-", low=1, high=256, description="torch threads (over all processes)")
    network: str = parameter("behavior_planner_node/config/network.yaml", unit="-",
                             description="network configuration file")
    init_from: str = parameter("", unit="-", description="a model.safetensors whose weights start the run "
                                                         "(fine-tuning: hplan retrain); empty: from the seed")
    data: DataSelection = field(default_factory=DataSelection)
    validation_samples: int = parameter(2048, unit="-", low=0, high=10**7,
                                        description="validation samples evaluated after every epoch")
    optimisation: Optimisation = field(default_factory=Optimisation)
    loss: LossWeights = field(default_factory=LossWeights)
    augmentation: Augmentation = field(default_factory=Augmentation)
    checkpoint_every: int = parameter(200, unit="-", low=1, high=10**7, description="steps between checkpoints")
    log_every: int = parameter(20, unit="-", low=1, high=10**7, description="steps between log entries")


def load_train_config(path: str | Path) -> TrainConfig:
    config = load_parameters(TrainConfig, path)
    config.loss.check()
    return config


# ---------------------------------------------------------------------------- distribution


@dataclass(frozen=True)
class Distributed:
    rank: int = 0
    world: int = 1

    @classmethod
    def from_env(cls) -> Distributed:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        import torch.distributed as dist

        if not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        return cls(dist.get_rank(), world)

    @property
    def main(self) -> bool:
        return self.rank == 0

    def leave(self) -> None:
        """End a data-parallel process once every rank is done (a barrier), without tearing the
        process group down: gloo's teardown (``destroy_process_group``, or the destructors at
        interpreter exit) aborted a rank now and then with 'terminate called without an active
        exception' -- 2 of about 25 runs of the gradient test, after a barrier -- and torchrun then
        failed a run whose results were written. Every file is closed by then; the streams are
        flushed and the process exits at once. One process: returns."""
        if self.world <= 1:
            return
        import torch.distributed as dist

        if dist.is_initialized():
            dist.barrier()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)

    def sum(self, value: torch.Tensor) -> torch.Tensor:
        if self.world == 1:
            return value
        import torch.distributed as dist

        total = value.clone()
        dist.all_reduce(total, op=dist.ReduceOp.SUM)
        return total

    def barrier(self) -> None:
        if self.world > 1:
            import torch.distributed as dist

            dist.barrier()


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


# ---------------------------------------------------------------------------- the trainer


class Trainer:
    def __init__(self, config: TrainConfig, distributed: Distributed | None = None,
                 echo: Callable[[str], None] = print, config_path: str | Path | None = None) -> None:
        from behavior_planner_node.network import PlannerNetwork, check_limits, load_network_config
        from planning_common.vehicle import load_vehicle

        self.config, self.echo = config, echo
        self.config_path = config_path
        self.distributed = distributed or Distributed()
        self.out = Path(config.out)
        torch.set_num_threads(max(1, config.threads // self.distributed.world))
        data = config.data
        self.train_set = SampleSet.load(data.datasets, "train", data.domains, data.pseudo_ego, echo=echo)
        if data.max_samples and len(self.train_set) > data.max_samples:
            chosen = np.sort(np.random.default_rng(_seed(config.seed, 1)).choice(len(self.train_set),
                                                                                 data.max_samples, replace=False))
            self.train_set = self.train_set.subset(chosen)
            self.train_set.manifest["samples"] = int(data.max_samples)
        try:
            self.val_set = SampleSet.load(data.datasets, "val", data.domains, False, echo=echo)
        except ValueError:
            self.val_set = None  # no validation logs in these domains: reported in the history
        network_config = load_network_config(config.network)
        vehicle = load_vehicle()
        self.front = vehicle.dimensions.rear_axle_to_front_bumper
        problems = check_limits(network_config.limits, vehicle, network_config.stop_target)
        if problems:
            raise ValueError(f"{config.network}: decoder limits outside the vehicle's: {'; '.join(problems)}")
        torch.manual_seed(_seed(config.seed, 0))
        self.network = PlannerNetwork(network_config, self.train_set.encoder)
        if config.init_from:
            self._initialise_from(config.init_from)
        self.model = self.network
        if self.distributed.world > 1:
            self.model = torch.nn.parallel.DistributedDataParallel(self.network)
        o = config.optimisation
        self.optimizer = torch.optim.AdamW(self.network.parameters(), lr=o.learning_rate, weight_decay=o.weight_decay)
        repeated = np.flatnonzero([any(d == r or d.startswith(r.rstrip("/") + "/") for r in data.repeat_domains)
                                   for d in self.train_set.domain]) if data.repeat_domains else np.zeros(0, int)
        braking = np.flatnonzero(braking_frames(self.train_set.arrays)) if data.repeat_braking > 1 else np.zeros(0, int)
        self.epoch_pool = np.concatenate([np.arange(len(self.train_set))] + [repeated] * (data.repeat_factor - 1)
                                         + [braking] * (data.repeat_braking - 1))
        self.steps_per_epoch = len(self.epoch_pool) // o.batch_size
        if self.steps_per_epoch == 0:
            raise ValueError(f"{len(self.epoch_pool)} training samples do not fill one batch of {o.batch_size}")
        self.total_steps = self.steps_per_epoch * o.epochs
        self.step = 0
        self.wall_before = 0.0  # s of training in earlier starts of this run (from the checkpoint)
        self._started = time.monotonic()
        self.manifest = {"train": self.train_set.manifest,
                         "val": self.val_set.manifest if self.val_set is not None else None}

    def _initialise_from(self, path: str) -> None:
        """Start from the weights of the model file ``path`` (read safely); its network and scene-encoder
        configurations must be this run's, else the weights would mean something else (only the
        standstill margin, the light rule's settings, hold_history, and the encoder's route_rules and
        route_stop_radius may differ)."""
        from behavior_planner_node.model_file import load_model
        from behavior_planner_node.network import weighted_settings

        loaded = load_model(path)  # ModelFileError names the file and what is wrong with it
        # Some settings may change, the weights meaning the same: the standstill margin (the
        # velocity's tanh range starts lower: a model trained without one learns to reach its
        # standstill), the light rule (no weights of its own: the decoder learns to follow its
        # choices), hold_history (no weights: the agent encoder learns the held steps), and the
        # encoder's route_rules (an attribute the stop lines lacked: it learns to
        # read it) and route_stop_radius (the route's farther lines in view, encoded as the near ones).
        ours, theirs = (dataclasses.asdict(network.scene) for network in (self.network, loaded.network))
        for scene in (ours, theirs):
            scene.pop("route_rules")
            scene.pop("route_stop_radius")
        if ours != theirs:
            changed = sorted(k for k in ours if ours[k] != theirs[k])
            raise ValueError(f"init_from {path}: trained with another scene encoder than the data's, differing in "
                             f"{', '.join(changed)}")
        ours, theirs = weighted_settings(self.network.config), weighted_settings(loaded.network.config)
        if ours != theirs:
            changed = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
            raise ValueError(f"init_from {path}: its network differs from {self.config.network} in "
                             f"{', '.join(changed)}")
        self.network.load_state_dict(loaded.network.state_dict())

    # --------------------------------------------------------------- pieces

    def config_record(self) -> dict:
        return flatten(self.config)

    def learning_rate(self, step: int) -> float:
        o = self.config.optimisation
        if step < o.warmup_steps:
            return o.learning_rate * (step + 1) / o.warmup_steps
        progress = (step - o.warmup_steps) / max(1, self.total_steps - o.warmup_steps)
        return o.learning_rate * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    def batch_indices(self, step: int) -> np.ndarray:
        """The global batch of ``step`` (every process draws the same)."""
        size = self.config.optimisation.batch_size
        epoch, within = divmod(step, self.steps_per_epoch)
        order = np.random.default_rng(_seed(self.config.seed, 2, epoch)).permutation(self.epoch_pool)
        return order[within * size:(within + 1) * size]

    def batch(self, step: int) -> tuple[tuple[torch.Tensor, ...], dict[str, torch.Tensor]]:
        """This process's share of ``step``'s global batch, augmented as the whole batch is: a
        data-parallel step sees the same samples as one process would."""
        batch = {key: value[self.batch_indices(step)] for key, value in self.train_set.arrays.items()}
        a = self.config.augmentation
        if a.enable:
            rng = np.random.default_rng(_seed(self.config.seed, 3, step))
            if a.counterfactual > 0.0:  # before the noise: the edits read the recorded histories
                batch = augment_counterfactual(batch, np.random.default_rng(_seed(self.config.seed, 4, step)),
                                               a.counterfactual, self.front, a.counterfactual_braking,
                                               route_rules=self.train_set.encoder.route_rules)
            if a.parked_cars > 0.0:
                batch = augment_parked_cars(batch, np.random.default_rng(_seed(self.config.seed, 7, step)),
                                            a.parked_cars, self.train_set.encoder.radius, a.parked_cars_most)
            if a.goal_dropout > 0.0:
                batch = drop_far_goals(batch, np.random.default_rng(_seed(self.config.seed, 8, step)), a.goal_dropout)
            batch = augment(batch, rng, position_noise=a.position_noise, heading_noise=a.heading_noise,
                            speed_noise=a.speed_noise, dropout=a.dropout, track_starts=a.track_starts)
        share = slice(self.distributed.rank, None, self.distributed.world)
        return tensors(with_grounding({key: value[share] for key, value in batch.items()}))

    def backward(self, step: int) -> tuple[float, dict[str, float]]:
        """Forward and backward of ``step``'s batch (gradients left on the parameters)."""
        from behavior_planner_node.network import outputs_by_name

        self.model.train()
        # dropout: each process its own draw (a data-parallel step equals one process without dropout)
        torch.manual_seed(_seed(self.config.seed, 4, step, self.distributed.rank))
        inputs, targets = self._with_stop_labels(*self.batch(step))
        outputs = outputs_by_name(self.model(*inputs, stop_logits=True))
        loss, terms = imitation_loss(outputs, targets, self.config.loss, count_reduce=self.distributed.sum)
        self.optimizer.zero_grad(set_to_none=True)
        # DDP averages the gradients; with globally counted means the sum over processes is the loss
        (loss * self.distributed.world).backward()
        return float(self.distributed.sum(loss.detach())), terms

    def _with_stop_labels(self, inputs, targets):
        """The targets with the stop target's class where the network chooses one."""
        stop_target = self.network.config.stop_target
        if stop_target.enabled:
            targets = {**targets, "stop_target": stop_target_labels(inputs, targets["future"], stop_target)}
        return inputs, targets

    def train_step(self) -> tuple[float, dict[str, float]]:
        lr = self.learning_rate(self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        loss, terms = self.backward(self.step)
        if self.config.optimisation.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.network.parameters(), self.config.optimisation.grad_clip)
        self.optimizer.step()
        self.step += 1
        return loss, {**terms, "lr": lr}

    # --------------------------------------------------------------- checkpoints

    def save_checkpoint(self) -> None:
        if not self.distributed.main:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        record = {"format_version": 1, "step": self.step, "config": self.config_record(),
                  "wall_s": self.wall_before + (time.monotonic() - self._started),
                  "network": dataclasses.asdict(self.network.config),
                  "encoder": dataclasses.asdict(self.network.scene), "manifest_sha256": manifest_hash(self.manifest),
                  "model": self.network.state_dict(), "optimizer": self.optimizer.state_dict()}
        tmp = self.out / (CHECKPOINT + ".tmp")
        torch.save(record, tmp)
        tmp.replace(self.out / CHECKPOINT)

    def try_resume(self) -> bool:
        path = self.out / CHECKPOINT
        if not path.is_file():
            return False
        try:
            record = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as error:  # noqa: BLE001 -- any unreadable checkpoint is named, never half-used
            raise ValueError(f"{path}: unreadable checkpoint ({type(error).__name__}: {error}); move it away to "
                             "start over") from None
        if record.get("config") != self.config_record():
            changed = sorted(k for k in set(record.get("config", {})) | set(self.config_record())
                             if record.get("config", {}).get(k) != self.config_record().get(k))
            raise ValueError(f"{path}: a checkpoint of another config (differs in {', '.join(changed)}); use "
                             "another out folder or move it away")
        if record.get("manifest_sha256") != manifest_hash(self.manifest):
            raise ValueError(f"{path}: trained on other data than the config selects now (the datasets changed)")
        self.network.load_state_dict(record["model"])
        self.optimizer.load_state_dict(record["optimizer"])
        self.step = int(record["step"])
        self.wall_before = float(record.get("wall_s", 0.0))
        history = self.out / "history.jsonl"
        if self.distributed.main and history.is_file():  # the steps after the checkpoint run again
            kept = [line for line in history.read_text().splitlines() if json.loads(line)["step"] <= self.step]
            history.write_text("".join(line + "\n" for line in kept))
        return True

    # --------------------------------------------------------------- validation

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        from behavior_planner_node.network import outputs_by_name

        if self.val_set is None or self.config.validation_samples == 0:
            return {}
        count = min(len(self.val_set), self.config.validation_samples)
        chosen = np.sort(np.random.default_rng(_seed(self.config.seed, 5)).choice(len(self.val_set), count,
                                                                                  replace=False))
        self.network.eval()
        totals: dict[str, float] = {}
        for start in range(0, count, 256):
            inputs, targets = self._with_stop_labels(*tensors(self.val_set.batch(chosen[start:start + 256])))
            outputs = outputs_by_name(self.network(*inputs, stop_logits=True))
            loss, terms = imitation_loss(outputs, targets, self.config.loss)
            error = torch.linalg.vector_norm(outputs["positions"] - targets["future"][..., 0:2], dim=-1)
            n = len(error)
            for name, value in {"loss": float(loss), **terms, "pos_ade_8s": float(error.mean()),
                                "pos_fde_8s": float(error[:, -1].mean())}.items():
                totals[name] = totals.get(name, 0.0) + value * n
        return {f"val/{name}": value / count for name, value in totals.items()}

    # --------------------------------------------------------------- the run

    def run(self, max_minutes: float | None = None, max_steps: int | None = None) -> dict:
        """Train until the config's epochs are done (or ``max_minutes`` / ``max_steps`` pass,
        after a checkpoint); returns the state: step, total, finished."""
        from tqdm import tqdm

        resumed = self.try_resume()
        main = self.distributed.main
        writer = None
        if main:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "manifest.json").write_text(json.dumps(self.manifest, indent=1) + "\n")
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(self.out / "tensorboard"))
            self.echo(f"{self.config.name}: {len(self.train_set)} training samples, {self.total_steps} steps "
                      f"({self.config.optimisation.epochs} epochs of {self.steps_per_epoch}), "
                      + (f"resumed at step {self.step}" if resumed else "from the start")
                      + (f", {self.distributed.world} processes" if self.distributed.world > 1 else ""))
        started = self._started = time.monotonic()
        stop_at = None if max_steps is None else min(self.total_steps, self.step + max_steps)
        progress = tqdm(total=self.total_steps, initial=self.step, disable=not main, unit="step",
                        file=sys.stderr, dynamic_ncols=True)
        history = (self.out / "history.jsonl").open("a", buffering=1) if main else None  # a line at a time
        try:
            while self.step < self.total_steps:
                if stop_at is not None and self.step >= stop_at:
                    break
                if max_minutes is not None and time.monotonic() - started > 60.0 * max_minutes:
                    break
                loss, terms = self.train_step()
                progress.update(1)
                if main and (self.step % self.config.log_every == 0 or self.step == self.total_steps):
                    progress.set_postfix(loss=f"{loss:.3f}")
                    for name, value in {"loss": loss, **terms}.items():
                        writer.add_scalar(f"train/{name}", value, self.step)
                    history.write(json.dumps({"step": self.step, "loss": loss, **terms}) + "\n")
                end_of_epoch = self.step % self.steps_per_epoch == 0
                if end_of_epoch or self.step % self.config.checkpoint_every == 0:
                    self.save_checkpoint()
                if end_of_epoch and main:
                    figures = self.validate()
                    for name, value in figures.items():
                        writer.add_scalar(name, value, self.step)
                    history.write(json.dumps({"step": self.step, "epoch": self.step // self.steps_per_epoch,
                                              **figures}) + "\n")
                    history.flush()
            self.save_checkpoint()
            finished = self.step >= self.total_steps
            if finished and main:
                self.export_model()
        finally:
            progress.close()
            if history is not None:
                history.close()
            if writer is not None:
                writer.close()
        self.distributed.barrier()
        return {"step": self.step, "total_steps": self.total_steps, "finished": self.step >= self.total_steps,
                "wall_s": round(time.monotonic() - started, 1)}

    def export_model(self) -> str:
        """``model.safetensors`` and ``model_card.md`` beside it; returns the model's SHA-256."""
        from behavior_planner_node.model_file import save_model

        wall = self.wall_before + (time.monotonic() - self._started)
        licence = data_licence(self.train_set.domain)
        digest = save_model(self.out / MODEL, self.network, name=self.config.name, version=f"step-{self.step}",
                            extra={"manifest_sha256": manifest_hash(self.manifest), "data_licence": licence,
                                   "train_config": json.dumps(self.config_record()),
                                   "train_wall_s": f"{wall:.0f}"})
        (self.out / "model_card.md").write_text(model_card(self, digest, wall, licence))
        return digest


#: Licences that training data passes on to a model, by domain prefix (the importers' domains).
DATA_LICENCES = (("nuscenes", "CC BY-NC-SA 4.0 (nuScenes)"), ("av2", "CC BY-NC-SA 4.0 (Argoverse 2)"),
                 ("sim/", "Apache-2.0 (generated by this project's simulator and expert)"))


def data_licence(domains) -> str:
    """The terms the training data passes on: any nuScenes or Argoverse 2 sample makes the model
    non-commercial and share-alike (CC BY-NC-SA 4.0); an unknown domain (a team's own drives) is
    named for its owner to decide."""
    found, unknown = set(), set()
    for domain in set(domains):
        name = next((licence for prefix, licence in DATA_LICENCES if domain.startswith(prefix)), None)
        (found.add(name) if name else unknown.add(domain))
    terms = sorted(found)
    if any("NC-SA" in t for t in terms):
        terms.insert(0, "non-commercial, share-alike: the model inherits CC BY-NC-SA 4.0")
    if unknown:
        terms.append(f"own data, its owner's terms: {', '.join(sorted(unknown))}")
    return "; ".join(terms)


def model_card(trainer: Trainer, digest: str, wall: float, licence: str) -> str:
    from behavior_planner_node.model_file import file_sha256
    from behavior_planner_node.network import parameter_count

    train = trainer.train_set
    domains = {}
    for domain in train.domain:
        domains[domain] = domains.get(domain, 0) + 1
    lines = [f"# {trainer.config.name}", "",
             f"- model file: `{MODEL}`, SHA-256 `{digest}`, {parameter_count(trainer.network)} parameters",
             f"- trained by `hplan train {trainer.config_path or '<config>'}`: {trainer.step} steps, "
             f"{wall / 60:.1f} min of training (over every start of the run)",
             *([f"- fine-tuned from `{trainer.config.init_from}`, SHA-256 `{file_sha256(trainer.config.init_from)}`"]
               if trainer.config.init_from else []),
             f"- data licence: {licence}", "", "## Training data", "",
             f"{len(train)} samples of {len(set(train.log_uid))} logs (the exact logs: `manifest.json`):", ""]
    lines += [f"- `{domain}`: {count}" for domain, count in sorted(domains.items())]
    lines += ["", "## Config", "", "```json", json.dumps(trainer.config_record(), indent=1), "```", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point under torchrun: ``python -m planning_learning.train CONFIG [--max-minutes M]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="planning_learning.train")
    parser.add_argument("config")
    parser.add_argument("--max-minutes", type=float, default=None)
    parser.add_argument("--max-steps", type=int, default=None)
    args = parser.parse_args(argv)
    distributed = Distributed.from_env()
    try:
        trainer = Trainer(load_train_config(args.config), distributed, config_path=args.config)
        state = trainer.run(max_minutes=args.max_minutes, max_steps=args.max_steps)
    except ValueError as error:  # configuration, data and checkpoint problems, worded for the user
        print(f"hplan train: {error}", file=sys.stderr)
        return 2
    if distributed.main:
        print(json.dumps(state))
    distributed.leave()
    return 0


def free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def torchrun_command(processes: int, port: int, program: list[str]) -> tuple[list[str], dict]:
    """The torchrun command line and environment that run ``program`` (``["-m", module, ...]`` or
    a script and its arguments) in ``processes`` data-parallel processes on this machine, with the
    rendezvous on loopback only."""
    env = {**os.environ, "MASTER_ADDR": "127.0.0.1", "GLOO_SOCKET_IFNAME": "lo", "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc-per-node", str(processes),
               "--master-addr", "127.0.0.1", "--master-port", str(port), *program]
    return command, env


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["DATA_LICENCES", "Distributed", "TrainConfig", "Trainer", "data_licence", "model_card", "load_train_config", "free_loopback_port", "main", "torchrun_command"]
