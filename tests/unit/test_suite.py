"""The scenario suite's report: its JSON shape and provenance, unique scenario names, error entries, the
markdown table, ``hplan suite compare`` and the wall-clock fields (the drives in parallel:
tests/closed_loop/test_suite_parallel.py)."""

from __future__ import annotations

import json
import re
import socket
import subprocess

import pytest

from behavior_planner_node.model_file import file_sha256
from hplan_cli.main import main
from planning_common.provenance import REPOSITORY
from planning_sim.scenario import shipped_scenario_path
from planning_sim.report import write_report
from planning_sim.stacks import PLANNER_NODE, STACKS, NodeLaunch, Stack, stack, with_node_parameters
from planning_sim.suite import (WALL_CLOCK_FIELDS, compare_reports, load_suite_scenarios, markdown_table,
                                progress_ratio, provenance, run_suite, scenario_score, without_wall_clock)

#: A stack whose drive fails inside its worker: its node's module does not exist.
BROKEN = Stack("broken", "a node whose module does not exist", (NodeLaunch("no_such_package.node", "safety_fallback"),))


def _scenario_copy(folder, name: str, seed: int):
    """The shipped stopped_vehicle as a file of its own, named ``name``, with ``seed``."""
    text = shipped_scenario_path("stopped_vehicle").read_text()
    text = text.replace("name: stopped_vehicle", f"name: {name}").replace("seed: 0", f"seed: {seed}")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.yaml").write_text(text)
    return folder / "scenario.yaml"


def test_the_report_has_a_run_per_stack_in_order_and_names_no_host(tmp_path, monkeypatch):
    monkeypatch.setenv("HPLAN_DATA_DIR", str(tmp_path / "nowhere"))  # the real scene is skipped: nothing drives
    report = run_suite([stack("fallback"), stack("hybrid")], scenarios=["karlsruhe_roundabout"], engine="inprocess")
    assert set(report) == {"runs", "provenance"}
    assert [run["stack"] for run in report["runs"]] == ["fallback", "hybrid"]
    for run in report["runs"]:
        assert set(run) == {"stack", "engine", "results", "skipped", "errors", "stopping_error", "score"}
        assert run["engine"] == "inprocess" and run["results"] == [] and run["errors"] == [] and run["score"] is None
        assert [entry["scenario"] for entry in run["skipped"]] == ["karlsruhe_roundabout"]
    assert socket.gethostname() not in json.dumps(report, allow_nan=False)
    assert str(REPOSITORY) not in json.dumps(report["provenance"])  # paths relative to the checkout


def test_the_provenance_names_commit_model_parameter_files_and_seeds(tmp_path):
    from behavior_planner_node.core import SHIPPED_MODEL

    scenarios, skipped = load_suite_scenarios(["stopped_vehicle", _scenario_copy(tmp_path / "s", "seeded", 7)])
    assert skipped == []
    origin = provenance([stack("hybrid"), stack("fallback")], scenarios, engine="inprocess", workers=3, ray=None)
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=REPOSITORY).stdout.strip()
    assert origin["git"]["commit"] == commit and isinstance(origin["git"]["dirty"], bool)
    model = origin["models"]["hybrid"]
    assert set(origin["models"]) == {"hybrid"}  # the fallback stack runs no model
    assert model["file"] == str((SHIPPED_MODEL / "model.onnx").relative_to(REPOSITORY))
    assert model["backend"] == "onnxruntime"
    assert model["sha256"] == file_sha256(SHIPPED_MODEL / "model.onnx") and model["version"] and model["name"]
    files = origin["parameter_files"]
    for path in ("behavior_planner_node/config/params.yaml", "trajectory_supervision_node/config/params.yaml",
                 "safety_fallback_node/config/params.yaml", "trajectory_switch_node/config/params.yaml",
                 "ackermann_controller_node/config/params.yaml", "planning_common/config/vehicle.yaml"):
        assert files[path] == file_sha256(REPOSITORY / path)
    assert len(files) == 6  # the planner names no encoder file: it encodes as its model records (hashed)
    encoder_file = "planning_common/config/scene_encoder_route_stops.yaml"
    named_stack = with_node_parameters(stack("hybrid"), PLANNER_NODE,
                                       (("scene_encoder", str(REPOSITORY / encoder_file)),), "the test names one")
    named = provenance([named_stack], scenarios, engine="inprocess", workers=1, ray=None)["parameter_files"]
    assert named[encoder_file] == file_sha256(REPOSITORY / encoder_file) and len(named) == 7
    assert origin["scenarios"]["stopped_vehicle"]["seed"] == 0 and origin["scenarios"]["seeded"]["seed"] == 7
    assert origin["scenarios"]["seeded"]["sha256"] == file_sha256(tmp_path / "s" / "scenario.yaml")
    assert (origin["engine"], origin["workers"], origin["distribution"]) == ("inprocess", 3, "process pool")
    assert provenance([stack("fallback")], scenarios, engine="ros", workers=2, ray="10.1.2.3:6379")[
        "distribution"] == "ray-cluster"  # the cluster's address is not recorded


def test_a_model_that_cannot_be_opened_is_recorded_with_the_reason(tmp_path):
    from planning_sim.stacks import with_model

    origin = provenance([with_model(stack("hybrid"), tmp_path / "absent")], [], engine="ros", workers=1, ray=None)
    assert origin["models"]["hybrid"]["error"] == f"model file {tmp_path / 'absent'} does not exist"


def test_two_scenarios_of_one_name_are_refused_naming_both_files(tmp_path, capsys):
    first, second = _scenario_copy(tmp_path / "a", "twin", 0), _scenario_copy(tmp_path / "b", "twin", 1)
    with pytest.raises(ValueError, match=f"two scenarios are named 'twin': {first} and {second}"):
        run_suite([stack("fallback")], scenarios=[first, second], engine="inprocess")
    copy = _scenario_copy(tmp_path / "c", "stopped_vehicle", 0)  # a file named as a shipped scenario
    with pytest.raises(ValueError, match=f"{shipped_scenario_path('stopped_vehicle')} and {copy}"):
        run_suite([stack("fallback")], scenarios=["stopped_vehicle", copy], engine="inprocess")
    assert main(["suite", "--stack", "fallback", "--engine", "inprocess", "--scenarios", str(tmp_path / "a"),
                 "--scenarios", str(tmp_path / "b"), "--json", str(tmp_path / "x.json")]) == 2
    assert f"{first} and {second}" in capsys.readouterr().err and not (tmp_path / "x.json").exists()


def test_a_stack_given_twice_is_refused():
    with pytest.raises(ValueError, match="fallback given more than once"):
        run_suite([stack("fallback"), stack("fallback")], scenarios=["stopped_vehicle"])


def test_a_drive_that_raises_is_an_error_entry_and_the_command_fails_after_writing_the_json(tmp_path, monkeypatch,
                                                                                           capsys):
    [run] = run_suite([BROKEN], scenarios=["stopped_vehicle"], engine="inprocess")["runs"]
    assert run["results"] == [] and run["errors"] == [
        {"stack": "broken", "scenario": "stopped_vehicle",
         "error": "ModuleNotFoundError: No module named 'no_such_package'"}]
    monkeypatch.setitem(STACKS, "broken", BROKEN)
    path = tmp_path / "out" / "suite.json"
    assert main(["suite", "--stack", "broken", "--engine", "inprocess", "--scenario", "stopped_vehicle",
                 "--workers", "1", "--json", str(path)]) == 1
    assert "1 drive(s) failed to run" in capsys.readouterr().err
    assert json.loads(path.read_text())["runs"][0]["errors"][0]["scenario"] == "stopped_vehicle"


def test_the_command_writes_json_tables_and_report_and_can_leave_the_reference_drives_out(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["suite", "--stack", "fallback", "--engine", "inprocess", "--scenario", "stopped_vehicle",
                 "--workers", "1", "--no-reference", "--json", str(out / "s.json"), "--markdown", str(out / "s.md"),
                 "--report", str(out / "report")]) == 0
    [row] = json.loads((out / "s.json").read_text())["runs"][0]["results"]
    assert row["reference"] is None and row["progress_ratio"] is None and row["success"]
    assert row["score"] == pytest.approx(13 / 18)  # everything but progress, which has no reference
    assert "| stopped_vehicle | yes |" in (out / "s.md").read_text()
    assert (out / "report" / "index.html").read_text().count("<img ") == 1
    printed = capsys.readouterr().out
    assert f"report: {out / 'report' / 'index.html'}" in printed and "score 0.722" in printed


def _row(scenario: str, **changes) -> dict:
    row = {"scenario": scenario, "success": True, "collisions": 0, "at_fault_collisions": 0,
           "not_at_fault_collisions": 0, "min_ttc_s": 2.5, "red_light_violations": 0, "progress_m": 100.0,
           "time_to_goal_s": 20.0, "max_abs_long_accel": 1.5, "max_abs_lat_accel": 0.5, "max_abs_jerk": 2.0,
           "fallback_share": 0.25, "failures": [], "missed_deadlines": 0, "node_deaths": {}, "wall_time_s": 9.0,
           "right_of_way_violations": 0, "speed_limit_exceedance_s": 0.0, "lane_departure_s": 0.0,
           "progress_ratio": 1.0, "comfortable": True, "score": 1.0,
           "summary": {"wall_time_s": 9.0, "wall_breakdown_s": {"answers": 5.0}, "sim_time": 20.0,
                       "metrics": {"duration": 20.0}}}
    return {**row, **changes}


def _report(*runs: tuple[str, list[dict]]) -> dict:
    return {"runs": [{"stack": name, "engine": "inprocess", "results": rows, "skipped": [], "errors": [],
                      "stopping_error": {}} for name, rows in runs], "provenance": {}}


def test_compare_names_what_changed_per_stack_and_scenario_and_what_only_one_has():
    before = _report(("fallback", [_row("a"), _row("b"), _row("c"), _row("gone")]), ("old", [_row("a")]))
    after = _report(("fallback", [_row("a", success=False, time_to_goal_s=None, red_light_violations=1),
                                  _row("b", min_ttc_s=2.52, max_abs_jerk=3.0, progress_m=100.001),
                                  _row("c", wall_time_s=50.0, summary={"wall_time_s": 1.0, "sim_time": 20.0}),
                                  _row("new")]),
                    ("fresh", []))
    lines = compare_reports(before, after, "A.json", "B.json")
    assert lines == [
        "stacks only in A.json: old",
        "stacks only in B.json: fresh",
        "stack fallback:",
        "  a: success True -> False; red_light_violations 0 -> 1; time_to_goal_s 20.000 s -> -",
        # min TTC moved by 0.8 %: not shown
        "  b: progress_m 100.000 m -> 100.001 m; max_abs_jerk 2.000 -> 3.000 (+50.0%)",
        "  unchanged: c",  # its wall time changed only
        "  only in A.json: gone",
        "  only in B.json: new",
    ]


def test_hplan_suite_compare_prints_the_changes_and_exits_0(tmp_path, capsys):
    (tmp_path / "a.json").write_text(json.dumps(_report(("fallback", [_row("a")]))))
    (tmp_path / "b.json").write_text(json.dumps(_report(("fallback", [_row("a", collisions=1)]))))
    assert main(["suite", "compare", str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 0
    assert capsys.readouterr().out.splitlines() == ["stack fallback:", "  a: collisions 0 -> 1"]
    (tmp_path / "old.json").write_text(json.dumps({"stack": "fallback", "results": []}))  # before the runs format
    assert main(["suite", "compare", str(tmp_path / "old.json"), str(tmp_path / "b.json")]) == 2
    assert "no suite report" in capsys.readouterr().err


def test_the_wall_clock_fields_are_stripped_at_any_depth_and_nothing_else():
    row = _row("a", nested=[{"wall_breakdown_s": {}, "kept": 1}])
    stripped = without_wall_clock(row)
    assert not {"wall_time_s", "wall_breakdown_s"} - set(WALL_CLOCK_FIELDS)
    assert "wall_time_s" not in stripped and stripped["summary"] == {"sim_time": 20.0, "metrics": {"duration": 20.0}}
    assert stripped["nested"] == [{"kept": 1}]
    assert {key: value for key, value in row.items() if key not in ("wall_time_s", "summary", "nested")} == {
        key: value for key, value in stripped.items() if key not in ("summary", "nested")}
    assert row["summary"]["wall_time_s"] == 9.0  # the row itself is left as it was


def test_the_markdown_table_has_a_row_per_scenario_and_lists_errors():
    run = _report(("fallback", [_row("a"), _row("b", success=False, collisions=2, at_fault_collisions=1,
                                                 time_to_goal_s=None)]))["runs"][0]
    run["errors"] = [{"stack": "fallback", "scenario": "c", "error": "RuntimeError: boom"}]
    lines = markdown_table(run).splitlines()
    assert lines[0] == "### fallback (engine inprocess, score -)"
    header, rule, first, second = lines[2:6]
    cells = [len(re.split(r"(?<!\\)\|", line)) for line in (header, rule, first, second)]  # "\|": a pipe in a cell
    assert len(set(cells)) == 1 and cells[0] == 13
    assert first == "| a | yes | 0 (0) | 0 / 0 | 2.50 | 100.0 (1.00) | 20.00 | 0.0 / 0.0 | 0.25 | 1.50 / 0.50 / 2.00 | 1.00 |"
    assert second == ("| b | **no** | 2 (1) | 0 / 0 | 2.50 | 100.0 (1.00) | - | 0.0 / 0.0 | 0.25 | 1.50 / 0.50 / 2.00 "
                      "| 1.00 |")
    assert lines[6] == "- c: **error** RuntimeError: boom"


@pytest.mark.parametrize("changes, expected", [
    ({}, 1.0),
    ({"at_fault_collisions": 1}, 0.0), ({"red_light_violations": 1}, 0.0), ({"right_of_way_violations": 2}, 0.0),
    ({"progress_ratio": 0.5}, (5 * 0.5 + 13) / 18),  # weights: progress 5, TTC 5, speed limit 4, comfort 2, lanes 2
    ({"progress_ratio": None}, 13 / 18),  # no reference: no progress credit
    ({"min_ttc_s": 0.9}, 13 / 18), ({"min_ttc_s": None}, 1.0),  # below nuPlan's 0.95 s; never a TTC
    ({"speed_limit_exceedance_s": 5.0}, (18 - 4 * 0.25) / 18),  # above the limit a quarter of the 20 s run
    ({"comfortable": False}, 16 / 18), ({"lane_departure_s": 40.0}, 16 / 18),  # the share is capped at 1
])
def test_the_score_gates_on_safety_and_weighs_progress_ttc_speed_comfort_and_lane_keeping(changes, expected):
    assert scenario_score(_row("a", **changes)) == pytest.approx(expected)


@pytest.mark.parametrize("progress, reference, ratio", [
    (50.0, {"progress_m": 100.0}, 0.5), (150.0, {"progress_m": 100.0}, 1.0), (-3.0, {"progress_m": 100.0}, 0.0),
    (2.0, {"progress_m": 0.2}, 1.0),  # the reference stood still: any progress is full
    (50.0, None, None), (50.0, {"progress_m": None}, None),
])
def test_the_progress_ratio_is_capped_and_needs_a_reference(progress, reference, ratio):
    assert progress_ratio(progress, reference) == ratio


def test_each_scenario_has_a_reference_drive_the_expert_here_the_logged_ego_for_an_imported_log(tmp_path):
    imported = _scenario_copy(tmp_path / "log", "imported", 0)
    imported.write_text(imported.read_text().replace("duration:", "reference_progress: 80.0\nduration:", 1))
    report = run_suite([stack("fallback")], scenarios=["stopped_vehicle", imported], engine="inprocess")
    [run] = report["runs"]
    shipped, logged = run["results"]
    assert shipped["reference"]["source"] == "expert" and shipped["reference"]["time_to_goal_s"] is not None
    assert shipped["reference"]["progress_m"] == pytest.approx(shipped["progress_m"], abs=1.0)  # both reach the goal
    assert logged["reference"] == {"source": "logged ego", "progress_m": 80.0, "time_to_goal_s": None}
    assert logged["progress_ratio"] == pytest.approx(min(1.0, logged["progress_m"] / 80.0))
    assert run["score"] == pytest.approx((shipped["score"] + logged["score"]) / 2) and 0.0 < run["score"] <= 1.0
    # The HTML report: the table, and one figure per scenario with the drive on its map.
    page = write_report(report, tmp_path / "report").read_text()
    assert page.count("<img ") == 2 and page.count("<tr>") == 3  # the heading row and two scenarios
    assert "stopped_vehicle" in page and "imported" in page and "map not drawn" not in page
    assert len(shipped["summary"]["ego_track"]["t"]) == pytest.approx(shipped["summary"]["sim_time"] / 0.2, abs=1)
    bare = run_suite([stack("fallback")], scenarios=["stopped_vehicle"], engine="inprocess", reference=False)
    assert bare["runs"][0]["results"][0]["reference"] is None and bare["runs"][0]["results"][0]["progress_ratio"] is None


def test_a_report_whose_scenario_file_is_gone_is_drawn_without_the_map_and_says_why(tmp_path):
    row = _row("vanished", summary={"ego_track": {"t": [0.0, 0.2], "x": [0.0, 1.0], "y": [0.0, 0.0],
                                                  "velocity": [5.0, 5.0], "acceleration": [0.0, 0.0]}})
    report = _report(("fallback", [row]))
    report["provenance"] = {"scenarios": {"vanished": {"file": str(tmp_path / "gone.yaml")}}}
    page = write_report(report, tmp_path / "r").read_text()
    assert page.count("<img ") == 1 and "map not drawn: ScenarioError" in page


def test_the_report_table_shows_a_failed_scenario_in_bold():
    from planning_sim.report import html_table

    table = html_table(_report(("fallback", [_row("a"), _row("b", success=False)]))["runs"][0])
    assert table.count("<td>yes</td>") == 1 and table.count("<td><b>no</b></td>") == 1


def test_ray_without_the_package_is_refused_saying_how_to_install_it(monkeypatch, tmp_path, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # what an environment without ray gives: ImportError
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")  # set by the refusal too: restored after the test
    assert main(["suite", "--stack", "fallback", "--engine", "inprocess", "--scenario", "stopped_vehicle",
                 "--ray", "local", "--json", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "--ray needs the ray package: .venv/bin/pip install -r requirements.lock" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "x.json").exists()
