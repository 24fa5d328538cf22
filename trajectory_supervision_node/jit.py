"""Compiled (C code generated) NLP functions for the supervision's solvers, cached by a hash.

Without compilation the NLP solvers spend about half of their time in CasADi's SX virtual
machine (Hessian of the Lagrangian, constraint Jacobian). With ``solver.jit`` the OCP instead

1. builds each solver once from the SX problem (no compilation) and generates the C code of
   every function that solver evaluates (``Function.generate_dependencies``: ``nlp``, ``nlp_f``,
   ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g``, ``nlp_hess_l``, ``nlp_grad``, with the sparsities
   and derivative forms that plugin asked for; fatrop's and Ipopt's Hessians differ, so each
   plugin has its own library);
2. compiles that file with the system C compiler into a shared library (both libraries in
   parallel, :func:`prepare_libraries`);
3. builds the solver from the library (``nlpsol(name, plugin, "lib.so", opts)``): CasADi loads
   the oracle ``nlp`` and finds each derivative function by name in the same library. fatrop's
   ``structure_detection="auto"`` only reads the sparsity of ``nlp_jac_g`` and ``equality``, so it
   works unchanged on the compiled functions.

(A trial with nlpsol's own ``jit`` option took 260 s to compile and showed no speed-up; it has
no persistent cache either. This module does the steps explicitly.)

The library is cached under :func:`cache_dir` by a key: the sha256 of the serialised SX
problem, the plugin, the options that shape the derivative functions, the CasADi version and
the compiler command with its flags. On a cache hit no code is generated and nothing is
compiled: a start is faster than without JIT (no symbolic differentiation either). A build
writes a temporary file in the cache folder and renames it into place atomically, under an
exclusive ``flock`` on the key's lock file, so two processes starting at once compile each
library once and never load a half-written one. A valid entry is used without creating the folder
or the lock file, so a cache prebuilt into a read-only container image works
(``python -m trajectory_supervision_node.jit DIR`` prebuilds one). Each library has a sidecar ``.sha256`` with
its digest; a library whose digest does not match (a truncated or corrupted file) is rebuilt
with a logged warning.

Errors (no compiler, compilation failed, library not loadable) raise :class:`JitError` naming
the command and the tail of its stderr; there is no silent fallback to the SX virtual machine.
Stale ``*.tmp`` files or ``*.src.*`` folders of a killed build may be left and can be deleted.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import logging
import os
import shlex
import shutil
import subprocess
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

#: Bumped when the layout of the cache or the key changes.
CACHE_FORMAT = 1
#: The C compiler (``$CC`` overrides) and the flags (``$HPLAN_JIT_FLAGS`` overrides). Measured on
#: the default problem (2-CPU machine): -O0 compiles the fatrop library in ~90 s but runs no
#: faster than the SX virtual machine; -O1 takes ~80-100 s and evaluates the Lagrangian Hessian
#: ~5x faster (fatrop warm solves ~2x faster overall).
DEFAULT_COMPILER = "gcc"
DEFAULT_FLAGS = ("-O1", "-fPIC", "-shared", "-fno-math-errno")
#: Options of nlpsol that the generated functions depend on (the derivative forms).
_SHAPING_OPTIONS = ("calc_lam_p", "calc_lam_x", "calc_f", "calc_g", "bound_consistency", "no_nlp_grad")
#: Serialises the CasADi calls and the chdir around code generation (threads of
#: :func:`prepare_libraries`); only the compiler processes run in parallel.
_CASADI_LOCK = threading.Lock()
#: The tail of the compiler's stderr shown in an error.
STDERR_TAIL = 3000


class JitError(RuntimeError):
    """Compilation or loading of the compiled NLP functions failed."""


@dataclass(frozen=True)
class BuildInfo:
    """What :func:`ensure_library` (and :func:`compiled_nlpsol`) did, for the log and the tests."""

    library: Path
    key: str
    cache_hit: bool
    generate_time: float  # s, C code generation (0 on a hit)
    compile_time: float  # s, the compiler (0 on a hit)
    load_time: float  # s, nlpsol from the library


def cache_dir(configured: str = "") -> Path:
    """``configured`` if set, else ``$XDG_CACHE_HOME/hplan/supervision`` (``~/.cache`` without it)."""
    if configured:
        return Path(configured).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hplan" / "supervision"


def compiler_command() -> list[str]:
    """The compiler and flags: ``$CC`` (default gcc) and ``$HPLAN_JIT_FLAGS`` (default -O1 ...)."""
    cc = shlex.split(os.environ.get("CC", "") or DEFAULT_COMPILER)
    flags = shlex.split(os.environ["HPLAN_JIT_FLAGS"]) if os.environ.get("HPLAN_JIT_FLAGS") else list(DEFAULT_FLAGS)
    for needed in ("-fPIC", "-shared"):
        if needed not in flags:
            flags.append(needed)
    return cc + flags


def problem_key(nlp: dict, plugin: str, opts: dict, command: list[str]) -> str:
    """sha256 of everything the compiled library depends on."""
    x, p = nlp["x"], nlp.get("p", ca.SX(0, 1))
    oracle = ca.Function("nlp", [x, p], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    h = hashlib.sha256()
    h.update(f"hplan-supervision-jit/{CACHE_FORMAT}\0casadi {ca.__version__}\0{plugin}\0".encode())
    shaping = {k: opts[k] for k in _SHAPING_OPTIONS if k in opts}
    shaping["hessian_approximation"] = dict(opts.get(plugin, {})).get("hessian_approximation", "exact")
    h.update(json.dumps(shaping, sort_keys=True, default=str).encode() + b"\0")
    h.update(json.dumps(command).encode() + b"\0")
    h.update(oracle.serialize().encode())
    return h.hexdigest()


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _valid(library: Path, manifest: Path) -> bool:
    """The library is there, complete and unchanged (its digest matches the sidecar)."""
    if not library.is_file() or not manifest.is_file():
        return False
    try:
        expected = manifest.read_text().split()[0]
    except (OSError, IndexError):
        return False
    return _digest(library) == expected


def _atomic_write_text(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _compile(source: Path, target: Path, command: list[str]) -> float:
    """Compile ``source`` into ``target`` (via a temporary file and an atomic rename); seconds."""
    compiler = command[0]
    if shutil.which(compiler) is None:
        raise JitError(f"JIT needs a C compiler: {compiler!r} not found on PATH (set $CC, or set "
                       f"solver.jit: false)")
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.name + ".", suffix=".tmp")
    os.close(fd)
    cmd = command + [str(source), "-o", tmp, "-lm"]
    started = time.perf_counter()
    try:
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
        except OSError as exc:
            raise JitError(f"JIT compilation could not run: {shlex.join(cmd)}: {exc}") from exc
        if proc.returncode != 0:
            raise JitError(f"JIT compilation failed (exit {proc.returncode}): {shlex.join(cmd)}\n"
                           f"stderr (tail):\n{proc.stderr[-STDERR_TAIL:]}")
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, 0o755)
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return time.perf_counter() - started


def _library_paths(directory: Path, plugin: str, key: str) -> tuple[Path, Path, Path]:
    stem = f"{plugin}-{key[:32]}"
    return directory / f"{stem}.so", directory / f"{stem}.sha256", directory / f"{stem}.lock"


def ensure_library(plugin: str, nlp: dict, opts: dict, directory: Path) -> BuildInfo:
    """The cached library for ``nlpsol(.., plugin, nlp, opts)``: found valid, or generated and
    compiled now (under the key's lock; a concurrent builder of the same key is waited for)."""
    command = compiler_command()
    with _CASADI_LOCK:
        key = problem_key(nlp, plugin, opts, command)
    library, manifest, lockfile = _library_paths(directory, plugin, key)
    generate_time = compile_time = 0.0
    hit = True
    if _valid(library, manifest):
        # A valid entry is only read: no folder is created and no lock file opened, so a cache
        # prebuilt into a read-only image (or mounted read-only) works. A library is only ever
        # renamed into place complete, with its digest written after it, so reading without the
        # lock never sees a half-written one.
        return BuildInfo(library, key, hit, generate_time, compile_time, 0.0)
    directory.mkdir(parents=True, exist_ok=True)
    with open(lockfile, "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # another process compiling the same key: wait for it
        try:
            if not _valid(library, manifest):
                hit = False
                if library.exists() or manifest.exists():
                    log.warning("JIT cache entry %s is incomplete or corrupted (digest mismatch); rebuilding",
                                library)
                if shutil.which(command[0]) is None:
                    raise JitError(f"JIT needs a C compiler: {command[0]!r} not found on PATH (set $CC, or "
                                   f"set solver.jit: false)")
                started = time.perf_counter()
                with tempfile.TemporaryDirectory(dir=directory, prefix=f"{library.stem}.src.") as tmpdir:
                    source = Path(tmpdir) / f"{plugin}_nlp.c"
                    with _CASADI_LOCK:  # generate_dependencies takes a bare file name: chdir
                        source_solver = ca.nlpsol("jit_source", plugin, nlp, opts)
                        cwd = os.getcwd()
                        os.chdir(tmpdir)
                        try:
                            source_solver.generate_dependencies(source.name, {"with_header": False})
                        finally:
                            os.chdir(cwd)
                    generate_time = time.perf_counter() - started
                    log.info("JIT: compiling %s (%s) ...", library.name, shlex.join(command))
                    compile_time = _compile(source, library, command)
                _atomic_write_text(manifest, f"{_digest(library)}  {library.name}\n")
                log.info("JIT: compiled %s in %.1f s", library.name, compile_time)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return BuildInfo(library, key, hit, generate_time, compile_time, 0.0)


def prepare_libraries(nlp: dict, requests: list[tuple[str, dict]], directory: Path) -> list[BuildInfo]:
    """:func:`ensure_library` for each ``(plugin, opts)``, the compilations in parallel (one
    compiler process per library; requests with the same key share one build)."""
    command = compiler_command()
    by_key: dict[str, tuple[str, dict]] = {}
    keys = []
    for plugin, opts in requests:
        key = problem_key(nlp, plugin, opts, command)
        keys.append(key)
        by_key.setdefault(key, (plugin, opts))
    with ThreadPoolExecutor(max_workers=max(1, len(by_key))) as pool:
        futures = {key: pool.submit(ensure_library, plugin, nlp, opts, directory)
                   for key, (plugin, opts) in by_key.items()}
        built = {key: future.result() for key, future in futures.items()}
    return [built[key] for key in keys]


def compiled_nlpsol(name: str, plugin: str, nlp: dict, opts: dict, directory: Path, *,
                    runtime_opts: dict | None = None) -> tuple[ca.Function, BuildInfo]:
    """``nlpsol(name, plugin, nlp, opts)`` with its functions compiled to C, cached in ``directory``
    (compiled first if the cache lacks it, see :func:`ensure_library`).

    ``opts`` are the options of the uncompiled solver; ``expand`` only applies to the SX problem
    before code generation (the compiled functions need no expansion). ``runtime_opts`` (an
    iteration callback) apply to the loaded solver only and are not part of the cache key.
    """
    info = ensure_library(plugin, nlp, opts, directory)
    started = time.perf_counter()
    lib_opts = {k: v for k, v in opts.items() if k != "expand"} | (runtime_opts or {})
    try:
        solver = ca.nlpsol(name, plugin, str(info.library), lib_opts)
    except RuntimeError as exc:
        raise JitError(f"loading the JIT library {info.library} failed: {exc}") from exc
    return solver, dataclasses.replace(info, load_time=time.perf_counter() - started)


def prebuild(directory: Path, params_file: str | None = None, vehicle_file: str | None = None) -> list[BuildInfo]:
    """Compile the libraries the supervision's solvers load with ``params_file`` (default: the shipped
    parameters) and the vehicle file, into ``directory``; what a container image does at build time."""
    from planning_common.vehicle import load_vehicle
    from trajectory_supervision_node.ocp import SupervisionOCP
    from trajectory_supervision_node.params import load_supervision_params

    params = load_supervision_params(params_file)
    solver = dataclasses.replace(params.solver, jit=True, jit_cache_dir=str(directory))
    ocp = SupervisionOCP(dataclasses.replace(params, solver=solver), load_vehicle(vehicle_file))
    return list(ocp.jit_builds)


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(description="prebuild the supervision's JIT cache (e.g. into an image)")
    parser.add_argument("directory", type=Path, help="the cache folder (solver.jit_cache_dir)")
    parser.add_argument("--params-file", default=None, help="supervision parameters (default: the shipped ones)")
    parser.add_argument("--vehicle-file", default=None, help="vehicle file (default: the shipped one)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for info in prebuild(args.directory, args.params_file, args.vehicle_file):
        print(f"{info.library}: {'cached' if info.cache_hit else f'compiled in {info.compile_time:.0f} s'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
