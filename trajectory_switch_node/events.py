"""Data-collection events: the switch's inputs, the learned reference and its explanation around
every switch to the fallback.

No ROS graph and no rclpy needed: the node feeds every received message into an
:class:`EventRecorder`, calls :meth:`EventRecorder.trigger` when it switches
to the fallback and :meth:`EventRecorder.poll` every cycle. Once the post
window has passed, the messages from ``pre`` s before to ``post`` s after the
trigger are written as one rosbag2 MCAP bag with
``planning_common.recording.BagWriter``, into the configured folder. These
bags feed the learned planner's training set.

Off the safety cycle: the node's 10 Hz cycle only appends to a ring buffer and hands a due event
to one writer thread through a bounded queue (``queue_size``); serialising, sizing the folder,
creating it and writing the bag all happen on that thread, inside its error handling. A full
queue drops the event and counts it; a folder that cannot be created or written counts the
failure and keeps the reason (``last_error``). Nothing the disk does can stop or slow the switch.

Bounds: a ring buffer holds only the last ``pre`` s of messages (an open
event copies them at its trigger and collects the post window itself); triggers closer
than ``min_interval`` s to the last accepted one are dropped; an event is not
written when the folder plus the event's uncompressed size would exceed the
disk budget (already recorded data is never deleted to make room).

Times are ROS-clock nanoseconds (simulated time under ``use_sim_time``).
"""

from __future__ import annotations

import collections
import queue
import re
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Collection, Mapping, NamedTuple

from planning_common.params import parameter
from planning_common.recording import BagWriter

NS = 1_000_000_000


@dataclass(frozen=True)
class EventParams:
    enable: bool = parameter(True, unit="-", description="record a bag at every switch to the fallback")
    folder: str = parameter("out/switch_events", unit="-",
                            description="where event bags go: an absolute path on a vehicle; a relative one is "
                                        "relative to the working directory")
    pre: float = parameter(10.0, unit="s", low=0.0, high=60.0, description="recorded span before the switch")
    post: float = parameter(9.0, unit="s", low=0.0, high=60.0,
                            description="recorded span after the switch (at least the planner's 8 s horizon, so "
                                        "that an event's frames have their future)")
    min_interval: float = parameter(30.0, unit="s", low=0.0, high=3600.0,
                                    description="triggers closer than this to the last accepted one are dropped")
    max_disk_mb: float = parameter(512.0, unit="MiB", low=0.0, high=1e6,
                                   description="disk budget of the folder; events that would exceed it are dropped")
    queue_size: int = parameter(4, unit="events", low=1, high=100,
                                description="events waiting for the writer thread; more are dropped and counted")

    def __post_init__(self) -> None:
        if not self.folder.strip():
            raise ValueError("events.folder is empty: give the folder event bags go to")


class BufferedMessage(NamedTuple):
    topic: str
    msg_type: str  # package/msg/Type
    log_time_ns: int  # receive time, ns of the node clock
    message: Any  # an rclpy message object


class MessageRingBuffer:
    """The messages of the last ``span_ns`` ns, oldest first."""

    def __init__(self, span_ns: int) -> None:
        self.span_ns = span_ns
        self._messages: collections.deque[BufferedMessage] = collections.deque()

    def __len__(self) -> int:
        return len(self._messages)

    def append(self, item: BufferedMessage) -> None:
        if self._messages and item.log_time_ns < self._messages[-1].log_time_ns:
            # The clock went back (a simulation restarted): older entries belong to another run.
            self._messages.clear()
        self._messages.append(item)
        while self._messages[0].log_time_ns < item.log_time_ns - self.span_ns:
            self._messages.popleft()

    def between(self, start_ns: int, end_ns: int) -> list[BufferedMessage]:
        """The messages with start_ns <= log time <= end_ns."""
        return [m for m in self._messages if start_ns <= m.log_time_ns <= end_ns]


@dataclass
class _PendingEvent:
    trigger_ns: int
    end_ns: int  # trigger + post
    reason: str
    messages: list[BufferedMessage]  # the pre window at the trigger, then what arrives until end_ns


def folder_size(folder: Path) -> int:
    """Bytes in all files below ``folder``; 0 when it does not exist."""
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else 0


class EventRecorder:
    """Buffers inputs and hands one bag per accepted trigger to its writer thread once the post window
    has passed. :meth:`record`, :meth:`trigger` and :meth:`poll` run on the caller's cycle and never touch
    the disk; :meth:`close` writes what is pending and stops the thread."""

    def __init__(self, params: EventParams, serialize: Callable[[Any], bytes], *,
                 latched_topics: Collection[str] = (), note: Mapping[str, str] | None = None) -> None:
        """``serialize`` turns a buffered message into CDR bytes: the node passes rclpy's
        ``serialize_message``, so this core needs no rclpy.

        The latest message of each of ``latched_topics`` goes into every event even when it
        arrived before the pre window (the route is published once; a bag without it cannot be
        turned into training data). ``note`` goes into every bag's custom_data (the map)."""
        self.params = params
        self._serialize = serialize
        self._latched_topics = frozenset(latched_topics)
        self._latched: dict[str, BufferedMessage] = {}
        self._note = dict(note or {})
        self.folder = Path(params.folder)
        self.buffer = MessageRingBuffer(round(params.pre * NS))
        self._pending: list[_PendingEvent] = []
        self._last_trigger_ns: int | None = None
        self._lock = threading.Lock()  # guards what the writer thread reports: written, counters, last_error
        self.written: list[Path] = []
        self.dropped_rate = 0  # triggers dropped by the rate limit
        self.dropped_queue = 0  # events dropped because the writer was still busy with queue_size others
        self.dropped_disk = 0  # events dropped by the disk budget
        self.failed = 0  # events the disk refused (folder not creatable, not writable, full)
        self.last_error = ""  # why the last write failed; "" when none did
        self._queue: queue.Queue[_PendingEvent | None] = queue.Queue(maxsize=params.queue_size)
        self._writer = threading.Thread(target=self._write_loop, name="event-bag-writer", daemon=True)
        self._writer.start()

    def record(self, topic: str, msg_type: str, log_time_ns: int, message: Any) -> None:
        if not self.params.enable:
            return
        item = BufferedMessage(topic, msg_type, log_time_ns, message)
        self.buffer.append(item)
        if topic in self._latched_topics:
            self._latched[topic] = item
        for event in self._pending:
            if event.trigger_ns <= log_time_ns <= event.end_ns:  # later arrivals at the trigger time too
                event.messages.append(item)

    def trigger(self, now_ns: int, reason: str) -> bool:
        """Request an event around ``now_ns``; False when disabled or rate-limited."""
        if not self.params.enable:
            return False
        if self._last_trigger_ns is not None and 0 <= now_ns - self._last_trigger_ns < self.params.min_interval * NS:
            self.dropped_rate += 1
            return False
        self._last_trigger_ns = now_ns
        start_ns = now_ns - round(self.params.pre * NS)
        messages = self.buffer.between(start_ns, now_ns)
        older = sorted((m for m in self._latched.values() if m.log_time_ns < start_ns), key=lambda m: m.log_time_ns)
        messages = older + messages
        self._pending.append(_PendingEvent(now_ns, now_ns + round(self.params.post * NS), reason, messages))
        return True

    def poll(self, now_ns: int) -> int:
        """Hand every event whose post window has passed to the writer; returns how many it accepted."""
        return self._hand_over([e for e in self._pending if now_ns >= e.end_ns])

    def drain(self, timeout: float = 10.0) -> bool:
        """Wait until the writer has finished everything handed to it; False on timeout (tests, shutdown)."""
        with self._queue.all_tasks_done:
            return self._queue.all_tasks_done.wait_for(lambda: not self._queue.unfinished_tasks, timeout)

    def close(self, timeout: float = 10.0) -> None:
        """Hand over every pending event with what the buffer holds now, write them and stop the writer."""
        self._hand_over(list(self._pending))
        self.drain(timeout)
        try:
            self._queue.put(None, timeout=timeout)
        except queue.Full:
            return  # the writer is stuck on the disk; it is a daemon and ends with the process
        self._writer.join(timeout)

    def _hand_over(self, events: list[_PendingEvent]) -> int:
        accepted = 0
        for event in events:
            self._pending.remove(event)
            try:
                self._queue.put_nowait(event)
                accepted += 1
            except queue.Full:
                with self._lock:
                    self.dropped_queue += 1
        return accepted

    # ------------------------------------------------------------------ the writer thread

    def _write_loop(self) -> None:
        while (event := self._queue.get()) is not None:
            try:
                path = self._write(event)
            except Exception as error:  # noqa: BLE001 -- a serialiser or disk fault must not end the writer
                with self._lock:
                    self.failed += 1
                    self.last_error = f"event at {event.trigger_ns} ns not written: {type(error).__name__}: {error}"
            else:
                if path is not None:
                    with self._lock:
                        self.written.append(path)
            finally:
                self._queue.task_done()
        self._queue.task_done()

    def _write(self, event: _PendingEvent) -> Path | None:
        # Serialise first: the uncompressed size bounds the bag, so the budget holds before writing.
        records = [(m, self._serialize(m.message)) for m in event.messages]
        size = sum(len(data) for _, data in records)
        if folder_size(self.folder) + size > self.params.max_disk_mb * 1024 * 1024:
            with self._lock:
                self.dropped_disk += 1
            return None
        path = self._unique_path(event)
        custom = {**self._note, "trigger": "switch_to_fallback", "reason": event.reason,
                  "trigger_time_ns": str(event.trigger_ns), "pre_s": str(self.params.pre), "post_s": str(self.params.post)}
        with BagWriter(path, custom_data=custom) as writer:
            for m, data in records:
                writer.write(m.topic, data, m.log_time_ns, msg_type=m.msg_type)
        return path

    def _unique_path(self, event: _PendingEvent) -> Path:
        self.folder.mkdir(parents=True, exist_ok=True)
        slug = re.sub(r"[^A-Za-z0-9]+", "_", event.reason.split(";")[0]).strip("_")[:40]
        base = f"event_{event.trigger_ns}_{slug}" if slug else f"event_{event.trigger_ns}"
        path, n = self.folder / base, 1
        while path.exists():
            path, n = self.folder / f"{base}_{n}", n + 1
        return path


__all__ = ["BufferedMessage", "EventParams", "EventRecorder", "MessageRingBuffer", "folder_size"]
