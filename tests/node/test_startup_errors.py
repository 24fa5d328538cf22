"""Every node of the stack refuses a bad start the same way: one line ``<node>: cannot start:
<reason>`` naming what is wrong, exit status 2 (``planning_common.ros.runner.STARTUP_FAILED``),
no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from planning_common.ros.runner import STARTUP_FAILED

PROJECT_ROOT = Path(__file__).resolve().parents[2]

#: module, node name, the extra parameters it needs to get as far as reading its parameter file.
NODES = [
    ("behavior_planner_node.node", "behavior_planner", ["map:=test_track"]),
    ("safety_fallback_node.node", "safety_fallback", ["map:=test_track"]),
    ("trajectory_supervision_node.node", "trajectory_supervision", ["map:=test_track"]),
    ("trajectory_switch_node.node", "trajectory_switch", ["map:=test_track"]),
    ("ackermann_controller_node.node", "ackermann_controller", ["can_interface:=virtual"]),
]


def _start(module: str, parameters: list[str]) -> subprocess.CompletedProcess:
    arguments = [argument for parameter in parameters for argument in ("-p", parameter)]
    return subprocess.run([sys.executable, "-m", module, "--ros-args", *arguments], cwd=PROJECT_ROOT,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("module, name, needs", NODES, ids=[n[1] for n in NODES])
def test_a_missing_parameter_file_is_one_line_and_exit_status_2(module, name, needs, tmp_path):
    missing = tmp_path / "no_such_params.yaml"
    result = _start(module, [*needs, f"params_file:={missing}"])
    assert result.returncode == STARTUP_FAILED, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines and lines[-1].startswith(f"{name}: cannot start: ") and str(missing) in lines[-1], result.stderr
    assert "Traceback" not in result.stderr


def test_an_unknown_map_is_refused_in_the_same_format():
    result = _start("safety_fallback_node.node", ["map:=no_such_map"])
    assert result.returncode == STARTUP_FAILED and "Traceback" not in result.stderr
    assert "safety_fallback: cannot start: " in result.stderr and "no_such_map" in result.stderr


def test_the_planner_names_a_missing_or_incompatible_model_file(tmp_path):
    import dataclasses

    from planning_common.scene_encoder import DEFAULT_CONFIG, load_encoder_params
    from tests.fixtures.planner_models.make_models import model_folder

    ROUTE_STOPS = DEFAULT_CONFIG.with_name("scene_encoder_route_stops.yaml")

    missing = tmp_path / "no_such_model"
    other = model_folder(tmp_path / "other", encoder=dataclasses.replace(load_encoder_params(), history_steps=3))
    route_stops = model_folder(tmp_path / "route_stops", encoder=load_encoder_params(ROUTE_STOPS))
    no_encoder = tmp_path / "no_such_encoder.yaml"
    shipped_encoder = f"scene_encoder:={DEFAULT_CONFIG}"  # a deployment that expects the shipped encoder
    for extra, says in ((["model:=" + str(missing)], f"model: model file {missing} does not exist"),
                        (["model:=" + str(other), shipped_encoder],
                         "trained with another scene-encoder configuration: history_steps 3 (model) vs 5"),
                        # a light-rule model where the shipped encoder is expected, and an encoder file
                        # that is not there
                        (["model:=" + str(route_stops), shipped_encoder],
                         "trained with another scene-encoder configuration: route_rules True (model) vs False"),
                        (["model:=" + str(route_stops), f"scene_encoder:={no_encoder}"],
                         f"scene_encoder: parameter file {no_encoder} does not exist")):
        result = _start("behavior_planner_node.node", ["map:=test_track", *extra])
        assert result.returncode == STARTUP_FAILED and "Traceback" not in result.stderr, result.stderr
        last = [line for line in result.stderr.splitlines() if line.strip()][-1]
        assert last.startswith("behavior_planner: cannot start: ") and says in last, result.stderr


def test_the_switch_refuses_to_drive_without_supervision_status_outside_the_simulator():
    result = _start("trajectory_switch_node.node", ["map:=test_track", "switch.require_supervision_status:=false"])
    assert result.returncode == STARTUP_FAILED and "Traceback" not in result.stderr, result.stderr
    assert "trajectory_switch: cannot start: switch.require_supervision_status: false is for simulation only" \
        in result.stderr
