"""The network behind one call, on either backend: PyTorch or ONNX Runtime.

``open_backend(model, backend, ...)`` resolves a model folder (``models/<name>/`` with
``model.safetensors`` and its ONNX export ``model.onnx``) or a file to the file the backend
reads, checks its metadata against the scene encoder the node encodes with
(``model_file.check_metadata``: format, version, encoder configuration) and returns an
``InferenceBackend``: ``run(inputs)`` maps the network's input arrays (``INPUT_NAMES``, batch
first) to its outputs (``OUTPUT_NAMES``) as numpy arrays. A missing, truncated, foreign or
incompatible file is a ``ModelFileError`` naming it. The ONNX Runtime backend imports no torch,
so a planner image without torch can run it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Protocol

import numpy as np

from behavior_planner_node.model_file import (INPUT_NAMES, OUTPUT_NAMES, ModelFileError, check_metadata,
                                              file_sha256)
from planning_common.scene_encoder import SceneEncoderParams

BACKENDS = ("torch", "onnxruntime")
MODEL_FILES = {"torch": "model.safetensors", "onnxruntime": "model.onnx"}


@dataclass(frozen=True)
class ModelInfo:
    path: Path
    name: str
    version: str
    sha256: str  # of the file the backend reads
    steps: int  # trajectory steps
    step: float  # s between them
    agent_prediction_steps: int
    encoder: SceneEncoderParams


class InferenceBackend(Protocol):
    name: str
    info: ModelInfo

    def run(self, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]: ...


def _info(path: Path, metadata: Mapping[str, str], encoder: SceneEncoderParams | None) -> ModelInfo:
    network, trained_encoder = check_metadata(path, metadata, encoder)
    try:
        steps, step, aux = int(network["steps"]), float(network["step"]), int(network["agent_prediction_steps"])
    except (KeyError, TypeError, ValueError) as error:
        raise ModelFileError(f"{path}: the network configuration lacks its steps ({error!r})") from None
    return ModelInfo(path, metadata.get("name", ""), metadata.get("version", ""), file_sha256(path), steps, step,
                     aux, trained_encoder)


class TorchBackend:
    name = "torch"

    def __init__(self, path: Path, encoder: SceneEncoderParams | None, device: str, threads: int) -> None:
        import torch

        from behavior_planner_node.model_file import load_model

        torch.set_num_threads(threads)
        loaded = load_model(path, encoder)
        try:
            self.device = torch.device(device)
            self.network = loaded.network.to(self.device)
        except (RuntimeError, ValueError) as error:
            raise ModelFileError(f"{path}: cannot run on device {device!r} ({error})") from None
        self.info = _info(path, loaded.metadata, encoder)
        self._torch = torch

    def run(self, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        torch = self._torch
        with torch.inference_mode():
            tensors = [torch.from_numpy(np.ascontiguousarray(inputs[name])).to(self.device) for name in INPUT_NAMES]
            outputs = self.network(*tensors)
        return {name: value.cpu().numpy() for name, value in zip(OUTPUT_NAMES, outputs)}


class OnnxRuntimeBackend:
    name = "onnxruntime"

    def __init__(self, path: Path, encoder: SceneEncoderParams | None, device: str, threads: int) -> None:
        import onnxruntime

        if device != "cpu":
            raise ModelFileError(f"{path}: the onnxruntime backend runs on the cpu, not {device!r}")
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
        try:
            self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        except Exception as error:  # noqa: BLE001 -- onnxruntime raises its own types for a bad file
            raise ModelFileError(f"{path}: not a readable ONNX model ({type(error).__name__}: {error})") from None
        metadata = dict(self.session.get_modelmeta().custom_metadata_map)
        self.info = _info(path, metadata, encoder)
        inputs = tuple(i.name for i in self.session.get_inputs())
        outputs = tuple(o.name for o in self.session.get_outputs())
        if inputs != INPUT_NAMES or outputs != OUTPUT_NAMES:
            raise ModelFileError(f"{path}: inputs {inputs} and outputs {outputs}, expected {INPUT_NAMES} and "
                                 f"{OUTPUT_NAMES}")

    def run(self, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        values = self.session.run(list(OUTPUT_NAMES), {name: np.ascontiguousarray(inputs[name]) for name in INPUT_NAMES})
        return dict(zip(OUTPUT_NAMES, values))


def model_file(model: str | Path, backend: str) -> Path:
    """The file ``backend`` reads for ``model`` (a model folder, or the file itself)."""
    if backend not in BACKENDS:
        raise ModelFileError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    path = Path(model)
    if path.is_dir():
        path = path / MODEL_FILES[backend]
    if not path.is_file():
        raise ModelFileError(f"model file {path} does not exist")
    return path


def open_backend(model: str | Path, backend: str, encoder: SceneEncoderParams | None = None, device: str = "cpu",
                 threads: int = 1) -> InferenceBackend:
    path = model_file(model, backend)
    kind = TorchBackend if backend == "torch" else OnnxRuntimeBackend
    return kind(path, encoder, device, threads)


__all__ = ["BACKENDS", "InferenceBackend", "MODEL_FILES", "ModelInfo", "OnnxRuntimeBackend", "TorchBackend",
           "model_file", "open_backend"]
