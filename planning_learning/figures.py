"""BEV figures of evaluated samples, in the paper's colours, with a velocity graph.

Route green, map grey, ego history purple, objects blue, the prediction orange (the recorded
future dashed black), traffic-light stop lines in their state's colour. Drawn from the encoded
sample alone (ego frame), with matplotlib's file backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning_common.scene_encoder import LIGHT_STATES, MAP_ATTRIBUTES

_A = {name: k for k, name in enumerate(MAP_ATTRIBUTES)}
ROUTE, MAP, HISTORY, OBJECTS, PREDICTION = "#2ca02c", "#9a9a9a", "#7b2d8e", "#1f77b4", "#ff7f0e"
LIGHT_COLOURS = {"red": "#d62728", "yellow": "#e5c100", "green": "#2ca02c", "red_yellow": "#ff7f0e"}


def draw_sample(sample: dict[str, np.ndarray], prediction_xy: np.ndarray, prediction_speed: np.ndarray,
                path: str | Path, title: str, step: float = 0.5) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (bev, speed) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1.6, 1]})
    for points, attributes, present in zip(sample["map_points"], sample["map_attributes"], sample["map_mask"]):
        if not present:
            continue
        if attributes[_A["kind_stop_line"]] > 0.5:
            state = next((s for s in LIGHT_STATES if attributes[_A[f"light_{s}"]] > 0.5), None)
            bev.plot(points[:, 0], points[:, 1], color=LIGHT_COLOURS.get(state, MAP), linewidth=3)
        elif attributes[_A["on_route"]] > 0.5:
            bev.plot(points[:, 0], points[:, 1], color=ROUTE, linewidth=2.5, alpha=0.8)
        else:
            bev.plot(points[:, 0], points[:, 1], color=MAP, linewidth=0.8)
    agents, mask = sample["agents"], sample["agent_mask"]
    history = agents[0][agents[0][:, 8] > 0.5]
    bev.plot(history[:, 0], history[:, 1], color=HISTORY, linewidth=2.5, marker="o", markersize=3, label="ego history")
    for row in np.flatnonzero(mask)[1:]:
        x, y, c, s, _, _, length, width, valid = agents[row, -1]
        if valid < 0.5:
            continue
        corners = np.array([[length, width], [-length, width], [-length, -width], [length, -width],
                            [length, width]]) / 2.0
        rotated = corners @ np.array([[c, s], [-s, c]])
        bev.plot(x + rotated[:, 0], y + rotated[:, 1], color=OBJECTS, linewidth=1.2)
    future = sample["future"]
    bev.plot(future[:, 0], future[:, 1], "k--", linewidth=1.2, label="recorded future")
    bev.plot(prediction_xy[:, 0], prediction_xy[:, 1], color=PREDICTION, linewidth=2.5, marker=".", label="prediction")
    bev.set_aspect("equal")
    reach = max(30.0, float(np.abs(np.concatenate((prediction_xy, future[:, :2]))).max()) + 10.0)
    bev.set_xlim(-20.0, reach)
    bev.set_ylim(-0.5 * (reach + 20.0), 0.5 * (reach + 20.0))
    bev.set_xlabel("x [m] (ego frame)")
    bev.set_ylabel("y [m]")
    bev.legend(loc="upper left", fontsize=8)
    bev.set_title(title, fontsize=9)
    times = np.arange(1, len(future) + 1) * step
    speed.plot(times, future[:, 3], "k--", label="recorded")
    speed.plot(times, prediction_speed, color=PREDICTION, linewidth=2, label="prediction")
    speed.set_xlabel("t [s]")
    speed.set_ylabel("v [m/s]")
    speed.set_ylim(bottom=0.0)
    speed.grid(alpha=0.3)
    speed.legend(fontsize=8)
    figure.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return path


__all__ = ["draw_sample"]
