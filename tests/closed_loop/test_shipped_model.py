"""The shipped model against its card: the reproducible subset of the simulated validation split,
regenerated from its seeds on this machine, evaluates to the card's numbers within 1 %; and the
shipped folder holds what the card promises."""

from __future__ import annotations

import json
import shutil

import pytest

from behavior_planner_node.core import SHIPPED_MODEL
from behavior_planner_node.inference import open_backend
from behavior_planner_node.model_file import file_sha256
from planning_common.scene_encoder import load_encoder_params
from planning_learning.evaluate import markdown_table
from planning_learning.release import SUBSET_SEEDS, encoder_option, metric_differences, refresh_subset


def test_the_shipped_folder_holds_weights_export_card_and_evaluations():
    card = (SHIPPED_MODEL / "model_card.md").read_text()
    infos = {backend: open_backend(SHIPPED_MODEL, backend).info for backend in ("torch", "onnxruntime")}
    for info in infos.values():
        assert info.name and info.version and info.steps == 16 and info.step == 0.5
    # both files record one encoder, and the card names the file of it that rebuilds the data
    assert infos["torch"].encoder == infos["onnxruntime"].encoder
    option = encoder_option(SHIPPED_MODEL / "model.safetensors")
    assert (option in card) if option else infos["torch"].encoder == load_encoder_params()
    assert file_sha256(SHIPPED_MODEL / "model.safetensors") in card  # the card names the very weights
    assert (SHIPPED_MODEL / "model.safetensors").stat().st_size < 8 * 2**20  # a few MB at most
    subset = json.loads((SHIPPED_MODEL / "evaluation_subset.json").read_text())
    assert subset["domains"] and "## Reproducible subset" in card and "## Known limits" in card
    assert all(str(seed) in card for seed in SUBSET_SEEDS)


@pytest.mark.long
def test_the_card_subset_is_reproduced_within_one_percent(tmp_path):
    # refresh_subset (hplan model resubset) re-evaluates a copy of the shipped folder: nothing may differ
    shipped = tmp_path / "model"
    shutil.copytree(SHIPPED_MODEL, shipped)
    expected = json.loads((SHIPPED_MODEL / "evaluation_subset.json").read_text())
    assert refresh_subset(shipped, tmp_path / "subset", echo=lambda _: None) == []
    got = json.loads((shipped / "evaluation_subset.json").read_text())
    assert metric_differences(expected, got) == []
    assert got["provenance"]["model_sha256"] == expected["provenance"]["model_sha256"]
    # the card's subset section is the new report's table; the rest of the card is as published
    card, published = (shipped / "model_card.md").read_text(), (SHIPPED_MODEL / "model_card.md").read_text()
    start, end = card.index("## Reproducible subset"), card.index("## Known limits")
    assert card[:start] == published[:published.index("## Reproducible subset")]
    assert card[end:] == published[published.index("## Known limits"):]
    assert markdown_table(got).rstrip() in card[start:end]
