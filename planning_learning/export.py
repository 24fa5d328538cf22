"""ONNX export of a trained planner, checked against PyTorch with ONNX Runtime.

``export_onnx(model, out, scenes)`` writes the network with a dynamic batch axis, the inputs
``INPUT_NAMES`` and the outputs ``OUTPUT_NAMES`` (``behavior_planner_node.network``), the
model's metadata as ONNX metadata props, and then runs both on ``scenes`` (encoded samples,
e.g. real ones from a dataset) plus a fully padded scene (the ego alone, no map, no goal). The
largest absolute difference over every output is returned; above ``PARITY_TOLERANCE`` it is an
error.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import numpy as np

PARITY_TOLERANCE = 1e-4
OPSET = 17


class ExportError(RuntimeError):
    pass


def _padded_scene(scene) -> dict[str, np.ndarray]:
    from behavior_planner_node.network import INPUT_NAMES, dummy_inputs

    return {name: value.numpy() for name, value in zip(INPUT_NAMES, dummy_inputs(scene, 1))}


def export_onnx(model_path: str | Path, out: str | Path, scenes: Mapping[str, np.ndarray] | None = None) -> dict:
    import onnx
    import onnxruntime
    import torch

    from behavior_planner_node.model_file import load_model
    from behavior_planner_node.network import INPUT_NAMES, OUTPUT_NAMES

    loaded = load_model(model_path)
    network = loaded.network
    padded = _padded_scene(network.scene)
    batches = [padded]
    if scenes is not None and len(scenes["agents"]):
        batches.append({name: np.ascontiguousarray(scenes[name]) for name in INPUT_NAMES})
    example = tuple(torch.from_numpy(padded[name]) for name in INPUT_NAMES)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dynamic = {name: {0: "batch"} for name in (*INPUT_NAMES, *OUTPUT_NAMES)}
    with torch.no_grad():
        torch.onnx.export(network, example, str(out), input_names=list(INPUT_NAMES), output_names=list(OUTPUT_NAMES),
                          dynamic_axes=dynamic, opset_version=OPSET, dynamo=False)
    document = onnx.load(str(out))
    for key, value in loaded.metadata.items():
        entry = document.metadata_props.add()
        entry.key, entry.value = key, value
    entry = document.metadata_props.add()
    entry.key, entry.value = "source_sha256", loaded.sha256
    onnx.save(document, str(out))
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    largest, count = 0.0, 0
    with torch.no_grad():
        for batch in batches:
            expected = network(*(torch.from_numpy(batch[name]) for name in INPUT_NAMES))
            got = session.run(list(OUTPUT_NAMES), {name: batch[name] for name in INPUT_NAMES})
            for name, reference, value in zip(OUTPUT_NAMES, expected, got):
                if reference.shape != value.shape:
                    raise ExportError(f"{out}: output {name} has shape {value.shape}, PyTorch gives "
                                      f"{tuple(reference.shape)}")
                largest = max(largest, float(np.max(np.abs(reference.numpy() - value))) if value.size else 0.0)
            count += len(batch["agents"])
    if not largest <= PARITY_TOLERANCE:
        raise ExportError(f"{out}: ONNX Runtime differs from PyTorch by {largest:.2e} (> {PARITY_TOLERANCE})")
    return {"onnx": str(out), "scenes": count, "max_abs_difference": largest}


__all__ = ["ExportError", "PARITY_TOLERANCE", "export_onnx"]
