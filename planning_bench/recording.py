"""Replay timing benchmark: how closely a replay reproduces a bag's timing, and how fast it can go.

A synthetic bag (EgoState at 50 Hz and ObjectList at 10 Hz) is replayed at rate 1
and at maximum speed (rate 0) into a subscriber in a separate process, with the
interface-table QoS, like a node of the stack. Timing is measured at the receiver
with the middleware's receive timestamps, so the figures include DDS transport.
A benchmark that reports, not a test: it asserts nothing.
"""

from __future__ import annotations

import contextlib
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from rclpy.executors import ExternalShutdownException
from rclpy.serialization import serialize_message

from planning_common.ros.conversions import time_to_nanoseconds
from planning_common.interfaces import TOPICS, T
from planning_common.recording.reader import BagReader
from planning_common.recording.replay import ReplayOptions, Replayer, ReplayStats
from planning_common.recording.writer import write_bag
from planning_common.ros.qos import message_class, qos_profile
from planning_common.ros.samples import populated

_NS_PER_S = 1_000_000_000
#: Log time of the synthetic bag's first message (ns since the epoch; 2030-01-01, arbitrary).
_BAG_START_NS = 1_893_456_000 * _NS_PER_S
STREAMS = ((T.EGO_STATE, 50.0), (T.OBJECTS, 10.0))


def write_synthetic_bag(path: Path, duration_s: float) -> int:
    """EgoState at 50 Hz and ObjectList at 10 Hz for ``duration_s`` s, header stamps = log times; returns the count."""
    records = []
    for key, rate_hz in STREAMS:
        message = populated(message_class(TOPICS[key].msg_type))
        for i in range(int(duration_s * rate_hz)):
            stamp = _BAG_START_NS + round(i * _NS_PER_S / rate_hz)
            message.header.stamp.sec, message.header.stamp.nanosec = divmod(stamp, _NS_PER_S)
            records.append((key.value, TOPICS[key].msg_type, stamp, serialize_message(message)))
    write_bag(path, sorted(records, key=lambda record: record[2]))
    return len(records)


@dataclass
class Percentiles:
    """Median, 95th percentile and maximum of absolute values (ms)."""

    median: float
    p95: float
    max: float

    @classmethod
    def of(cls, values_s: list[float]) -> Percentiles:
        ms = sorted(abs(v) * 1e3 for v in values_s)
        if not ms:
            return cls(float("nan"), float("nan"), float("nan"))
        return cls(statistics.median(ms), ms[min(len(ms) - 1, int(0.95 * len(ms)))], ms[-1])

    def __str__(self) -> str:
        return f"median {self.median:.3f}  p95 {self.p95:.3f}  max {self.max:.3f}"


@dataclass
class RunFigures:
    """One replay run as the receiver saw it (times in s unless named otherwise)."""

    rate: float
    published: int
    received: int
    wall_time_s: float
    bag_span_s: float
    interval_error: Percentiles  # |(t_i - t_{i-1}) - (log_i - log_{i-1}) / rate| at the receiver
    offset_error: Percentiles  # |(t_i - t_0) - (log_i - log_0) / rate| at the receiver
    unacknowledged: int


def _receiver_main() -> None:
    """Child process: print "<header stamp ns> <middleware receive time ns>" for every benchmark message."""
    import rclpy

    rclpy.init()
    node = rclpy.create_node("hplan_bench_receiver")

    def on_message(message, info) -> None:
        stamp = time_to_nanoseconds(message.header.stamp)
        print(stamp, info["received_timestamp"], flush=True)

    for key, _rate in STREAMS:
        node.create_subscription(message_class(TOPICS[key].msg_type), key.value, on_message, qos_profile(TOPICS[key].qos))
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(node)


class _Receiver:
    """Runs ``_receiver_main`` in a child process (a separate process, like a node of the stack) and collects its lines."""

    def __init__(self):
        self._process = subprocess.Popen([sys.executable, "-m", __name__], stdout=subprocess.PIPE, text=True)
        self._arrivals: list[tuple[int, int]] = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self._process.stdout:
            stamp, received = map(int, line.split())
            with self._lock:
                self._arrivals.append((stamp, received))

    def take(self, expected: int, timeout_s: float = 3.0) -> list[tuple[int, int]]:
        """The arrivals so far (waiting up to ``timeout_s`` for ``expected`` of them), sorted by stamp."""
        deadline = time.monotonic() + timeout_s
        while len(self._arrivals) < expected and time.monotonic() < deadline:
            time.sleep(0.01)
        with self._lock:
            arrivals, self._arrivals = sorted(self._arrivals), []
        return arrivals

    def close(self) -> None:
        self._process.terminate()
        self._process.wait(timeout=10)


def _figures(rate: float, stats: ReplayStats, arrivals: list[tuple[int, int]]) -> RunFigures:
    scale = 1.0 / rate if rate > 0 else 0.0
    intervals, offsets = [], []
    for (stamp0, recv0), (stamp, recv) in zip(arrivals, arrivals[1:]):
        intervals.append((recv - recv0 - (stamp - stamp0) * scale) / _NS_PER_S)
    if arrivals:
        first_stamp, first_recv = arrivals[0]
        offsets = [(recv - first_recv - (stamp - first_stamp) * scale) / _NS_PER_S for stamp, recv in arrivals]
    return RunFigures(rate, stats.published, len(arrivals), stats.wall_time_s, stats.bag_span_s,
                      Percentiles.of(intervals), Percentiles.of(offsets), stats.unacknowledged)


def run_replay_benchmark(duration_s: float, *, node, echo: Callable[[str], None]) -> list[RunFigures]:
    """Write the synthetic bag, replay it through ``node`` at rate 1 and rate 0, echo and return the figures."""
    with tempfile.TemporaryDirectory(prefix="hplan-bench-") as directory:
        bag_path = Path(directory) / "synthetic"
        count = write_synthetic_bag(bag_path, duration_s)
        echo(f"synthetic bag: {duration_s:g} s, EgoState at 50 Hz + ObjectList at 10 Hz = {count} messages; "
             "receiver: a separate process")
        receiver = _Receiver()
        results = []
        try:
            with BagReader(bag_path) as bag:
                for rate in (1.0, 0.0):
                    replayer = Replayer(node, bag, ReplayOptions(rate=rate))
                    if replayer.wait_for_subscribers(10.0):
                        raise RuntimeError("the benchmark's receiver process did not subscribe within 10 s")
                    stats = replayer.run()
                    results.append(_figures(rate, stats, receiver.take(stats.published)))
                    _echo_figures(results[-1], echo)
                    for publisher in replayer.publishers.values():
                        node.destroy_publisher(publisher)
        finally:
            receiver.close()
    return results


def _echo_figures(figures: RunFigures, echo: Callable[[str], None]) -> None:
    if figures.rate > 0:
        echo(f"rate {figures.rate:g}: {figures.published} messages over {figures.wall_time_s:.3f} s wall for "
             f"{figures.bag_span_s:.3f} s of bag time; received {figures.received}/{figures.published}")
        echo(f"  inter-message timing error |actual - intended| (ms): {figures.interval_error}")
        echo(f"  offset-from-start error    |actual - intended| (ms): {figures.offset_error}")
    else:
        throughput = figures.published / figures.wall_time_s if figures.wall_time_s > 0 else float("inf")
        echo(f"max speed (rate 0, acknowledged queue by queue): {figures.published} messages in "
             f"{figures.wall_time_s:.3f} s = {throughput:,.0f} msg/s, {figures.bag_span_s / figures.wall_time_s:.1f}x "
             f"real time; received {figures.received}/{figures.published}, "
             f"{figures.unacknowledged} acknowledgement timeouts")


if __name__ == "__main__":
    _receiver_main()
