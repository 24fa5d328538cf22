"""Solve-time benchmark of the trajectory supervision over a fixed replanning sequence (no ROS).

The sequence is the test-track scenario's references: the safety fallback planner drives the
test track from (300, 0) heading east at 10 m/s along the route through the straight and the
50 m curve, and each 0.1 s cycle's input (reference, ego state, objects) is recorded once, the
ego advanced along the fallback's own trajectory. Every solver configuration then sees exactly
the same inputs. Obstacles are placed deterministically (seeded RNG) beside the route: parked
cars 3.5 m to the side of the corridor's reference line, slower cars ahead in the adjacent lane
and oncoming ones, all within the search radius of the plan but off the ego's lane.

Each configuration (solver kind, obstacle count, cold or warm) builds its own supervisor:

* ``warm``: one supervisor steps through the sequence in order (its own warm start);
* ``cold``: the previous-solution state is cleared before every step, as after a failure, so
  every solve starts from the reference and the measured state.

Solves run with ``lockstep=True`` so that the wall-clock budget does not fail them; the
report's ``solve_time`` (the solver's wall clock only) is what is measured, and the solves over
``params.solver.time_budget`` are counted. With ``wall=True`` they run as on the vehicle, outside
lock-step: the cycle's solves share the budget as a deadline, and each row also gives the
longest whole cycle, the longest single solver iteration and whether the one stayed within the
budget plus the other.
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import time
from dataclasses import dataclass

import numpy as np

from planning_common.maps import HDMap
from planning_common.resampling import state_at
from planning_common.scene import EgoState, ObjectClass, ObjectList, Pose2D, Route, TrackedObject, \
    TrafficLightStates
from planning_common.trajectory import Trajectory
from planning_common.vehicle import VehicleParams, load_vehicle
from planning_common.planning import PlanningInput
from trajectory_supervision_node.core import TrajectorySupervisor
from trajectory_supervision_node.params import SolverKind, SupervisionParams, load_supervision_params

#: Replanning period (s) of the recorded sequence.
CYCLE = 0.1
#: Lateral offset (m) of the objects from the corridor's reference line (the adjacent lane / shoulder).
SIDE_OFFSET = 3.5
START = Pose2D(300.0, 0.0, 0.0)
GOAL = Pose2D(400.0, 100.0, math.pi)
START_SPEED = 10.0  # m/s
SEED = 20240607
MODES = ("cold", "warm")


@dataclass(frozen=True)
class Cycle:
    """One recorded cycle: everything the supervisor gets."""

    now: float
    reference: Trajectory
    ego: EgoState
    objects: ObjectList


@dataclass(frozen=True)
class Sequence:
    obstacles: int
    route: Route
    cycles: tuple[Cycle, ...]
    record_time: float  # s, wall time to record (fallback planning)


def place_objects(track: HDMap, route: Route, count: int, seed: int = SEED) -> tuple[TrackedObject, ...]:
    """``count`` cars at time 0, deterministic for a seed: parked on the right shoulder, slower ones
    ahead in the left (adjacent) lane and oncoming ones in it, cycling through the three kinds."""
    rng = np.random.default_rng(seed)
    corridor = track.corridor(route.lanelet_ids)
    objects = []
    for i in range(count):
        kind = i % 3
        if kind == 0:  # parked on the right shoulder, anywhere along the first 250 m (the curve included)
            s, lateral, speed, flip = rng.uniform(15.0, 250.0), -SIDE_OFFSET, 0.0, False
        elif kind == 1:  # slower, same direction, in the adjacent lane, ahead on the straight
            s, lateral, speed, flip = rng.uniform(10.0, 80.0), SIDE_OFFSET, rng.uniform(4.0, 8.0), False
        else:  # oncoming in the adjacent lane, meeting the ego on the straight
            s, lateral, speed, flip = rng.uniform(60.0, 190.0), SIDE_OFFSET, rng.uniform(6.0, 10.0), True
        p = corridor.at(s)
        x0, y0, h = float(p.x[0]), float(p.y[0]), float(p.heading[0])
        x = x0 - math.sin(h) * lateral  # left normal (-sin h, cos h) times the offset
        y = y0 + math.cos(h) * lateral
        heading = h + math.pi if flip else h
        heading = math.atan2(math.sin(heading), math.cos(heading))
        velocity = (speed * math.cos(heading), speed * math.sin(heading))
        objects.append(TrackedObject(100 + i, ObjectClass.CAR, Pose2D(x, y, heading), velocity, (0.0, 0.0),
                                     4.5, 1.8, 1.5, 1.0, ()))
    return tuple(objects)


def objects_at(objects: tuple[TrackedObject, ...], t: float) -> ObjectList:
    """The objects moved by constant velocity to time ``t`` (s)."""
    return ObjectList(t, tuple(dataclasses.replace(
        obj, pose=Pose2D(obj.pose.x + obj.velocity[0] * t, obj.pose.y + obj.velocity[1] * t, obj.pose.heading))
        for obj in objects))


def record_sequence(track: HDMap, cycles: int, obstacles: int, vehicle: VehicleParams | None = None,
                    seed: int = SEED) -> Sequence:
    """Drive the fallback planner through ``cycles`` cycles and record each cycle's inputs."""
    from safety_fallback_node.core import FallbackPlanner, load_fallback_params

    started = time.perf_counter()
    route = track.plan_route(START, GOAL).to_route(0.0)
    planner = FallbackPlanner(track, load_fallback_params(), vehicle)
    initial = place_objects(track, route, obstacles, seed)
    ego = EgoState(0.0, START, START_SPEED, 0.0, 0.0, 0.0)
    recorded = []
    for k in range(cycles):
        t = k * CYCLE
        objects = objects_at(initial, t)
        output = planner.plan(PlanningInput(now=t, ego=ego, objects=objects, lights=TrafficLightStates(t, ()),
                                            route=route))
        reference = output.trajectory
        if reference is None:
            raise RuntimeError(f"fallback published nothing at t = {t:.1f} s: {output.reason}")
        recorded.append(Cycle(t, reference, ego, objects))
        nxt = state_at(reference, t + CYCLE - reference.stamp, extrapolate=True)
        ego = EgoState(t + CYCLE, Pose2D(nxt["x"], nxt["y"], nxt["heading"]), nxt["velocity"], nxt["acceleration"],
                       nxt["velocity"] * nxt["curvature"], nxt["steering_angle"])
    return Sequence(obstacles, route, tuple(recorded), time.perf_counter() - started)


def _percentile(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) if values.size else float("nan")


def run_configuration(track: HDMap, params: SupervisionParams, vehicle: VehicleParams, sequence: Sequence,
                      mode: str, wall: bool = False) -> dict:
    """Step one freshly built supervisor through the sequence; one result row. ``wall``: outside
    lock-step, so the wall-time budget caps each cycle."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    started = time.perf_counter()
    supervisor = TrajectorySupervisor(track, params, vehicle)
    build_time = time.perf_counter() - started
    times, iterations, successes, over_budget, reasons, cycle_times = [], [], 0, 0, {}, []
    for cycle in sequence.cycles:
        if mode == "cold":
            supervisor.forget()  # as after a failure: the next solve starts from the reference
        cycle_started = time.perf_counter()
        report = supervisor.plan(PlanningInput(cycle.now, cycle.ego, cycle.objects, None, sequence.route,
                                               reference=cycle.reference, lockstep=not wall)).report
        cycle_times.append(time.perf_counter() - cycle_started)
        times.append(report.solve_time)
        iterations.append(report.iterations)
        successes += bool(report.success)
        over_budget += bool(report.solve_time > params.solver.time_budget)
        if not report.success:
            reasons[report.reason] = reasons.get(report.reason, 0) + 1
    t_ms = np.asarray(times) * 1e3
    its = np.asarray(iterations)
    n = len(times)
    return {
        "solver": solver_label(params), "jit": params.solver.jit, "obstacles": sequence.obstacles,
        "max_objects": params.obstacles.max_objects, "mode": mode, "cycles": n,
        "build_time_s": build_time,
        "solve_ms_median": _percentile(t_ms, 50), "solve_ms_p95": _percentile(t_ms, 95),
        "solve_ms_p99": _percentile(t_ms, 99), "solve_ms_max": float(t_ms.max()) if n else float("nan"),
        "solve_ms_mean": float(t_ms.mean()) if n else float("nan"),
        "iterations_median": float(np.median(its)) if n else float("nan"),
        "iterations_max": int(its.max()) if n else 0,
        "success_rate": successes / n if n else float("nan"),
        "over_budget": over_budget, "time_budget_ms": params.solver.time_budget * 1e3,
        "failure_reasons": reasons, "wall": wall,
        "cycle_ms_max": 1e3 * max(cycle_times, default=float("nan")),
        "longest_iteration_ms": 1e3 * supervisor.longest_iteration,
        "within_budget_plus_one_iteration": bool(max(cycle_times, default=0.0)
                                                 <= params.solver.time_budget + supervisor.longest_iteration),
        "solve_times_ms": [float(v) for v in t_ms], "iterations": [int(v) for v in its],
    }


def machine() -> dict:
    return {"cpu_count": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor(),
            "python": platform.python_version()}


#: Solver settings the bench compares: the shipped one (fatrop warm, Ipopt cold and retry) and each
#: solver alone for every solve.
SOLVER_SETTINGS: dict[str, tuple[SolverKind, SolverKind]] = {
    "fatrop+ipopt": (SolverKind.fatrop, SolverKind.ipopt),
    "fatrop": (SolverKind.fatrop, SolverKind.fatrop),
    "ipopt": (SolverKind.ipopt, SolverKind.ipopt),
}


def solver_label(params: SupervisionParams) -> str:
    """``fatrop`` / ``ipopt`` when one solver does every solve, else ``WARM+COLD``."""
    warm, cold = params.solver.kind.value, params.solver.cold_kind.value
    return warm if warm == cold else f"{warm}+{cold}"


def run_bench(*, solvers=tuple(SOLVER_SETTINGS), obstacles=(0, 5, 15), cycles: int = 250, modes=MODES,
              params: SupervisionParams | None = None, vehicle: VehicleParams | None = None,
              on_row=None, jit: bool | None = None, wall: bool = False) -> dict:
    """Every (solver, obstacle count, mode) configuration over the fixed sequence.

    ``solvers`` are keys of ``SOLVER_SETTINGS``. ``params`` defaults to the shipped supervision
    parameters; per configuration only ``solver.kind``, ``solver.cold_kind`` and ``obstacles.max_objects`` (= the obstacle count, so the problem has a slot
    for each object) change. ``jit`` (if not None) sets ``solver.jit``: compiled NLP functions,
    cached (the first build of each problem compiles; its ``build_time_s`` includes that).
    ``on_row`` is called with each row as it completes.
    """
    base = params or load_supervision_params()
    if jit is not None:
        base = dataclasses.replace(base, solver=dataclasses.replace(base.solver, jit=jit))
    vehicle = vehicle or load_vehicle()
    track = HDMap.load_shipped("test_track")
    rows, sequences = [], {}
    for count in obstacles:
        sequences[count] = record_sequence(track, cycles, count, vehicle)
    for kind in solvers:
        for count in obstacles:
            warm, cold = SOLVER_SETTINGS[kind]
            p = dataclasses.replace(base, solver=dataclasses.replace(base.solver, kind=warm, cold_kind=cold),
                                    obstacles=dataclasses.replace(base.obstacles, max_objects=count))
            for mode in modes:
                row = run_configuration(track, p, vehicle, sequences[count], mode, wall)
                rows.append(row)
                if on_row is not None:
                    on_row(row)
    ego_end = {count: {"x": seq.cycles[-1].ego.pose.x, "y": seq.cycles[-1].ego.pose.y,
                       "velocity": seq.cycles[-1].ego.velocity, "record_time_s": seq.record_time}
               for count, seq in sequences.items()}
    return {"machine": machine(), "cycles": cycles, "cycle_s": CYCLE, "seed": SEED, "sequence_end": ego_end,
            "rows": rows}


TABLE_HEADER = ("| solver | obstacles | mode | build s | median ms | p95 ms | p99 ms | max ms | iter med/max "
                "| success % | over budget |")


def table_row(row: dict) -> str:
    return (f"| {row['solver']} | {row['obstacles']} | {row['mode']} | {row['build_time_s']:.2f} "
            f"| {row['solve_ms_median']:.1f} | {row['solve_ms_p95']:.1f} | {row['solve_ms_p99']:.1f} "
            f"| {row['solve_ms_max']:.1f} | {row['iterations_median']:g}/{row['iterations_max']} "
            f"| {100 * row['success_rate']:.0f} | {row['over_budget']}/{row['cycles']} |")


WALL_HEADER = ("| solver | obstacles | mode | budget ms | longest cycle ms | longest iteration ms | overrun ms "
               "| within budget + 1 iteration |")


def wall_row(row: dict) -> str:
    overrun = max(row["cycle_ms_max"] - row["time_budget_ms"], 0.0)
    return (f"| {row['solver']} | {row['obstacles']} | {row['mode']} | {row['time_budget_ms']:.0f} "
            f"| {row['cycle_ms_max']:.1f} | {row['longest_iteration_ms']:.2f} | {overrun:.1f} "
            f"| {'yes' if row['within_budget_plus_one_iteration'] else 'NO'} |")
