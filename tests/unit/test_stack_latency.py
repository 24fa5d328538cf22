"""planning_bench.stack: the latencies of ``hplan bench stack`` from what its observer saw (synthetic events
with known delays; the live run is ``tests/closed_loop/test_bench_stack.py``)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from planning_msgs.msg import ActuatorCommand, SupervisionStatus, SwitchDecision, Trajectory

from planning_bench.stack import LatencyLog, latency_report, on_time_share
from planning_common.ros.conversions import seconds_to_time
from planning_common.trajectory import TrajectorySource

SUPERVISED, FALLBACK = int(TrajectorySource.SUPERVISED), int(TrajectorySource.FALLBACK)


def _trajectory(source: int, sequence: int, ego_stamp: float) -> Trajectory:
    message = Trajectory(source=source, sequence_number=sequence)
    message.header.stamp = seconds_to_time(ego_stamp)
    return message


def _command(stamp: float, source: int, sequence: int, plan_stamp: float) -> ActuatorCommand:
    message = ActuatorCommand(mode=ActuatorCommand.MODE_ACTIVE, selected_source=source,
                              selected_sequence_number=sequence, selected_stamp=seconds_to_time(plan_stamp))
    message.header.stamp = seconds_to_time(stamp)
    return message


def test_every_hop_of_a_supervised_plan_and_of_a_fallback_plan():
    log = LatencyLog()
    # Ego state at 100.00 s -> reference 7 received at 100.04 -> supervised 3 (from the ego state at 100.05)
    # received at 100.09 -> selected at 100.12 -> first command following it at 100.13 (a second one later).
    log.on_reference(_trajectory(int(TrajectorySource.LEARNED_REFERENCE), 7, 100.00), 100.04)
    log.on_status(SupervisionStatus(success=True, reference_sequence_number=7, output_sequence_number=3), 100.09)
    log.on_plan(_trajectory(SUPERVISED, 3, 100.05), 100.09)
    log.on_decision(SwitchDecision(selected_source=SUPERVISED, selected_sequence_number=3), 100.12)
    log.on_command(_command(100.13, SUPERVISED, 3, 100.05), 100.131)
    log.on_command(_command(100.15, SUPERVISED, 3, 100.05), 100.151)
    # The fallback's plan 9 from the ego state at 101.00, received at 101.02, selected at 101.05, followed at 101.07.
    log.on_plan(_trajectory(FALLBACK, 9, 101.00), 101.02)
    log.on_decision(SwitchDecision(selected_source=FALLBACK, selected_sequence_number=9), 101.05)
    log.on_command(_command(101.07, FALLBACK, 9, 101.00), 101.071)
    # A controlled stop follows no plan: counted for the rate, not as a plan.
    log.on_command(_command(101.09, 0, 0, 0.0), 101.091)

    report = latency_report(log)
    latency = {name: stats["p50_ms"] for name, stats in report["latency"].items()}
    assert latency["ego_to_reference"] == pytest.approx(40.0)
    assert latency["reference_to_supervised"] == pytest.approx(50.0)
    assert latency["supervised_to_selected"] == pytest.approx(30.0)
    assert latency["end_to_end_from_reference_ego"] == pytest.approx(130.0)
    assert latency["ego_to_fallback"] == pytest.approx(20.0)
    assert latency["fallback_to_selected"] == pytest.approx(30.0)
    # End to end: the first command only, from each plan's own ego state: 80 ms and 70 ms.
    assert report["latency"]["end_to_end"]["count"] == 2
    assert report["latency"]["end_to_end"]["max_ms"] == pytest.approx(80.0)
    assert report["latency"]["selected_to_command"]["max_ms"] == pytest.approx(20.0)
    assert report["plans_followed"] == {"SUPERVISED": 1, "FALLBACK": 1}
    assert report["controller"]["rate_hz"] == pytest.approx(3 / (101.09 - 100.13))


def test_a_plan_never_selected_or_never_followed_has_no_latency():
    log = LatencyLog()
    log.on_plan(_trajectory(FALLBACK, 1, 10.0), 10.02)
    log.on_command(_command(10.1, FALLBACK, 2, 10.05), 10.1)  # follows a plan the observer never saw
    assert latency_report(log)["latency"] == {}


def test_cycles_within_ten_milliseconds_of_their_slot_count_as_on_time():
    slots = [5.0 + 0.1 * k for k in range(20)]
    assert on_time_share(slots) == 1.0
    late = list(slots)
    late[3] += 0.025  # one cycle 25 ms late, one 9 ms late
    late[7] += 0.009
    assert on_time_share(late) == pytest.approx(19 / 20)
    # The phase is the one most cycles keep, also when the first cycle was the late one.
    first_late = [slots[0] + 0.03] + slots[1:]
    assert on_time_share(first_late) == pytest.approx(19 / 20)
    assert on_time_share([1.0]) is None


def test_the_controller_figures_come_from_its_diagnostics():
    log = LatencyLog()
    for stamp, longest in ((1.0, "0.40"), (2.0, "0.90"), (3.0, "bad")):
        status = SimpleNamespace(name="ackermann_controller", values=[SimpleNamespace(key="processing_time_max_ms",
                                                                                      value=longest)])
        log.on_diagnostics(SimpleNamespace(header=SimpleNamespace(stamp=seconds_to_time(stamp)), status=[status]),
                           stamp)
    compute = latency_report(log)["controller"]["compute_max_per_period_ms"]
    assert compute == {"p50": pytest.approx(0.65), "max": pytest.approx(0.9), "periods": 2}
