"""Shipping a trained model: ``models/<name>/`` with weights, ONNX export, evaluation and model card.

``publish(run, to, evaluations)`` copies a finished run's ``model.safetensors`` (unchanged: its
hash is the one the run's card names), exports ``model.onnx`` (parity-checked), and writes

* ``evaluation.json``: the evaluation reports (``hplan evaluate --json``) the card's tables come from;
* ``evaluation_subset.json``: the report on the reproducible subset (``SUBSET_SEEDS``), which the
  slow tier re-evaluates and compares within ``SUBSET_TOLERANCE``;
* ``manifest.json``: the run's training-data manifest (exact logs and index hashes);
* ``model_card.md``: the run's card (data per domain, command, config, training time, licence),
  how the data is rebuilt (the expert's seeds, the real logs' import), the evaluation tables with
  every baseline, the subset's numbers and how to reproduce them, and the known limits.

The subset: validation logs of the expert run that generated ``out/expert90`` (``EXPERT_RUN``),
regenerated bit-identically from their seeds by ``build_subset`` (``hplan data expert`` is
deterministic per seed), so anyone can rebuild it in under a minute on a fresh clone.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from typing import Callable, Mapping, Sequence

#: The expert run behind ``out/datasets/sim``: ``hplan data expert --count 90 --seed 1000 --expert-config
#: planning_sim/config/expert_v1.yaml --out out/expert90`` (the expert before corner cutting, frozen).
EXPERT_RUN = {"count": 90, "seed": 1000, "perturb_share": 0.3, "maps": ["urban", "test_track"],
              "expert_config": "planning_sim/config/expert_v1.yaml"}
#: Validation logs of that run (urban traffic, urban lead, test-track mixed): the reproducible subset.
SUBSET_SEEDS = (1005, 1050, 1078)
SUBSET_STRIDE = 0.5  # s
SUBSET_TOLERANCE = 0.01  # relative, per metric (absolute 1e-6 for metrics at zero)


def build_subset(out: str | Path, echo: Callable[[str], None] = print) -> Path:
    """Regenerate the subset's expert logs and build their dataset under ``out``; returns the dataset."""
    from planning_learning.expert_data import run_episode
    from planning_learning.samples import build_dataset
    from planning_sim.expert import EXPERT_V1_CONFIG

    out = Path(out)
    logs = out / "logs"
    for seed in SUBSET_SEEDS:
        result = run_episode(seed, str(logs), EXPERT_RUN["perturb_share"], tuple(EXPERT_RUN["maps"]),
                             str(EXPERT_V1_CONFIG))
        if result.error:
            raise RuntimeError(f"expert episode {seed} failed: {result.error}")
    dataset = out / "dataset"
    build_dataset([logs], dataset, echo=echo)
    return dataset


def evaluate_subset(model: str | Path, out: str | Path, echo: Callable[[str], None] = print) -> dict:
    from planning_learning.evaluate import evaluate

    dataset = build_subset(out, echo=echo)
    return evaluate(model, [dataset], split="val", stride=SUBSET_STRIDE, domain_depth=3, echo=echo)


def metric_differences(expected: dict, got: dict) -> list[str]:
    """Every metric of every domain and method that differs by more than ``SUBSET_TOLERANCE``."""
    problems = []
    for domain, entry in expected["domains"].items():
        other = got["domains"].get(domain)
        if other is None or other["samples"] != entry["samples"]:
            problems.append(f"{domain}: {entry['samples']} samples expected, "
                            f"{None if other is None else other['samples']} got")
            continue
        for method, metrics in entry.items():
            if not isinstance(metrics, dict):
                continue
            for name, value in metrics.items():
                new = other.get(method, {}).get(name)
                if not isinstance(value, (int, float)) or new is None:
                    continue
                if not math.isclose(value, new, rel_tol=SUBSET_TOLERANCE, abs_tol=1e-6):
                    problems.append(f"{domain} {method} {name}: {value:.6g} expected, {new:.6g} got")
    return problems


def encoder_option(weights: str | Path) -> str:
    """The ``hplan data build`` option that encodes as the model ``weights`` records (`` --encoder FILE``
    of the shipped configuration file it equals; empty for the default one)."""
    from behavior_planner_node.model_file import load_model
    from planning_common.scene_encoder import DEFAULT_CONFIG, load_encoder_params
    from planning_common.provenance import REPOSITORY

    recorded = load_model(weights).network.scene
    if recorded == load_encoder_params(DEFAULT_CONFIG):
        return ""
    for candidate in sorted(DEFAULT_CONFIG.parent.glob("scene_encoder*.yaml")):
        if load_encoder_params(candidate) == recorded:
            return f" --encoder {candidate.relative_to(REPOSITORY)}"
    raise ValueError(f"{weights}: its scene-encoder configuration is none of {DEFAULT_CONFIG.parent}'s files")


def _card(run: Path, evaluations: Mapping[str, dict], subset: dict, limits: Sequence[str], shipped: Path) -> str:
    from behavior_planner_node.model_file import file_sha256, load_model
    from planning_learning.evaluate import markdown_table

    option = encoder_option(run / "model.safetensors")
    # the dataset folders this project's configs name: scene_encoder_route_stops.yaml -> sim_rs, real_rs
    words = Path(option.split()[-1]).stem.removeprefix("scene_encoder_").split("_") if option else []
    suffix = "_" + "".join(w[0] if w.isalpha() else w.rstrip("m") for w in words) if words else ""
    lines = [(run / "model_card.md").read_text().rstrip(), ""]
    metadata = load_model(shipped).metadata
    if "network_settings" in metadata:  # the run's weights with other settings that have no weights
        settings = json.loads(metadata["network_settings"])
        changes = "; ".join(f"`{name}` {old} -> {new}" for name, (old, new) in settings["changed"].items())
        lines += ["## Shipped settings", "",
                  f"The shipped `model.safetensors` (SHA-256 `{file_sha256(shipped)}`) holds the run's weights "
                  f"(SHA-256 `{metadata['weights_sha256']}`, above) with the network settings that "
                  f"have no weights of their own from `{settings['file']}`: {changes or 'none changed'}. "
                  "Every evaluation below is of the shipped file.", ""]
    lines += ["## Rebuilding the data", "",
              f"- simulated: `hplan data expert --count {EXPERT_RUN['count']} --seed {EXPERT_RUN['seed']} "
              f"--expert-config {EXPERT_RUN['expert_config']} "
              f"--out out/expert90` (episode k is the generated scenario of seed {EXPERT_RUN['seed']} + k, "
              f"{EXPERT_RUN['perturb_share']:.0%} of them with one displacement of the ego), then "
              f"`hplan data build --from out/expert90 --out out/datasets/sim{suffix}{option}`;",
              "- real: `hplan data import ../shared/data/real --out out/real`, then "
              f"`hplan data build --from out/real --out out/datasets/real{suffix} --pseudo-ego{option}`;",
              *([f"- the scene encoder: `{option.split()[-1]}`, the configuration the model file records "
                 "(the planner node encodes with it; `hplan evaluate` encodes the frames with it)."] if option else []),
              "- the split of every log is a hash of its id (by log, never by sample); `manifest.json` lists "
              "the exact training logs and each dataset index's SHA-256.", ""]
    for title, report in evaluations.items():
        lines += [f"## Evaluation: {title}", "", markdown_table(report).rstrip(), ""]
    lines += [_subset_section(subset), LIMITS_HEADING, ""]
    lines += [f"- {limit}" for limit in limits]
    return "\n".join(lines) + "\n"


SUBSET_HEADING, LIMITS_HEADING = "## Reproducible subset", "## Known limits"


def _subset_section(subset: dict) -> str:
    from planning_learning.evaluate import markdown_table

    return "\n".join([
        SUBSET_HEADING, "",
        f"The validation logs of seeds {', '.join(map(str, SUBSET_SEEDS))}, regenerated from their seeds "
        "(`planning_learning.release.build_subset`); `hplan evaluate --model models/<name> --data "
        f"SUBSET/dataset --split val --stride {SUBSET_STRIDE} --domain-depth 3` reproduces this table within "
        f"{SUBSET_TOLERANCE:.0%} (the slow tier checks it: `tests/closed_loop/test_shipped_model.py`).", "",
        markdown_table(subset).rstrip(), ""])


def refresh_subset(folder: str | Path, scratch: str | Path, echo: Callable[[str], None] = print) -> list[str]:
    """Re-evaluate a shipped model's reproducible subset after the evaluation itself changed, and
    rewrite ``evaluation_subset.json`` and the card's subset section (the rest of the card, and
    ``evaluation.json``, stay as published). Returns what changed (``metric_differences``)."""
    folder = Path(folder)
    card = (folder / "model_card.md").read_text()
    start, end = card.find(SUBSET_HEADING), card.find(LIMITS_HEADING)
    if start < 0 or end < start:
        raise ValueError(f"{folder / 'model_card.md'}: no '{SUBSET_HEADING}' section before '{LIMITS_HEADING}'")
    before = json.loads((folder / "evaluation_subset.json").read_text())
    subset = evaluate_subset(folder, scratch, echo=echo)
    (folder / "evaluation_subset.json").write_text(json.dumps(subset, indent=1) + "\n")
    (folder / "model_card.md").write_text(card[:start] + _subset_section(subset) + "\n" + card[end:])
    return metric_differences(before, subset)


def _flat(settings: Mapping, prefix: str = "") -> dict:
    """Nested settings as one mapping of dotted names (``stop_target.hold_gap``)."""
    flat = {}
    for name, value in settings.items():
        flat |= _flat(value, f"{prefix}{name}.") if isinstance(value, Mapping) else {f"{prefix}{name}": value}
    return flat


def with_network_settings(weights: str | Path, network_file: str | Path, out: str | Path) -> str:
    """Write ``weights``' network with the settings that have no weights of their own
    (``network.weighted_settings``: the light rule's, the held history, the standstill margin) taken
    from ``network_file`` into ``out``; every other setting must be the file's already, else the
    weights would mean something else (``ValueError`` naming them). The file records where it came
    from (``weights_sha256``, ``network_settings``). Where ``weights`` is itself such a file (a
    shipped model given new settings), the record stays the run's: its weights' hash, its version,
    and every setting changed from the run's. Returns its SHA-256."""
    import dataclasses

    from behavior_planner_node.model_file import load_model, save_model
    from behavior_planner_node.network import PlannerNetwork, load_network_config, weighted_settings

    loaded = load_model(weights)
    config = load_network_config(network_file)
    ours, theirs = _flat(weighted_settings(loaded.network.config)), _flat(weighted_settings(config))
    differ = sorted(name for name in ours if ours[name] != theirs.get(name))
    if differ:
        raise ValueError(f"{network_file}: differs from {weights} in settings with weights ({', '.join(differ)})")
    before, after = _flat(dataclasses.asdict(loaded.network.config)), _flat(dataclasses.asdict(config))
    earlier = loaded.metadata.get("network_settings")
    # the run's own values, where an earlier settings file changed them
    before |= {name: old for name, (old, _) in (json.loads(earlier)["changed"] if earlier else {}).items()}
    changed = {name: [before[name], after[name]] for name in before if before[name] != after[name]}
    network = PlannerNetwork(config, loaded.network.scene)
    network.load_state_dict(loaded.network.state_dict(), strict=True)
    # sorted: the metadata read back comes in no fixed order, and the file's hash must not depend on it
    extra = {key: loaded.metadata[key] for key in sorted(loaded.metadata)
             if key not in ("format", "format_version", "name", "version", "network", "encoder")}
    extra |= {"weights_sha256": loaded.metadata.get("weights_sha256", loaded.sha256),
              "network_settings": json.dumps({"file": str(network_file), "changed": changed})}
    run_version = loaded.version.partition("+")[0] if earlier else loaded.version
    return save_model(out, network.eval(), name=loaded.name, version=f"{run_version}+{Path(network_file).stem}",
                      extra=extra)


def publish(run: str | Path, to: str | Path, evaluations: Mapping[str, dict], scratch: str | Path,
            limits: Sequence[str] = (), echo: Callable[[str], None] = print,
            network: str | Path | None = None, comparisons: Mapping[str, dict] | None = None) -> Path:
    """Ship ``run`` into ``to``; the subset is rebuilt under ``scratch`` and evaluated there. With
    ``network`` (a network configuration file), the run's weights ship with that file's settings
    without weights (``with_network_settings``), and the card says which changed. Every report of
    ``evaluations`` must be of the shipped file (its ``provenance.model_sha256``); ``comparisons`` are
    reports of other models shown beside them (a fine-tune's parent), each table naming its model."""
    from behavior_planner_node.model_file import file_sha256
    from planning_learning.export import export_onnx

    run, to = Path(run), Path(to)
    weights = run / "model.safetensors"
    if not weights.is_file():
        raise FileNotFoundError(f"{weights} does not exist: the run has not finished")
    to.mkdir(parents=True, exist_ok=True)
    if network is None:
        shutil.copyfile(weights, to / "model.safetensors")
    else:
        with_network_settings(weights, network, to / "model.safetensors")
    (to / "model.safetensors").chmod(0o644)  # readable by a container's non-root user
    shipped = file_sha256(to / "model.safetensors")
    other = [title for title, report in evaluations.items()
             if report.get("provenance", {}).get("model_sha256") != shipped]
    if other:
        raise ValueError(f"evaluations of another model file than the shipped one ({shipped[:12]}): {', '.join(other)}")
    if set(comparisons or {}) & set(evaluations):
        raise ValueError(f"a comparison has an evaluation's title: {', '.join(set(comparisons) & set(evaluations))}")
    evaluations = {**evaluations, **(comparisons or {})}
    export_onnx(to / "model.safetensors", to / "model.onnx")
    shutil.copyfile(run / "manifest.json", to / "manifest.json")
    subset = evaluate_subset(to, scratch, echo=echo)
    (to / "evaluation.json").write_text(json.dumps(evaluations, indent=1) + "\n")
    (to / "evaluation_subset.json").write_text(json.dumps(subset, indent=1) + "\n")
    (to / "model_card.md").write_text(_card(run, evaluations, subset, limits, to / "model.safetensors"))
    return to


__all__ = ["EXPERT_RUN", "SUBSET_SEEDS", "SUBSET_TOLERANCE", "build_subset", "encoder_option", "evaluate_subset",
           "metric_differences", "publish", "refresh_subset", "with_network_settings"]
