"""Learned-planner inference benchmark: one forward pass on the dense urban scene, per call, on
a given number of threads, with PyTorch (eager) and with ONNX Runtime on the same weights.
A model file is optional: without one a freshly initialised network of the shipped configuration
is timed (the time depends on the shape, not on the weights). Reports; asserts nothing.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np


def _percentiles(times: list[float]) -> str:
    ms = np.array(times) * 1000.0
    return f"median {np.median(ms):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms"


def bench_planner(model: str | None, calls: int, threads: int, echo: Callable[[str], None] = print) -> dict:
    import onnxruntime
    import torch

    from behavior_planner_node.model_file import load_model, save_model
    from behavior_planner_node.network import INPUT_NAMES, PlannerNetwork, load_network_config, parameter_count
    from planning_bench.scene import dense_urban_scene
    from planning_learning.export import export_onnx

    torch.set_num_threads(threads)
    encoder, scene = dense_urban_scene()
    encoded = encoder.encode(scene).arrays()
    with tempfile.TemporaryDirectory(prefix="hplan-bench-planner-") as scratch:
        if model is None:
            torch.manual_seed(0)
            model = str(Path(scratch) / "model.safetensors")
            save_model(model, PlannerNetwork(load_network_config(), encoder.params), name="untrained", version="0")
        network = load_model(model, encoder.params).network
        onnx_path = Path(scratch) / "model.onnx"
        export_onnx(model, onnx_path)
        feed = {name: encoded[name][None] for name in INPUT_NAMES}
        inputs = tuple(torch.from_numpy(feed[name]) for name in INPUT_NAMES)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = threads
        session = onnxruntime.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
        figures = {}
        with torch.no_grad():
            for name, call in (("torch", lambda: network(*inputs)), ("onnxruntime", lambda: session.run(None, feed))):
                for _ in range(10):
                    call()
                times = []
                for _ in range(calls):
                    started = time.perf_counter()
                    call()
                    times.append(time.perf_counter() - started)
                figures[name] = times
    echo(f"planner forward pass, {parameter_count(network)} parameters, dense urban scene, {threads} thread(s), "
         f"{calls} calls:")
    for name, times in figures.items():
        echo(f"  {name:12s} {_percentiles(times)}")
    ratio = np.median(figures["torch"]) / np.median(figures["onnxruntime"])
    echo(f"  onnxruntime is {ratio:.2f}x faster than torch (medians)")
    return {name: {"median_ms": float(np.median(t) * 1000), "p99_ms": float(np.percentile(t, 99) * 1000)}
            for name, t in figures.items()}


__all__ = ["bench_planner"]
