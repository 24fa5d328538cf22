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


@click.command()
@click.option("--stack", "stack_name", required=True, help="the stack to run every scenario against")
@click.option("--json", "json_path", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="write {\"stack\": ..., \"results\": [...], \"skipped\": [...], \"stopping_error\": {...}} here")
@click.option("--scenario", "scenario_names", multiple=True, help="only these shipped scenarios (repeatable)")
@click.option("--scenarios", "scenario_paths", multiple=True, type=click.Path(exists=True, path_type=Path),
              help="scenario files, or folders searched recursively for them (imported real scenes, generated "
                   "scenarios), instead of the shipped ones (repeatable)")
@click.option("--logs", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="node logs, one folder per scenario (engine ros)")
@click.option("--engine", default="ros", show_default=True, type=click.Choice(["ros", "inprocess"]),
              help="ros: one process per node, lock-step over DDS (the deployed wiring); inprocess: the same nodes "
                   "stepped in this process, without DDS (identical commands, for scale)")
@click.option("--events", "events", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="the switch writes each scenario's fallback-event bags into EVENTS/<scenario>/ (for hplan retrain "
                   "--events); default: the switch's parameter file's folder")
@click.option("--record", "record", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="record each scenario's drive into RECORD/<scenario>/ (rosbag2; for hplan retrain --recordings)")
@click.option("--model", "model", type=click.Path(exists=True, path_type=Path), default=None,
              help="the behaviour planner runs this model (a models/<name>/ folder or a model file) instead of its "
                   "parameter file's")
def suite(stack_name: str, json_path: Path, scenario_names: tuple[str, ...], scenario_paths: tuple[Path, ...],
          logs: Path | None, engine: str, events: Path | None, record: Path | None, model: Path | None) -> None:
    """Run every shipped scenario (or the given ones) against a stack; print a table and write the results as JSON."""
    from planning_common.isolation import isolate_environment
    from planning_sim.scenario import shipped_scenarios
    from planning_sim.stacks import PLANNER_NODE, SWITCH_NODE, stack
    from planning_sim.suite import run_suite, scenario_files

    try:
        selected = stack(stack_name)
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
    if events is not None and not any(node.name == SWITCH_NODE for node in selected.nodes):
        raise click.BadParameter(f"stack {stack_name!r} has no switch: it records no fallback events",
                                 param_hint="--events")
    if model is not None and not any(node.name == PLANNER_NODE for node in selected.nodes):
        raise click.BadParameter(f"stack {stack_name!r} has no behaviour planner: it runs no learned model",
                                 param_hint="--model")
    isolate_environment()

    def show(row: dict) -> None:
        def number(value, unit=""):
            return "-" if value is None else f"{value:.2f}{unit}"

        click.echo(f"{row['scenario']:24} success {str(row['success']):5} collisions {row['collisions']} "
                   f"(at fault {row['at_fault_collisions']}) "
                   f"min TTC {number(row['min_ttc_s'], ' s'):>8} red {row['red_light_violations']} "
                   f"progress {row['progress_m']:7.1f} m goal {number(row['time_to_goal_s'], ' s'):>8} "
                   f"|a| {number(row['max_abs_long_accel'])}/{number(row['max_abs_lat_accel'])} "
                   f"|jerk| {number(row['max_abs_jerk'])} "
                   f"fallback {number(row['fallback_share'])} lat RMS {number(row['lateral_error_rms_m'], ' m')} "
                   f"stops {row['standstills']} |stop error| {number(row['max_abs_stopping_error_m'], ' m')} "
                   f"line gap {number(row['min_stop_line_gap_m'], ' m')}")

    def skip(entry: dict) -> None:
        click.echo(f"{entry['scenario']:24} skipped: {entry['reason']}")

    report = run_suite(selected, scenarios=[*scenario_names, *files] or None, log_dir=logs, on_result=show,
                       on_skip=skip, engine=engine, events=events, record=record,
                       model=model.resolve() if model is not None else None)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n")
    passed = sum(row["success"] for row in report["results"])
    stopping = report["stopping_error"]
    if stopping["compared"]:
        click.echo(f"stopping error over {stopping['compared']} standstills ({stopping['unplanned']} without a plan to "
                   f"compare): median {stopping['median']:.4f} m, p99 {stopping['p99']:.4f} m, max {stopping['max']:.4f} m")
    skipped = f", {len(report['skipped'])} skipped (reasons above)" if report["skipped"] else ""
    click.echo(f"stack {selected.name}: {passed} of {len(report['results'])} scenarios met their success criteria"
               f"{skipped}; {json_path}")
    if any(row["node_deaths"] for row in report["results"]):
        raise click.ClickException("node processes died during the suite (see node_deaths in the JSON)")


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


COMMANDS = [sim, suite, bench]
