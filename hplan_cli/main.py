"""``hplan``: the stack's one command line.

Every subcommand has ``--help``. Bad arguments exit with status 2 and one line
on stderr saying why; a failed job exits with status 1 and its reason.
Subcommands import their heavy dependencies (rclpy, torch, lanelet2) lazily so
that ``hplan --help`` stays fast.
"""

from __future__ import annotations

import os
import subprocess
import sys

import click


class JobFailed(click.ClickException):
    """A job that ran and failed; printed as one line, exit status 1."""


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
def cli() -> None:
    """Hybrid behavior-planning stack for automated driving (ROS 2 Jazzy)."""


@cli.command()
def info() -> None:
    """Show the environment: interpreter, ROS client library, middleware and message packages."""
    from planning_common.isolation import isolate_environment

    isolate_environment()
    import rclpy

    from planning_common.interfaces import TOPICS
    from planning_common.ros.qos import message_class

    click.echo(f"python            {sys.version.split()[0]} ({sys.executable})")
    click.echo(f"rmw               {rclpy.get_rmw_implementation_identifier()}")
    click.echo(f"ROS_DOMAIN_ID     {os.environ['ROS_DOMAIN_ID']}")
    click.echo(f"discovery range   {os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']}")
    types = sorted({t.msg_type for t in TOPICS.values()})
    for msg_type in types:
        message_class(msg_type)  # raises when a package is missing from the environment
    click.echo(f"message types     {len(types)} topic types import: {', '.join(types)}")


@cli.command()
def interfaces() -> None:
    """Print the topic table (type, QoS, rate) and every node's port wiring."""
    from planning_common.interfaces import NODE_PORTS, TOPICS

    click.echo(f"{'topic':32} {'type':40} {'reliability':12} {'durability':16} {'depth':>5} {'rate':>6}")
    for topic in TOPICS.values():
        rate = f"{topic.rate_hz:g} Hz" if topic.rate_hz else "-"
        click.echo(f"{topic.name:32} {topic.msg_type:40} {topic.qos.reliability.value:12} "
                   f"{topic.qos.durability.value:16} {topic.qos.depth:>5} {rate:>6}")
    for node, ports in NODE_PORTS.items():
        click.echo(f"\n{node}")
        for p in ports:
            click.echo(f"  {p.name:28} -> {p.topic.value}")


@cli.group()
def vehicle() -> None:
    """The shared vehicle description (vehicle.yaml)."""


@vehicle.command("check")
@click.argument("path", required=False, type=click.Path(dir_okay=False))
def vehicle_check(path: str | None) -> None:
    """Validate a vehicle file (default: the shipped one) and show its nested limits."""
    import dataclasses

    from planning_common.params import ParameterError
    from planning_common.vehicle import LIMIT_LAYERS, Limits, default_vehicle_file, load_vehicle

    try:
        params = load_vehicle(path)
    except (ParameterError, ValueError) as error:
        raise JobFailed(str(error)) from None
    click.echo(f"{path or default_vehicle_file()}: valid; limits nest {' ⊆ '.join(LIMIT_LAYERS)}")
    click.echo(f"{'quantity':22}" + "".join(f"{layer:>20}" for layer in LIMIT_LAYERS))
    for f in dataclasses.fields(Limits):
        cells = "".join(f"{str(list(getattr(getattr(params.limits, layer), f.name))):>20}" for layer in LIMIT_LAYERS)
        click.echo(f"{f.name:22}{cells}")


@cli.command(context_settings={"ignore_unknown_options": True, "allow_interspersed_args": False})
@click.argument("command", nargs=-1, required=True, type=click.UNPROCESSED)
def isolate(command: tuple[str, ...]) -> None:
    """Run COMMAND with localhost-only DDS discovery and a ROS domain id of its own.

    The id stays claimed until COMMAND exits, so concurrent runs never share one.
    Example: hplan isolate -- pytest tests
    """
    from planning_common.isolation import isolate_environment

    env = isolate_environment(dict(os.environ, ROS_DOMAIN_ID=""))
    click.echo(f"[isolate] ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST", err=True)
    try:
        result = subprocess.run(list(command), env=env)
    except FileNotFoundError:
        raise click.UsageError(f"command not found: {command[0]}") from None
    sys.exit(result.returncode)


@cli.command("under-load", context_settings={"ignore_unknown_options": True, "allow_interspersed_args": False})
@click.option("--runs", default=2, show_default=True, type=click.IntRange(min=1), help="run COMMAND this many times")
@click.option("--workers", default=None, type=click.IntRange(min=1),
              help="busy processes (default: one per CPU, so every core is kept busy)")
@click.argument("command", nargs=-1, required=True, type=click.UNPROCESSED)
def under_load(runs: int, workers: int | None, command: tuple[str, ...]) -> None:
    """Run COMMAND RUNS times in a row while busy loops keep every CPU core occupied; fails unless every run
    passed. `make test-under-load` runs `make test` twice this way: timing that only holds on an idle
    machine shows up here, not on a vehicle PC doing other work. Example: hplan under-load -- make test
    """
    import time

    count = workers or os.cpu_count() or 1
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    click.echo(f"[under-load] {count} busy process(es) started", err=True)
    statuses = []
    try:
        for run in range(1, runs + 1):
            started = time.monotonic()
            try:
                result = subprocess.run(list(command))
            except FileNotFoundError:
                raise click.UsageError(f"command not found: {command[0]}") from None
            statuses.append(result.returncode)
            click.echo(f"[under-load] run {run}/{runs}: exit status {result.returncode} after "
                       f"{time.monotonic() - started:.0f} s", err=True)
    finally:
        for process in load:
            process.kill()
        for process in load:
            process.wait()
    if any(statuses):
        raise JobFailed(f"{sum(1 for s in statuses if s)} of {runs} run(s) failed under load")


@cli.command()
@click.option("--scenario", "scenario_name", default="test_track_demo", show_default=True,
              help="shipped scenario (or .yaml file) to drive")
@click.option("--output", type=click.Path(file_okay=False), default="out/demo", show_default=True,
              help="folder for the recording, node logs and metrics summary")
@click.option("--stack", "stack_name", default="hybrid", show_default=True,
              help="stack to drive with (see planning_sim/stacks.py)")
@click.option("--timeout", default=20.0, show_default=True, type=click.FloatRange(min=1.0),
              help="seconds to wait for the interface check's peer")
@click.option("--engine", default="inprocess", show_default=True, type=click.Choice(["inprocess", "ros"]),
              help="the drive's engine: the stack's nodes stepped in this process, or one process per node over DDS "
                   "(they drive identically: tests/closed_loop/test_engines.py)")
def demo(scenario_name: str, output: str, stack_name: str, timeout: float, engine: str) -> None:
    """The project's main job, as far as it is built: check the interfaces, then drive a scenario.

    1. Every planning_msgs type goes to a second process over Fast DDS and back, intact.
    2. The scenario runs in the closed-loop simulator, in lock-step with the stack's nodes (by
       default stepped in this process, with --engine ros one process per node over DDS),
       commands going over CAN; the run is recorded as a rosbag2 MCAP, with the metrics summary
       (the order of passage through each conflict zone included), BEV snapshots and an
       animation of the drive.
    The stack is hybrid: the shipped learned planner -> trajectory supervision (the OCP) -> switch,
    the safety fallback in parallel -> controller.
    """
    from pathlib import Path

    from hplan_cli.demo_interfaces import run_interfaces_demo
    from hplan_cli.sim_commands import run_demo_drive

    click.echo("== 1/2 interface check: every planning_msgs type across two processes ==")
    if not run_interfaces_demo(timeout=timeout, echo=click.echo):
        raise JobFailed("interfaces demo: some messages did not come back intact (see the table above)")
    click.echo("\n== 2/2 closed-loop drive ==")
    run_demo_drive(scenario_name, Path(output), stack_name=stack_name, engine=engine, echo=click.echo)


#: Modules that each define ``COMMANDS``: click commands or groups added to ``hplan``.
#: They import their heavy dependencies inside the command functions.
COMMAND_MODULES: tuple[str, ...] = (
    "hplan_cli.recording_commands",
    "hplan_cli.maps_commands",
    "hplan_cli.params_commands",
    "hplan_cli.scenario_commands",
    "hplan_cli.sim_commands",
    "hplan_cli.supervision_commands",
    "hplan_cli.data_commands",
    "hplan_cli.learning_commands",
    "hplan_cli.images_commands",
)


def _register_command_modules() -> None:
    import importlib

    for module_name in COMMAND_MODULES:
        for command in importlib.import_module(module_name).COMMANDS:
            existing = cli.commands.get(command.name)
            if existing is None:
                cli.add_command(command)
            elif isinstance(existing, click.Group) and isinstance(command, click.Group):
                # Several modules contribute to one group (e.g. `hplan bench replay`, `hplan bench sim`).
                for name, sub in command.commands.items():
                    if name in existing.commands:
                        raise RuntimeError(f"hplan {command.name} {name} is defined twice ({module_name})")
                    existing.add_command(sub, name)
            else:
                raise RuntimeError(f"hplan {command.name} is defined twice ({module_name})")


_register_command_modules()


def main(argv: list[str] | None = None) -> int:
    """Entry point: click in non-standalone mode so usage errors print as one line."""
    try:
        cli.main(args=argv, prog_name="hplan", standalone_mode=False)
    except click.exceptions.NoArgsIsHelpError as shown:  # pragma: no cover - depends on click version
        click.echo(shown.ctx.get_help())
        return 0
    except click.UsageError as error:
        command = error.ctx.command_path if error.ctx else "hplan"
        click.echo(f"{command}: error: {error.format_message()} (see --help)", err=True)
        return 2
    except click.ClickException as error:
        click.echo(f"hplan: error: {error.format_message()}", err=True)
        return 1
    except click.exceptions.Abort:
        click.echo("hplan: aborted", err=True)
        return 130
    except click.exceptions.Exit as done:
        return done.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
