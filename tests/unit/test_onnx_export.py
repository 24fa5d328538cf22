"""The ONNX export of the planner matches PyTorch within 1e-4 on real scenes (an imported
nuScenes scene and an AV2 scenario) and on a fully padded scene; skipped with the reason where
the shared real data is absent."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
import torch

from behavior_planner_node.model_file import save_model
from behavior_planner_node.network import NetworkConfig, PlannerNetwork, StopTargetConfig
from planning_common.scene_encoder import load_encoder_params
from planning_learning.export import PARITY_TOLERANCE, export_onnx
from planning_learning.real_import import import_all
from planning_learning.samples import build_dataset, load_shards
from tests.conftest import SHARED_DATA

SOURCES = ("nuscenes_mini/sd_nuscenes_v1.0-mini_scene-0061.pkl", "av2/forecasting/0a0a2bb7-c4f4-44cd-958a-9ee15cb34aca")


@pytest.fixture(scope="module")
def real_scenes(tmp_path_factory):
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent (it is not shipped with the project)")
    root = tmp_path_factory.mktemp("real")
    for source in SOURCES:
        import_all(SHARED_DATA / "real" / source, root / "imported", echo=lambda _: None)
    build_dataset([root / "imported"], root / "dataset", stride=1.0, echo=lambda _: None)
    return load_shards(root / "dataset", echo=lambda _: None)


VARIANTS = {"plain": {}, "standstill": {"standstill_margin": 1.0},
            "stop_target": {"standstill_margin": 1.0, "stop_target": StopTargetConfig(enabled=True)},
            "hold_history": {"standstill_margin": 1.0, "hold_history": True}}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_onnx_runtime_matches_pytorch_on_real_and_padded_scenes(real_scenes, tmp_path, variant):
    assert len(real_scenes["agents"]) >= 8
    assert (~real_scenes["agent_mask"]).any()  # padded agent rows in real scenes too
    # and tracks that begin within the history (what hold_history fills)
    assert (real_scenes["agent_mask"][..., None] & (real_scenes["agents"][..., 8] < 0.5)).any()
    torch.manual_seed(3)
    network = PlannerNetwork(NetworkConfig(d_model=64, heads=4, encoder_layers=2, feedforward=128, **VARIANTS[variant]),
                             load_encoder_params()).eval()
    model = tmp_path / "model.safetensors"
    save_model(model, network, name="parity", version="1")
    report = export_onnx(model, tmp_path / "model.onnx", real_scenes)
    assert report["scenes"] == len(real_scenes["agents"]) + 1  # and the padded one
    assert report["max_abs_difference"] <= PARITY_TOLERANCE
    props = {p.key: p.value for p in onnx.load(str(tmp_path / "model.onnx")).metadata_props}
    assert props["name"] == "parity" and len(props["source_sha256"]) == 64
    assert np.isfinite(report["max_abs_difference"])
