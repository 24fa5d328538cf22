"""``hplan retrain --events DIR``: the retraining loop from the stack's own fallback events.

1. **Import** every event bag under DIR (``real_import.import_all``: a log, its map, a scenario),
   and with ``--recordings`` every recording of the stack's own drives.
2. **Relabel** each event with the privileged expert re-driven from the event's state (``dagger``),
   each recording at every ``recording_stride`` s (on ``workers`` processes); what cannot be
   relabelled is listed with the reason, never dropped silently.
3. **Build** the relabelled logs' samples (``samples.build_dataset``) and add them to the current
   model's own data manifest: its training config's datasets and domains plus ``events`` (whose
   samples come ``event_repeat`` times per epoch: a few hundred beside tens of thousands) and
   ``dagger`` (the recordings' re-drive points).
4. **Fine-tune** the current model (``TrainConfig.init_from``): a run of its own in the run folder,
   resumable like every training run (the same command again goes on from its checkpoint).
5. **Evaluate** the current and the new model with ``hplan evaluate`` on the same samples: the
   validation split of every dataset of the fine-tuning (simulated, events) and of ``real_data``.
6. **Promote** the new model into ``models/<parent>-r<N>/`` (``release.publish``: weights, ONNX,
   manifest, card) only if ``promotion.judge`` finds it no worse on any domain, with
   ``lineage.json``: its version, its parent (name, version, SHA-256), the events it learned from
   and the metrics of both. The side-by-side table (``retrain_report.md``) says why it was or was not.
   Promoted or not, the candidate's ONNX export lies beside its weights in ``WORK/run/``, so that
   ``hplan suite --model WORK/run`` drives it in closed loop.

The node's default model is not switched by a promotion: which model a car runs stays a reviewed
change of the node's parameters (``model``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import yaml

from planning_common.params import load_parameters, parameter, unflatten

#: The shipped retraining parameters.
RETRAIN_CONFIG = Path(__file__).resolve().parent / "configs" / "retrain.yaml"
REPORT_JSON = "retrain_report.json"
REPORT_MARKDOWN = "retrain_report.md"
LINEAGE = "lineage.json"


@dataclass(frozen=True)
class RetrainParams:
    learning_rate: float = parameter(2e-4, unit="-", low=1e-7, high=1.0,
                                     description="peak learning rate of the fine-tuning (below the base run's)")
    epochs: int = parameter(1, unit="-", low=1, high=100, description="passes over the base and event samples")
    warmup_steps: int = parameter(50, unit="-", low=0, high=10**6, description="linear warm-up steps")
    event_repeat: int = parameter(20, unit="-", low=1, high=1000,
                                  description="times each relabelled event sample comes per epoch")
    real_data: tuple[str, ...] = parameter(("out/datasets/real",), unit="-",
                                           description="datasets evaluated beside the fine-tuning's own (their "
                                                       "validation split); absent ones are listed and skipped")
    evaluation_stride: float = parameter(0.5, unit="s", low=0.05, high=10.0, description="s between evaluated "
                                                                                        "samples")
    evaluation_depth: int = parameter(2, unit="-", low=1, high=5, description="domain depth of the judged table")
    recording_stride: float = parameter(2.0, unit="s", low=0.1, high=60.0,
                                        description="s between the re-drive points of a recording (each gives "
                                                    "the samples of that many seconds)")
    workers: int = parameter(2, unit="-", low=1, high=256, description="processes relabelling recordings")


def load_retrain_params(path: str | Path = RETRAIN_CONFIG) -> RetrainParams:
    return load_parameters(RetrainParams, path)


def next_name(parent: str, models: Path) -> str:
    """``<base>-r<N>``: the next free retraining version of ``parent``'s line in ``models``."""
    base, _, number = parent.rpartition("-r")
    if not base or not number.isdigit():
        base, number = parent, "0"
    version = int(number) + 1
    while (models / f"{base}-r{version}").exists():
        version += 1
    return f"{base}-r{version}"


def fine_tune_config(parent_config: dict, *, name: str, out: Path, init_from: Path, events_dataset: Path,
                     params: RetrainParams) -> dict:
    """The fine-tuning's parameter document: the parent's own training config (its data manifest's
    datasets and domains) plus the relabelled events, starting from the parent's weights."""
    config = unflatten(parent_config)  # the training config record back into a parameter file
    data = config.setdefault("data", {})
    data["datasets"] = [*data.get("datasets", []), str(events_dataset)]
    if data.get("domains"):
        data["domains"] = [*data["domains"], "events", "dagger"]
    data["repeat_domains"] = ["events"]  # a handful of events beside the base data and the re-drive points
    data["repeat_factor"] = params.event_repeat
    optimisation = config.setdefault("optimisation", {})
    optimisation.update(epochs=params.epochs, learning_rate=params.learning_rate, warmup_steps=params.warmup_steps)
    config.update(name=name, out=str(out / "run"), init_from=str(init_from))
    return {"/**": {"ros__parameters": config}}


def _relabel_recording_task(entry: dict, out: str, stride: float) -> tuple[list[dict], list[dict]]:
    from planning_learning.dagger import relabel_recording

    done, refused = relabel_recording(entry, out, stride)
    return [r.__dict__ for r in done], refused


def _relabel_all(events: Path | None, recordings: Path | None, work: Path, params: RetrainParams,
                 echo: Callable[[str], None]) -> dict:
    from concurrent.futures import ProcessPoolExecutor

    from planning_learning.dagger import RelabelError, relabel_event
    from planning_learning.real_import import import_all

    relabelled, refused, imported = [], [], 0
    if events is not None:
        report = import_all(events, work / "imported_events", echo=echo)
        imported += report["imported"]
        refused += report["skipped_sources"]
        for entry in report["logs"]:
            try:
                result = relabel_event(entry, work / "relabelled")
            except RelabelError as error:
                refused.append({"source": entry["source"], "reason": str(error)})
                echo(f"REFUSED {entry['source']}: {error}")
                continue
            relabelled.append(result.__dict__)
            echo(f"RELABELLED {result.uid}: trigger at {result.trigger_s:.1f} s, expert re-drove "
                 f"{result.redrive_s:.1f} s ({result.expert_valid_share:.0%} of its cycles valid)")
    if recordings is not None:
        report = import_all(recordings, work / "imported_recordings", echo=echo)
        imported += report["imported"]
        refused += report["skipped_sources"]
        with ProcessPoolExecutor(max_workers=params.workers) as pool:
            futures = [(entry, pool.submit(_relabel_recording_task, entry, str(work / "relabelled"),
                                           params.recording_stride)) for entry in report["logs"]]
            for entry, future in futures:
                done, failed = future.result()
                relabelled += done
                refused += failed
                echo(f"RELABELLED {entry['uid']}: {len(done)} re-drive points, {len(failed)} refused")
    return {"events": str(events) if events is not None else None,
            "recordings": str(recordings) if recordings is not None else None,
            "imported": imported, "relabelled": relabelled, "refused": refused}


def _evaluate_both(current: Path, candidate: Path, sources: list[str], params: RetrainParams,
                   echo: Callable[[str], None]) -> tuple[dict, dict]:
    from planning_learning.evaluate import evaluate

    reports = []
    for model in (current, candidate):
        reports.append(evaluate(model, sources, split="val", stride=params.evaluation_stride,
                                domain_depth=params.evaluation_depth, echo=echo))
    return reports[0], reports[1]


def retrain(events: str | Path | None, *, model: str | Path, out: str | Path, models: str | Path = "models",
            recordings: str | Path | None = None, params: RetrainParams | None = None,
            max_minutes: float | None = None, echo: Callable[[str], None] = print) -> dict:
    """The whole loop (module docstring); returns the report (also written to ``out``). With
    ``max_minutes`` the fine-tuning may stop at a checkpoint: the report then says so
    (``finished`` false) and the same call goes on from there."""
    from behavior_planner_node.inference import model_file
    from behavior_planner_node.model_file import load_model
    from planning_learning.export import export_onnx
    from planning_learning.promotion import judge
    from planning_learning.samples import build_dataset
    from planning_learning.train import Trainer, load_train_config

    params = params or load_retrain_params()
    out, models = Path(out), Path(models)
    events = Path(events) if events is not None else None
    recordings = Path(recordings) if recordings is not None else None
    if events is None and recordings is None:
        raise ValueError("nothing to learn from: give the fallback events, the stack's recordings, or both")
    for option, folder in (("--events", events), ("--recordings", recordings)):
        if folder is not None and not folder.is_dir():
            raise FileNotFoundError(f"{option} {folder}: no such folder")
    parent_file = Path(model_file(model, "torch"))
    parent = load_model(parent_file)
    parent_config = json.loads(parent.metadata.get("train_config", "{}"))
    if not parent_config:
        raise ValueError(f"{parent_file}: the model records no training config, so its data manifest is unknown")
    missing = [d for d in parent_config.get("data.datasets", []) if not (Path(d) / "index.json").is_file()]
    if missing:
        raise FileNotFoundError(f"the parent model's training datasets are absent: {', '.join(missing)} (rebuild "
                                "them with the commands in its model card)")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    dataset = out / "dataset"
    relabel_record = out / "relabel.json"
    if (dataset / "index.json").is_file() and relabel_record.is_file():
        relabel = json.loads(relabel_record.read_text())  # resumed: the fine-tuning's data stays the same
        echo(f"reusing the relabelled events of {relabel_record} (remove {out} to start over)")
    else:
        relabel = _relabel_all(events, recordings, out, params, echo)
        if not relabel["relabelled"]:
            raise ValueError(f"none of the {relabel['imported']} events and recordings could be relabelled: "
                             + "; ".join(r["reason"] for r in relabel["refused"][:5]))
        index = build_dataset([out / "relabelled"], dataset, echo=echo)
        relabel["samples"] = index["samples"]
        relabel["filter"] = index["filter"]
        relabel_record.write_text(json.dumps(relabel, indent=1) + "\n")
    if not relabel.get("samples"):
        raise ValueError(f"the {len(relabel['relabelled'])} relabelled logs give no sample (each needs 2 s of "
                         f"history before and 8 s of expert future after it): {relabel.get('filter')}")
    name_file = out / "name"
    name = name_file.read_text().strip() if name_file.is_file() else next_name(parent.metadata.get("name", "model"),
                                                                                models)
    name_file.write_text(name + "\n")
    config_path = out / "fine_tune.yaml"
    config_path.write_text("# Written by hplan retrain: the parent's training config, its events, its weights.\n"
                           + yaml.safe_dump(fine_tune_config(parent_config, name=name, out=out,
                                                             init_from=parent_file, events_dataset=dataset,
                                                             params=params), sort_keys=False, width=120))
    trainer = Trainer(load_train_config(config_path), echo=echo, config_path=config_path)
    state = trainer.run(max_minutes=max_minutes)
    report = {"name": name, "parent": {"name": parent.metadata.get("name"), "version": parent.metadata.get("version"),
                                       "sha256": parent.sha256, "file": str(parent_file)},
              "events": {k: relabel.get(k) for k in ("events", "recordings", "imported", "samples")},
              "relabelled": relabel["relabelled"], "refused": relabel["refused"], "training": state}
    if not state["finished"]:
        echo(f"fine-tuning stopped at step {state['step']} of {state['total_steps']}: run the same command again "
             "to go on")
        report["finished"] = False
        (out / REPORT_JSON).write_text(json.dumps(report, indent=1, default=str) + "\n")
        return report
    candidate = out / "run" / "model.safetensors"
    # the candidate drives in closed loop as it would ship (hplan suite --model WORK/run), promoted or not
    export_onnx(candidate, out / "run" / "model.onnx")
    sources = [*parent_config.get("data.datasets", []), str(dataset)]
    absent_real = [d for d in params.real_data if not (Path(d) / "index.json").is_file()]
    sources += [d for d in params.real_data if d not in absent_real]
    current_report, candidate_report = _evaluate_both(parent_file, candidate, sources, params, echo)
    verdict = judge(current_report, candidate_report)
    report.update(finished=True, evaluated_on=sources, absent_real_data=absent_real,
                  promoted=verdict.promote, reasons=verdict.reasons,
                  current={"domains": current_report["domains"]}, candidate={"domains": candidate_report["domains"]},
                  wall_s=round(time.perf_counter() - started, 1))
    table = verdict.table()
    if verdict.promote:
        report["model"] = str(_promote(out, models / name, report, current_report, candidate_report, echo))
    (out / REPORT_JSON).write_text(json.dumps(report, indent=1, default=str) + "\n")
    (out / REPORT_MARKDOWN).write_text(_markdown(report, table))
    echo(table)
    return report


def _promote(out: Path, to: Path, report: dict, current: dict, candidate: dict, echo: Callable[[str], None]) -> Path:
    from planning_learning.release import publish

    title = "validation (hplan retrain: the fine-tuning's datasets and the real data)"
    publish(out / "run", to, {title: candidate}, out / "subset",
            limits=(f"fine-tuned from {report['parent']['name']} on {len(report['relabelled'])} "
                    "relabelled fallback events and re-drive points (lineage.json)",), echo=echo,
            comparisons={f"{title}, parent {report['parent']['name']}": current})
    lineage = {"name": report["name"], "version": report["name"].rpartition("-r")[2], "parent": report["parent"],
               "events": report["events"], "relabelled": [r["uid"] for r in report["relabelled"]],
               "verdict": report["reasons"], "metrics": {"candidate": candidate["domains"],
                                                         "parent": current["domains"]}}
    (to / LINEAGE).write_text(json.dumps(lineage, indent=1) + "\n")
    echo(f"promoted into {to} (the node's default model is unchanged: set its 'model' parameter to use it)")
    return to


def _markdown(report: dict, table: str) -> str:
    lines = [f"# hplan retrain: {report['name']} from {report['parent']['name']} ({report['parent']['version']})", "",
             f"- events under `{report['events']['events']}`, recordings under `{report['events']['recordings']}`: "
             f"{report['events']['imported']} imported; {len(report['relabelled'])} relabelled (events and re-drive "
             f"points), {len(report['refused'])} refused; {report['events']['samples']} samples",
             f"- fine-tuning: {report['training']['step']} steps; evaluated on "
             + ", ".join(f"`{s}`" for s in report["evaluated_on"]) + " (validation split)",
             f"- verdict: {'promoted' if report['promoted'] else 'not promoted'}: {'; '.join(report['reasons'])}", ""]
    lines += [f"- refused: `{r['source']}`: {r['reason']}" for r in report["refused"][:20]]
    if len(report["refused"]) > 20:
        lines.append(f"- ... {len(report['refused']) - 20} more refused (retrain_report.json)")
    return "\n".join(lines) + "\n\n" + table


__all__ = ["RetrainParams", "fine_tune_config", "load_retrain_params", "next_name", "retrain"]
