"""The container images' description (docker/images.yaml), the Dockerfile and the compose file agree with
the stack, and each node image holds what its node loads -- checked without Docker, on every `make test`.
(The images themselves are built and run by `make images-test`: tests/containers.)"""

from __future__ import annotations

import importlib.metadata as metadata
import json
import re
import subprocess
import sys

import pytest
import yaml
from packaging.requirements import Requirement

from planning_deploy.images import COMPOSE_FILE, DOCKERFILE, ROOT, ImageError, load_spec, run
from planning_sim.stacks import STACKS

SPEC = load_spec()
COMPOSE = yaml.safe_load(COMPOSE_FILE.read_text())
HYBRID = {node.name: node for node in STACKS["hybrid"].nodes}
NODE_IMAGES = {name: image for name, image in SPEC.images.items()
               if image.node is not None and not name.endswith("-torch")}
PROJECT_PACKAGES = ("planning_common", "planning_sim", "hplan_cli", "planning_learning", "planning_bench",
                    "planning_deploy", *(node.module.split(".")[0] for node in HYBRID.values()))

#: Builds a node of the hybrid stack as its process does, runs each of its timers' callbacks once,
#: and prints the distributions and project packages that were loaded.
LOADED_SCRIPT = """
import importlib, json, sys
import importlib.metadata as md
import rclpy
name, module_name, arguments = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
rclpy.init()
module = importlib.import_module(module_name)
node = rclpy.create_node(name, cli_args=arguments, use_global_arguments=False)
adapter = module.ADAPTER(node)
for timer in list(node.timers):
    timer.callback()
if hasattr(adapter, "close"):
    adapter.close()
tops = {name.split(".")[0] for name in list(sys.modules)}
owners = md.packages_distributions()
print(json.dumps({"distributions": sorted({d for top in tops for d in owners.get(top, ())}),
                  "modules": sorted(tops)}))
"""


def _name(requirement: str) -> str:
    return re.split(r"[\\[=<>!~; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def closure(requirements: tuple[str, ...]) -> set[str]:
    """The requirements with everything they depend on, as installed here (extras followed)."""
    seen: set[str] = set()
    pending = [Requirement(r) for r in requirements]
    while pending:
        requirement = pending.pop()
        name = requirement.name.lower().replace("_", "-")
        extras = tuple(requirement.extras)
        key = name + "[" + ",".join(sorted(extras)) + "]"
        if key in seen:
            continue
        seen.add(key)
        seen.add(name)
        for raw in metadata.requires(requirement.name) or ():
            dependency = Requirement(raw)
            if dependency.marker is None or any(dependency.marker.evaluate({"extra": extra}) for extra in extras or ("",)):
                pending.append(dependency)
    return {entry for entry in seen if "[" not in entry}


def installed_dist_info() -> set[str]:
    """Distributions installed by pip (dist-info); the ROS wheels' inner .egg-info records are not."""
    return {d.metadata["Name"].lower().replace("_", "-") for d in metadata.distributions()
            if not str(getattr(d, "_path", "")).endswith(".egg-info")}


def assert_within_image(image_name: str, loaded: dict) -> None:
    """What a process loaded (``distributions``, top-level ``modules``) is all in the image."""
    image = SPEC.images[image_name]
    needed = {d.lower().replace("_", "-") for d in loaded["distributions"]} & installed_dist_info()
    needed.discard("hplan")  # the repository's packages, checked below
    provided = closure(SPEC.common_requirements + image.requirements)
    assert needed <= provided, f"{image_name} lacks {sorted(needed - provided)} (docker/images.yaml)"
    project = {module for module in loaded["modules"] if module in PROJECT_PACKAGES}
    assert project <= set(image.packages), f"{image_name} lacks packages {sorted(project - set(image.packages))}"


def test_every_node_of_the_stack_has_one_image_and_one_compose_service():
    assert {image.node for image in NODE_IMAGES.values()} == set(HYBRID)
    for name, image in NODE_IMAGES.items():
        assert image.module == HYBRID[image.node].module, name
        assert name in COMPOSE["services"], f"compose has no service for image {name}"
        assert COMPOSE["services"][name]["image"].startswith(f"hplan/{name}:")
    assert {"simulator", "recorder"} <= set(SPEC.images) and {"simulator", "recorder"} <= set(COMPOSE["services"])


def test_every_listed_package_and_requirement_exists():
    for name, image in SPEC.images.items():
        for package in image.packages:
            assert (ROOT / package / "__init__.py").is_file(), f"{name}: no package {package}"
    locked = {_name(line) for line in (ROOT / "requirements.lock").read_text().splitlines()
              if line and not line.startswith("#")}
    for requirement in SPEC.wheelhouse_requirements():
        if "==" in requirement:
            continue  # pinned where it is named (pip, whose version tools/setup_env.py pins)
        assert _name(requirement) in locked, f"{requirement} is not pinned by requirements.lock"


def test_only_the_nodes_that_import_them_carry_torch_and_casadi():
    for name, image in NODE_IMAGES.items():
        wanted = closure(SPEC.common_requirements + image.requirements)
        assert ("casadi" in wanted) == (image.node == "trajectory_supervision"), name
        assert "torch" not in wanted, name
    assert "torch" in closure(SPEC.images["behavior-planner-torch"].requirements)


@pytest.mark.parametrize("image_name", sorted(NODE_IMAGES))
def test_a_node_needs_nothing_beyond_its_images_list(image_name):
    """Start the node as in its container and compare what it loaded with what its image installs:
    a node that begins to import something new fails here, not on the car."""
    from planning_sim.scenario import load_shipped_scenario

    image = SPEC.images[image_name]
    launch = HYBRID[image.node]
    arguments = launch.ros_arguments(scenario=load_shipped_scenario("test_track_demo"), lockstep=False)
    proc = subprocess.run([sys.executable, "-c", LOADED_SCRIPT, launch.name, launch.module, json.dumps(arguments)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert_within_image(image_name, json.loads(proc.stdout.strip().splitlines()[-1]))


#: Runs an hplan command in this process and prints what it loaded, as LOADED_SCRIPT does.
COMMAND_SCRIPT = """
import json, sys
import importlib.metadata as md
from hplan_cli.main import main
status = main(json.loads(sys.argv[1]))
tops = {name.split(".")[0] for name in list(sys.modules)}
owners = md.packages_distributions()
print(json.dumps({"status": status, "distributions": sorted({d for top in tops for d in owners.get(top, ())}),
                  "modules": sorted(tops)}))
"""
#: What each command image runs, short.
COMMAND_RUNS = {
    "recorder": lambda tmp: ["record", str(tmp / "bag"), "--duration", "1", "--can-interface", "udp_multicast"],
    "simulator": lambda tmp: ["sim", "test_track_demo", "--no-lockstep", "--summary", str(tmp / "summary.json")],
}


@pytest.mark.parametrize("image_name", sorted(COMMAND_RUNS))
def test_a_command_image_needs_nothing_beyond_its_list(image_name, tmp_path):
    proc = subprocess.run([sys.executable, "-c", COMMAND_SCRIPT, json.dumps(COMMAND_RUNS[image_name](tmp_path))],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-3000:]
    loaded = json.loads(proc.stdout.strip().splitlines()[-1])
    assert loaded["status"] in (0, None), proc.stdout[-2000:]
    assert_within_image(image_name, loaded)


def test_the_dockerfile_builds_on_a_public_python_311_slim_base_by_default():
    text = DOCKERFILE.read_text()
    assert "ARG BASE_IMAGE=python:3.11-slim-bookworm" in text
    assert "ARG BUILD_BASE_IMAGE=python:3.11-slim-bookworm" in text
    assert re.search(r"^USER hplan$", text, re.MULTILINE), "the images run as a user without privileges"
    assert "HEALTHCHECK" in text and "planning_common.container\", \"health\"" in text


def test_the_compose_services_are_confined_restarted_and_rotate_their_logs():
    for name in (*NODE_IMAGES, "simulator", "recorder"):
        service = COMPOSE["services"][name]
        assert service["network_mode"] == "host", name
        assert service["ipc"] == "service:ipc", name  # one IPC namespace for Fast DDS's shared memory
        assert service["read_only"] is True, name
        assert any(entry.startswith("/var/log/hplan") for entry in service["tmpfs"]), name
        assert service["logging"]["options"]["max-size"], name
        assert service["restart"] in ("unless-stopped", "no"), name
        environment = service["environment"]
        assert environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}", name
        assert environment["ROS_DOMAIN_ID"].startswith("${ROS_DOMAIN_ID"), name
    for name in NODE_IMAGES:
        assert COMPOSE["services"][name]["restart"] == "unless-stopped"
    for name in ("simulator", "recorder"):
        assert COMPOSE["services"][name]["profiles"] == ["bench"]
    switch_volumes = COMPOSE["services"]["trajectory-switch"]["volumes"]
    assert "switch-events:/var/lib/hplan/events" in switch_volumes


def test_the_bench_lockstep_order_is_the_hybrid_stacks():
    stack = STACKS["hybrid"]
    for name, image in NODE_IMAGES.items():
        after = COMPOSE["services"][name]["environment"].get("HPLAN_LOCKSTEP_AFTER", "")
        assert tuple(n for n in after.split(",") if n) == stack.predecessors(HYBRID[image.node]), name
    command = COMPOSE["services"]["simulator"]["command"]
    waited = tuple(command[i + 1] for i, flag in enumerate(command) if flag == "--participant")
    assert waited == stack.participants


def test_a_host_tool_that_is_not_installed_is_named_with_its_package(tmp_path):
    # CI once met a machine without docker-compose: the compose call died in subprocess with a bare
    # FileNotFoundError after the images had been built.
    empty_path = {"PATH": str(tmp_path)}
    with pytest.raises(ImageError, match="docker-compose is not installed here: apt-get install docker-compose"):
        run(["docker-compose", "version"], env=empty_path, capture=True)
    with pytest.raises(ImageError, match="no-such-tool-here is not installed here$"):
        run(["no-such-tool-here"], capture=True)
    assert run([sys.executable, "-c", "print(7)"], capture=True).stdout.strip() == "7"
