"""The set-up step: interpreter choice, clear refusals, and a no-op second run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SETUP = ROOT / "tools" / "setup_env.py"


def _fake_interpreter(tmp_path: Path, implementation="cpython", version=(3, 9, 18), machine="x86_64", system="Linux") -> Path:
    """An executable that answers the set-up step's probe like the described interpreter would."""
    info = json.dumps({"implementation": implementation, "version": list(version), "machine": machine,
                       "system": system, "executable": str(tmp_path / "python")})
    fake = tmp_path / "python"
    fake.write_text(f"#!/bin/sh\necho '{info}'\n")
    fake.chmod(0o755)
    return fake


def _setup(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SETUP), *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("kwargs, reason", [
    ({"version": (3, 9, 18)}, "CPython 3.10-3.13 only"),
    ({"version": (3, 14, 0)}, "CPython 3.10-3.13 only"),
    ({"machine": "aarch64"}, "x86-64 Linux only"),
    ({"system": "Darwin"}, "x86-64 Linux only"),
    ({"implementation": "pypy", "version": (3, 11, 0)}, "CPython only"),
])
def test_unsupported_interpreter_gets_a_clear_error(tmp_path, kwargs, reason):
    result = _setup("--python", str(_fake_interpreter(tmp_path, **kwargs)), "--venv", str(tmp_path / "venv"))
    assert result.returncode == 1
    assert result.stderr.startswith("setup failed: unsupported interpreter")
    assert reason in result.stderr
    assert not (tmp_path / "venv").exists()


def test_an_interpreter_that_cannot_run_is_named(tmp_path):
    result = _setup("--python", str(tmp_path / "missing-python"), "--venv", str(tmp_path / "venv"))
    assert result.returncode == 1 and "cannot run the interpreter" in result.stderr


def test_second_run_with_nothing_changed_does_nothing():
    venv = ROOT / ".venv"
    if Path(sys.prefix).resolve() != venv.resolve():
        pytest.skip("the suite is not running inside the project's .venv")
    result = _setup()
    assert result.returncode == 0, result.stderr
    assert "up to date, nothing to do" in result.stdout
