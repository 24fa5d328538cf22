"""``hplan bench supervision``: solve times of the trajectory supervision's OCP."""

from __future__ import annotations

from pathlib import Path

import click

#: Cycles of the fixed sequence with --quick.
QUICK_CYCLES = 5


def _int_list(ctx, param, value: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(v) for v in value.split(",") if v.strip())
    except ValueError:
        raise click.BadParameter(f"comma-separated whole numbers expected, got {value!r}") from None
    if not counts or any(c < 0 or c > 30 for c in counts):
        raise click.BadParameter(f"obstacle counts must be 0..30 (the max_objects range), got {value!r}")
    return counts


def _solver_list(ctx, param, value: str) -> tuple[str, ...]:
    from planning_bench.supervision import SOLVER_SETTINGS

    kinds = tuple(v.strip() for v in value.split(",") if v.strip())
    known = list(SOLVER_SETTINGS)
    bad = [k for k in kinds if k not in known]
    if not kinds or bad:
        raise click.BadParameter(f"solvers must be among {', '.join(known)}, got {value!r}")
    return kinds


@click.group()
def bench() -> None:
    """Benchmarks that print their figures."""


@bench.command("supervision")
@click.option("--solvers", default="fatrop+ipopt,fatrop,ipopt", show_default=True, callback=_solver_list,
              help="comma-separated solver settings: fatrop+ipopt (the shipped one: fatrop for warm starts, "
                   "Ipopt for cold starts and retries), fatrop, ipopt (one solver for every solve)")
@click.option("--obstacles", default="0,5,15", show_default=True, callback=_int_list,
              help="comma-separated obstacle counts (each also sets obstacles.max_objects)")
@click.option("--cycles", default=250, show_default=True, type=click.IntRange(min=1),
              help="replanning cycles (0.1 s each) of the fixed sequence")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="write every row (with the per-cycle solve times) to this file")
@click.option("--quick", is_flag=True, help=f"only {QUICK_CYCLES} cycles (for tests)")
@click.option("--jit/--no-jit", "jit", default=None,
              help="compiled (cached) NLP functions, or the SX virtual machine; default: solver.jit of the "
                   "parameters. A cold cache compiles each problem first (minutes; counted in build s)")
@click.option("--wall", is_flag=True,
              help="run outside lock-step, as on the vehicle: the budget caps each cycle's solves; prints the "
                   "longest cycle against the budget plus the longest single solver iteration")
def bench_supervision(solvers: tuple[str, ...], obstacles: tuple[int, ...], cycles: int, json_path: Path | None,
                      quick: bool, jit: bool | None, wall: bool) -> None:
    """Solve time (median, p95, p99, max), iterations and success rate of the supervision's OCP
    per solver, obstacle count, cold and warm start, over one fixed replanning sequence on the
    test track (the safety fallback's references, recorded once)."""
    import json

    from planning_bench.supervision import TABLE_HEADER, WALL_HEADER, machine, run_bench, table_row, wall_row

    if quick:
        cycles = QUICK_CYCLES
    m = machine()
    click.echo(f"machine: {m['cpu_count']} CPUs, {m['platform']}, Python {m['python']}")
    timing = ("outside lock-step (the budget caps each cycle)" if wall
              else "lock-step (the budget is only counted)")
    click.echo(f"sequence: test track from (300, 0) at 10 m/s, {cycles} cycles of 0.1 s, {timing}, solvers {', '.join(solvers)}, obstacles "
               f"{', '.join(map(str, obstacles))}, JIT {'parameters' if jit is None else ('on' if jit else 'off')}\n")
    click.echo(TABLE_HEADER)
    click.echo("|" + "---|" * (TABLE_HEADER.count("|") - 1))
    report = run_bench(solvers=solvers, obstacles=obstacles, cycles=cycles, jit=jit, wall=wall,
                       on_row=lambda row: click.echo(table_row(row)))
    failures = {}
    for row in report["rows"]:
        for reason, n in row["failure_reasons"].items():
            key = (row["solver"], row["obstacles"], row["mode"])
            failures.setdefault(key, []).append(f"{n}x {reason}")
    for (solver, count, mode), reasons in failures.items():
        click.echo(f"failures {solver}/{count}/{mode}: " + "; ".join(reasons))
    budget = report["rows"][0]["time_budget_ms"] if report["rows"] else float("nan")
    click.echo(f"over budget: solves longer than the real-time budget ({budget:.0f} ms); times are the solver's "
               f"wall clock only")
    if wall:
        click.echo("\n" + WALL_HEADER)
        click.echo("|" + "---|" * (WALL_HEADER.count("|") - 1))
        for row in report["rows"]:
            click.echo(wall_row(row))
        click.echo("longest iteration: between Ipopt's iteration callbacks; fatrop reports none, so for its solves "
                   "the mean iteration of the solve")
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(report, indent=2) + "\n")
        click.echo(f"rows: {json_path}")


COMMANDS = [bench]
