"""The suite's self-contained HTML report (``hplan suite --report DIR``): every run's table, and per scenario
a bird's-eye view of the paths the stacks drove and their speed and acceleration over time, the stacks
overlaid. Figures are embedded as PNG data, so ``DIR/index.html`` is one file to archive or mail.

The drives come from each row's ``summary["ego_track"]`` (the ego sampled every
``planning_sim.world.TRACK_PERIOD_NS``); the map from the scenario file the provenance names. A scenario
whose file or map cannot be read is drawn without lanes, with the reason under its figure.
"""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

import numpy as np

from planning_common.provenance import REPOSITORY
from planning_sim.suite import TABLE_COLUMNS

#: Line colours of the stacks, in the order of the runs.
STACK_COLOURS = ("#0b3d91", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b")
LANES = "#9a9a9a"
MARGIN = 15.0  # m around the driven paths


def _plain(cell: str) -> str:
    """A markdown table cell as HTML text: escaped pipes and bold markers undone."""
    text = html.escape(cell.replace("\\|", "|"))
    return f"<b>{text[2:-2]}</b>" if text.startswith("**") and text.endswith("**") else text.replace("**", "")


def html_table(run: dict) -> str:
    """One run's rows as an HTML table, the columns of the markdown table (``suite.TABLE_COLUMNS``)."""
    head = "".join(f"<th>{_plain(heading)}</th>" for heading, _ in TABLE_COLUMNS)
    body = "".join("<tr>" + "".join(f"<td>{_plain(cell(row))}</td>" for _, cell in TABLE_COLUMNS) + "</tr>"
                   for row in run["results"])
    notes = "".join(f"<li>{html.escape(entry['scenario'])}: error {html.escape(entry['error'])}</li>"
                    for entry in run.get("errors", []))
    notes += "".join(f"<li>{html.escape(str(entry['scenario']))}: skipped ({html.escape(entry['reason'])})</li>"
                     for entry in run["skipped"])
    return f"<table><tr>{head}</tr>{body}</table>" + (f"<ul>{notes}</ul>" if notes else "")


def _scenario_map(report: dict, name: str):
    """``(hdmap, None)`` for the scenario's map, or ``(None, reason)``."""
    from planning_sim.scenario import load_map, load_scenario

    entry = report.get("provenance", {}).get("scenarios", {}).get(name)
    if entry is None:
        return None, "the provenance names no file for it"
    path = Path(entry["file"])
    path = path if path.is_absolute() else REPOSITORY / path
    try:
        return load_map(load_scenario(path).map), None
    except Exception as error:  # noqa: BLE001 -- a report is drawn whatever the scenario's fate since the run
        return None, f"map not drawn: {type(error).__name__}: {error}"


def _figure_png(hdmap, drives: list[tuple[str, str, dict]]) -> str:
    """The scenario's figure as base64 PNG: paths on the map (left), speed and acceleration (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure = plt.figure(figsize=(11, 4.6))
    bev = figure.add_subplot(1, 2, 1)
    speed, accel = figure.add_subplot(2, 2, 2), figure.add_subplot(2, 2, 4)
    points = np.vstack([np.column_stack((track["x"], track["y"])) for _, _, track in drives if track["x"]]
                       or [np.zeros((1, 2))])
    centre, half = 0.5 * (points.min(axis=0) + points.max(axis=0)), 0.5 * float(np.max(points.max(axis=0) - points.min(axis=0))) + MARGIN
    low, high = centre - half, centre + half  # square: a straight drive is not squeezed into a strip
    if hdmap is not None:
        for lanelet in hdmap.lanelet_ids():
            lane = hdmap.lane(lanelet)
            for bound in (lane.left.points, lane.right.points):
                if np.any(np.all((bound >= low) & (bound <= high), axis=1)):
                    bev.plot(bound[:, 0], bound[:, 1], color=LANES, lw=0.6)
    for stack, colour, track in drives:
        bev.plot(track["x"], track["y"], color=colour, lw=1.6, label=stack)
        speed.plot(track["t"], track["velocity"], color=colour, lw=1.2, label=stack)
        accel.plot(track["t"], track["acceleration"], color=colour, lw=1.2)
    if drives and drives[0][2]["x"]:
        start = drives[0][2]
        bev.plot(start["x"][0], start["y"][0], "ko", ms=4)
    bev.set_xlim(low[0], high[0])
    bev.set_ylim(low[1], high[1])
    bev.set_aspect("equal")
    if drives:
        bev.legend(fontsize=7, loc="best")
    bev.tick_params(labelsize=7)
    speed.set_ylabel("speed m/s", fontsize=8)
    accel.set_ylabel("accel. m/s^2", fontsize=8)
    accel.set_xlabel("t s", fontsize=8)
    for axes in (speed, accel):
        axes.tick_params(labelsize=7)
        axes.grid(alpha=0.3)
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    plt.close(figure)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _models(origin: dict) -> str:
    """The stacks' models as one line: ``stack: name version`` (or why it could not be opened)."""
    shown = [f"{stack}: {model['name']} {model['version']}" if "error" not in model else f"{stack}: {model['error']}"
             for stack, model in origin.get("models", {}).items() if model is not None]
    return ", ".join(shown) or "none"


def write_report(report: dict, folder: str | Path) -> Path:
    """``folder/index.html`` for a suite report (``run_suite``'s); returns its path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    runs = report["runs"]
    origin = report.get("provenance", {})
    git = origin.get("git", {})
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>hplan suite</title><style>"
             "body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;font-size:12px}"
             "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}td:first-child{text-align:left}"
             "</style></head><body><h1>Scenario suite</h1>",
             f"<p>commit {html.escape(str(git.get('commit')))}{' (dirty)' if git.get('dirty') else ''}, engine "
             f"{html.escape(str(origin.get('engine')))}, models {html.escape(_models(origin))}</p>"]
    for run in runs:
        score = "-" if run.get("score") is None else f"{run['score']:.3f}"
        parts.append(f"<h2>{html.escape(run['stack'])} (score {score})</h2>{html_table(run)}")
    names = list(dict.fromkeys(row["scenario"] for run in runs for row in run["results"]))
    for name in names:
        drives = [(run["stack"], STACK_COLOURS[k % len(STACK_COLOURS)], row["summary"]["ego_track"])
                  for k, run in enumerate(runs) for row in run["results"]
                  if row["scenario"] == name and "ego_track" in row["summary"]]
        hdmap, reason = _scenario_map(report, name)
        parts.append(f"<h3>{html.escape(name)}</h3><img alt='{html.escape(name)}' "
                     f"src='data:image/png;base64,{_figure_png(hdmap, drives)}'>")
        if reason:
            parts.append(f"<p>{html.escape(reason)}</p>")
    parts.append("</body></html>")
    path = folder / "index.html"
    path.write_text("\n".join(parts))
    return path


__all__ = ["html_table", "write_report"]
