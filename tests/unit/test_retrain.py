"""The retraining loop: a fallback event relabelled by the expert re-driven from the event's state
(never the stack's own driving), events that cannot be relabelled refused with the reason, and
``hplan retrain`` end to end on a small base dataset: fine-tune, the same samples evaluated for
both models, and a promotion only with its lineage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from planning_common.scene import LightState, ObjectClass
from planning_learning.dagger import CROP_BEFORE, RelabelError, light_programs, relabel_event
from planning_learning.driving_log import DrivingLog, LightSeries, Track, load_log
from planning_learning.real_import import import_all
from planning_learning.samples import build_dataset, load_shards
from tests.fixtures.driving_logs.make_logs import red_light_event_bag, small_dataset

#: x of J10's west stop line on the urban map (red_light_stop_and_go.yaml)
STOP_LINE_X = 84.0
TRIGGER = 3.0


def _imported(root: Path, name: str = "ran_red", trigger: float = TRIGGER) -> dict:
    red_light_event_bag(root, name, trigger_s=trigger)
    report = import_all(root / "events", root / "imported", echo=lambda _: None)
    assert report["skipped"] == 0, report["skipped_sources"]
    return report["logs"][0]


def test_an_event_is_relabelled_by_the_expert_re_driven_from_its_state_not_by_the_stack(tmp_path):
    relabelled = relabel_event(_imported(tmp_path), tmp_path / "relabelled")
    assert relabelled.trigger_s == pytest.approx(TRIGGER) and relabelled.uid.startswith("events/urban/")
    log = load_log(relabelled.folder)
    recorded = load_log(tmp_path / "ran_red_log")
    before = log.ego.t < TRIGGER - 1e-6
    # the history a sample reads is the stack's own drive, untouched (cropped to CROP_BEFORE s) ...
    assert log.ego.t[0] == pytest.approx(TRIGGER - CROP_BEFORE)
    kept = (recorded.ego.t < TRIGGER - 1e-6) & (recorded.ego.t >= TRIGGER - CROP_BEFORE - 1e-6)
    np.testing.assert_allclose(log.ego.x[before], recorded.ego.x[kept])
    # ... and from the trigger on the expert drives: where the stack ran the red light at 10 m/s, it stops
    after = ~before
    assert log.ego.t[after][0] == pytest.approx(TRIGGER) and log.ego.x[after][0] == pytest.approx(50.0, abs=0.01)
    # (the rear axle stops short of the line by at least the front bumper's 3 m and more)
    assert float(np.max(log.ego.x[after])) < STOP_LINE_X - 3.0, "the expert's re-drive crossed the red light"
    assert float(log.ego.speed[-1]) < 0.1 and float(np.max(recorded.ego.x)) > STOP_LINE_X + 50.0
    redrive = yaml.safe_load((Path(relabelled.folder) / "scenario.yaml").read_text())
    assert redrive["traffic_lights"] == [{"id": 5004, "offset": 0.0, "phases": [{"state": "RED", "duration": 1e6}]}]
    # samples: only where the whole 8 s future is the expert's, each with 2 s of history
    index = build_dataset([tmp_path / "relabelled"], tmp_path / "dataset", echo=lambda _: None)
    times = load_shards(tmp_path / "dataset", echo=lambda _: None)["time"]
    assert index["samples"] == len(times) > 30
    assert float(np.min(times)) >= TRIGGER - 1e-6 and index["filter"]["removed"]["fallback_in_future"] > 0


def test_events_that_cannot_be_relabelled_are_refused_with_the_reason(tmp_path):
    entry = _imported(tmp_path)
    with pytest.raises(RelabelError, match="not within the recording"):
        relabel_event({**entry, "clock_start_s": -100.0}, tmp_path / "late")  # a trigger after the log's end
    bag = Path(entry["source"])
    metadata = bag / "metadata.yaml"
    document = yaml.safe_load(metadata.read_text())
    del document["rosbag2_bagfile_information"]["custom_data"]["trigger"]
    metadata.write_text(yaml.safe_dump(document))
    with pytest.raises(RelabelError, match="not a fallback-event bag"):
        relabel_event(entry, tmp_path / "plain")


def test_recorded_light_changes_become_a_program_from_the_trigger_and_unknown_states_are_refused():
    t = np.array([0.0, 1.0])
    ego = Track("ego", ObjectClass.CAR, 4.8, 1.9, 1.5, t, t, t * 0, t * 0, t * 0, t * 0)
    series = LightSeries("5004", (), np.array([0.0, 4.0, 6.5]), np.array([LightState.RED, LightState.RED_YELLOW,
                                                                          LightState.GREEN]))
    log = DrivingLog("d", "l", "rosbag2", "src", ego, (), (series, LightSeries("7", (), np.array([9.0]),
                                                                               np.array([LightState.GREEN]))))
    assert light_programs(log, 3.0, "src") == [{"id": 5004, "offset": 0.0, "phases": [
        {"state": "RED", "duration": 1.0}, {"state": "RED_YELLOW", "duration": 2.5},
        {"state": "GREEN", "duration": 1e6}]}]  # light 7 is not seen yet at 3 s: the scenario's default
    unknown = DrivingLog("d", "l", "rosbag2", "src", ego, (), (LightSeries("5004", (), np.array([0.0]),
                                                                           np.array([LightState.UNKNOWN])),))
    with pytest.raises(RelabelError, match="UNKNOWN"):
        light_programs(unknown, 1.0, "src")


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """A small base dataset, a parent model trained on it, and a recorded event (the stack ran a red light)."""
    from planning_learning.train import Trainer, load_train_config
    from tests.unit.test_training import _config

    root = tmp_path_factory.mktemp("retrain")
    small_dataset(root / "logs", root / "dataset")
    assert Trainer(load_train_config(_config(root, "parent")), echo=lambda _: None).run()["finished"]
    red_light_event_bag(root / "recorded", "ran_red", trigger_s=TRIGGER)
    return root


def _loop(base: Path, parent: Path, out: Path, models: Path, learning_rate: float, **kwargs) -> dict:
    from planning_learning.retrain import RetrainParams, retrain

    params = RetrainParams(learning_rate=learning_rate, epochs=1, warmup_steps=1, event_repeat=4, real_data=(),
                           evaluation_stride=1.0, evaluation_depth=2)
    return retrain(base / "recorded" / "events", model=parent, out=out, models=models, params=params,
                   echo=lambda _: None, **kwargs)


def test_retrain_fine_tunes_resumably_evaluates_both_on_the_same_samples_and_refuses_a_worse_model(base, tmp_path):
    from behavior_planner_node.model_file import file_sha256, load_model
    from planning_learning.retrain import next_name

    parent, models, out = base / "parent" / "model.safetensors", tmp_path / "models", tmp_path / "loop"
    # a learning rate far too high makes the fine-tuned model worse: it must not be promoted
    first = _loop(base, parent, out, models, 0.3, max_minutes=0.0)
    assert not first["finished"] and first["training"]["step"] <= 1  # stopped at once: the same call goes on
    report = _loop(base, parent, out, models, 0.3)
    assert report["finished"] and report["name"] == "parent-r1" == next_name("parent", models)
    assert report["parent"]["sha256"] == file_sha256(parent) and len(report["relabelled"]) == 1
    config = yaml.safe_load((out / "fine_tune.yaml").read_text())["/**"]["ros__parameters"]
    assert config["init_from"] == str(parent) and config["data"]["repeat_domains"] == ["events"]
    assert f"fine-tuned from `{parent}`, SHA-256 `{file_sha256(parent)}`" in (out / "run" / "model_card.md").read_text()
    assert config["data"]["datasets"] == [str(base / "dataset"), str(out / "dataset")]
    candidate = load_model(out / "run" / "model.safetensors").network.state_dict()
    start = load_model(parent).network.state_dict()
    assert any(not np.allclose(candidate[k].numpy(), start[k].numpy()) for k in start), "nothing was fine-tuned"
    # the same domains and sample counts for both models (judge refuses anything else)
    assert {d: e["samples"] for d, e in report["current"]["domains"].items()} == \
        {d: e["samples"] for d, e in report["candidate"]["domains"].items()}
    table = (out / "retrain_report.md").read_text()
    assert "| domain | metric | current | candidate |" in table and "1 relabelled" in table
    assert not report["promoted"] and "| worse |" in table and "not promoted" in table
    assert (out / "run" / "model.onnx").is_file()  # the candidate can drive in closed loop all the same
    assert not models.exists() or not (models / "parent-r1").exists()


@pytest.mark.long
def test_a_fine_tune_that_is_no_worse_anywhere_is_promoted_with_its_lineage(base, tmp_path):
    import torch

    from behavior_planner_node.model_file import file_sha256, load_model, save_model

    trained = load_model(base / "parent" / "model.safetensors")
    generator = torch.Generator().manual_seed(3)
    with torch.no_grad():  # a degraded parent (its weights with noise), which fine-tuning repairs
        for weights in trained.network.parameters():
            weights.add_(0.3 * torch.randn(weights.shape, generator=generator))
    parent = tmp_path / "degraded.safetensors"
    save_model(parent, trained.network, name="degraded", version="step-0",
               extra={"train_config": trained.metadata["train_config"]})
    models = tmp_path / "models"
    report = _loop(base, parent, tmp_path / "loop", models, 1e-3)
    assert report["promoted"], (tmp_path / "loop" / "retrain_report.md").read_text()
    folder = models / "degraded-r1"
    lineage = json.loads((folder / "lineage.json").read_text())
    assert lineage["parent"]["sha256"] == file_sha256(parent) and lineage["version"] == "1"
    assert lineage["relabelled"] == [r["uid"] for r in report["relabelled"]]
    assert set(lineage["metrics"]) == {"candidate", "parent"}
    for name in ("model.safetensors", "model.onnx", "manifest.json", "model_card.md", "evaluation.json"):
        assert (folder / name).is_file(), name
    assert file_sha256(folder / "model.safetensors") == file_sha256(tmp_path / "loop" / "run" / "model.safetensors")


def test_hplan_retrain_names_what_is_missing_instead_of_training_on_nothing(base, tmp_path):
    from click.testing import CliRunner

    from behavior_planner_node.model_file import load_model, save_model
    from hplan_cli.main import cli

    parent = base / "parent" / "model.safetensors"
    empty = tmp_path / "no_events"
    empty.mkdir()
    result = CliRunner().invoke(cli, ["retrain", "--events", str(empty), "--model", str(parent),
                                      "--out", str(tmp_path / "a"), "--models", str(tmp_path / "models")])
    assert result.exit_code == 1 and "none of the 0 events" in result.output, result.output
    loaded = load_model(parent)
    record = json.loads(loaded.metadata["train_config"])
    orphan = tmp_path / "orphan.safetensors"  # trained on a dataset this machine does not have
    save_model(orphan, loaded.network, name="orphan", version="0",
               extra={"train_config": json.dumps({**record, "data.datasets": [str(tmp_path / "gone")]})})
    result = CliRunner().invoke(cli, ["retrain", "--events", str(base / "recorded" / "events"), "--model",
                                      str(orphan), "--out", str(tmp_path / "b")])
    assert result.exit_code == 1 and "training datasets are absent" in result.output and "gone" in result.output
    assert not (tmp_path / "b").exists()


def test_a_recording_is_relabelled_at_every_stride_and_its_pieces_share_one_split(tmp_path):
    from planning_learning.dagger import RECORDING_DOMAIN, redrive_points, relabel_recording
    from planning_learning.to_bag import write_env_bag
    from tests.fixtures.driving_logs.make_logs import red_light_run_log

    red_light_run_log(tmp_path / "log", "drive")  # 16 s of the stack running J10's red light
    write_env_bag(tmp_path / "log", tmp_path / "recordings" / "drive")
    entry = import_all(tmp_path / "recordings", tmp_path / "imported", echo=lambda _: None)["logs"][0]
    assert redrive_points(load_log(entry["folder"]), 2.0) == [2.0, 4.0]  # 2 s of history, 2 + 8 s ahead
    done, refused = relabel_recording(entry, tmp_path / "relabelled", stride=2.0)
    assert refused == [] and [r.trigger_s for r in done] == [2.0, 4.0]
    for result in done:
        log = load_log(result.folder)
        assert log.domain == f"{RECORDING_DOMAIN}/urban"
        assert log.ego.t[-1] == pytest.approx(result.trigger_s + 9.9)  # the expert's last 10 Hz cycle
        assert float(np.max(log.ego.x[log.ego.t >= result.trigger_s])) < STOP_LINE_X - 3.0  # the expert stops
    index = build_dataset([tmp_path / "relabelled"], tmp_path / "dataset", echo=lambda _: None)
    assert len({entry["split"] for entry in index["logs"]}) == 1  # one drive, one split
    times = np.sort(load_shards(tmp_path / "dataset", echo=lambda _: None)["time"])
    assert times[0] == pytest.approx(2.0) and times[-1] == pytest.approx(5.9) and len(times) == 40


def test_a_re_drive_starts_every_agent_from_its_recorded_state_at_the_re_drive_point(tmp_path):
    import csv

    from planning_learning.dagger import redrive_scenario
    from planning_sim.scenario import parse_scenario

    t = np.arange(0.0, 20.0, 0.1)
    ego = Track("ego", ObjectClass.CAR, 4.8, 1.9, 1.5, t, 10.0 * t, t * 0, t * 0, np.full_like(t, 10.0), t * 0)
    lead = Track("7", ObjectClass.CAR, 4.5, 1.8, 1.5, t[::3], 30.0 + 8.0 * t[::3], t[::3] * 0, t[::3] * 0,
                 np.full_like(t[::3], 8.0), t[::3] * 0)  # its own rate: no sample at the re-drive point
    late = Track("8", ObjectClass.CAR, 4.5, 1.8, 1.5, t[150:], 200.0 + t[150:], t[150:] * 0, t[150:] * 0,
                 np.ones(50), t[150:] * 0)
    gone = Track("9", ObjectClass.CAR, 4.5, 1.8, 1.5, t[:20], t[:20], t[:20] * 0, t[:20] * 0, np.ones(20), t[:20] * 0)
    log = DrivingLog("d", "l", "rosbag2", "src", ego, (lead, late, gone))
    imported = {"name": "unit", "map": "test_track", "ego": {"goal": {"x": 400.0, "y": 0.0, "heading": 0.0}}}
    document = redrive_scenario(log, imported, 5.05, tmp_path)
    assert [a["id"] for a in document["agents"]] == [1, 2]  # the agent gone before 5.05 s is not replayed
    rows = list(csv.DictReader((tmp_path / "tracks" / "0001.csv").open()))
    assert float(rows[0]["t"]) == 0.0 and float(rows[0]["x"]) == pytest.approx(30.0 + 8.0 * 5.05, abs=1e-3)
    assert float(rows[1]["t"]) > 0.0
    later = list(csv.DictReader((tmp_path / "tracks" / "0002.csv").open()))
    assert float(later[0]["t"]) == pytest.approx(15.0 - 5.05)  # enters later, at its own time
    assert document["ego"]["start"]["x"] == pytest.approx(50.5) and document["duration"] == pytest.approx(14.85)
    parse_scenario({**document, "map": "test_track"}, base_dir=tmp_path)  # a valid scenario (no negative times)
