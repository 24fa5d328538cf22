"""``hplan record``, ``hplan replay`` and ``hplan bench replay``: rosbag2-compatible bags.

Heavy imports (rclpy, mcap, rosbags) happen inside the commands so ``hplan --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from pathlib import Path
from typing import Iterator

import click

#: Seconds between progress lines of long commands.
PROGRESS_INTERVAL_S = 2.0


class RecordingFailed(click.ClickException):
    """A record or replay job that ran and failed (a damaged bag, an unknown type); exit status 1.

    Defined here rather than importing hplan_cli.main.JobFailed: main imports this module while
    it is itself being imported, so importing back from it would be a cycle.
    """


@contextlib.contextmanager
def _ros_node(name: str) -> Iterator[tuple[object, object, object]]:
    """(context, node, executor) in a private rclpy context with localhost-only discovery.

    rclpy's own signal handlers are off: the commands handle SIGINT/SIGTERM to finish cleanly.
    """
    from planning_common.isolation import isolate_environment

    isolate_environment()  # before rclpy reads the environment
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield context, node, executor
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


@contextlib.contextmanager
def _stop_requested() -> Iterator[threading.Event]:
    """An event set by SIGINT or SIGTERM while the block runs (the previous handlers come back after)."""
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _failures_reported(*also: type[Exception]) -> Iterator[None]:
    """A BagError (or one of ``also``) becomes RecordingFailed: one line on stderr, exit status 1."""
    from planning_common.recording.errors import BagError

    try:
        yield
    except (BagError, *also) as error:
        raise RecordingFailed(str(error)) from None


def _topics(count: int) -> str:
    return f"{count} topic" if count == 1 else f"{count} topics"


@click.command()
@click.argument("output_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--topic", "-t", "topics", multiple=True, metavar="TOPIC",
              help="record this topic (repeatable); default: every interface topic that has publishers")
@click.option("--duration", type=click.FloatRange(min=0.0, min_open=True), metavar="S",
              help="stop after S seconds (default: at Ctrl-C or SIGTERM)")
@click.option("--can-interface", type=click.Choice(["udp_multicast", "socketcan"]), default=None,
              help="also log every frame on this vehicle bus, to OUTPUT_DIR/can.log (candump format)")
@click.option("--can-channel", default=None, metavar="CHANNEL",
              help="the bus's channel (socketcan: e.g. can0; udp_multicast: the group, default the stack's)")
def record(output_dir: Path, topics: tuple[str, ...], duration: float | None, can_interface: str | None,
           can_channel: str | None) -> None:
    """Record topics into a rosbag2 bag OUTPUT_DIR (metadata.yaml + MCAP), readable by ros2 bag.

    Stops at Ctrl-C, SIGTERM or after --duration, always leaving a complete bag. With --can-interface
    the frames on the vehicle bus go to OUTPUT_DIR/can.log beside it (python-can's ``can.LogReader``
    and can-utils' ``canplayer`` read it), each line with its wall-clock receive time.
    """
    if can_channel is not None and can_interface is None:
        raise click.UsageError("--can-channel needs --can-interface")
    if output_dir.exists() and (not output_dir.is_dir() or any(output_dir.iterdir())):
        raise click.UsageError(f"output directory {output_dir} exists and is not empty")
    bad = [t for t in topics if not t.startswith("/")]
    if bad:
        raise click.UsageError(f"topic names must be absolute (start with /): {', '.join(bad)}")
    from planning_common.recording.recorder import Recorder

    with _failures_reported(), _ros_node("hplan_recorder") as (_context, node, executor), _stop_requested() as stop:
        recorder = Recorder(node, output_dir, list(topics) or None,
                            on_subscribed=lambda topic, msg_type: click.echo(f"recording {topic} ({msg_type})"))
        can_log = CanLog(output_dir / "can.log", can_interface, can_channel) if can_interface else None
        started = time.monotonic()
        next_report = started + PROGRESS_INTERVAL_S
        try:
            while not stop.is_set() and (duration is None or time.monotonic() - started < duration):
                executor.spin_once(timeout_sec=0.02 if can_log else 0.05)
                if can_log is not None:
                    can_log.drain()
                if time.monotonic() >= next_report:
                    next_report += PROGRESS_INTERVAL_S
                    waiting = recorder.waiting_for or ([] if recorder.types else ["publishers on the interface topics"])
                    click.echo(f"{time.monotonic() - started:6.1f} s  {recorder.message_count} messages"
                               + (f"  (waiting for {', '.join(waiting)})" if waiting else ""))
        finally:
            path = recorder.stop()  # whatever ended the loop, the bag is finished
            if can_log is not None:
                can_log.close()
        counts = recorder.writer.topic_counts()
    click.echo(f"wrote {sum(counts.values())} messages on {_topics(len(counts))} to {path}"
               + (f"; {can_log.frames} CAN frames to {can_log.path}" if can_log is not None else ""))


class CanLog:
    """Every frame on a vehicle bus, appended to a candump-format log as it arrives."""

    def __init__(self, path: Path, interface: str, channel: str | None) -> None:
        import can

        from planning_common.vehicle_interface.transport import open_bus

        try:
            self.bus = open_bus(interface, channel)
        except (OSError, ValueError, can.CanError) as error:
            raise click.ClickException(f"cannot open the {interface} bus {channel or '(default channel)'}: "
                                       f"{error}") from None
        self.path = path
        self.writer = can.CanutilsLogWriter(str(path), channel=channel or interface)
        self.frames = 0

    def drain(self) -> None:
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            self.writer.on_message_received(frame)
            self.frames += 1

    def close(self) -> None:
        self.drain()
        self.writer.stop()
        self.bus.shutdown()


def _remap(_ctx: click.Context, _param: click.Parameter, rules: tuple[str, ...]) -> dict[str, str]:
    from planning_common.recording.replay import parse_remap

    try:
        return dict(parse_remap(rule) for rule in rules)
    except ValueError as error:
        raise click.BadParameter(str(error)) from None


@click.command()
@click.argument("bag", type=click.Path(exists=True, path_type=Path))
@click.option("--rate", "-r", default=1.0, show_default=True, type=click.FloatRange(min=0.0),
              help="speed factor (2 = twice as fast); 0 = as fast as the subscribers acknowledge")
@click.option("--start", default=0.0, show_default=True, type=click.FloatRange(min=0.0), metavar="S",
              help="skip the first S seconds of the bag")
@click.option("--end", type=click.FloatRange(min=0.0), metavar="S",
              help="stop S seconds after the bag's start (default: its end)")
@click.option("--topic", "-t", "topics", multiple=True, metavar="TOPIC", help="replay only this topic (repeatable)")
@click.option("--remap", multiple=True, metavar="OLD:=NEW", callback=_remap,
              help="publish bag topic OLD on NEW (repeatable)")
@click.option("--no-clock", is_flag=True, help="do not publish /clock (a recorded /clock is then replayed)")
@click.option("--wait", default=2.0, show_default=True, type=click.FloatRange(min=0.0), metavar="S",
              help="wait up to S seconds for every replayed topic to have a subscriber before starting")
def replay(bag: Path, rate: float, start: float, end: float | None, topics: tuple[str, ...],
           remap: dict[str, str], no_clock: bool, wait: float) -> None:
    """Publish the messages of BAG (rosbag2 directory, .mcap or .db3) with their original timing and /clock."""
    from planning_common.recording import BagReader
    from planning_common.recording.replay import ReplayOptions, Replayer

    if end is not None and end < start:
        raise click.UsageError(f"--end {end:g} is before --start {start:g}")
    try:
        options = ReplayOptions(rate=rate, start_offset_s=start, end_offset_s=end, topics=topics, remap=remap,
                                publish_clock=not no_clock)
    except ValueError as error:  # what click's ranges let through, e.g. a rate of nan
        raise click.UsageError(str(error)) from None
    with _failures_reported(), BagReader(bag) as reader:
        if start > reader.duration_ns / 1e9:
            raise click.UsageError(f"--start {start:g} is past the end of the bag ({reader.duration_ns / 1e9:.3f} s)")
        with _ros_node("hplan_replay") as (_context, node, _executor), _stop_requested() as stop:
            try:
                replayer = Replayer(node, reader, options)
            except ValueError as error:
                raise click.UsageError(str(error)) from None
            lonely = replayer.wait_for_subscribers(wait) if wait > 0 else []
            if lonely:
                click.echo(f"no subscriber yet on {', '.join(lonely)}; replaying anyway")
            stats = replayer.run(should_stop=stop.is_set, progress_interval_s=PROGRESS_INTERVAL_S,
                                 progress=lambda p: click.echo(
                                     f"{p.bag_time_s:8.2f} / {p.bag_span_s:.2f} s of bag time  {p.published} messages"))
            replayer.flush(options.ack_timeout_s)  # let the last messages reach the subscribers before exiting
    how = "stopped after" if stats.stopped else "replayed"
    click.echo(f"{how} {stats.published} messages on {_topics(sum(1 for n in stats.per_topic.values() if n))} in "
               f"{stats.wall_time_s:.2f} s (bag time {stats.bag_span_s:.2f} s)"
               + (f"; {stats.unacknowledged} not acknowledged in time" if stats.unacknowledged else ""))


@click.group()
def bench() -> None:
    """Benchmarks that print figures (they assert nothing)."""


@bench.command("replay")
@click.option("--duration", default=20.0, show_default=True, type=click.FloatRange(min=1.0), metavar="S",
              help="length of the synthetic bag in seconds")
def bench_replay(duration: float) -> None:
    """Replay a synthetic bag at rate 1 and at maximum speed; print timing error and throughput."""
    from planning_bench.recording import run_replay_benchmark

    # RuntimeError: the benchmark's receiver process never subscribed.
    with _failures_reported(RuntimeError), _ros_node("hplan_bench") as (_context, node, _executor):
        run_replay_benchmark(duration, node=node, echo=click.echo)


COMMANDS = [record, replay, bench]
