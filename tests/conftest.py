"""Test harness shared by every tier.

* The whole session runs with localhost-only DDS discovery and a ROS domain id
  of its own (claimed and held for the session unless ``hplan isolate``
  already set one), before anything initialises rclpy. Child processes inherit both.
* ``ros``: a fresh rclpy context and single-threaded executor per test, so node
  tests run in one process without sharing state. ``ros.node(name)`` creates a
  node in that context and adds it to the executor; ``ros.spin_until(pred)``
  spins until the predicate holds or a timeout expires.
* ``ros_process``: starts a Python module in a child process with the same
  ROS environment, for cross-process tests, and stops it afterwards (its
  output is printed when the test fails).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from planning_common.isolation import isolate_environment

isolate_environment()  # before rclpy is imported anywhere

PROJECT_ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA = PROJECT_ROOT.parent / "shared" / "data"


@dataclass
class RosTestContext:
    """One test's rclpy context, executor and nodes."""

    context: object
    executor: object
    nodes: list = field(default_factory=list)

    def node(self, name: str, **kwargs):
        import rclpy

        node = rclpy.create_node(name, context=self.context, **kwargs)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 5.0, step: float = 0.01) -> bool:
        """Spin the executor until ``predicate()`` is true (returns True) or ``timeout`` s pass (False)."""
        deadline = time.monotonic() + timeout
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            self.executor.spin_once(timeout_sec=step)

    def spin_for(self, duration: float) -> None:
        """Spin for ``duration`` seconds of wall time."""
        self.spin_until(lambda: False, timeout=duration)


@pytest.fixture
def ros():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    harness = RosTestContext(context=context, executor=executor)
    try:
        yield harness
    finally:
        for node in harness.nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


@dataclass
class ChildProcess:
    process: subprocess.Popen
    command: list[str]

    def alive(self) -> bool:
        return self.process.poll() is None

    def stop(self, timeout: float = 10.0) -> str:
        """Terminate (then kill) the child; returns everything it printed."""
        if self.alive():
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.stdout.read() if self.process.stdout else ""


@pytest.fixture
def ros_process(request):
    """Factory: ``ros_process("package.module", *args)`` starts ``python -m package.module args``."""
    children: list[ChildProcess] = []

    def start(module: str, *args: str, env: dict | None = None) -> ChildProcess:
        command = [sys.executable, "-m", module, *args]
        process = subprocess.Popen(command, env=dict(os.environ, **(env or {})), cwd=PROJECT_ROOT,
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        child = ChildProcess(process, command)
        children.append(child)
        return child

    yield start
    for child in children:
        output = child.stop()
        report = getattr(request.node, "rep_call", None)
        if report is not None and report.failed:
            print(f"--- output of {' '.join(child.command)} ---\n{output}")


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the test item, so fixtures can tell whether the test failed."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)


@pytest.fixture
def shared_data() -> Path:
    """../shared/data beside the project; the test is skipped (with the reason) where it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"real data folder {SHARED_DATA} is absent (it is not shipped with the project)")
    return SHARED_DATA


_FIGURES: list[str] = []


@pytest.fixture
def report_figure():
    """``report_figure(line)``: a measured figure printed in the test report's summary (closed-loop runs)."""
    return _FIGURES.append


def pytest_terminal_summary(terminalreporter):
    if _FIGURES:
        terminalreporter.section("measured figures")
        for line in _FIGURES:
            terminalreporter.write_line(line)
