"""``hplan replay-stack``: a recorded drive fed through a stack in lock-step (planning_sim.replay_stack).

A drive recorded by the simulator, replayed open loop through a fresh stack, must repeat the stack's
switch decisions cycle by cycle (the issue asks at least 95 %; lock-step gives all of them), and the
new recording holds the replayed inputs beside the stack's outputs. A bag that cannot be replayed is
an error naming the file before any node is started (the fault matrix's corrupt-bag row)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from planning_common.interfaces import T
from planning_common.recording import BagReader, deserialize, write_bag
from planning_sim import replay_stack as replay_module
from planning_sim.run import run_scenario
from planning_sim.scenario import load_shipped_scenario
from planning_sim.stacks import stack


@pytest.fixture(scope="module")
def recorded_drive(tmp_path_factory) -> Path:
    """The fallback stack's drive of stopped_vehicle, recorded by the simulator (in process)."""
    out = tmp_path_factory.mktemp("drive")
    summary = run_scenario(load_shipped_scenario("stopped_vehicle"), stack=stack("fallback"), record=out / "bag",
                           engine="inprocess")
    assert summary["success"]
    return Path(summary["recording"])


def _topics(bag: Path) -> dict[str, int]:
    with BagReader(bag) as reader:
        return {name: topic.message_count for name, topic in reader.topics.items()}


@pytest.mark.parametrize("engine", ["inprocess", pytest.param("ros", marks=pytest.mark.long)])
def test_a_replayed_drive_repeats_every_switch_decision_and_records_inputs_beside_outputs(
        recorded_drive, engine, tmp_path, report_figure):
    report = replay_module.replay_stack(recorded_drive, "fallback", tmp_path / "replay", engine=engine)
    result = json.loads((tmp_path / "replay" / "report.json").read_text())
    report_figure(f"replay-stack fallback ({engine}), stopped_vehicle: {result['compared']} of "
                  f"{result['recorded_decisions']} decisions compared, agreement {report.agreement}")
    assert result["recorded_decisions"] >= 90 and result["compared"] == result["recorded_decisions"]
    assert report.agreement == 1.0 and result["agreement"] == 1.0
    assert report.summary["node_deaths"] == {} and report.summary["missed_deadlines"] == []
    # Each replayed cycle in the report, with the recorded and the replayed source.
    assert {cycle["recorded"] for cycle in result["cycles"]} == {"FALLBACK"}
    topics = _topics(Path(report.summary["recording"]))
    original = _topics(recorded_drive)
    for name in (T.EGO_STATE.value, T.OBJECTS.value, T.SWITCH_DECISION.value, T.ACTUATOR_COMMAND.value):
        assert topics.get(name, 0) >= 0.95 * original[name], (name, topics.get(name), original[name])
    # Cycle times of every node, for the latencies.
    assert set(report.summary["node_cycle_ms"]) >= {"safety_fallback", "trajectory_switch"}


def test_the_replayed_ego_moves_as_recorded(recorded_drive):
    inputs = replay_module.read_recording(recorded_drive)
    world = replay_module.ReplayWorld(inputs)
    first = world.ego_state()
    for _ in range(50):
        world.apply_command(-3.0, 0.0)  # whatever is commanded: open loop
        world.step()
    assert world.ego_state() == inputs.egos[50]
    assert world.ego_state().pose.x != first.pose.x
    assert len(world.commands) == 50


def test_a_corrupt_bag_is_an_error_naming_the_file_and_nothing_is_started(recorded_drive, tmp_path, monkeypatch):
    """The fault matrix's row: a corrupt bag given to replay-stack."""
    mcap = next(recorded_drive.glob("*.mcap"))
    damaged = tmp_path / "damaged.mcap"
    data = bytearray(mcap.read_bytes())
    damaged.write_bytes(bytes(data[: len(data) // 2]))  # cut in the middle, as a crashed recorder leaves it

    started = []
    monkeypatch.setattr("planning_sim.run.run_scenario", lambda *a, **k: started.append(a))
    with pytest.raises(replay_module.ReplayError, match=str(damaged)):
        replay_module.replay_stack(damaged, "hybrid", tmp_path / "out")
    assert started == [] and not (tmp_path / "out").exists()

    from hplan_cli.main import cli

    result = CliRunner().invoke(cli, ["replay-stack", str(damaged), "--stack", "fallback", "--out",
                                      str(tmp_path / "cli")])
    assert result.exit_code == 1 and str(damaged) in result.output, result.output
    assert started == []


def test_a_bag_without_a_drive_or_a_map_is_refused_with_the_reason(recorded_drive, tmp_path):
    empty = write_bag(tmp_path / "empty", [], custom_data={"hplan.map": "test_track"})
    with pytest.raises(replay_module.ReplayError, match="0 usable ego states"):
        replay_module.read_recording(empty)
    # The same drive without the note naming its map: the ids of its route would mean nothing.
    with BagReader(recorded_drive) as reader:
        records = [(m.topic, None, m.log_time_ns, deserialize(m))
                   for m in reader.messages([T.EGO_STATE.value, T.ROUTE.value])]
    unnamed = write_bag(tmp_path / "unnamed", records)
    with pytest.raises(replay_module.ReplayError, match=f"{unnamed}.*names no map"):
        replay_module.read_recording(unnamed)
    assert replay_module.read_recording(recorded_drive).map.name == "urban"


@pytest.mark.long
def test_a_real_drive_written_by_data_to_bag_replays_through_the_stack(shared_data, tmp_path):
    """A nuScenes scene: imported (``hplan data import``), written as an environment-model bag (``hplan data
    to-bag``), replayed through the fallback stack in process. Such a log has no switch decisions of its own:
    the replay's are reported, and every node cycled through the drive."""
    import shutil

    from planning_learning.real_import import import_all
    from planning_learning.to_bag import write_env_bag

    scene = sorted((shared_data / "real" / "nuscenes_mini").glob("*.pkl"))[0]
    (tmp_path / "src" / "nuscenes_mini").mkdir(parents=True)
    shutil.copy(scene, tmp_path / "src" / "nuscenes_mini" / scene.name)
    imported = import_all(tmp_path / "src", tmp_path / "imported", echo=lambda _: None)
    assert imported["imported"] == 1, imported
    log_folder = next(p.parent for p in (tmp_path / "imported").rglob("scenario.yaml"))
    bag = write_env_bag(log_folder, tmp_path / "bag")
    report = replay_module.replay_stack(bag, "fallback", tmp_path / "replay", engine="inprocess")
    result = report.as_dict()
    assert result["recorded_decisions"] == 0 and report.agreement is None
    assert sum(result["replayed_sources"].values()) >= 0.9 * report.summary["sim_time"] * 10  # a decision per cycle
    assert report.summary["node_deaths"] == {} and report.summary["missed_deadlines"] == []
