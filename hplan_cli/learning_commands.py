"""``hplan train``, ``hplan export``, ``hplan evaluate`` and ``hplan retrain``: the learned planner's
training, ONNX export, open-loop evaluation and the retraining loop from fallback events.

torch is imported inside the commands so ``hplan --help`` stays fast.
"""

from __future__ import annotations

import subprocess
import sys

import click


@click.command("train")
@click.argument("config", type=click.Path(exists=True, dir_okay=False))
@click.option("--processes", default=1, show_default=True, type=click.IntRange(min=1),
              help="data-parallel processes (torchrun, rendezvous on 127.0.0.1)")
@click.option("--max-minutes", default=None, type=click.FloatRange(min=0.0),
              help="stop after this long (after a checkpoint); the next start resumes")
@click.option("--max-steps", default=None, type=click.IntRange(min=1), help="stop after this many steps")
def train(config: str, processes: int, max_minutes: float | None, max_steps: int | None) -> None:
    """Train the learned planner from CONFIG (planning_learning/configs/*.yaml). A run folder that
    holds a checkpoint of the same config resumes; the result equals an uninterrupted run."""
    extra = [*(["--max-minutes", str(max_minutes)] if max_minutes is not None else []),
             *(["--max-steps", str(max_steps)] if max_steps is not None else [])]
    if processes > 1:
        from planning_learning.train import free_loopback_port, torchrun_command

        command, env = torchrun_command(processes, free_loopback_port(), ["-m", "planning_learning.train", config, *extra])
        status = subprocess.run(command, env=env).returncode
        if status:
            raise click.ClickException(f"torchrun exited with status {status}")
        return
    from planning_learning.train import main

    if main([config, *extra]):
        sys.exit(1)


@click.command("export")
@click.argument("model", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False), help="ONNX file to write")
def export(model: str, out: str) -> None:
    """Export MODEL (a model.safetensors) to ONNX and check ONNX Runtime against PyTorch."""
    from planning_learning.export import export_onnx

    try:
        report = export_onnx(model, out)
    except (ValueError, RuntimeError) as error:  # an unusable model file, or a parity failure
        raise click.ClickException(str(error)) from None
    click.echo(f"wrote {out}; largest |onnxruntime - torch| on {report['scenes']} scenes: "
               f"{report['max_abs_difference']:.2e}")


@click.command("evaluate")
@click.option("--model", "model", default=None, type=click.Path(exists=True),
              help="a model folder (models/<name>/) or a model.safetensors; without it only the baselines")
@click.option("--data", "sources", required=True, multiple=True, type=click.Path(exists=True),
              help="a dataset (hplan data build), folders of logs, or raw recordings (imported first); repeatable")
@click.option("--split", default="val", show_default=True, type=click.Choice(["train", "val", "test", "all"]),
              help="a dataset's split to evaluate (folders of logs and recordings: all of them)")
@click.option("--stride", default=0.5, show_default=True, type=click.FloatRange(min=0.05), help="s between samples")
@click.option("--domain-depth", default=2, show_default=True, type=click.IntRange(min=1),
              help="domains are the logs' domains cut to this many parts (sim/urban/traffic -> sim/urban)")
@click.option("--agents", default="ego", show_default=True, type=click.Choice(["ego", "all"]),
              help="all: also every pseudo-ego window (other vehicles as the ego), reported separately")
@click.option("--json", "json_path", default=None, type=click.Path(dir_okay=False), help="write every number here")
@click.option("--figures", "figures", default=None, type=click.Path(file_okay=False),
              help="write BEV figures of a few samples per domain here")
def evaluate_command(model: str | None, sources: tuple[str, ...], split: str, stride: float, domain_depth: int,
                     agents: str, json_path: str | None, figures: str | None) -> None:
    """Open-loop evaluation: the planner and its baselines (constant velocity, route following, the
    fallback run open loop) on the same samples, per domain; prints a markdown table."""
    import json
    from pathlib import Path

    from planning_learning.evaluate import evaluate, markdown_table

    try:
        report = evaluate(model, sources, split=split, stride=stride, domain_depth=domain_depth, echo=click.echo,
                          figures=figures, agents=agents)
    except ValueError as error:  # an unusable model file or dataset, worded with the file
        raise click.ClickException(str(error)) from None
    for entry in report["provenance"]["skipped"]:
        click.echo(f"SKIPPED {entry['source']}: {entry['reason']}")
    click.echo(markdown_table(report))
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(report, indent=1) + "\n")
        click.echo(f"wrote {json_path}")


@click.group()
def bench() -> None:
    """Benchmarks that print their figures."""


@bench.command("planner")
@click.option("--model", "model", default=None, type=click.Path(exists=True, file_okay=False),
              help="a model folder with model.safetensors and model.onnx (default: the shipped model)")
@click.option("--cycles", default=500, show_default=True, type=click.IntRange(min=10), help="node cycles timed")
@click.option("--threads", default=1, show_default=True, type=click.IntRange(min=1), help="inference threads")
@click.option("--json", "json_path", default=None, type=click.Path(dir_okay=False), help="also write the figures here")
def bench_planner_command(model: str | None, cycles: int, threads: int, json_path: str | None) -> None:
    """The behaviour planner node's cycle (messages in, scene, network, messages out) on a dense
    urban scene: median, p95 and p99 for the torch and onnxruntime backends side by side (target:
    p99 under 15 ms on one thread for the shipped backend)."""
    import json
    import os

    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    from planning_bench.planner import bench_planner

    figures = bench_planner(model, cycles, threads, echo=click.echo)
    if json_path:
        with open(json_path, "w") as handle:
            json.dump(figures, handle, indent=1)


@click.group("model")
def model_group() -> None:
    """Shipping trained models (models/<name>/)."""


@model_group.command("publish")
@click.argument("run", type=click.Path(exists=True, file_okay=False))
@click.option("--to", "to", required=True, type=click.Path(file_okay=False), help="the model folder, models/<name>")
@click.option("--eval", "evaluations", multiple=True, required=True, metavar="TITLE=JSON",
              help="an hplan evaluate --json report and its table's title in the card (repeatable)")
@click.option("--limit", "limits", multiple=True, help="a known limit for the card (repeatable)")
@click.option("--scratch", default="out/model_subset", show_default=True, type=click.Path(file_okay=False),
              help="where the reproducible subset is regenerated")
@click.option("--network", type=click.Path(exists=True, dir_okay=False), default=None,
              help="ship the weights with this network file's settings that have no weights (the light rule's, "
                   "the held history, the standstill margin); every other setting must be the run's")
def model_publish(run: str, to: str, evaluations: tuple[str, ...], limits: tuple[str, ...], scratch: str,
                  network: str | None) -> None:
    """Copy a finished run's weights into TO with their ONNX export, the evaluation reports, the
    reproducible subset's evaluation and the model card. Each report must be of the shipped file
    (with --network: the file `hplan model settings` writes)."""
    import json
    import shutil
    from pathlib import Path

    from planning_learning.release import publish

    reports = {}
    for entry in evaluations:
        title, sep, path = entry.partition("=")
        if not sep:
            raise click.BadParameter(f"{entry!r}: expected TITLE=JSON", param_hint="--eval")
        try:
            reports[title] = json.loads(Path(path).read_text())
        except (OSError, ValueError) as error:
            raise click.BadParameter(f"{path}: {error}", param_hint="--eval") from None
    if Path(scratch).exists():
        shutil.rmtree(scratch)
    try:
        folder = publish(run, to, reports, scratch, limits, echo=click.echo, network=network)
    except (OSError, ValueError, RuntimeError) as error:
        raise click.ClickException(str(error)) from None
    click.echo(f"published {folder}: " + ", ".join(sorted(p.name for p in folder.iterdir())))


@model_group.command("settings")
@click.argument("weights", type=click.Path(exists=True, dir_okay=False))
@click.option("--network", required=True, type=click.Path(exists=True, dir_okay=False),
              help="the network file whose settings without weights the model takes")
@click.option("--out", required=True, type=click.Path(dir_okay=False), help="the model file to write")
def model_settings(weights: str, network: str, out: str) -> None:
    """Write WEIGHTS (a model.safetensors) with NETWORK's settings that have no weights of their own
    (the light rule's, the held history, the standstill margin) to OUT, for evaluating before
    `hplan model publish --network` ships the same file."""
    from planning_learning.release import with_network_settings

    try:
        sha = with_network_settings(weights, network, out)
    except (OSError, ValueError) as error:
        raise click.ClickException(str(error)) from None
    click.echo(f"wrote {out}, sha256 {sha}")


@model_group.command("resubset")
@click.argument("folder", type=click.Path(exists=True, file_okay=False))
@click.option("--scratch", default="out/model_subset", show_default=True, type=click.Path(file_okay=False),
              help="where the reproducible subset is regenerated")
def model_resubset(folder: str, scratch: str) -> None:
    """Re-evaluate a shipped model's reproducible subset after a change to the evaluation itself:
    rewrites FOLDER's evaluation_subset.json and its card's subset section, and prints what changed."""
    import shutil
    from pathlib import Path

    from planning_learning.release import refresh_subset

    if Path(scratch).exists():
        shutil.rmtree(scratch)
    try:
        changed = refresh_subset(folder, scratch, echo=click.echo)
    except (OSError, ValueError) as error:
        raise click.ClickException(str(error)) from None
    click.echo("\n".join(changed) if changed else "no metric changed")


@click.command("retrain")
@click.option("--events", "events", default=None, type=click.Path(exists=True, file_okay=False),
              help="folder of the switch's fallback-event bags (searched recursively; hplan suite --events)")
@click.option("--recordings", "recordings", default=None, type=click.Path(exists=True, file_okay=False),
              help="folder of recordings of the stack's own drives (hplan sim/suite --record), relabelled at every "
                   "recording_stride s (DAgger on every state the stack visited)")
@click.option("--model", "model", default=None, type=click.Path(exists=True),
              help="the current model (a models/<name>/ folder or its model.safetensors); default: the node's "
                   "shipped one")
@click.option("--out", "out", required=True, type=click.Path(file_okay=False),
              help="the loop's work folder: imported and relabelled events, their dataset, the fine-tuning run, "
                   "the report; the same command with the same folder resumes")
@click.option("--models", "models", default="models", show_default=True, type=click.Path(file_okay=False),
              help="where a promoted model goes (models/<parent>-r<N>/)")
@click.option("--config", "config", default=None, type=click.Path(exists=True, dir_okay=False),
              help="retraining parameters; default: planning_learning/configs/retrain.yaml")
@click.option("--max-minutes", default=None, type=click.FloatRange(min=0.0),
              help="stop the fine-tuning after this long (after a checkpoint); the same command goes on")
def retrain_command(events: str | None, recordings: str | None, model: str | None, out: str, models: str,
                    config: str | None, max_minutes: float | None) -> None:
    """The retraining loop: import the fallback events (and recordings), relabel each with the privileged
    expert re-driven from its state (DAgger), fine-tune the current model on its own data plus the
    events, evaluate old and new on the same samples, and promote the new one only if it is no worse
    on any domain (planning_learning.retrain)."""
    from behavior_planner_node.core import SHIPPED_MODEL
    from behavior_planner_node.model_file import ModelFileError
    from planning_common.params import ParameterError
    from planning_learning.retrain import load_retrain_params, retrain
    from planning_learning.training_data import DataError

    if events is None and recordings is None:
        raise click.UsageError("give --events, --recordings or both: the loop needs something to learn from")
    try:
        params = load_retrain_params(config) if config else load_retrain_params()
        report = retrain(events, recordings=recordings, model=model or SHIPPED_MODEL, out=out, models=models,
                         params=params, max_minutes=max_minutes, echo=click.echo)
    except (FileNotFoundError, ModelFileError, ParameterError, DataError, ValueError) as error:
        raise click.ClickException(str(error)) from None
    if not report.get("finished"):
        sys.exit(3)
    verdict = f"promoted into {report['model']}" if report["promoted"] else "not promoted"
    click.echo(f"report: {out}/retrain_report.md; {verdict}")


COMMANDS = (train, export, evaluate_command, bench, model_group, retrain_command)
