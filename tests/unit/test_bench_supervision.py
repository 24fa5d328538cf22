"""``hplan bench supervision`` and its pure core: rows over a fixed sequence, sane figures."""

from __future__ import annotations

import json
import math

from hplan_cli.main import main
from planning_common.maps import HDMap
from planning_bench.supervision import record_sequence, run_bench


def test_sequence_is_recorded_deterministically_with_objects_beside_the_route():
    track = HDMap.load_shipped("test_track")
    first, second = record_sequence(track, 3, 5), record_sequence(track, 3, 5)
    assert len(first.cycles) == 3
    assert [c.ego for c in first.cycles] == [c.ego for c in second.cycles]
    assert [c.objects for c in first.cycles] == [c.objects for c in second.cycles]
    assert len(first.cycles[0].objects.objects) == 5
    assert first.cycles[1].ego.pose.x > first.cycles[0].ego.pose.x  # advanced along the fallback's plan


def test_quick_bench_rows_have_finite_positive_figures():
    report = run_bench(solvers=("ipopt",), obstacles=(0, 5), cycles=5)
    rows = {(r["solver"], r["obstacles"], r["mode"]): r for r in report["rows"]}
    assert set(rows) == {("ipopt", n, m) for n in (0, 5) for m in ("cold", "warm")}
    for row in rows.values():
        assert row["cycles"] == 5 and len(row["solve_times_ms"]) == 5
        for key in ("solve_ms_median", "solve_ms_p95", "solve_ms_p99", "solve_ms_max", "build_time_s"):
            assert math.isfinite(row[key]) and row[key] > 0.0, key
        assert row["solve_ms_median"] <= row["solve_ms_p95"] <= row["solve_ms_p99"] <= row["solve_ms_max"]
        assert 0.0 <= row["success_rate"] <= 1.0
        assert row["iterations_median"] >= 1 and row["iterations_max"] >= 1
        assert 0 <= row["over_budget"] <= row["cycles"]
    assert report["machine"]["cpu_count"] >= 1


def test_cli_quick_writes_parseable_json(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert main(["bench", "supervision", "--quick", "--solvers", "ipopt", "--obstacles", "0", "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "| ipopt | 0 | cold |" in out and "| ipopt | 0 | warm |" in out and "machine:" in out
    report = json.loads(path.read_text())
    assert [(r["solver"], r["obstacles"], r["mode"]) for r in report["rows"]] == [("ipopt", 0, "cold"),
                                                                                  ("ipopt", 0, "warm")]


def test_cli_rejects_unknown_solver(capsys):
    assert main(["bench", "supervision", "--quick", "--solvers", "snopt"]) == 2
    assert "error:" in capsys.readouterr().err


def test_cli_wall_mode_runs_outside_lockstep_and_prints_cycle_against_budget_plus_one_iteration(capsys):
    assert main(["bench", "supervision", "--quick", "--wall", "--solvers", "ipopt", "--obstacles", "0"]) == 0
    out = capsys.readouterr().out
    assert "outside lock-step" in out and "| longest cycle ms | longest iteration ms |" in out
    rows = [line for line in out.splitlines() if line.startswith("| ipopt | 0 |") and line.count("|") == 9]
    assert len(rows) == 2 and all(line.rstrip(" |").endswith(("yes", "NO")) for line in rows)
