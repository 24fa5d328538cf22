"""Dependencies point down: each module is imported alone in a fresh interpreter and what it
pulled into ``sys.modules`` is checked against the layering.

* ``planning_common`` (the shared base) imports no node package and no tooling (simulator,
  benchmarks, CLI); outside its ROS adapters (``planning_common.ros``, the recorder and the
  replay) it does not import rclpy either.
* A node package's core -- every module but its ``node`` adapter -- imports no rclpy, no other
  node package and no tooling. Its ``node`` module may import rclpy, but no other node package
  and no tooling.

A failure names the module and what it imported, so the offending import is one search away.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from importlib import import_module

import pytest

NODE_PACKAGES = ("behavior_planner_node", "safety_fallback_node", "trajectory_supervision_node", "trajectory_switch_node",
                 "ackermann_controller_node")
TOOLING = ("planning_sim", "planning_bench", "planning_learning", "hplan_cli")
#: planning_common modules that are ROS adapters by design (they need an rclpy node).
ROS_ADAPTERS = ("planning_common.ros", "planning_common.recording.recorder", "planning_common.recording.replay")


def _modules(package: str) -> list[str]:
    root = import_module(package)
    return [package] + [info.name for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}.")]


def _loaded_by(module: str) -> set[str]:
    """Top-level packages in sys.modules after importing ``module`` alone."""
    code = f"import json, sys, {module}; print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"importing {module} alone failed:\n{done.stderr[-2000:]}"
    return set(json.loads(done.stdout.strip().splitlines()[-1]))


def _is_adapter(module: str) -> bool:
    return any(module == a or module.startswith(a + ".") for a in ROS_ADAPTERS)


def _forbidden(module: str) -> set[str]:
    """What ``module`` must not pull in."""
    top = module.split(".")[0]
    if top == "planning_common":
        return set(NODE_PACKAGES) | set(TOOLING) | (set() if _is_adapter(module) else {"rclpy"})
    others = set(NODE_PACKAGES) - {top}
    is_adapter = module == f"{top}.node"
    return others | set(TOOLING) | (set() if is_adapter else {"rclpy"})


MODULES = [m for package in ("planning_common", *NODE_PACKAGES) for m in _modules(package)]


@pytest.fixture(scope="module")
def loaded() -> dict[str, set[str]]:
    with ThreadPoolExecutor(max_workers=4) as pool:  # each is its own process: the threads only wait
        return dict(zip(MODULES, pool.map(_loaded_by, MODULES)))


def test_the_layering_is_what_the_module_docstring_says():
    assert _forbidden("planning_common.scene") >= {"rclpy", "trajectory_supervision_node", "planning_sim"}
    assert "rclpy" not in _forbidden("planning_common.ros.conversions")
    assert "rclpy" in _forbidden("trajectory_switch_node.events")
    assert "rclpy" not in _forbidden("trajectory_switch_node.node")
    assert "safety_fallback_node" in _forbidden("trajectory_supervision_node.core")
    assert {"planning_common.planning", "safety_fallback_node.core", "trajectory_switch_node.node",
            "behavior_planner_node.network", "behavior_planner_node.model_file"} <= set(MODULES)


def test_no_module_imports_against_the_layering(loaded):
    broken = {module: sorted(_forbidden(module) & packages) for module, packages in loaded.items()
              if _forbidden(module) & packages}
    assert not broken, "imports against the layering (module: what it pulled in): " + json.dumps(broken, indent=1)


def test_the_planner_node_runs_onnx_runtime_without_torch(tmp_path):
    """A planner image may carry no torch: the node and its onnxruntime backend must not import it."""
    from tests.fixtures.planner_models.make_models import model_folder

    model = model_folder(tmp_path / "model")
    code = ("import json, sys; import behavior_planner_node.node; "
            "from behavior_planner_node.inference import open_backend; "
            "from planning_common.scene_encoder import load_encoder_params; "
            f"open_backend({str(model)!r}, 'onnxruntime', load_encoder_params()); "
            "print(json.dumps('torch' in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) is False
