"""``hplan params``: the JSON schema of every node's parameter file, generated from its dataclasses.

Each node package ships ``config/params.schema.json`` beside its ``params.yaml`` (as Autoware does),
so an editor or a CI job can check a vehicle team's parameter file before any node starts. The schema
is generated from the same frozen dataclasses the node loads (``planning_common.params.json_schema``);
``hplan params schema`` rewrites the shipped files and ``--check`` fails when one is stale.
``hplan params check FILE --node NAME`` validates a file against the schema and with the node's own
loader, and prints what each refuses.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import import_module, resources
from pathlib import Path
from typing import Any

import click
import yaml

from planning_common.params import ParameterError, json_schema, load_parameters


@dataclass(frozen=True)
class NodeParameterFile:
    node: str  # the ROS node name
    package: str  # the node's Python package, whose config/ holds params.yaml and the schema
    file_class: str  # "module:Class" of the dataclass the whole file loads into

    def load_class(self) -> type:
        module, name = self.file_class.split(":")
        return getattr(import_module(module), name)

    @property
    def config_dir(self) -> Path:
        return Path(str(resources.files(self.package) / "config"))

    @property
    def params_file(self) -> Path:
        return self.config_dir / "params.yaml"

    @property
    def schema_file(self) -> Path:
        return self.config_dir / "params.schema.json"

    def render_schema(self) -> str:
        schema = json_schema(self.load_class(), f"{self.node} parameters ({self.package}/config/params.yaml)")
        return json.dumps(schema, indent=2) + "\n"


NODE_PARAMETER_FILES = {f.node: f for f in (
    NodeParameterFile("behavior_planner", "behavior_planner_node", "behavior_planner_node.core:BehaviorPlannerParamsFile"),
    NodeParameterFile("safety_fallback", "safety_fallback_node", "safety_fallback_node.core:FallbackParamsFile"),
    NodeParameterFile("trajectory_supervision", "trajectory_supervision_node",
                      "trajectory_supervision_node.params:SupervisionParamsFile"),
    NodeParameterFile("trajectory_switch", "trajectory_switch_node", "trajectory_switch_node:NodeParameters"),
    NodeParameterFile("ackermann_controller", "ackermann_controller_node",
                      "ackermann_controller_node.core:ControllerFile"),
)}


def schema_errors(document: Any, schema: dict) -> list[str]:
    """What the schema refuses in a loaded YAML document, one line each; [] when it validates.

    The document is first converted to strict JSON, which has no NaN or infinity: such a value is
    refused there, with its path, as a JSON validator would see it."""
    import jsonschema

    non_finite = list(_non_finite_paths(document, ""))
    if non_finite:
        return [f"{path}: {value!r} is not a JSON number (non-finite)" for path, value in non_finite]
    strict = json.loads(json.dumps(document, allow_nan=False))
    validator = jsonschema.Draft202012Validator(schema)
    return [f"{'.'.join(str(p) for p in error.absolute_path) or '(top)'}: {error.message}"
            for error in sorted(validator.iter_errors(strict), key=lambda e: list(map(str, e.absolute_path)))]


def _non_finite_paths(value: Any, path: str):
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _non_finite_paths(item, f"{path}.{key}" if path else str(key))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _non_finite_paths(item, f"{path}[{index}]")
    elif isinstance(value, float) and not math.isfinite(value):
        yield path, value


def loader_error(entry: NodeParameterFile, document: Any) -> str:
    """What the node's own loader refuses in a document; "" when it loads."""
    try:
        load_parameters(entry.load_class(), document, node_name=entry.node)
    except (ParameterError, ValueError, TypeError) as error:
        return str(error)
    return ""


@click.group()
def params() -> None:
    """The nodes' parameter files: JSON schemas and checks."""


@params.command("schema")
@click.option("--check", is_flag=True, help="fail when a shipped schema differs from the generated one")
def params_schema(check: bool) -> None:
    """Write every node's config/params.schema.json from its parameter dataclasses."""
    stale = []
    for entry in NODE_PARAMETER_FILES.values():
        text = entry.render_schema()
        current = entry.schema_file.read_text() if entry.schema_file.is_file() else None
        if check:
            if current != text:
                stale.append(str(entry.schema_file))
            continue
        entry.schema_file.write_text(text)
        click.echo(str(entry.schema_file))
    if stale:
        raise click.ClickException(f"stale schema(s): {', '.join(stale)}; regenerate with `hplan params schema`")


@params.command("check")
@click.argument("path", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--node", "node_name", required=True, type=click.Choice(sorted(NODE_PARAMETER_FILES)))
def params_check(path: Path, node_name: str) -> None:
    """Validate the parameter file PATH for NODE against its schema and with its loader."""
    entry = NODE_PARAMETER_FILES[node_name]
    try:
        document = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise click.ClickException(f"{path}: not valid YAML: {error}") from None
    errors = schema_errors(document, json.loads(entry.schema_file.read_text()))
    for line in errors:
        click.echo(f"schema: {line}")
    refused = loader_error(entry, document)
    if refused:
        click.echo(f"loader: {refused}")
    if errors or refused:
        raise click.ClickException(f"{path} is not a valid {node_name} parameter file")
    click.echo(f"{path}: valid {node_name} parameters")


COMMANDS = [params]
