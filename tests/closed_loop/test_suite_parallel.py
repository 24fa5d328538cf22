"""The suite on every core and on Ray: a pool of two workers and a local Ray instance give the rows of one
worker, apart from the wall-clock fields (planning_sim.suite.WALL_CLOCK_FIELDS), with no missed deadline;
each worker drives in a ROS domain of its own; a drive that fails in a worker is its run's error entry."""

from __future__ import annotations

import os

import pytest

from planning_sim.scenario import load_shipped_scenario
from planning_sim.stacks import NodeLaunch, Stack, stack
from planning_sim.suite import WALL_CLOCK_FIELDS, run_in_pool, run_suite, without_wall_clock, work_items

#: Two short shipped scenarios (about 6 s and 25 s simulated), driven by the fallback stack in process.
SCENARIOS = ("stopped_vehicle", "pedestrian_crosswalk")


def _suite(**parallelism) -> dict:
    return run_suite([stack("fallback")], scenarios=list(SCENARIOS), engine="inprocess", **parallelism)


def _rows(report: dict) -> list[dict]:
    """The rows, checked clean (in the scenarios' order, no error, no missed deadline, no node death), without
    the wall-clock fields -- each of which the rows must have, so that the list names real fields."""
    [run] = report["runs"]
    assert run["errors"] == [] and [row["scenario"] for row in run["results"]] == list(SCENARIOS)
    for row in run["results"]:
        assert row["missed_deadlines"] == 0 and row["node_deaths"] == {}
        assert set(WALL_CLOCK_FIELDS) <= set(row["summary"])
    return [without_wall_clock(row) for row in run["results"]]


def _wall(report: dict) -> str:
    return " + ".join(f"{row['summary']['wall_time_s']:.1f}" for row in report["runs"][0]["results"])


@pytest.fixture(scope="module")
def one_worker() -> dict:
    return _suite(workers=1)


@pytest.mark.long
@pytest.mark.timeout(900)  # each worker imports the stack first; on a loaded machine that takes minutes
def test_a_pool_of_two_workers_gives_the_rows_of_one(one_worker, report_figure):
    two = _suite(workers=2)
    assert _rows(two) == _rows(one_worker)
    assert two["provenance"]["distribution"] == "process pool" and two["provenance"]["workers"] == 2
    report_figure(f"suite {', '.join(SCENARIOS)} (fallback, inprocess): simulation wall s, 1 worker "
                  f"{_wall(one_worker)}, 2 workers {_wall(two)}; rows identical apart from {WALL_CLOCK_FIELDS}")


@pytest.mark.long
@pytest.mark.timeout(900)  # as the pool's, plus starting Ray's own processes
def test_local_ray_gives_the_rows_of_the_pool(one_worker, report_figure):
    on_ray = _suite(workers=2, ray="local")
    assert _rows(on_ray) == _rows(one_worker)
    assert on_ray["provenance"]["distribution"] == "ray-local"
    report_figure(f"suite {', '.join(SCENARIOS)} on local Ray (2 CPUs): simulation wall s {_wall(on_ray)}; "
                  "rows identical to one worker's")


def test_each_pool_worker_drives_in_its_own_domain_and_a_failing_drive_is_an_error(report_figure):
    broken = Stack("broken", "a node whose module does not exist",
                   (NodeLaunch("no_such_package.node", "safety_fallback"),))
    scenarios = [("stopped_vehicle", load_shipped_scenario("stopped_vehicle"))]
    items = work_items([broken, stack("fallback")], scenarios, engine="inprocess", log_dir=None, events=None,
                       record=None)
    outcomes: dict[int, dict] = {}
    run_in_pool(items, 2, outcomes.__setitem__)
    failed, drove = outcomes[0], outcomes[1]
    assert failed["error"] == "ModuleNotFoundError: No module named 'no_such_package'" and "row" not in failed
    assert drove["row"]["success"] and drove["row"]["missed_deadlines"] == 0
    assert os.environ["ROS_DOMAIN_ID"] not in {str(o["ros_domain_id"]) for o in outcomes.values()}
    if failed["pid"] != drove["pid"]:
        assert failed["ros_domain_id"] != drove["ros_domain_id"]
    report_figure(f"pool of 2: workers {failed['pid']} and {drove['pid']} in ROS domains {failed['ros_domain_id']} "
                  f"and {drove['ros_domain_id']} (this process: {os.environ['ROS_DOMAIN_ID']})")
