"""Training samples from logs: windows, routes, filtering, splits by log, shards that verify."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planning_learning.samples import AGENT_FUTURE_STEPS, FUTURE_STEPS, augment, build_dataset, load_shards, split_of
from tests.fixtures.driving_logs.make_logs import lap_log


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("logs")
    for k in range(3):
        lap_log(root / f"log{k}", f"{k:03d}")
    lap_log(root / "jump", "jump", teleport_at=20.0)
    out = tmp_path_factory.mktemp("dataset")
    return build_dataset([root], out, stride=0.5, shard_size=40, echo=lambda _: None), out


def test_samples_are_the_windows_with_history_and_future_and_the_future_is_in_the_ego_frame(dataset):
    index, out = dataset
    # 30 s logs at 0.5 s strides: t in [2, 21.9] has 2 s of history and 8 s of future -> 40 windows per log
    per_log = {m["uid"]: m["samples"] for m in index["logs"]}
    assert all(per_log[f"sim/test_track/unit/{k:03d}"] == 40 for k in range(3))
    data = load_shards(out, echo=lambda _: None)
    assert len(data["future"]) == index["samples"] and data["future"].shape[1:] == (FUTURE_STEPS, 4)
    clean = data["log_index"] < 3
    assert np.allclose(data["future"][clean][:, :, 0], 10.0 * 0.5 * np.arange(1, FUTURE_STEPS + 1), atol=1e-3)
    assert np.allclose(data["future"][clean][:, :, 1:3], 0.0, atol=1e-3)
    assert np.all(data["agent_mask"][:, :2]) and np.all(data["map_mask"].any(axis=1))
    assert np.all(data["goal"][:, 4] == 1.0)  # a generated episode has its destination


def test_each_agent_row_carries_its_own_recorded_future_in_the_ego_frame(dataset):
    index, out = dataset
    data = load_shards(out, echo=lambda _: None)
    clean = data["log_index"] < 3
    future, valid = data["agent_future"][clean], data["agent_future_valid"][clean]
    assert future.shape[1:] == (data["agents"].shape[1], AGENT_FUTURE_STEPS, 2)
    assert not valid[:, 0].any() and not valid[:, 2:].any()  # the ego's row and padding have none
    assert valid[:, 1].all()  # the lead, 20 m ahead at the ego's speed, for the whole log
    expected_x = 20.0 + 10.0 * 0.5 * np.arange(1, AGENT_FUTURE_STEPS + 1)
    assert np.allclose(future[:, 1, :, 0], expected_x, atol=1e-3) and np.allclose(future[:, 1, :, 1], 0.0, atol=1e-3)


def test_a_dataset_of_another_format_version_is_refused_naming_the_file(dataset, tmp_path):
    index, out = dataset
    old = tmp_path / "old"
    old.mkdir()
    (old / "index.json").write_text(json.dumps({**index, "format_version": 1}))
    with pytest.raises(ValueError, match=r"old/index.json: dataset format_version 1.*rebuild"):
        load_shards(old, echo=lambda _: None)


def test_a_teleport_is_filtered_and_counted(dataset):
    index, _ = dataset
    jump = next(m for m in index["logs"] if m["uid"].endswith("jump"))
    assert index["filter"]["removed"]["teleport"] > 0 and jump["samples"] < 40


def test_no_sample_has_a_future_the_fallback_drove(tmp_path):
    lap_log(tmp_path / "logs" / "a", "a")
    (tmp_path / "logs" / "a" / "episode.json").write_text(json.dumps({"fallback_times": [15.0, 15.1]}))
    index = build_dataset([tmp_path / "logs"], tmp_path / "ds", stride=0.5, echo=lambda _: None)
    samples = load_shards(tmp_path / "ds", echo=lambda _: None)
    # samples at 2.0 .. 21.5 s; those whose 8 s future covers 15.0-15.1 s (t in [7.0, 15.1]) are out
    assert index["filter"]["removed"]["fallback_in_future"] == 17
    assert not np.any((samples["time"] >= 7.0 - 1e-9) & (samples["time"] <= 15.1))
    assert index["samples"] == len(samples["time"]) == 40 - 17


def test_splits_are_by_log_and_listed_in_the_manifest(dataset):
    index, out = dataset
    for name, uids in index["splits"].items():
        assert all(split_of(uid) == name for uid in uids)
    assert sorted(sum(index["splits"].values(), [])) == sorted(m["uid"] for m in index["logs"])
    for split in ("train", "val", "test"):
        part = load_shards(out, split=split, echo=lambda _: None)
        logs = {m["index"] for m in index["logs"] if m["split"] == split}
        assert set(part["log_index"].tolist()) <= logs  # no sample of a log crosses its split


def test_a_damaged_shard_is_reported_and_skipped_and_the_rest_loads(dataset, tmp_path):
    index, out = dataset
    copy = tmp_path / "copy"
    copy.mkdir()
    for f in out.iterdir():
        (copy / f.name).write_bytes(f.read_bytes())
    first = copy / index["shards"][0]["file"]
    data = bytearray(first.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte
    first.write_bytes(bytes(data))
    messages = []
    loaded = load_shards(copy, echo=messages.append)
    assert [d["shard"] for d in loaded["damaged"]] == [first.name] and "checksum" in loaded["damaged"][0]["reason"]
    assert len(loaded["future"]) == index["samples"] - index["shards"][0]["samples"]
    assert messages and first.name in messages[0]


def test_augmentation_is_seeded_and_drops_only_agents_that_do_not_interact(dataset):
    _, out = dataset
    batch = load_shards(out, echo=lambda _: None)
    batch.pop("damaged")
    a = augment(batch, np.random.default_rng(3), dropout=1.0, interaction_distance=30.0)
    b = augment(batch, np.random.default_rng(3), dropout=1.0, interaction_distance=30.0)
    assert np.array_equal(a["agents"], b["agents"])
    # the lead car 20 m ahead on the ego's path interacts: never dropped; the ego never is
    assert np.all(a["agent_mask"][:, :2])
    assert not np.array_equal(a["agents"], batch["agents"])
    assert np.all(a["agents"][~a["agent_mask"]] == 0.0) and np.all(np.isfinite(a["agents"]))


def test_late_track_starts_blank_the_first_history_steps_of_other_agents_only(dataset):
    _, out = dataset
    batch = load_shards(out, echo=lambda _: None)
    batch.pop("damaged")
    plain = augment(batch, np.random.default_rng(3), dropout=0.0)
    assert np.array_equal(plain["agents"], augment(batch, np.random.default_rng(3), dropout=0.0,
                                                   track_starts=0.0)["agents"])  # off: the same draws as before
    late = augment(batch, np.random.default_rng(3), dropout=0.0, track_starts=1.0)
    valid = late["agents"][..., 8] > 0.5
    present = late["agent_mask"] & ~batch["agent_is_ego"]
    # every other agent now begins within the history, still seen now; its unseen steps are the
    # encoder's padding (all zero); the seen ones are those of the plain draw
    assert np.all(valid[present][:, -1]) and not np.any(np.all(valid[present], axis=1))
    assert np.all(late["agents"][present][~valid[present]] == 0.0)
    assert np.array_equal(late["agents"][present][valid[present]], plain["agents"][present][valid[present]])
    starts = np.argmax(valid[present], axis=1)  # a track, once begun, goes on to now
    assert np.all(valid[present] == (np.arange(valid.shape[2]) >= starts[:, None]))
    assert len(set(starts.tolist())) > 1
    ego = batch["agent_is_ego"]
    assert np.array_equal(late["agents"][ego], plain["agents"][ego])  # the ego's own history stays whole
