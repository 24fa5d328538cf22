"""Samples for training and evaluation: datasets selected by split and domain, batched as tensors.

``SampleSet.load(datasets, split, domains, pseudo_ego)`` concatenates the intact shards of
``hplan data build`` datasets (``planning_learning.samples.load_shards``), keeping the logs of
one split (by log, as the manifest assigns them) whose domain starts with one of ``domains``
(all when empty). Every dataset must have been encoded with the same scene-encoder
configuration. ``manifest`` names the exact logs used and each dataset's index hash, so a run
can be rebuilt; ``batch(indices)`` gives numpy arrays, ``tensors(arrays)`` the network's inputs.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from planning_common.scene_encoder import SceneEncoderParams
from planning_learning.grounding import map_grounding
from planning_learning.samples import load_shards

#: The arrays a batch carries: the network's inputs and the loss's targets.
SAMPLE_KEYS = ("agents", "agent_mask", "agent_class", "agent_is_ego", "map_points", "map_attributes", "map_mask",
               "map_lanelet_id", "goal", "future", "agent_future", "agent_future_valid", "pseudo_ego", "time")


class DataError(ValueError):
    """Datasets that cannot be used together (or not at all); the message names the file."""


def _selected(domain: str, domains: Sequence[str]) -> bool:
    return not domains or any(domain == d or domain.startswith(d.rstrip("/") + "/") for d in domains)


@dataclass
class SampleSet:
    arrays: dict[str, np.ndarray]
    domain: np.ndarray  # (N,) str: each sample's log domain
    log_uid: np.ndarray  # (N,) str
    encoder: SceneEncoderParams
    manifest: dict

    def __len__(self) -> int:
        return len(self.arrays["future"])

    @classmethod
    def load(cls, datasets: Sequence[str | Path], split: str | None, domains: Sequence[str] = (),
             pseudo_ego: bool = False, echo: Callable[[str], None] = print) -> SampleSet:
        parts, domain_parts, uid_parts, entries, encoder = [], [], [], [], None
        for dataset in datasets:
            dataset = Path(dataset)
            index_path = dataset / "index.json"
            try:
                raw = index_path.read_bytes()
                index = json.loads(raw)
            except (OSError, ValueError) as error:
                raise DataError(f"{index_path}: unreadable dataset index ({error})") from None
            params = SceneEncoderParams(**index["encoder"])
            if encoder is not None and params != encoder:
                raise DataError(f"{index_path}: encoded with {params}, the other datasets with {encoder}")
            encoder = params
            data = load_shards(dataset, split=split, echo=echo)
            logs = {m["index"]: m for m in index["logs"]}
            log_index = data.get("log_index", np.zeros(0, dtype=np.int64))
            domain = np.array([logs[int(k)]["domain"] for k in log_index], dtype=object)
            uid = np.array([logs[int(k)]["uid"] for k in log_index], dtype=object)
            keep = np.array([_selected(d, domains) for d in domain], dtype=bool)
            if not pseudo_ego and "pseudo_ego" in data:
                keep &= ~data["pseudo_ego"].astype(bool)
            if keep.any():
                parts.append({key: data[key][keep] for key in SAMPLE_KEYS})
                domain_parts.append(domain[keep])
                uid_parts.append(uid[keep])
            used = sorted(set(uid[keep]))
            entries.append({"dataset": str(dataset), "index_sha256": hashlib.sha256(raw).hexdigest(),
                            "split": split, "logs": used, "samples": int(keep.sum()),
                            "damaged_shards": data["damaged"]})
        if encoder is None:
            raise DataError("no dataset given")
        if not parts:
            raise DataError(f"no {split or 'any'} samples of domains {list(domains) or 'all'} in "
                            f"{', '.join(str(d) for d in datasets)}")
        arrays = {key: np.concatenate([p[key] for p in parts]) for key in SAMPLE_KEYS}
        manifest = {"datasets": entries, "domains": list(domains), "pseudo_ego": pseudo_ego,
                    "samples": int(len(arrays["future"]))}
        return cls(arrays, np.concatenate(domain_parts), np.concatenate(uid_parts), encoder, manifest)

    def batch(self, indices: np.ndarray) -> dict[str, np.ndarray]:
        """The samples ``indices`` with their map-grounding targets (of the recorded future)."""
        batch = {key: value[indices] for key, value in self.arrays.items()}
        return with_grounding(batch)

    def subset(self, keep: np.ndarray) -> SampleSet:
        return SampleSet({k: v[keep] for k, v in self.arrays.items()}, self.domain[keep], self.log_uid[keep],
                         self.encoder, self.manifest)


def with_grounding(batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    grounding = map_grounding(batch["map_points"], batch["map_attributes"], batch["map_mask"],
                              batch["future"][..., 0:2])
    return {**batch, **grounding}


#: A frame counts as braking when the recorded future's slowest speed is below this share of the
#: current speed (from at least ``BRAKING_MIN_SPEED``), or a red or yellow light's stop line on the
#: route lies within ``BRAKING_LIGHT_RANGE`` ahead: the rare frames that teach stopping.
BRAKING_SPEED_SHARE = 0.5
BRAKING_MIN_SPEED = 2.0  # m/s
BRAKING_LIGHT_RANGE = 60.0  # m


def braking_frames(arrays: dict[str, np.ndarray]) -> np.ndarray:
    """(N,) bool: the frames in which the recorded driver brakes or faces a red/yellow light."""
    from planning_common.scene_encoder import MAP_ATTRIBUTES

    a = {name: k for k, name in enumerate(MAP_ATTRIBUTES)}
    speed = np.linalg.norm(arrays["agents"][:, 0, -1, 4:6], axis=-1)
    braking = (speed >= BRAKING_MIN_SPEED) & (arrays["future"][:, :, 3].min(axis=1) < BRAKING_SPEED_SHARE * speed)
    attributes, mask = arrays["map_attributes"], arrays["map_mask"]
    middle = arrays["map_points"][..., 0:2].mean(axis=2)  # (N, M, 2)
    lines = mask & (attributes[..., a["kind_stop_line"]] > 0.5) \
        & (attributes[..., [a["light_red"], a["light_red_yellow"], a["light_yellow"]]] > 0.5).any(axis=-1) \
        & (middle[..., 0] > 0.0) & (np.linalg.norm(middle, axis=-1) <= BRAKING_LIGHT_RANGE)
    route = mask & (attributes[..., a["on_route"]] > 0.5)
    for k in np.flatnonzero(lines.any(axis=1) & ~braking):
        braking[k] = np.isin(arrays["map_lanelet_id"][k][lines[k]], arrays["map_lanelet_id"][k][route[k]]).any()
    return braking


def manifest_hash(manifest: dict) -> str:
    return hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()


def tensors(batch: dict[str, np.ndarray], device=None):
    """A batch as the network's inputs (``INPUT_NAMES`` order) and the loss's targets (torch)."""
    import torch

    from behavior_planner_node.network import INPUT_NAMES

    def tensor(value: np.ndarray):
        t = torch.from_numpy(np.ascontiguousarray(value))
        return t.to(device) if device is not None else t

    inputs = tuple(tensor(batch[name]) for name in INPUT_NAMES)
    targets = {name: tensor(batch[name]) for name in ("future", "agent_future", "agent_future_valid", "agent_mask",
                                                      "route_offset", "route_valid", "corridor_distance",
                                                      "corridor_valid")}
    return inputs, targets


__all__ = ["DataError", "SAMPLE_KEYS", "SampleSet", "braking_frames", "manifest_hash", "tensors", "with_grounding"]
