"""``hplan sim`` and ``hplan bench sim``: closed-loop simulation."""

from __future__ import annotations

import json
import time
from pathlib import Path

import click


def _scenario(value: str):
    """A shipped scenario's name or a scenario file; click.BadParameter with the reason otherwise."""
    from planning_sim.scenario import ScenarioError, load_scenario, shipped_scenario_path, shipped_scenarios

    try:
        path = Path(value) if value.endswith((".yaml", ".yml")) else shipped_scenario_path(value)
        return load_scenario(path)
    except KeyError:
        raise click.BadParameter(f"{value!r} is neither a scenario file nor a shipped scenario "
                                 f"({', '.join(shipped_scenarios())})") from None
    except ScenarioError as error:
        raise click.BadParameter(str(error)) from None


@click.command()
@click.argument("scenario_name", metavar="SCENARIO")
@click.option("--stack", "stack_name", default=None, help="start this stack's nodes, one process each (see --list-stacks)")
@click.option("--participant", "participants", multiple=True, metavar="NODE",
              help="an already running node to wait for, e.g. /safety_fallback (repeatable): in lock-step at "
                   "every step; with --no-lockstep until it is up and subscribed, before the start")
@click.option("--lockstep/--no-lockstep", default=True, show_default=True,
              help="advance time only when the nodes answered; --no-lockstep: step freely (see --realtime)")
@click.option("--realtime", default=0.0, show_default=True, type=click.FloatRange(min=0.0),
              help="without lock-step: simulated/wall time ratio (0 = as fast as possible)")
@click.option("--step-timeout", default=5.0, show_default=True, type=click.FloatRange(min=0.01),
              help="wall seconds to wait for a node before recording a missed deadline")
@click.option("--startup-timeout", default=30.0, show_default=True, type=click.FloatRange(min=0.1),
              help="wall seconds to wait for the nodes before the start")
@click.option("--can-sender", "can_senders", multiple=True, metavar="NODE",
              help="a --participant that sends CAN frames every cycle (the controller): in lock-step each step "
                   "waits for its frames (repeatable; a --stack's are known)")
@click.option("--can-interface", default="udp_multicast", show_default=True,
              type=click.Choice(["udp_multicast", "virtual"]), help="CAN transport to the nodes")
@click.option("--record", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="record every interface topic to this rosbag2 directory")
@click.option("--summary", "summary_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="write the metrics summary as JSON here")
@click.option("--logs", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="write each node's output to a log file in this folder")
@click.option("--engine", default="ros", show_default=True, type=click.Choice(["ros", "inprocess"]),
              help="ros: one process per node, lock-step over DDS (the deployed wiring); inprocess: the same nodes "
                   "stepped in this process, without DDS (identical commands, for scale)")
def sim(scenario_name: str, stack_name: str | None, participants: tuple[str, ...], lockstep: bool, realtime: float,
        step_timeout: float, startup_timeout: float, can_senders: tuple[str, ...], can_interface: str,
        record: Path | None, summary_path: Path | None,
        logs: Path | None, engine: str) -> None:
    """Run SCENARIO (a shipped name or a .yaml file) in the closed-loop simulator.

    With --stack, the stack's nodes are started as processes; with --participant, nodes that
    are already running are waited for. Prints the metrics summary.
    """
    from planning_common.isolation import isolate_environment
    from planning_sim.node import SimulatorParams, write_summary
    from planning_sim.run import run_scenario
    from planning_sim.stacks import stack

    scenario = _scenario(scenario_name)
    try:
        selected = stack(stack_name) if stack_name else None
    except KeyError as error:
        raise click.BadParameter(str(error.args[0]), param_hint="--stack") from None
    if lockstep and selected is None and not participants:
        raise click.UsageError("lock-step needs nodes to wait for: give --stack or --participant, or --no-lockstep")
    if engine == "inprocess":
        refused = [option for option, given in (("--participant", participants), ("--no-lockstep", not lockstep),
                                                ("--logs", logs), ("--can-interface", can_interface != "udp_multicast"))
                   if given]
        if selected is None or refused:
            raise click.UsageError("--engine inprocess runs a --stack's nodes in lock-step in this process (they log "
                                   "to its output, CAN on an in-process bus)" +
                                   (f"; it takes no {', '.join(refused)}" if refused else ""))
    isolate_environment()
    unknown = [name for name in can_senders if name not in participants]
    if unknown:
        raise click.UsageError(f"--can-sender {', '.join(unknown)}: not a --participant")
    params = SimulatorParams(lockstep=lockstep, realtime_factor=realtime, step_timeout=step_timeout,
                             startup_timeout=startup_timeout, can_senders=can_senders if lockstep else (),
                             can_interface=can_interface)
    with click.progressbar(length=int(scenario.duration * 10), label=f"simulating {scenario.name}",
                           file=click.get_text_stream("stderr")) as bar:
        def progress(now: float, _duration: float) -> None:
            bar.update(int(now * 10) - bar.pos)

        try:
            summary = run_scenario(scenario, stack=selected, participants=participants, params=params,
                                   record=record, log_dir=logs, progress=progress, engine=engine)
        except RuntimeError as error:
            raise click.ClickException(str(error)) from None
    if summary_path is not None:
        write_summary(summary, summary_path)
    click.echo(json.dumps(summary, indent=2))
    if summary.get("node_deaths"):
        raise click.ClickException(f"node processes died during the run: {summary['node_deaths']}")


def run_demo_drive(scenario_name: str, output: Path, *, stack_name: str = "hybrid", engine: str = "ros",
                   echo) -> dict:
    """Drive a scenario with a stack, recorded; print what happened."""
    from planning_common.isolation import isolate_environment
    from planning_sim.node import write_summary
    from planning_sim.run import run_scenario
    from planning_sim.scenario import load_map
    from planning_sim.stacks import stack

    scenario = _scenario(scenario_name)
    selected = stack(stack_name)
    isolate_environment()
    bag = output / "recording"
    if bag.exists():
        import shutil

        shutil.rmtree(bag)  # one demo, one recording: a stale bag would be mistaken for this run's
    echo(f"scenario {scenario.name}: {scenario.description.strip()}")
    echo(f"stack {selected.name}: {selected.description}; nodes {', '.join(selected.participants)}, "
         + ("one process each, over DDS" if engine == "ros"
            else "stepped in this process (--engine ros: a process each)"))
    summary = run_scenario(scenario, stack=selected, record=bag, log_dir=output / "logs" if engine == "ros" else None,
                           engine=engine)
    write_summary(summary, output / "summary.json")
    metrics = summary["metrics"]
    echo(f"simulated {summary['sim_time']:.1f} s in {summary['wall_time_s']:.1f} s wall, finished by {summary['finished']}; "
         f"success {summary['success']}" + (f" (failed: {summary['failures']})" if summary["failures"] else ""))
    echo(f"collisions {metrics['collisions']}, red-light violations {metrics['red_light_violations']}, "
         f"progress {metrics['progress']:.0f} m, max |a_long| {metrics['max_abs_longitudinal_acceleration']:.2f} m/s^2, "
         f"max |a_lat| {metrics['max_abs_lateral_acceleration']:.2f} m/s^2")
    if summary["fallback_share"] is not None:
        echo(f"switch decisions {summary['switch_decisions']}; lateral error RMS {summary['lateral_error_rms']:.3f} m, "
             f"max speed {summary['max_speed'] * 3.6:.1f} km/h")
    echo(f"CAN frames accepted {summary['can']['accepted_frames']}, rejected {sum(summary['can']['rejected_frames'].values())}; "
         f"missed lock-step deadlines {len(summary['missed_deadlines'])}; node processes died: {summary['node_deaths'] or 'none'}")
    for passage in metrics.get("conflict_passages", []):
        echo(f"conflict zone of lanelets {passage['route_lanelet']}/{passage['other_lanelet']}: agent "
             f"{passage['agent_id']} at {passage['agent_time']:.1f} s, ego at "
             + (f"{passage['ego_time']:.1f} s" if passage["ego_time"] is not None else "never")
             + f": {passage['first']} first")
    echo(f"recording {summary['recording']} (replay: hplan replay {summary['recording']}); summary {output / 'summary.json'}")
    if summary["node_deaths"]:
        raise click.ClickException(f"node processes died during the run: {summary['node_deaths']}")
    from planning_sim.bev import render_drive

    figures = render_drive(bag, load_map(scenario.map), output / "bev")
    echo(f"BEV snapshots {', '.join(str(p) for p in figures['snapshots'])}; animation {figures['animation']}")
    return summary


class _RunByDefault(click.Group):
    """A group whose ``run`` subcommand is also its default: ``hplan suite --stack X ...`` is
    ``hplan suite run --stack X ...``, as it was before the suite gained subcommands."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if not args or (args[0] not in self.commands and args[0] not in ctx.help_option_names):
            args = ["run", *args]
        return super().parse_args(ctx, args)


@click.group(cls=_RunByDefault)
def suite() -> None:
    """Scenario suites: `hplan suite [run] --stack NAME ... --json PATH` drives every scenario with every stack
    (see `hplan suite run --help`); `hplan suite compare A.json B.json` shows what changed between two runs."""


@suite.command("run")
@click.option("--stack", "stack_names", required=True, multiple=True,
              help="a stack to run every scenario against (repeatable: one run per stack)")
@click.option("--json", "json_path", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="write {\"runs\": [{\"stack\", \"engine\", \"results\": [...], \"skipped\", \"errors\", "
                   "\"stopping_error\"}, ...], \"provenance\": {...}} here")
@click.option("--scenario", "scenario_names", multiple=True, help="only these shipped scenarios (repeatable)")
@click.option("--scenarios", "scenario_paths", multiple=True, type=click.Path(exists=True, path_type=Path),
              help="scenario files, or folders searched recursively for them (imported real scenes, generated "
                   "scenarios), instead of the shipped ones (repeatable)")
@click.option("--logs", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="node logs, one folder per scenario (engine ros; LOGS/<stack>/<scenario> with several stacks)")
@click.option("--engine", default="ros", show_default=True, type=click.Choice(["ros", "inprocess"]),
              help="ros: one process per node, lock-step over DDS (the deployed wiring); inprocess: the same nodes "
                   "stepped in this process, without DDS (identical commands, for scale)")
@click.option("--events", "events", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="the switch writes each scenario's fallback-event bags into EVENTS/<scenario>/ (for hplan retrain "
                   "--events; EVENTS/<stack>/<scenario>/ with several stacks); default: the switch's parameter "
                   "file's folder")
@click.option("--record", "record", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="record each scenario's drive into RECORD/<scenario>/ (rosbag2; for hplan retrain --recordings; "
                   "RECORD/<stack>/<scenario>/ with several stacks)")
@click.option("--model", "model", type=click.Path(exists=True, path_type=Path), default=None,
              help="the behaviour planner runs this model (a models/<name>/ folder or a model file) instead of its "
                   "parameter file's, in every stack that has one")
@click.option("--workers", default=None, type=click.IntRange(min=1),
              help="drives at a time, each worker process in a ROS domain of its own; 1: one after the other in "
                   "this process  [default: one per CPU core]")
@click.option("--ray", "ray_address", default=None, metavar="ADDRESS",
              help="run the drives as Ray tasks instead of a process pool: 'local' starts a Ray instance on this "
                   "machine (WORKERS CPUs, loopback only, no dashboard); else the address of a running cluster "
                   "(every node needs this project installed, e.g. the same image or venv, and the scenario files "
                   "and data at the same paths)")
@click.option("--markdown", "markdown_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="also write the tables (one per stack) to this markdown file")
@click.option("--report", "report_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="also write a self-contained HTML report into this folder (REPORT/index.html): the tables, and per "
                   "scenario the driven paths on the map and speed and acceleration over time, the stacks overlaid")
@click.option("--reference/--no-reference", default=True, show_default=True,
              help="drive each scenario's reference (the privileged expert in process; an imported log's own ego "
                   "progress) for the progress ratio and the score")
def suite_run(stack_names: tuple[str, ...], json_path: Path, scenario_names: tuple[str, ...],
              scenario_paths: tuple[Path, ...], logs: Path | None, engine: str, events: Path | None,
              record: Path | None, model: Path | None, workers: int | None, ray_address: str | None,
              markdown_path: Path | None, report_dir: Path | None, reference: bool) -> None:
    """Run every shipped scenario (or the given ones) against each stack; print a table per stack and write
    the results, with their provenance, as JSON. Exits non-zero when a drive failed (an error entry in the
    JSON) or a node process died.

    The drives run on every core by default: a pool of --workers processes, each with a ROS domain id of its
    own; the lock-step makes the rows identical whatever the parallelism, apart from the wall-clock fields
    (planning_sim.suite.WALL_CLOCK_FIELDS). With --ray they are Ray tasks. On a real cluster: start it
    (`ray start --head` on one node, `ray start --address=HEAD:6379` on the others) with this project
    installed on every node, then give --ray HEAD:6379 (or ray://HEAD:10001 for the Ray client); Ray's own
    network settings govern which addresses it uses.
    """
    import os

    from planning_common.isolation import isolate_environment
    from planning_sim.scenario import shipped_scenarios
    from planning_sim.stacks import stack
    from planning_sim.suite import import_ray, markdown_report, run_suite, scenario_files

    try:
        selected = [stack(name) for name in stack_names]
    except KeyError as error:
        raise click.BadParameter(str(error.args[0]), param_hint="--stack") from None
    unknown = sorted(set(scenario_names) - set(shipped_scenarios()))
    if unknown:
        raise click.BadParameter(f"not shipped: {', '.join(unknown)}", param_hint="--scenario")
    try:
        files = scenario_files(scenario_paths)
    except ValueError as error:
        raise click.BadParameter(str(error), param_hint="--scenarios") from None
    if engine == "inprocess" and logs is not None:
        raise click.UsageError("--logs is for --engine ros: in process the nodes log to this command's output")
    if ray_address is not None:
        try:
            import_ray()
        except RuntimeError as error:
            raise click.UsageError(str(error)) from None
    workers = workers or os.cpu_count() or 1
    isolate_environment()

    def number(value, unit=""):
        return "-" if value is None else f"{value:.2f}{unit}"

    def show(row: dict) -> None:
        click.echo(f"{row['stack']:>14} {row['scenario']:24} success {str(row['success']):5} "
                   f"collisions {row['collisions']} (at fault {row['at_fault_collisions']}) "
                   f"min TTC {number(row['min_ttc_s'], ' s'):>8} red {row['red_light_violations']} "
                   f"right of way {row['right_of_way_violations']} "
                   f"progress {row['progress_m']:7.1f} m goal {number(row['time_to_goal_s'], ' s'):>8} "
                   f"fallback {number(row['fallback_share'])} lat RMS {number(row['lateral_error_rms_m'], ' m')} "
                   f"stops {row['standstills']} |stop error| {number(row['max_abs_stopping_error_m'], ' m')} "
                   f"line gap {number(row['min_stop_line_gap_m'], ' m')}")

    def skip(entry: dict) -> None:
        click.echo(f"{entry['scenario']:24} skipped: {entry['reason']}")

    def failed(entry: dict) -> None:
        click.echo(f"{entry['stack']:>14} {entry['scenario']:24} error: {entry['error']}", err=True)

    try:
        report = run_suite(selected, scenarios=[*scenario_names, *files] or None, log_dir=logs, on_result=show,
                           on_skip=skip, on_error=failed, engine=engine, events=events, record=record,
                           model=model.resolve() if model is not None else None, workers=workers, ray=ray_address,
                           reference=reference)
    # refused before the first drive: a stack given twice, two scenarios of one name, --events or --model
    # for stacks without the node they need
    except ValueError as error:
        raise click.UsageError(str(error)) from None
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    tables = markdown_report(report)
    click.echo("\n" + tables)
    if markdown_path is not None:
        markdown_path.parent.mkdir(parents=True, exist_ok=True)
        markdown_path.write_text(tables)
    if report_dir is not None:
        from planning_sim.report import write_report

        click.echo(f"report: {write_report(report, report_dir)}")
    for run in report["runs"]:
        passed = sum(row["success"] for row in run["results"])
        stopping = run["stopping_error"]
        if stopping["compared"]:
            click.echo(f"stack {run['stack']}: stopping error over {stopping['compared']} standstills "
                       f"({stopping['unplanned']} without a plan to compare): median {stopping['median']:.4f} m, "
                       f"p99 {stopping['p99']:.4f} m, max {stopping['max']:.4f} m")
        skipped = f", {len(run['skipped'])} skipped (reasons above)" if run["skipped"] else ""
        errors = f", {len(run['errors'])} failed to run" if run["errors"] else ""
        score = "" if run["score"] is None else f"; score {run['score']:.3f}"
        click.echo(f"stack {run['stack']}: {passed} of {len(run['results'])} scenarios met their success criteria"
                   f"{skipped}{errors}{score}")
    click.echo(f"results: {json_path}" + (f"; tables: {markdown_path}" if markdown_path is not None else ""))
    failures = sum(len(run["errors"]) for run in report["runs"])
    if failures:
        raise click.ClickException(f"{failures} drive(s) failed to run (see errors in the JSON)")
    if any(row["node_deaths"] for run in report["runs"] for row in run["results"]):
        raise click.ClickException("node processes died during the suite (see node_deaths in the JSON)")


@suite.command("compare")
@click.argument("before", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("after", type=click.Path(exists=True, dir_okay=False, path_type=Path))
def suite_compare(before: Path, after: Path) -> None:
    """Print what changed from BEFORE to AFTER (two `hplan suite --json` files), per stack and scenario found in
    both: success, collisions, red-light violations, time to goal, progress and fallback share when they
    changed at all, any other numeric row field that changed by more than 1 % (never the wall-clock fields),
    and the stacks and scenarios only one of them has. Exits 0 whatever changed."""
    from planning_sim.suite import compare_reports

    reports = []
    for path in (before, after):
        try:
            report = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            raise click.BadParameter(f"{path}: not readable JSON ({error})") from None
        if not isinstance(report, dict) or not isinstance(report.get("runs"), list):
            raise click.BadParameter(f"{path}: no suite report ({{\"runs\": [...], ...}}); older single-stack files "
                                     "need running again")
        reports.append(report)
    for line in compare_reports(*reports, before_label=str(before), after_label=str(after)):
        click.echo(line)


@click.group()
def bench() -> None:
    """Benchmarks that print their figures."""


@bench.command("sim")
@click.option("--scenario", "scenario_name", default="test_track_demo", show_default=True,
              help="shipped scenario or file")
@click.option("--duration", default=None, type=click.FloatRange(min=1.0),
              help="simulated seconds per run (default: the scenario's own with --stack, else 60)")
@click.option("--stack", "stack_name", default=None,
              help="run this stack in lock-step and print where the wall time goes (default: the world alone, "
                   "the simulator node alone and the one-node reference driver)")
@click.option("--engine", default="ros", show_default=True, type=click.Choice(["ros", "inprocess"]),
              help="ros: one process per node, lock-step over DDS (the deployed wiring); inprocess: the same nodes "
                   "stepped in this process, without DDS (identical commands, for scale)")
def bench_sim(scenario_name: str, duration: float | None, stack_name: str | None, engine: str) -> None:
    """Wall time of simulated seconds: with --stack, the stack's run split into the simulator's phases, each
    node's cycles, the rest of the wait for answers, and the messages per simulated second on each topic."""
    import dataclasses

    from planning_common.isolation import isolate_environment
    from planning_sim.node import SimulatorParams
    from planning_sim.run import run_scenario
    from planning_sim.stacks import stack
    from planning_sim.world import bench_world

    scenario = _scenario(scenario_name)
    if stack_name is not None:
        from planning_bench.sim import measure_run, report_lines

        try:
            selected = stack(stack_name)
        except KeyError as error:
            raise click.BadParameter(str(error.args[0]), param_hint="--stack") from None
        if duration is not None:
            scenario = dataclasses.replace(scenario, duration=duration)
        isolate_environment()
        summary = measure_run(scenario, selected, engine)
        for line in report_lines(summary):
            click.echo(line)
        if summary["node_deaths"] or summary["missed_deadlines"]:
            raise click.ClickException(f"not a clean run: node deaths {summary['node_deaths']}, "
                                       f"missed deadlines {len(summary['missed_deadlines'])}")
        return
    if engine != "ros":
        raise click.UsageError("--engine compares stacks: give --stack")
    duration = 60.0 if duration is None else duration
    scenario = dataclasses.replace(scenario, duration=duration)
    world_only = bench_world(scenario)
    click.echo(f"{scenario.name}: {duration:.0f} s simulated")
    click.echo(f"  world alone (in-process reference driver):   {world_only:6.2f} s wall  "
               f"({duration / world_only:5.1f}x real time)")
    isolate_environment()
    free = run_scenario(scenario, params=SimulatorParams(lockstep=False, can_interface="virtual"))
    click.echo(f"  simulator node, publishing, no nodes to wait:{free['wall_time_s']:6.2f} s wall  "
               f"({duration / free['wall_time_s']:5.1f}x real time)")
    started = time.monotonic()
    summary = run_scenario(scenario, stack=stack("reference-driver"), params=SimulatorParams())
    wall = time.monotonic() - started
    click.echo(f"  lock-step, reference driver in its process:  {wall:6.2f} s wall  ({duration / wall:5.1f}x real time; "
               f"simulation loop {summary['wall_time_s']:.2f} s, missed deadlines {len(summary['missed_deadlines'])})")


@bench.command("stack")
@click.option("--scenario", "scenario_name", default="test_track_demo", show_default=True,
              help="shipped scenario or file")
@click.option("--duration", default=30.0, show_default=True, type=click.FloatRange(min=2.0), metavar="S",
              help="seconds of the scenario, at real time")
@click.option("--stack", "stack_name", default="hybrid", show_default=True, help="the stack to measure")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="also write the figures as JSON")
def bench_stack(scenario_name: str, duration: float, stack_name: str, json_path: Path | None) -> None:
    """The stack as on the car: every node its own process on the system clock, the simulator free-running at
    real time with system-time stamps. Prints the end-to-end latency from the EgoState a plan was made from to
    the first command (and CAN frames) following it, hop by hop, the planning nodes' punctuality and the
    controller's rate and compute time. Exits non-zero only for a broken run (a node died), never for slow
    figures."""
    import dataclasses

    from planning_bench.stack import report_lines, run_stack_benchmark
    from planning_common.isolation import isolate_environment
    from planning_sim.stacks import stack

    try:
        selected = stack(stack_name)
    except KeyError as error:
        raise click.BadParameter(str(error.args[0]), param_hint="--stack") from None
    scenario = dataclasses.replace(_scenario(scenario_name), duration=duration)
    isolate_environment()
    try:
        report, summary = run_stack_benchmark(scenario, selected)
    except RuntimeError as error:
        raise click.ClickException(str(error)) from None
    for line in report_lines(report, summary):
        click.echo(line)
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps({"report": report, "summary": summary}, indent=2, default=str) + "\n")
    if summary.get("node_deaths"):
        raise click.ClickException(f"not a clean run: node processes died: {summary['node_deaths']}")


@click.command("replay-stack")
@click.argument("bag", type=click.Path(exists=True, path_type=Path))
@click.option("--stack", "stack_name", default="hybrid", show_default=True, help="the stack to replay through")
@click.option("--out", "out", type=click.Path(file_okay=False, path_type=Path), default=Path("out/replay-stack"),
              show_default=True, help="the new recording (inputs and the stack's outputs) and report.json go here")
@click.option("--engine", default="ros", show_default=True, type=click.Choice(["ros", "inprocess"]),
              help="ros: one process per node over DDS; inprocess: the same nodes stepped in this process")
def replay_stack_command(bag: Path, stack_name: str, out: Path, engine: str) -> None:
    """Feed a recorded environment model (/env/* of BAG, a rosbag2 folder or .mcap/.db3 file: the simulator's
    recordings, `hplan data to-bag` logs) through a stack in lock-step and record what it does; prints how
    many of the recording's switch decisions the replay repeated, cycle by cycle. Open loop: the ego moves
    as recorded. A bag that cannot be replayed is an error naming the file (exit 1), before any node starts."""
    from planning_sim.replay_stack import ReplayError, read_recording, replay_stack
    from planning_sim.stacks import stack

    try:
        selected = stack(stack_name)
    except KeyError as error:
        raise click.BadParameter(str(error.args[0]), param_hint="--stack") from None
    try:
        inputs = read_recording(bag)  # before anything starts or is printed
    except ReplayError as error:
        raise click.ClickException(str(error)) from None
    with click.progressbar(length=1000, label=f"replaying {bag.name} through {stack_name}",
                           file=click.get_text_stream("stderr")) as bar:
        def progress(now: float, duration: float) -> None:
            bar.update(int(1000 * min(1.0, now / duration if duration > 0 else 1.0)) - bar.pos)

        try:
            report = replay_stack(inputs, selected, out, engine=engine, progress=progress)
        except RuntimeError as error:
            raise click.ClickException(str(error)) from None
    result = report.as_dict()
    agreement = "-" if report.agreement is None else f"{100 * report.agreement:.1f} %"
    click.echo(f"switch decisions: {result['compared']} of the recording's {result['recorded_decisions']} compared, "
               f"{agreement} the same; replayed {result['replayed_sources']}")
    for name, cycle in sorted(report.summary.get("node_cycle_ms", {}).items()):
        click.echo(f"  {name}: cycle p50 {cycle['p50']:.2f} ms, p99 {cycle['p99']:.2f} ms ({cycle['samples']} cycles)")
    click.echo(f"recording: {report.summary['recording']}; report: {out / 'report.json'}")
    if report.summary.get("node_deaths"):
        raise click.ClickException(f"node processes died during the replay: {report.summary['node_deaths']}")


COMMANDS = [sim, suite, bench, replay_stack_command]
