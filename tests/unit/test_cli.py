"""The hplan command line: --help everywhere, one-line reasons on bad arguments."""

from __future__ import annotations

import subprocess
import sys

import pytest

from hplan_cli.main import cli, main


def _all_command_paths(group=cli, prefix=()):
    import click

    for name, command in group.commands.items():
        yield prefix + (name,)
        if isinstance(command, click.Group):
            yield from _all_command_paths(command, prefix + (name,))


@pytest.mark.parametrize("path", list(_all_command_paths()), ids=" ".join)
def test_every_subcommand_has_help(path, capsys):
    assert main([*path, "--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"Usage: hplan {' '.join(path)}")


@pytest.mark.parametrize("argv", [["no-such-command"], ["vehicle", "check", "--frobnicate"], ["demo", "--timeout", "x"],
                                  ["isolate"]])
def test_bad_arguments_exit_2_with_one_line(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "error:" in err


def test_failed_job_exits_1_with_its_reason(tmp_path, capsys):
    bad = tmp_path / "vehicle.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    vehicle: {}\n")
    assert main(["vehicle", "check", str(bad)]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "hplan: error: missing parameter vehicle.dimensions"


def test_installed_entry_point_runs():
    result = subprocess.run([sys.executable, "-m", "hplan_cli.main", "vehicle", "check"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "limits nest ocp ⊆ validator ⊆ controller ⊆ simulator" in result.stdout


def test_isolate_runs_the_command_in_a_domain_of_its_own():
    probe = "import os; print(os.environ['ROS_DOMAIN_ID'], os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])"
    result = subprocess.run([sys.executable, "-m", "hplan_cli.main", "isolate", "--", sys.executable, "-c", probe],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    domain, discovery = result.stdout.split()
    assert discovery == "LOCALHOST" and 1 <= int(domain) <= 101
    import os

    assert domain != os.environ["ROS_DOMAIN_ID"]  # the wrapper claims its own, not the caller's
