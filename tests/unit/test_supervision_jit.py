"""JIT-compiled supervision solvers (``solver.jit``): the cache, warm starts, parity, corruption.

Slow tier (``make test-long``): each cache miss runs the C compiler. The problem is kept small
(few shooting intervals, one object slot) so that a compilation takes seconds, not minutes;
the machinery is the same as for the shipped problem.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from planning_common.maps import HDMap
from planning_common.vehicle import load_vehicle
from trajectory_supervision_node import jit
from planning_common.planning import PlanningInput
from trajectory_supervision_node.core import TrajectorySupervisor
from trajectory_supervision_node.ocp import SupervisionOCP
from trajectory_supervision_node.params import load_supervision_params

pytestmark = pytest.mark.long

STEPS = 10
OBJECTS = 1
VEHICLE = load_vehicle()

#: Builds a supervisor in a fresh interpreter (no library already loaded) and reports its timing.
WARM_START_SCRIPT = """
import dataclasses, json, sys, time
started = time.perf_counter()
from planning_common.maps import HDMap
from planning_common.vehicle import load_vehicle
from trajectory_supervision_node.core import TrajectorySupervisor
from trajectory_supervision_node.params import load_supervision_params
base = load_supervision_params()
params = dataclasses.replace(
    base, steps=int(sys.argv[2]),
    solver=dataclasses.replace(base.solver, jit=True, jit_cache_dir=sys.argv[1]),
    obstacles=dataclasses.replace(base.obstacles, max_objects=int(sys.argv[3])))
track = HDMap.load_shipped("test_track")
imported = time.perf_counter()
supervisor = TrajectorySupervisor(track, params, load_vehicle())
done = time.perf_counter()
print(json.dumps({"construct_s": done - imported, "total_s": done - started,
                  "hits": [b.cache_hit for b in supervisor.ocp.jit_builds]}))
"""


def small_params(cache: Path | None):
    base = load_supervision_params()
    solver = dataclasses.replace(base.solver, jit=cache is not None, jit_cache_dir=str(cache or ""))
    return dataclasses.replace(base, steps=STEPS, solver=solver,
                               obstacles=dataclasses.replace(base.obstacles, max_objects=OBJECTS))


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("jit-cache")


@pytest.fixture(scope="module")
def built(cache):
    """The first (compiling) construction: the OCP and its wall time."""
    started = time.perf_counter()
    ocp = SupervisionOCP(small_params(cache), VEHICLE)
    return ocp, time.perf_counter() - started


def libraries(cache: Path) -> dict[Path, float]:
    return {p: p.stat().st_mtime_ns for p in sorted(cache.glob("*.so"))}


def test_cache_dir_default(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert jit.cache_dir("") == tmp_path / "hplan" / "supervision"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert jit.cache_dir("") == Path.home() / ".cache" / "hplan" / "supervision"
    assert jit.cache_dir(str(tmp_path / "x")) == tmp_path / "x"


def test_first_build_compiles_both_solvers(built, cache):
    ocp, _ = built
    assert [b.cache_hit for b in ocp.jit_builds] == [False, False]
    assert {b.library.name.split("-")[0] for b in ocp.jit_builds} == {"fatrop", "ipopt"}
    for b in ocp.jit_builds:
        assert b.library.is_file() and b.compile_time > 0
        assert b.library.parent == cache
    assert not list(cache.glob("*.tmp")), "no temporary files are left behind"


def test_warm_cache_starts_without_compiling(built, cache):
    ocp, compile_wall = built
    before = libraries(cache)
    assert len(before) == 2
    proc = subprocess.run([sys.executable, "-c", WARM_START_SCRIPT, str(cache), str(STEPS), str(OBJECTS)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["hits"] == [True, True]
    assert libraries(cache) == before, "the cached libraries were not rewritten"
    assert report["construct_s"] < 5.0
    assert report["construct_s"] < 0.5 * compile_wall


def test_jit_solution_equals_sx_solution(built, cache):
    """The same solves (a cold Ipopt start, then fatrop warm starts) on the SX virtual machine and
    on the compiled functions give the same primal and dual solutions."""
    from planning_bench.supervision import record_sequence

    jit_ocp, _ = built
    track = HDMap.load_shipped("test_track")
    supervisor = TrajectorySupervisor(track, small_params(None), VEHICLE)
    calls = []
    solve = supervisor.ocp.solve

    def recording(*args, **kwargs):
        solution = solve(*args, **kwargs)
        calls.append((args, kwargs, solution))
        return solution

    supervisor.ocp.solve = recording
    sequence = record_sequence(track, 4, OBJECTS, VEHICLE)
    for cycle in sequence.cycles:
        supervisor.plan(PlanningInput(cycle.now, cycle.ego, cycle.objects, None, sequence.route, reference=cycle.reference,
                                      lockstep=True))
    assert {kwargs.get("cold") for _, kwargs, _ in calls} == {True, False}, "both solvers are compared"
    for args, kwargs, expected in calls:
        got = jit_ocp.solve(*args, **kwargs)
        assert got.converged == expected.converged and got.iterations == expected.iterations
        np.testing.assert_allclose(got.w, expected.w, atol=1e-6, rtol=0)
        np.testing.assert_allclose(got.lam_g, expected.lam_g, atol=1e-6, rtol=0)


def test_corrupted_library_is_rebuilt(built, cache, caplog):
    ocp, _ = built
    library = next(b.library for b in ocp.jit_builds if b.library.name.startswith("ipopt"))
    data = library.read_bytes()
    truncated = library.with_name(library.name + ".corrupt")
    truncated.write_bytes(data[:len(data) // 2])
    os.replace(truncated, library)  # a new inode: the copy this process has loaded stays mapped
    with caplog.at_level(logging.WARNING, logger="trajectory_supervision_node.jit"):
        rebuilt = SupervisionOCP(small_params(cache), VEHICLE)
    hits = {b.library.name.split("-")[0]: b.cache_hit for b in rebuilt.jit_builds}
    assert hits == {"fatrop": True, "ipopt": False}
    assert "corrupted" in caplog.text
    assert library.stat().st_size == len(data)
    assert jit._valid(library, library.with_suffix(".sha256"))


def test_valid_cache_on_a_read_only_filesystem_is_used_without_writing(built, cache, tmp_path, monkeypatch):
    """A cache prebuilt into a container image with a read-only root: a valid entry is loaded
    without creating the folder or opening a lock file (every write there fails with EROFS)."""
    import builtins
    import errno
    import shutil

    read_only = tmp_path / "image" / "jit-cache"
    read_only.mkdir(parents=True)
    for entry in list(cache.glob("*.so")) + list(cache.glob("*.sha256")):
        shutil.copy2(entry, read_only / entry.name)

    def refuse(path) -> None:
        if Path(path).resolve().is_relative_to(read_only.parent):
            raise OSError(errno.EROFS, "Read-only file system", str(path))

    real_open, real_mkdir = builtins.open, Path.mkdir

    def guarded_open(file, mode="r", *args, **kwargs):
        if isinstance(file, (str, os.PathLike)) and any(flag in mode for flag in "wax+"):
            refuse(file)
        return real_open(file, mode, *args, **kwargs)

    def guarded_mkdir(self, *args, **kwargs):
        refuse(self)
        return real_mkdir(self, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", guarded_open)
    monkeypatch.setattr(Path, "mkdir", guarded_mkdir)
    ocp = SupervisionOCP(small_params(read_only), VEHICLE)
    assert [b.cache_hit for b in ocp.jit_builds] == [True, True]
    assert {b.library.parent for b in ocp.jit_builds} == {read_only}
    assert not list(read_only.glob("*.lock"))
    # A missing entry there must be built, and the read-only folder is named in the error.
    with pytest.raises(OSError, match="Read-only"):
        SupervisionOCP(small_params(read_only / "missing"), VEHICLE)


def test_missing_compiler_raises_clearly(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "/nonexistent/bin/cc")
    with pytest.raises(jit.JitError, match="not found"):
        SupervisionOCP(small_params(tmp_path), VEHICLE)


def test_failing_compiler_raises_with_command_and_stderr(monkeypatch, tmp_path):
    monkeypatch.setenv("HPLAN_JIT_FLAGS", "-O1 -fno-such-flag-for-the-test")
    with pytest.raises(jit.JitError, match=r"(?s)failed \(exit \d+\): gcc .*-fno-such-flag-for-the-test.*stderr"):
        SupervisionOCP(small_params(tmp_path), VEHICLE)
    assert not list(tmp_path.glob("*.so")), "a failed build leaves no library in the cache"


def test_two_processes_starting_at_once_compile_each_library_once(tmp_path):
    """Two nodes booting together on an empty cache: each library is compiled by one of them, the
    other waits on the key's lock and loads it; both start, and the cache holds valid libraries."""
    cache = tmp_path / "shared"
    procs = [subprocess.Popen([sys.executable, "-c", WARM_START_SCRIPT, str(cache), str(STEPS), str(OBJECTS)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    reports = []
    for proc in procs:
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-3000:]
        reports.append(json.loads(out.strip().splitlines()[-1]))
    for index in range(2):
        assert sorted(r["hits"][index] for r in reports) == [False, True], reports
    assert len(libraries(cache)) == 2
    for library in libraries(cache):
        assert jit._valid(library, library.with_suffix(".sha256"))
    assert not list(cache.glob("*.tmp")) and not list(cache.glob("*.src.*"))
