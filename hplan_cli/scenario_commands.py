"""``hplan scenario check FILE...`` and ``hplan scenario list``: simulator scenario files.

The scenario loader (and with it lanelet2) is imported inside the commands so ``hplan --help`` stays fast.
"""

from __future__ import annotations

import click


class ScenarioCheckFailed(click.ClickException):
    """At least one scenario file is invalid; exit status 1 (each error was printed above)."""


@click.group()
def scenario() -> None:
    """Simulator scenarios: validate files, list the shipped ones."""


@scenario.command("check")
@click.argument("files", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
def check(files: tuple[str, ...]) -> None:
    """Validate scenario FILEs against their maps: print OK or the error for each."""
    from planning_sim.scenario import ScenarioError, load_scenario

    failed = 0
    for path in files:
        try:
            loaded = load_scenario(path)
        except ScenarioError as error:
            failed += 1
            click.echo(f"INVALID {error}")
            continue
        click.echo(f"OK      {path}: {loaded.name} on {loaded.map.label}, {loaded.duration:g} s, "
                   f"{len(loaded.agents)} agent(s)")
    if failed:
        raise ScenarioCheckFailed(f"{failed} of {len(files)} scenario file(s) invalid")


@scenario.command("list")
def list_scenarios() -> None:
    """List the shipped scenarios with their duration and description."""
    from planning_sim.scenario import load_shipped_scenario, shipped_scenarios

    for name in shipped_scenarios():
        loaded = load_shipped_scenario(name)
        click.echo(f"{name:24} {loaded.map.label:11} {loaded.duration:6.0f} s  {loaded.description}")


COMMANDS = [scenario]
