"""The planner's model file: safetensors weights with their configuration in the metadata.

``model.safetensors`` holds the network's tensors (no pickle anywhere) and, as metadata,
``format`` (``MODEL_FORMAT``), ``format_version``, the network configuration, the scene-encoder
configuration it was trained with, the model's name and version, and the training data
manifest's hash. ``load_model`` refuses a missing, truncated or foreign file and a model whose
format version or encoder configuration differs from the one the caller encodes with, naming
the file and the mismatch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from planning_common.params import from_mapping
from planning_common.scene_encoder import SceneEncoderParams

#: The network's inputs and outputs, in this order (also the ONNX export's names); here, not in
#: ``network``, so that the ONNX Runtime backend reads them without torch.
INPUT_NAMES = ("agents", "agent_mask", "agent_class", "map_points", "map_attributes", "map_mask", "goal")
OUTPUT_NAMES = ("positions", "heading", "velocity", "heading_change", "agent_prediction", "route_offset",
                "corridor_distance", "fusion_attention", "decoder_attention")
MODEL_FORMAT = "hplan-behavior-planner"
MODEL_FORMAT_VERSION = 1


class ModelFileError(ValueError):
    """A model file that cannot be used; the message names the file and the reason."""


@dataclass(frozen=True)
class LoadedModel:
    network: object  # behavior_planner_node.network.PlannerNetwork, in eval mode
    metadata: Mapping[str, str]
    sha256: str
    path: Path

    @property
    def name(self) -> str:
        return self.metadata.get("name", "")

    @property
    def version(self) -> str:
        return self.metadata.get("version", "")


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def save_model(path: str | Path, network, *, name: str, version: str, extra: Mapping[str, str] | None = None) -> str:
    """Write ``network`` with its configuration; returns the file's SHA-256."""
    from safetensors.torch import save_file

    metadata = {"format": MODEL_FORMAT, "format_version": str(MODEL_FORMAT_VERSION), "name": name,
                "version": version, "network": json.dumps(dataclasses.asdict(network.config)),
                "encoder": json.dumps(dataclasses.asdict(network.scene)), **(extra or {})}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {key: value.detach().contiguous() for key, value in network.state_dict().items()}
    tmp = path.with_suffix(".tmp")
    save_file(state, str(tmp), metadata=metadata)
    _sort_header(tmp)
    tmp.replace(path)
    return file_sha256(path)


def _sort_header(path: Path) -> None:
    """Rewrite a safetensors file's JSON header with its keys sorted: ``save_file`` writes them in
    no fixed order, so the same weights and metadata gave files of different hashes. The tensor
    data and its offsets (relative to the data's start) are unchanged; the header is padded with
    spaces to a multiple of 8 bytes, as safetensors writes it."""
    raw = path.read_bytes()
    length = int.from_bytes(raw[:8], "little")
    header = json.dumps(json.loads(raw[8:8 + length]), sort_keys=True, separators=(",", ":")).encode()
    header += b" " * (-len(header) % 8)
    path.write_bytes(len(header).to_bytes(8, "little") + header + raw[8 + length:])


def check_metadata(path: Path, metadata: Mapping[str, str],
                   encoder: SceneEncoderParams | None = None) -> tuple[dict, SceneEncoderParams]:
    """The network configuration (a mapping) and the scene-encoder configuration a model file's
    metadata records -- the same for the safetensors file and its ONNX export; ``ModelFileError``
    naming ``path`` and the mismatch for a foreign file, another format version, or (``encoder``
    given) another encoder configuration than the caller's."""
    if metadata.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"{path}: format {metadata.get('format')!r}, expected {MODEL_FORMAT!r}")
    if metadata.get("format_version") != str(MODEL_FORMAT_VERSION):
        raise ModelFileError(f"{path}: format_version {metadata.get('format_version')!r}, this code reads "
                             f"{MODEL_FORMAT_VERSION}")
    try:
        network_settings = json.loads(metadata["network"])
        trained_encoder = SceneEncoderParams(**json.loads(metadata["encoder"]))
        if not isinstance(network_settings, dict):
            raise ValueError("the network configuration is not a mapping")
    except (KeyError, TypeError, ValueError) as error:
        raise ModelFileError(f"{path}: unusable configuration metadata ({error})") from None
    if encoder is not None and trained_encoder != encoder:
        differs = [f"{f.name} {getattr(trained_encoder, f.name)} (model) vs {getattr(encoder, f.name)} (encoder)"
                   for f in dataclasses.fields(SceneEncoderParams)
                   if getattr(trained_encoder, f.name) != getattr(encoder, f.name)]
        raise ModelFileError(f"{path}: trained with another scene-encoder configuration: {'; '.join(differs)}")
    return network_settings, trained_encoder


def load_model(path: str | Path, encoder: SceneEncoderParams | None = None) -> LoadedModel:
    """The network of ``path``, in eval mode; ``encoder``: the configuration the caller encodes with."""
    from safetensors import SafetensorError, safe_open

    from behavior_planner_node.network import NetworkConfig, PlannerNetwork

    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as handle:
            metadata = dict(handle.metadata() or {})
            state = {key: handle.get_tensor(key) for key in handle.keys()}
    except (SafetensorError, OSError, ValueError) as error:
        raise ModelFileError(f"{path}: not a readable safetensors file ({error})") from None
    network_settings, trained_encoder = check_metadata(path, metadata, encoder)
    try:
        network_config = from_mapping(NetworkConfig, network_settings)
    except (TypeError, ValueError) as error:
        raise ModelFileError(f"{path}: unusable network configuration ({error})") from None
    network = PlannerNetwork(network_config, trained_encoder)
    try:
        network.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise ModelFileError(f"{path}: weights do not fit the configured network ({error})") from None
    return LoadedModel(network.eval(), metadata, file_sha256(path), path)


__all__ = ["INPUT_NAMES", "LoadedModel", "MODEL_FORMAT", "MODEL_FORMAT_VERSION", "ModelFileError", "OUTPUT_NAMES",
           "check_metadata", "file_sha256", "load_model", "save_model"]
