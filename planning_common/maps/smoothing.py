"""A drivable reference line within the lane: curvature and its rate inside the vehicle's limits.

Real Lanelet2 maps are drawn by hand. Their centerlines have kinks -- the Karlsruhe example map
turns at up to 0.5 1/m where the vehicle can turn at 0.21 1/m -- that a human driver smooths by
cutting across the lane. ``smooth_line`` does the same for a corridor's reference line, as
Autoware's path smoothers do: where the line breaks a limit, it moves the vertices sideways (along
the line's normal) by offsets ``d`` that solve, with CasADi and Ipopt,

    minimise    sum d^2 + penalty * (sum curvature slack + sum rate slack)
    subject to  right bound + clearance <= d <= left bound - clearance      (the lane's edges)
                |curvature| <= max_curvature + curvature slack               (at every vertex)
                |d curvature / ds| <= max_curvature_rate + rate slack        (between vertices)

with the curvature the Menger curvature the planners compute (``geometry.polyline_curvature``), on
a uniform grid of ``spacing`` m. Only windows of ``window`` m around the vertices that break a
limit are solved; the line outside them keeps its vertices exactly, so a map that is already
drivable gets its own line back untouched. The limits are soft (slacks) so that the problem
always has a solution: where even the best line within the lane turns tighter than
``passable_curvature``, no drivable path exists there, and the span is reported as impassable
(a planner must stop before it, not crawl into it).

Corner cutting (``LineLimits.cut_curvature`` > 0, a human driver's line): windows open wherever the
line turns tighter than ``cut_curvature``, and the objective adds ``_CUT_WEIGHT`` times the squared
curvature and ``_CUT_RATE_WEIGHT`` times its squared rate, with the limits' slacks weighted up as
much. The squares spread a curve's turning over its approach and exit -- from the outside of the
band towards the inside and out again -- so a curve is entered and left gently instead of stepping
onto its arc. (The slacks alone would not: their sum is the same whether the turning is spread or
gathered into one kink.) A window that would come out turning tighter than both its input and
``max_curvature`` keeps its input: cutting is comfort, never at the cost of drivability.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from planning_common.geometry import cumulative_arc_length, interpolate_polyline, polyline_curvature, \
    polyline_heading

#: Weight of a slack (1/m, 1/m^2) against the offsets (m^2): breaking a limit costs far more than
#: moving the line.
_SLACK_PENALTY = 1.0e4
#: Weight (m^2 per (1/m)^2) of each vertex's curvature change against the offsets: a change of
#: 0.01 1/m between two vertices costs as much as moving one by 0.1 m.
_SMOOTHNESS = 100.0
#: Weight (m^2 per (1/m)^2) of each vertex's squared curvature when cutting corners: 0.05 1/m (a 20 m
#: radius) costs as much as moving a vertex by 5 m, so the line goes as far into the curve as the band lets it.
_CUT_WEIGHT = 1.0e4
#: m^2: d curvature / ds against curvature when cutting corners. A planner's speed where the curvature
#: changes is cbrt(lateral jerk / rate): 0.001 1/m^2 costs as much as 0.01 1/m, so curves are entered
#: and left over tens of metres (0.008 1/m^2 -- 6.8 m/s at 2.5 m/s^3 -- had the expert brake at a curve exit).
_CUT_RATE_WEIGHT = 100.0


@dataclass(frozen=True)
class LineLimits:
    """What a smoothed line must respect."""

    max_curvature: float  # 1/m, the target (below the vehicle's limit, leaving the tracker room)
    passable_curvature: float  # 1/m, tighter than this even after smoothing: impassable
    max_curvature_rate: float  # 1/m^2, target for d curvature / ds
    clearance: float  # m, kept between the line and each corridor edge (half the vehicle's width + a margin)
    spacing: float = 0.5  # m, grid where the line is smoothed
    window: float = 20.0  # m, smoothed on each side of a vertex that breaks a limit
    cut_curvature: float = 0.0  # 1/m, > 0: cut corners that turn tighter than this (module docstring)
    max_offset: float = math.inf  # m, farthest a vertex moves sideways, even where the band is wider
    # m, no output segment shorter than this at a window's edges or beside a kept vertex: a vertex a
    # hair's breadth from its neighbour makes the Menger curvature there noise and d curvature / ds a
    # spike (a window's edge 0.1 mm from an input vertex gave 28 1/m^2, and a planner slowed to walking
    # pace for it). 0 keeps every window edge where it falls (the stack's kink smoothing, unchanged so far).
    min_segment: float = 0.0

    def __post_init__(self) -> None:
        positive = dict(max_curvature=self.max_curvature, passable_curvature=self.passable_curvature,
                        max_curvature_rate=self.max_curvature_rate, spacing=self.spacing, window=self.window)
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {value}")
        if not self.max_offset > 0.0:
            raise ValueError(f"max_offset must be positive, got {self.max_offset}")
        for name, value in dict(clearance=self.clearance, cut_curvature=self.cut_curvature,
                                min_segment=self.min_segment).items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        if self.cut_curvature >= self.max_curvature:
            raise ValueError(f"cut_curvature {self.cut_curvature} is not below max_curvature {self.max_curvature}")
        if self.passable_curvature < self.max_curvature:
            raise ValueError(f"passable_curvature {self.passable_curvature} is below max_curvature "
                             f"{self.max_curvature}")


class SmoothedLine(NamedTuple):
    points: np.ndarray  # (K, 2) m, the line's vertices
    source_s: np.ndarray  # (K,) m, arc length on the input line that each vertex came from
    impassable: tuple[tuple[float, float], ...]  # m, arc-length spans of ``points`` turning too tight
    max_offset: float  # m, largest sideways move


def curvature_rate(points: np.ndarray) -> np.ndarray:
    """d curvature / ds (1/m^2) per segment of a polyline, ``(N - 1,)``; 0 on a zero-length segment."""
    curvature = polyline_curvature(points)
    ds = np.diff(cumulative_arc_length(points))
    rate = np.zeros(len(ds))
    moving = ds > 1e-9
    rate[moving] = np.diff(curvature)[moving] / ds[moving]
    return rate


def _violations(points: np.ndarray, limits: LineLimits) -> np.ndarray:
    """Vertices (bool, ``(N,)``) that turn too tight or beside a segment whose curvature changes too fast.
    Tolerances of 1 % keep a line that meets a limit exactly (a smoothed one) from counting."""
    curvature = np.abs(polyline_curvature(points))
    bad = curvature > 1.01 * limits.max_curvature
    if limits.cut_curvature > 0.0:
        bad |= curvature > limits.cut_curvature
    steep = np.abs(curvature_rate(points)) > 1.01 * limits.max_curvature_rate
    bad[:-1] |= steep
    bad[1:] |= steep
    return bad


def _windows(s: np.ndarray, bad: np.ndarray, half: float, length: float) -> list[tuple[float, float]]:
    """Merged arc-length intervals of ``half`` m around the bad vertices, clipped to the line."""
    spans: list[list[float]] = []
    for at in s[bad]:
        lo, hi = max(0.0, at - half), min(length, at + half)
        # Windows closer than their own half-width join: each window's ends are judged against the
        # input line around them, which a neighbouring window would have moved.
        if spans and lo <= spans[-1][1] + half:
            spans[-1][1] = max(spans[-1][1], hi)
        else:
            spans.append([lo, hi])
    return [(lo, hi) for lo, hi in spans]


def _solve_offsets(line: np.ndarray, normals: np.ndarray, low: np.ndarray, high: np.ndarray, free: np.ndarray,
                   limits: LineLimits) -> np.ndarray:
    """Offsets ``d`` (m) along ``normals`` for the vertices of ``line``; only ``free`` ones move."""
    import casadi as ca

    index = np.flatnonzero(free)
    n, m = len(line), len(index)
    d = ca.SX.sym("d", m)
    slack_k = ca.SX.sym("slack_curvature", n - 2)
    slack_r = ca.SX.sym("slack_rate", n - 3)
    # Vertex offsets as a linear map of the free ones: offsets = select @ d.
    select = ca.DM.zeros(n, m)
    for k, i in enumerate(index):
        select[int(i), k] = 1.0
    offsets = ca.mtimes(select, d)
    x = ca.DM(line[:, 0]) + offsets * ca.DM(normals[:, 0])
    y = ca.DM(line[:, 1]) + offsets * ca.DM(normals[:, 1])
    ax, ay = x[1:-1] - x[:-2], y[1:-1] - y[:-2]
    bx, by = x[2:] - x[1:-1], y[2:] - y[1:-1]
    la = ca.sqrt(ax * ax + ay * ay + 1e-12)
    lb = ca.sqrt(bx * bx + by * by + 1e-12)
    lc = ca.sqrt((ax + bx) ** 2 + (ay + by) ** 2 + 1e-12)
    curvature = 2.0 * (ax * by - ay * bx) / (la * lb * lc)  # Menger, as geometry.polyline_curvature
    rate = (curvature[1:] - curvature[:-1]) / lb[:-1]
    g = ca.vertcat(curvature - slack_k, curvature + slack_k, rate - slack_r, rate + slack_r)
    k_max, r_max = limits.max_curvature, limits.max_curvature_rate
    lbg = np.concatenate((np.full(n - 2, -np.inf), np.full(n - 2, -k_max), np.full(n - 3, -np.inf),
                          np.full(n - 3, -r_max)))
    ubg = np.concatenate((np.full(n - 2, k_max), np.full(n - 2, np.inf), np.full(n - 3, r_max),
                          np.full(n - 3, np.inf)))
    # Near the old line, and smooth: a line that only hugs the old one within the limits would weave
    # between them wherever the map's line zigzags (each weave a lateral jerk at speed).
    objective = (ca.sumsqr(d) + _SMOOTHNESS * ca.sumsqr(rate * lb[:-1])
                 + _SLACK_PENALTY * (ca.sum1(slack_k) + limits.spacing * ca.sum1(slack_r)))
    if limits.cut_curvature > 0.0:
        # The limits stay above comfort: their slacks are weighted up by as much as the cutting terms.
        objective += (_CUT_WEIGHT * (ca.sumsqr(curvature) + _CUT_RATE_WEIGHT * ca.sumsqr(rate))
                      + (_CUT_WEIGHT - 1.0) * _SLACK_PENALTY * ca.sum1(slack_k))
    solver = ca.nlpsol("line_smoother", "ipopt", {"x": ca.vertcat(d, slack_k, slack_r), "f": objective, "g": g},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 500,
                        "ipopt.tol": 1e-8})
    slack_count = 2 * n - 5
    result = solver(x0=np.zeros(m + slack_count), lbx=np.concatenate((low[index], np.zeros(slack_count))),
                    ubx=np.concatenate((high[index], np.full(slack_count, np.inf))), lbg=lbg, ubg=ubg)
    solution = np.zeros(len(line))
    solution[index] = np.asarray(result["x"]).ravel()[:len(index)]
    return np.clip(solution, low, high)


def smooth_line(points: np.ndarray, left: np.ndarray, right: np.ndarray, limits: LineLimits,
                keep: np.ndarray | None = None) -> SmoothedLine:
    """The line ``points`` (m, ``(N, 2)``) smoothed within the offsets ``left`` > 0 > ``right`` (m, per
    vertex, positive left) where it breaks ``limits``; see the module docstring. ``keep`` are arc lengths
    (m) of the input line that the output must hold a vertex for (step joins), in windows too."""
    points = np.asarray(points, dtype=np.float64)
    s = cumulative_arc_length(points)
    length = float(s[-1])
    if len(points) < 3 or length <= 0.0:
        return SmoothedLine(points, s, (), 0.0)
    windows = _windows(s, _violations(points, limits), limits.window, length)
    if not windows:
        return SmoothedLine(points, s, (), 0.0)
    keep = np.asarray([] if keep is None else keep, dtype=np.float64)

    pieces, sources = [], []
    done = -math.inf  # input arc length up to which the output is built
    gap = limits.min_segment
    for lo, hi in windows:
        lo, hi = _nearby_vertex(s, lo, gap), _nearby_vertex(s, hi, gap)
        outside = (s > done) & (s < lo)
        pieces.append(points[outside])
        sources.append(s[outside])
        count = max(2, int(math.ceil((hi - lo) / limits.spacing)))
        grid = np.linspace(lo, hi, count + 1)
        joins = keep[(keep > lo) & (keep < hi)]
        if len(joins) and gap > 0.0:
            far = np.min(np.abs(grid[:, None] - joins[None, :]), axis=1) >= gap
            far[[0, -1]] = True
            grid = grid[far]
        grid = np.union1d(grid, joins)
        # Two input vertices on each side anchor the window's ends (its curvature there is judged
        # with them as neighbours); they stay where they are.
        before = np.flatnonzero(s < grid[0])[-2:]
        after = np.flatnonzero(s > grid[-1])[:2]
        anchor_s = np.concatenate((s[before], grid, s[after]))
        line = np.concatenate((points[before], interpolate_polyline(points, grid), points[after]))
        heading = polyline_heading(line)
        normals = np.column_stack((-np.sin(heading), np.cos(heading)))
        band_left = np.interp(anchor_s, s, left) - limits.clearance
        band_right = np.interp(anchor_s, s, right) + limits.clearance
        middle = 0.5 * (band_left + band_right)
        low, high = np.minimum(band_right, middle), np.maximum(band_left, middle)
        low, high = (np.clip(low, -limits.max_offset, limits.max_offset),
                     np.clip(high, -limits.max_offset, limits.max_offset))
        free = np.zeros(len(line), dtype=bool)
        # The window's own end points stay too, where the line goes on beyond them; at the line's ends
        # (a route ending just after a turn) they move with the rest.
        free[len(before) + (1 if len(before) else 0):len(before) + len(grid) - (1 if len(after) else 0)] = True
        offsets = _solve_offsets(line, normals, np.where(free, low, 0.0), np.where(free, high, 0.0), free, limits)
        moved = line + offsets[:, None] * normals
        inner = slice(len(before), len(before) + len(grid))
        done = float(grid[-1])
        if limits.cut_curvature > 0.0 and _turns_tighter(moved, points[(s >= anchor_s[0]) & (s <= anchor_s[-1])],
                                                         limits.max_curvature):
            # Cutting is comfort, not drivability: a window it would make turn tighter than its own line
            # (and than the target) keeps the input's vertices (a narrow band near a real map's tight turn
            # traded 6 % more curvature for a gentler rate, and the line became impassable there).
            kept = (s >= grid[0]) & (s <= grid[-1])
            pieces.append(points[kept])
            sources.append(s[kept])
            continue
        pieces.append(moved[inner])
        sources.append(grid)
    rest = s > done
    pieces.append(points[rest])
    sources.append(s[rest])
    smoothed = np.concatenate(pieces)
    source_s = np.concatenate(sources)
    max_offset = float(np.max(np.linalg.norm(smoothed - interpolate_polyline(points, source_s), axis=1)))
    return SmoothedLine(smoothed, source_s, _impassable(smoothed, limits.passable_curvature), max_offset)


def _turns_tighter(moved: np.ndarray, original: np.ndarray, target: float) -> bool:
    """Whether the window ``moved`` turns tighter anywhere than both ``original`` (the input's own vertices
    over the same span) and ``target`` (1/m), beyond a 1 % tolerance."""
    peak = float(np.abs(polyline_curvature(moved)).max()) if len(moved) >= 3 else 0.0
    before = float(np.abs(polyline_curvature(original)).max()) if len(original) >= 3 else 0.0
    return peak > 1.01 * max(before, target)


def _nearby_vertex(s: np.ndarray, at: float, gap: float) -> float:
    """``at`` (m), moved onto the input vertex nearest to it when that one is closer than ``gap``."""
    nearest = float(s[int(np.argmin(np.abs(s - at)))])
    return nearest if abs(nearest - at) < gap else at


def _impassable(points: np.ndarray, passable: float) -> tuple[tuple[float, float], ...]:
    """Arc-length spans (m) of the vertices that turn tighter than ``passable`` (1/m)."""
    s = cumulative_arc_length(points)
    tight = np.abs(polyline_curvature(points)) > passable
    spans: list[tuple[float, float]] = []
    for i in np.flatnonzero(tight):
        lo, hi = float(s[max(i - 1, 0)]), float(s[min(i + 1, len(s) - 1)])
        if spans and lo <= spans[-1][1]:
            spans[-1] = (spans[-1][0], hi)
        else:
            spans.append((lo, hi))
    return tuple(spans)


__all__ = ["LineLimits", "SmoothedLine", "curvature_rate", "smooth_line"]
