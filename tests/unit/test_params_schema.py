"""Every node's shipped JSON schema: generated from its dataclasses, fresh, validating the shipped
params.yaml, and refusing the same corpus of bad files that the node's own loader refuses."""

from __future__ import annotations

import copy
import json

import pytest
import yaml

from hplan_cli.params_commands import NODE_PARAMETER_FILES, loader_error, schema_errors

NODES = sorted(NODE_PARAMETER_FILES)


def shipped(node: str) -> dict:
    return yaml.safe_load(NODE_PARAMETER_FILES[node].params_file.read_text())


def schema(node: str) -> dict:
    return json.loads(NODE_PARAMETER_FILES[node].schema_file.read_text())


def first_number(section: dict, path=()):
    """The dotted path of the first float leaf with a range in the shipped file (depth first)."""
    for key, value in section.items():
        if isinstance(value, dict):
            found = first_number(value, path + (key,))
            if found:
                return found
        elif isinstance(value, float):
            return path + (key,)
    return None


def edited(document: dict, path: tuple, value) -> dict:
    changed = copy.deepcopy(document)
    level = changed["/**"]["ros__parameters"]
    for key in path[:-1]:
        level = level[key]
    if value is _DELETE:
        del level[path[-1]]
    else:
        level[path[-1]] = value
    return changed


_DELETE = object()


def bad_corpus(node: str) -> dict[str, dict]:
    """One bad file per class of fault, built from the node's shipped file."""
    document = shipped(node)
    number = first_number(document["/**"]["ros__parameters"])
    return {
        "unknown key": edited(document, number[:-1] + ("no_such_parameter",), 1.0),
        "wrong type (string for a number)": edited(document, number, "fast"),
        "wrong type (flag for a number)": edited(document, number, True),
        "wrong type (list for a number)": edited(document, number, [1.0]),
        "missing section": edited(document, number[:1], "none"),
        "out of range": edited(document, number, 1e12),
        "NaN": edited(document, number, float("nan")),
        "infinity": edited(document, number, float("inf")),
        "no ros__parameters": {"/**": {"parameters": {}}},
    }


@pytest.mark.parametrize("node", NODES)
def test_the_shipped_schema_is_what_the_generator_writes(node):
    entry = NODE_PARAMETER_FILES[node]
    assert entry.schema_file.read_text() == entry.render_schema(), \
        f"{entry.schema_file} is stale: regenerate with `hplan params schema`"


@pytest.mark.parametrize("node", NODES)
def test_the_shipped_params_file_validates_against_the_schema_and_loads(node):
    assert schema_errors(shipped(node), schema(node)) == []
    assert loader_error(NODE_PARAMETER_FILES[node], shipped(node)) == ""


@pytest.mark.parametrize("node", NODES)
@pytest.mark.parametrize("fault", list(bad_corpus("safety_fallback")))
def test_schema_and_loader_refuse_the_same_bad_files(node, fault):
    document = bad_corpus(node)[fault]
    assert schema_errors(document, schema(node)), f"the schema accepts a file with {fault}"
    assert loader_error(NODE_PARAMETER_FILES[node], document), f"the loader accepts a file with {fault}"


def test_the_schema_carries_unit_range_and_description():
    supervision = schema("trajectory_supervision")["properties"]["/**"]["properties"]["ros__parameters"]
    horizon = supervision["properties"]["trajectory_supervision"]["properties"]["horizon"]
    assert horizon["type"] == "number" and horizon["minimum"] == 0.5 and horizon["maximum"] == 15.0
    assert horizon["description"].endswith("[s]")
