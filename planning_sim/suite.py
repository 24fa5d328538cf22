"""Run every shipped scenario, or scenario files, against one or more stacks and tabulate the results
(``hplan suite``).

A suite is a list of work items, one per (stack, scenario) pair, in the order of the stacks and then of the
scenarios. They run in this process one after the other (``workers=1``), in a pool of spawned processes
(rclpy does not survive a fork), or as tasks on a Ray cluster; every worker process holds a ROS domain id
of its own, so that concurrent drives never hear each other. The simulator's lock-step makes a drive's
outcome independent of how loaded the machine is, so the rows are the same whatever the parallelism, apart
from the fields that measure wall time (``WALL_CLOCK_FIELDS``); they come back in the items' order,
whatever finished first.
"""

from __future__ import annotations

import os
import platform
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from importlib.util import find_spec
from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from planning_common.isolation import isolate_environment
from planning_common.provenance import git_state, shown_path
from planning_sim.scenario import (MissingDataError, Scenario, ScenarioError, load_scenario, load_shipped_scenario,
                                   shipped_scenario_path, shipped_scenarios)
from planning_sim.stacks import PLANNER_NODE, SWITCH_NODE, Stack, with_events_folder, with_model

#: Row and summary fields whose values measure wall time -- the machine's speed and load, and with them the
#: parallelism -- rather than the simulated drive: two runs of the same suite may differ in these and in
#: nothing else. A field added later that depends on wall time (a node's cycle latency) belongs here. Missed
#: deadlines are not among them: a missed lock-step deadline changes the drive, and a clean run has none.
WALL_CLOCK_FIELDS: tuple[str, ...] = ("wall_time_s", "wall_breakdown_s", "node_cycle_ms")

#: Where ``hplan suite --ray`` takes "start a Ray instance on this machine" instead of a cluster's address.
LOCAL_RAY = "local"


def without_wall_clock(value):
    """``value`` (a row, a summary, any JSON-like structure) without the ``WALL_CLOCK_FIELDS``, at any depth."""
    if isinstance(value, dict):
        return {key: without_wall_clock(item) for key, item in value.items() if key not in WALL_CLOCK_FIELDS}
    if isinstance(value, list):
        return [without_wall_clock(item) for item in value]
    return value


#: The overall score's weighted terms (nuPlan's closed-loop score in spirit), each in [0, 1]: weight, and the
#: term of a row. The gates (``SCORE_GATES``) multiply the weighted mean.
SCORE_TERMS: tuple[tuple[str, float, Callable[[dict], float]], ...] = (
    ("progress", 5.0, lambda row: row["progress_ratio"] if row["progress_ratio"] is not None else 0.0),
    ("time_to_collision", 5.0, lambda row: float(row["min_ttc_s"] is None or row["min_ttc_s"] >= MIN_TTC)),
    ("speed_limit_compliance", 4.0, lambda row: 1.0 - _share_of_run(row, "speed_limit_exceedance_s")),
    ("comfort", 2.0, lambda row: float(bool(row["comfortable"]))),
    ("lane_keeping", 2.0, lambda row: 1.0 - _share_of_run(row, "lane_departure_s")),
)

#: Row counts that make the score 0 when any is above 0.
SCORE_GATES: tuple[str, ...] = ("at_fault_collisions", "red_light_violations", "right_of_way_violations")

#: s: nuPlan's bound on the time to collision (``time_to_collision_within_bound``).
MIN_TTC = 0.95

#: The progress ratio's reference drives below this (m) count as standing still: any progress is full progress.
MIN_REFERENCE_PROGRESS = 1.0


def _share_of_run(row: dict, key: str) -> float:
    duration = row["summary"]["metrics"]["duration"] or 0.0
    return min(1.0, row[key] / duration) if duration > 0.0 else 0.0


def scenario_score(row: dict) -> float:
    """The row's score in [0, 1]: 0 with any ``SCORE_GATES`` count, else the ``SCORE_TERMS``' weighted mean."""
    if any(row[gate] for gate in SCORE_GATES):
        return 0.0
    return sum(weight * term(row) for _, weight, term in SCORE_TERMS) / sum(weight for _, weight, _ in SCORE_TERMS)


def progress_ratio(progress: float | None, reference: dict | None) -> float | None:
    """min(1, the stack's route progress / the reference drive's); None without a reference."""
    if reference is None or reference.get("progress_m") is None or progress is None:
        return None
    if reference["progress_m"] < MIN_REFERENCE_PROGRESS:
        return 1.0
    return max(0.0, min(1.0, progress / reference["progress_m"]))


def result_row(summary: dict) -> dict:
    """The suite's per-scenario record: the issue's fixed keys, then the full summary. The reference drive,
    the progress ratio and the score are added once every drive is in (``with_reference``)."""
    metrics = summary["metrics"]
    return {
        "scenario": summary["scenario"],
        "success": summary["success"],
        "collisions": metrics["collisions"],
        "at_fault_collisions": metrics["at_fault_collisions"],
        "not_at_fault_collisions": metrics["not_at_fault_collisions"],
        "min_ttc_s": metrics["min_ttc"],
        "red_light_violations": metrics["red_light_violations"],
        "right_of_way_violations": metrics["right_of_way_violations"],
        "speed_limit_exceedance_s": metrics["speed_limit_exceedance_time"],
        "lane_departure_s": metrics["lane_departure_time"],
        "progress_m": metrics["progress"],
        "time_to_goal_s": metrics["time_to_goal"],
        "max_abs_long_accel": metrics["max_abs_longitudinal_acceleration"],
        "max_abs_lat_accel": metrics["max_abs_lateral_acceleration"],
        "max_abs_jerk": metrics["max_abs_longitudinal_jerk"],
        "rms_long_accel": metrics["rms_longitudinal_acceleration"],
        "rms_lat_accel": metrics["rms_lateral_acceleration"],
        "rms_jerk": metrics["rms_longitudinal_jerk"],
        "max_abs_yaw_rate": metrics["max_abs_yaw_rate"],
        "comfortable": metrics["comfortable"],
        "comfort_exceedances": metrics["comfort_exceedances"],
        "standstills": len(metrics["standstills"]),
        "max_abs_stopping_error_m": metrics["max_abs_stopping_error"],
        "unplanned_standstills": metrics["unplanned_standstills"],
        "min_stop_line_gap_m": min((s["stop_line_gap"] for s in metrics["standstills"]
                                    if s["stop_line_gap"] is not None), default=None),
        "max_creep_at_standstill_m": metrics["max_creep_at_standstill"],
        "fallback_share": summary["fallback_share"],
        "supervision_failures": summary.get("supervision_failures", {}),
        "node_cycle_ms": summary.get("node_cycle_ms", {}),  # wall clock: p50 and p99 per node
        "lateral_error_rms_m": summary["lateral_error_rms"],
        # the learned reference vs the supervised trajectory (stacks with a learned planner and a supervision)
        "reference_deviation_median_m": (summary.get("reference_deviation") or {}).get("median_m"),
        "failures": summary["failures"],
        "missed_deadlines": len(summary["missed_deadlines"]),
        "node_deaths": summary.get("node_deaths", {}),
        "summary": summary,
    }


def stopping_figures(rows: Iterable[dict]) -> dict:
    """The stopping error (m, where the ego came to rest minus where its plan said, along the plan) over
    every standstill of the suite: count, median, p99 and max of its magnitude, and the standstills
    without a plan to compare with."""
    standstills = [s for row in rows for s in row["summary"]["metrics"]["standstills"]]
    errors = np.abs([s["planned_error"] for s in standstills if s["planned_error"] is not None])
    figures = {"standstills": len(standstills), "compared": int(errors.size),
               "unplanned": len(standstills) - int(errors.size)}
    if errors.size:
        figures.update(median=float(np.median(errors)), p99=float(np.percentile(errors, 99)), max=float(errors.max()))
    return figures


def scenario_files(paths: Iterable[str | Path]) -> list[Path]:
    """Scenario files: each path that is a file, and the ``*.yaml`` files below each folder (recursively,
    sorted), e.g. what ``hplan data import`` or ``hplan data expert`` wrote. ValueError for a path
    that does not exist or a folder without any."""
    found: list[Path] = []
    for path in map(Path, paths):
        if path.is_file():
            found.append(path)
        elif path.is_dir():
            below = sorted(path.rglob("*.yaml"))
            if not below:
                raise ValueError(f"{path}: no scenario files (*.yaml) below it")
            found += below
        else:
            raise ValueError(f"{path}: no such file or folder")
    return list(dict.fromkeys(found))


# --------------------------------------------------------------------------- scenarios and work items


def load_suite_scenarios(sources: Iterable[str | Path], on_skip: Callable[[dict], None] | None = None,
                         ) -> tuple[list[tuple[str | Path, Scenario]], list[dict]]:
    """``([(source, scenario), ...], skipped)`` for shipped names or scenario files (``Path``). A scenario whose
    data is absent (a real map beside the project, ``MissingDataError``), or a file that is no valid
    scenario, is skipped with the reason (``{"scenario", "reason"}``), never silently. ValueError naming both
    files when two scenarios have the same name: the name keys the rows, the logs and the recordings."""
    loaded, skipped, files_by_name = [], [], {}
    for source in sources:
        try:
            scenario = load_scenario(source) if isinstance(source, Path) else load_shipped_scenario(source)
        except (MissingDataError, ScenarioError, OSError) as error:  # absent data, a malformed or unreadable file
            skipped.append({"scenario": str(source), "reason": str(error)})
            if on_skip is not None:
                on_skip(skipped[-1])
            continue
        file = source if isinstance(source, Path) else shipped_scenario_path(source)
        if scenario.name in files_by_name:
            raise ValueError(f"two scenarios are named {scenario.name!r}: {files_by_name[scenario.name]} and {file} "
                             "(scenario names key the suite's rows; rename one)")
        files_by_name[scenario.name] = file
        loaded.append((source, scenario))
    return loaded, skipped


@dataclass(frozen=True)
class WorkItem:
    """One scenario driven by one stack: everything a worker process (or a Ray task on another machine)
    needs, as plain picklable values; the scenario is loaded again where it runs."""

    stack: Stack  # as it drives this scenario: model and events folder applied
    scenario: str | Path  # a shipped scenario's name (each machine's own copy), or a file (absolute)
    name: str  # the scenario's name, its row's key
    engine: str
    log_dir: Path | None = None
    record: Path | None = None

    def error_entry(self, error: str) -> dict:
        return {"stack": self.stack.name, "scenario": self.name, "error": error}


@dataclass(frozen=True)
class ReferenceItem:
    """One scenario's reference drive, what the stacks' progress is measured against: the logged ego's
    progress where the scenario has one (an imported real log, ``Scenario.reference_progress``), else the
    privileged expert driven in process (``planning_sim.expert.drive_episode``; no ROS)."""

    scenario: str | Path
    name: str

    def error_entry(self, error: str) -> dict:
        return {"stack": "reference", "scenario": self.name, "error": error}


#: What a worker drives: a stack on a scenario, or a scenario's reference drive.
Item = WorkItem | ReferenceItem


def _load(source: str | Path) -> Scenario:
    return load_scenario(source) if isinstance(source, Path) else load_shipped_scenario(source)


def reference_drive(item: ReferenceItem) -> dict:
    """``{"source": "logged ego" | "expert", "progress_m", "time_to_goal_s"}`` of the item's scenario."""
    scenario = _load(item.scenario)
    if scenario.reference_progress is not None:
        return {"source": "logged ego", "progress_m": scenario.reference_progress, "time_to_goal_s": None}
    from planning_sim.expert import drive_episode
    from planning_sim.world import World

    metrics = drive_episode(World(scenario)).summary["metrics"]
    return {"source": "expert", "progress_m": metrics["progress"], "time_to_goal_s": metrics["time_to_goal"]}


def drive(item: Item) -> dict:
    """The item's result row (``result_row``), or a reference item's drive (``reference_drive``); raises what
    the drive raised."""
    if isinstance(item, ReferenceItem):
        return reference_drive(item)
    from planning_sim.run import run_scenario  # rclpy: only where a drive runs

    from planning_sim.node import SimulatorParams

    return result_row(run_scenario(_load(item.scenario), stack=item.stack, log_dir=item.log_dir, engine=item.engine,
                                   record=item.record, params=SimulatorParams(node_statistics=True)))


def error_line(error: BaseException) -> str:
    """The last line of ``error``'s traceback, e.g. ``ValueError: ...``."""
    return traceback.format_exception_only(type(error), error)[-1].strip()


def drive_or_report(item: Item) -> dict:
    """``{"row": row}``, or ``{"error": the traceback's last line}`` when the drive raised: one failed scenario
    is one error entry of its run, not a lost suite."""
    try:
        return {"row": drive(item)}
    except Exception as error:  # noqa: BLE001 -- any failure of one drive is reported, and the rest go on
        return {"error": error_line(error)}


_own_domain_id: int | None = None


def claim_own_domain() -> int:
    """This worker process's own ROS domain id, claimed at its first call and held for the process's life,
    with localhost-only discovery (``isolate_environment``). A worker inherits its parent's id, which the
    parent and the other workers use too: it must not keep it."""
    global _own_domain_id
    if _own_domain_id is None:
        os.environ.pop("ROS_DOMAIN_ID", None)
        _own_domain_id = int(isolate_environment()["ROS_DOMAIN_ID"])
    return _own_domain_id


def drive_isolated(item: Item) -> dict:
    """``drive_or_report`` in this worker process's own ROS domain (pool workers, Ray tasks), with the
    worker's ``pid`` and ``ros_domain_id``."""
    domain_id = claim_own_domain()
    return {**drive_or_report(item), "pid": os.getpid(), "ros_domain_id": domain_id}


# --------------------------------------------------------------------------- where the items run


def run_in_this_process(items: Sequence[Item], on_done: Callable[[int, dict], None]) -> None:
    """One item after the other, in this process and its ROS domain; ``on_done(index, outcome)`` after each."""
    for index, item in enumerate(items):
        on_done(index, drive_or_report(item))


def run_in_pool(items: Sequence[Item], workers: int, on_done: Callable[[int, dict], None]) -> None:
    """A pool of ``workers`` spawned processes (rclpy does not survive a fork), each in its own ROS domain;
    ``on_done(index, outcome)`` as each item finishes."""
    if not items:
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(drive_isolated, item): index for index, item in enumerate(items)}
        for future in as_completed(futures):
            try:
                outcome = future.result()
            except Exception as error:  # noqa: BLE001 -- a worker process died (BrokenProcessPool) or pickling failed
                outcome = {"error": error_line(error)}
            on_done(futures[future], outcome)


def import_ray():
    """The ``ray`` module, with its usage statistics off; ``RuntimeError`` saying how to install it."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"  # read when ray is imported: nothing is reported anywhere
    try:
        import ray
    except ImportError:
        raise RuntimeError("--ray needs the ray package: .venv/bin/pip install -r requirements.lock "
                           "(or pip install ray; see requirements.in)") from None
    return ray


def run_on_ray(items: Sequence[Item], address: str, workers: int, on_done: Callable[[int, dict], None]) -> None:
    """Every item as a Ray task (one CPU each) that drives its scenario in its worker's own ROS domain and
    returns the row. ``address`` ``local``: a Ray instance on this machine with ``workers`` CPUs, bound to
    loopback, without dashboard; else a running cluster's address (``ray.init(address=...)``; every node needs
    this project installed, and the scenario files at the same paths)."""
    if not items:
        return
    ray = import_ray()
    if address == LOCAL_RAY:
        ray.init(num_cpus=workers, _node_ip_address="127.0.0.1", include_dashboard=False)
    else:
        ray.init(address=address)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(drive_isolated)
        pending = {task.remote(item): index for index, item in enumerate(items)}
        while pending:
            [ready], _ = ray.wait(list(pending), num_returns=1)
            index = pending.pop(ready)
            try:
                outcome = ray.get(ready)
            except Exception as error:  # noqa: BLE001 -- the task's worker died (ray.exceptions.WorkerCrashedError)
                outcome = {"error": error_line(error)}
            on_done(index, outcome)
    finally:
        ray.shutdown()


# --------------------------------------------------------------------------- the suite


def _planner_params(overrides: Mapping[str, object]):
    """The behaviour planner's core parameters as a node with these ROS overrides loads them."""
    from behavior_planner_node.core import load_planner_params

    return load_planner_params(overrides.get("params_file") or None)


def model_provenance(selected: Stack) -> dict | None:
    """The behaviour planner's model as ``selected`` runs it -- ``{"file", "backend", "name", "version",
    "sha256"}`` -- or ``{"file", "error"}`` where it cannot be opened (the node refuses to start, and the
    stack drives on its fallback); None for a stack without a planner."""
    from behavior_planner_node.inference import open_backend
    from behavior_planner_node.model_file import ModelFileError

    planner = next((node for node in selected.nodes if node.name == PLANNER_NODE), None)
    if planner is None:
        return None
    overrides = dict(planner.parameters)
    params = _planner_params(overrides)
    model, backend = overrides.get("model") or params.model_path, overrides.get("backend") or params.backend
    try:
        info = open_backend(model, backend).info  # the node's own resolution of a folder to the file it reads
    except ModelFileError as error:
        return {"file": shown_path(model), "error": str(error)}
    return {"file": shown_path(info.path), "backend": backend, "name": info.name, "version": info.version,
            "sha256": info.sha256}


def parameter_files(stacks: Sequence[Stack]) -> dict[str, str]:
    """The sha256 of every parameter file the stacks' nodes read: each node's ``params_file`` (default: its
    package's ``config/params.yaml``), its ``vehicle_file`` (default: the shipped vehicle file) and, for
    the behaviour planner, the scene-encoder file its ``scene_encoder`` names (where it names none, the
    planner encodes as its model file records, and the model's hash covers that)."""
    from behavior_planner_node.model_file import file_sha256
    from planning_common.vehicle import default_vehicle_file

    files: list[Path] = []
    for node in (node for selected in stacks for node in selected.nodes):
        overrides = dict(node.parameters)
        package = find_spec(node.module.split(".")[0])  # None: not installed, the drive itself reports it
        shipped = Path(package.origin).parent / "config" / "params.yaml" if package is not None else None
        if overrides.get("params_file"):
            files.append(Path(overrides["params_file"]))
        elif shipped is not None and shipped.is_file():  # the simulator's own helper nodes read none
            files.append(shipped)
        files.append(Path(overrides.get("vehicle_file") or default_vehicle_file()))
        if node.name == PLANNER_NODE:
            named = overrides.get("scene_encoder") or _planner_params(overrides).scene_encoder
            if named:
                files.append(Path(named))
    return {shown_path(file): file_sha256(file) for file in dict.fromkeys(files)}


def provenance(stacks: Sequence[Stack], scenarios: Sequence[tuple[str | Path, Scenario]], *, engine: str,
               workers: int, ray: str | None) -> dict:
    """What made a suite's results: the checkout's commit (and whether tracked files differ from it), each
    stack's model, the parameter files, each scenario's file and seed, the engine and the parallelism.
    Nothing names the machine: a cluster's address is recorded as ``ray-cluster`` only."""
    from behavior_planner_node.model_file import file_sha256

    def described(source: str | Path, scenario: Scenario) -> dict:
        file = source if isinstance(source, Path) else shipped_scenario_path(source)
        return {"file": shown_path(file), "sha256": file_sha256(file), "seed": scenario.seed}

    distribution = ("this process" if workers == 1 and ray is None else "process pool" if ray is None
                    else "ray-local" if ray == LOCAL_RAY else "ray-cluster")
    return {
        "git": git_state(),
        "models": {selected.name: model_provenance(selected) for selected in stacks
                   if any(node.name == PLANNER_NODE for node in selected.nodes)},
        "parameter_files": parameter_files(stacks),
        "scenarios": {scenario.name: described(source, scenario) for source, scenario in scenarios},
        "engine": engine,
        "workers": None if distribution == "ray-cluster" else workers,  # a cluster's own CPUs decide there
        "distribution": distribution,
        "python": platform.python_version(),
    }


def prepared_stacks(stacks: Sequence[Stack], *, events: Path | None, model: Path | None) -> list[Stack]:
    """The stacks with ``model`` given to those with a behaviour planner; ValueError naming the node when none
    has one that ``model`` or ``events`` (the switch's fallback-event bags) needs."""
    names = ", ".join(selected.name for selected in stacks)
    if events is not None and not any(node.name == SWITCH_NODE for s in stacks for node in s.nodes):
        raise ValueError(f"stack(s) {names} have no {SWITCH_NODE} node: they record no fallback events")
    if model is None:
        return list(stacks)
    if not any(node.name == PLANNER_NODE for s in stacks for node in s.nodes):
        raise ValueError(f"stack(s) {names} have no {PLANNER_NODE} node: they run no learned model")
    return [with_model(s, model) if any(node.name == PLANNER_NODE for node in s.nodes) else s for s in stacks]


def work_items(stacks: Sequence[Stack], scenarios: Sequence[tuple[str | Path, Scenario]], *, engine: str,
               log_dir: Path | None, events: Path | None, record: Path | None) -> list[WorkItem]:
    """One item per stack and scenario, stacks first. Per-scenario folders are ``DIR/<scenario>/`` for one
    stack (as ``hplan retrain`` expects them) and ``DIR/<stack>/<scenario>/`` for several."""
    def folder(root: Path | None, selected: Stack, scenario: Scenario) -> Path | None:
        if root is None:
            return None
        return root.resolve() / (selected.name if len(stacks) > 1 else "") / scenario.name

    items = []
    for selected in stacks:
        for source, scenario in scenarios:
            driven = selected
            if events is not None and any(node.name == SWITCH_NODE for node in selected.nodes):
                driven = with_events_folder(selected, folder(events, selected, scenario))
            items.append(WorkItem(driven, source.resolve() if isinstance(source, Path) else source, scenario.name,
                                  engine, folder(log_dir, selected, scenario), folder(record, selected, scenario)))
    return items


def run_suite(stacks: Sequence[Stack], *, scenarios: Iterable[str | Path] | None = None, log_dir: Path | None = None,
              on_result: Callable[[dict], None] | None = None, on_skip: Callable[[dict], None] | None = None,
              on_error: Callable[[dict], None] | None = None, engine: str = "ros", events: Path | None = None,
              record: Path | None = None, model: Path | None = None, workers: int = 1,
              ray: str | None = None, reference: bool = True) -> dict:
    """``{"runs": [{"stack", "engine", "results": [row, ...], "skipped": [{"scenario", "reason"}, ...],
    "errors": [{"scenario", "error"}, ...], "stopping_error": {...}}, ...], "provenance": {...}}``: every stack
    (in the given order) on the given scenarios (shipped names or scenario files, ``Path``; default: every
    shipped one), the rows in the scenarios' order. Skipped scenarios: see ``load_suite_scenarios``; a drive
    that raised is an error entry (the traceback's last line) of its run, and the rest go on.

    ``workers``: 1 drives in this process (whose environment the caller isolates), more in a pool of that many
    spawned processes, each in its own ROS domain. ``ray``: the items as Ray tasks instead (``run_on_ray``:
    ``local`` or a cluster's address). ``on_result(row)`` and ``on_error(entry)`` (each with its ``stack``) are
    called as drives finish, in whatever order they do.

    ``events``: the switch writes each scenario's fallback-event bags into ``events/<scenario>/`` (the
    retraining loop's input, ``hplan retrain --events``). ``record``: each scenario's drive is recorded into
    ``record/<scenario>/`` (``hplan retrain --recordings``). With several stacks both folders, and
    ``log_dir``, gain a ``<stack>/`` level. ``model``: the behaviour planner runs this model instead of its
    parameter file's. A stack without the node that ``events`` or ``model`` needs drives as it is; with none
    among the stacks, ValueError before the first drive.

    ``reference``: each scenario's reference drive (``ReferenceItem``) runs first, in the same way as the
    stacks' drives; each row then has its ``progress_ratio`` and ``score``, and each run its mean ``score``.
    Without it (or where the reference drive failed: an error entry of stack ``reference``) the progress
    ratio is None and counts 0 in the score."""
    if not stacks:
        raise ValueError("no stack to run")
    repeated = sorted({s.name for s in stacks if [t.name for t in stacks].count(s.name) > 1})
    if repeated:
        raise ValueError(f"stack(s) {', '.join(repeated)} given more than once: each names one run")
    if workers < 1:
        raise ValueError(f"workers {workers}: at least 1")
    stacks = prepared_stacks(stacks, events=events, model=model)
    loaded, skipped = load_suite_scenarios(scenarios or shipped_scenarios(), on_skip)
    references = [ReferenceItem(source.resolve() if isinstance(source, Path) else source, scenario.name)
                  for source, scenario in loaded] if reference else []
    items = work_items(stacks, loaded, engine=engine, log_dir=log_dir, events=events, record=record)
    # before the drives: the files as they were driven, even if the checkout changes meanwhile
    origin = provenance(stacks, loaded, engine=engine, workers=workers, ray=ray)
    everything: list[Item] = [*references, *items]  # the references first: the rows need them
    outcomes: dict[int, dict] = {}

    def done(index: int, outcome: dict) -> None:
        outcomes[index] = outcome
        item = everything[index]
        if "error" in outcome and on_error is not None:
            on_error(item.error_entry(outcome["error"]))
        if "row" in outcome and on_result is not None and isinstance(item, WorkItem):
            on_result({**outcome["row"], "stack": item.stack.name})

    if ray is not None:
        run_on_ray(everything, ray, workers, done)
    elif workers == 1:
        run_in_this_process(everything, done)
    else:
        run_in_pool(everything, workers, done)
    reference_rows = {item.name: outcomes[index].get("row") for index, item in enumerate(references)}
    reference_errors = [item.error_entry(outcomes[index]["error"]) for index, item in enumerate(references)
                        if "error" in outcomes[index]]
    runs = []
    for number, selected in enumerate(stacks):  # the items: stacks first, then scenarios
        first = len(references) + number * len(loaded)
        mine = [(everything[index], outcomes[index]) for index in range(first, first + len(loaded))]
        results = [with_reference(outcome["row"], reference_rows.get(item.name))
                   for item, outcome in mine if "row" in outcome]
        runs.append({"stack": selected.name, "engine": engine, "results": results, "skipped": skipped,
                     "errors": reference_errors + [item.error_entry(outcome["error"])
                                                   for item, outcome in mine if "error" in outcome],
                     "stopping_error": stopping_figures(results),
                     "score": float(np.mean([row["score"] for row in results])) if results else None})
    return {"runs": runs, "provenance": origin}


def with_reference(row: dict, reference: dict | None) -> dict:
    """``row`` with its scenario's reference drive, progress ratio and score."""
    row = {**row, "reference": reference, "progress_ratio": progress_ratio(row["progress_m"], reference)}
    row["score"] = scenario_score(row)
    return row


# --------------------------------------------------------------------------- tables and comparisons


def _figure(value, digits: int = 2) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


#: The markdown table's columns: heading, and the cell of a row.
TABLE_COLUMNS: tuple[tuple[str, Callable[[dict], str]], ...] = (
    ("scenario", lambda row: row["scenario"]),
    ("success", lambda row: "yes" if row["success"] else "**no**"),
    ("collisions (at fault)", lambda row: f"{row['collisions']} ({row['at_fault_collisions']})"),
    ("red-light / right-of-way violations",
     lambda row: f"{row['red_light_violations']} / {row['right_of_way_violations']}"),
    ("min TTC s", lambda row: _figure(row["min_ttc_s"])),
    ("progress m (ratio)", lambda row: f"{_figure(row['progress_m'], 1)} ({_figure(row['progress_ratio'])})"),
    ("time to goal s", lambda row: _figure(row["time_to_goal_s"])),
    ("above limit / off lanes s",
     lambda row: f"{_figure(row['speed_limit_exceedance_s'], 1)} / {_figure(row['lane_departure_s'], 1)}"),
    ("fallback share", lambda row: _figure(row["fallback_share"])),
    ("max \\|long accel\\| / \\|lat accel\\| / \\|jerk\\|",
     lambda row: " / ".join(_figure(row[key]) for key in ("max_abs_long_accel", "max_abs_lat_accel", "max_abs_jerk"))),
    ("score", lambda row: _figure(row["score"])),
)


def markdown_table(run: dict) -> str:
    """One run (``report["runs"][i]``) as a markdown table, a row per scenario, headed by its stack and
    engine; errors and skipped scenarios are listed below it."""
    lines = [f"### {run['stack']} (engine {run['engine']}, score {_figure(run.get('score'))})", "",
             "| " + " | ".join(heading for heading, _ in TABLE_COLUMNS) + " |",
             "|" + "---|" * len(TABLE_COLUMNS)]
    lines += ["| " + " | ".join(cell(row) for _, cell in TABLE_COLUMNS) + " |" for row in run["results"]]
    lines += [f"- {entry['scenario']}: **error** {entry['error']}" for entry in run.get("errors", [])]
    lines += [f"- {entry['scenario']}: skipped ({entry['reason']})" for entry in run["skipped"]]
    return "\n".join(lines) + "\n"


def markdown_report(report: dict) -> str:
    """Every run's table (``markdown_table``), one after the other."""
    return "\n".join(markdown_table(run) for run in report["runs"])


#: Row fields ``compare`` always reports when they changed at all, with their units.
KEY_FIELDS: tuple[tuple[str, str], ...] = (
    ("success", ""), ("collisions", ""), ("at_fault_collisions", ""), ("red_light_violations", ""),
    ("right_of_way_violations", ""), ("time_to_goal_s", " s"), ("progress_m", " m"), ("fallback_share", ""),
    ("score", ""))

#: Other numeric row fields are reported when they changed by more than this share of their old value.
RELATIVE_CHANGE = 0.01


def _numeric(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _shown(value, unit: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}{unit}"
    return f"{value}{unit}" if _numeric(value) else str(value)


def row_changes(before: dict, after: dict) -> list[str]:
    """What changed from ``before`` to ``after`` (two rows of one stack and scenario): every ``KEY_FIELDS``
    field that changed, then every other numeric top-level field that changed by more than
    ``RELATIVE_CHANGE`` of its old value (or appeared, or vanished); wall-clock fields are never compared."""
    before, after = without_wall_clock(before), without_wall_clock(after)
    units = dict(KEY_FIELDS)
    changes = [f"{key} {_shown(before.get(key), unit)} -> {_shown(after.get(key), unit)}"
               for key, unit in KEY_FIELDS if before.get(key) != after.get(key)]
    for key in [k for k in before if k not in units] + [k for k in after if k not in before and k not in units]:
        old, new = before.get(key), after.get(key)
        if not (_numeric(old) or _numeric(new)) or old == new:
            continue
        both = _numeric(old) and _numeric(new)
        if both and abs(new - old) <= RELATIVE_CHANGE * abs(old):
            continue
        share = f" ({(new - old) / abs(old):+.1%})" if both and old else ""
        changes.append(f"{key} {_shown(old)} -> {_shown(new)}{share}")
    return changes


def compare_reports(before: dict, after: dict, before_label: str = "A", after_label: str = "B") -> list[str]:
    """Lines saying what changed between two suite reports, per stack and scenario present in both
    (``row_changes``), and which stacks and scenarios only one of them has (or only one drove without an
    error)."""
    runs_before = {run["stack"]: run for run in before["runs"]}
    runs_after = {run["stack"]: run for run in after["runs"]}
    lines = []
    for label, stacks in ((before_label, runs_before.keys() - runs_after.keys()),
                          (after_label, runs_after.keys() - runs_before.keys())):
        if stacks:
            lines.append(f"stacks only in {label}: {', '.join(sorted(stacks))}")
    for stack_name in [name for name in runs_before if name in runs_after]:
        rows_before = {row["scenario"]: row for row in runs_before[stack_name]["results"]}
        rows_after = {row["scenario"]: row for row in runs_after[stack_name]["results"]}
        lines.append(f"stack {stack_name}:")
        unchanged = []
        for scenario in [name for name in rows_before if name in rows_after]:
            changes = row_changes(rows_before[scenario], rows_after[scenario])
            if changes:
                lines.append(f"  {scenario}: " + "; ".join(changes))
            else:
                unchanged.append(scenario)
        if unchanged:
            lines.append(f"  unchanged: {', '.join(unchanged)}")
        for label, run, rows, others in ((before_label, runs_before[stack_name], rows_before, rows_after),
                                         (after_label, runs_after[stack_name], rows_after, rows_before)):
            only = [name for name in rows if name not in others]
            if only:
                lines.append(f"  only in {label}: {', '.join(only)}")
            lines += [f"  error in {label}: {entry['scenario']}: {entry['error']}" for entry in run.get("errors", [])]
    return lines
