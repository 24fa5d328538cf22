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


@pytest.mark.parametrize("argv, refused", [
    (["sim", "stopped_vehicle", "--engine", "inprocess", "--participant", "/x"], "--participant"),
    (["sim", "stopped_vehicle", "--stack", "fallback", "--engine", "inprocess", "--no-lockstep"], "--no-lockstep"),
    (["sim", "stopped_vehicle", "--stack", "fallback", "--engine", "inprocess", "--can-interface", "virtual"],
     "--can-interface"),
    (["suite", "--stack", "fallback", "--json", "x.json", "--engine", "inprocess", "--logs", "logs"], "--logs"),
    (["bench", "sim", "--engine", "inprocess"], "--stack"),
])
def test_the_in_process_engine_refuses_what_it_cannot_honour(argv, refused, capsys):
    """It steps a stack's own nodes in lock-step, with CAN in process and the nodes logging to its output:
    options about other processes or other transports are refused by name before anything runs."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and refused in err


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


def test_under_load_runs_the_command_beside_busy_cores_and_fails_when_a_run_fails(tmp_path):
    """The command runs --runs times while the busy processes exist (the probe counts them); one failing
    run fails the job, and no busy process outlives it (those that existed before, e.g. the load of an outer
    `make test-under-load`, are not the job's)."""
    before = _busy_pids()
    probe = tmp_path / "probe.py"
    probe.write_text(
        "import sys, pathlib\n"
        "def cmdline(p):\n"
        "    try:\n"
        "        return (p / 'cmdline').read_bytes()\n"
        "    except OSError:\n"
        "        return b''\n"
        "busy = [p for p in pathlib.Path('/proc').iterdir() if p.name.isdigit() and b'while True: pass' in cmdline(p)]\n"
        f"log = pathlib.Path({str(tmp_path / 'runs')!r})\n"
        "log.write_text(log.read_text() + f'{len(busy)}\\n' if log.exists() else f'{len(busy)}\\n')\n"
        "sys.exit(int(sys.argv[1]))\n")
    ok = subprocess.run([sys.executable, "-m", "hplan_cli.main", "under-load", "--runs", "2", "--workers", "2", "--",
                         sys.executable, str(probe), "0"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert [int(n) >= 2 for n in (tmp_path / "runs").read_text().split()] == [True, True]
    failing = subprocess.run([sys.executable, "-m", "hplan_cli.main", "under-load", "--runs", "1", "--workers", "1",
                              "--", sys.executable, str(probe), "3"], capture_output=True, text=True)
    assert failing.returncode == 1 and "1 of 1 run(s) failed under load" in failing.stderr
    assert not _busy_pids() - before, "a busy process outlived the job"


def _busy_pids() -> set[str]:
    import pathlib

    return {p.name for p in pathlib.Path("/proc").iterdir() if p.name.isdigit() and b"while True: pass" in _cmdline(p)}


def _cmdline(entry) -> bytes:
    try:
        return (entry / "cmdline").read_bytes()
    except OSError:
        return b""


@pytest.mark.parametrize("command", [["evaluate", "--data", "."], ["export", "--out", "x.onnx"]])
def test_an_unusable_model_file_is_one_line_naming_it(tmp_path, capsys, command):
    bad = tmp_path / "model.safetensors"
    bad.write_bytes(b"not a model")
    name, *rest = command
    assert main([name, "--model", str(bad), *rest] if name == "evaluate" else [name, str(bad), *rest]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{bad}: not a readable safetensors file" in err
