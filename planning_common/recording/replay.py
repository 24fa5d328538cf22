"""Replay a bag onto a live ROS graph with its original relative timing and a /clock.

Timing: message i is sent at ``wall_start + (log_time_i - log_time_first) / rate``;
``rate`` 2.0 replays twice as fast. ``rate`` 0 means as fast as the subscribers
acknowledge: no sleeping, but whenever a reliable topic's publisher has sent its
queue depth of messages, the replayer waits (up to ``ack_timeout_s``) until every
subscriber has acknowledged them (``Publisher.wait_for_all_acked``), so the
publisher never overwrites a sample a subscriber has not received. It does not
see whether a node has *processed* a message: a subscriber that takes messages
slower than they arrive still loses the oldest of its queue (KEEP_LAST), as it would
live.

/clock (rosgraph_msgs/Clock) follows the bag's log time: /clock = t is published
after every message logged at t (and before any later one), and every
``clock_interval_s`` of wall time while waiting for the next message (never
reaching that message's time), so nodes with ``use_sim_time`` see time pass
smoothly -- and, as in the lock-step simulator, a node whose timer fires at t
already holds the data stamped t. A recording made with simulated log time
(``Recorder(log_clock=...)``) thus replays step by step as it was simulated. A recorded /clock topic is then not
replayed (it would contradict the generated one).

QoS: interface-table topics use their table QoS (so /env/route is republished
transient-local, i.e. latched for late joiners); other topics take reliability and
durability from what their recorded publishers offered. Remapped topics keep the
QoS of the topic they were recorded on.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from planning_common.interfaces import TOPICS, T
from planning_common.recording.definitions import installed_message_class
from planning_common.recording.errors import BagError, UnknownMessageType
from planning_common.recording.reader import BagReader, BagTopic
from planning_common.ros.qos import create_topic_publisher, qos_profile

_NS_PER_S = 1_000_000_000
_TABLE = {topic.name: topic for topic in TOPICS.values()}
CLOCK_TOPIC = T.CLOCK.value
#: Queue of publishers for topics outside the interface table (messages).
DEFAULT_DEPTH = 10
#: Wall time (s) given to subscribers to discover the replayer after it has discovered them.
DISCOVERY_SETTLE_S = 0.25


def parse_remap(rule: str) -> tuple[str, str]:
    """``"/old:=/new"`` -> ``("/old", "/new")``; ValueError naming the rule when it is malformed."""
    old, separator, new = rule.partition(":=")
    if not separator or not old.startswith("/") or not new.startswith("/") or " " in rule:
        raise ValueError(f"bad remapping {rule!r}: expected /old/topic:=/new/topic")
    return old, new


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay. Times are seconds; offsets are relative to the bag's first message."""

    rate: float = 1.0  # bag seconds per wall second; 0 = as fast as the subscribers acknowledge
    start_offset_s: float = 0.0  # skip messages before this offset
    end_offset_s: float | None = None  # skip messages after this offset (None: to the end)
    topics: tuple[str, ...] = ()  # replay only these bag topics (empty: all)
    remap: Mapping[str, str] = field(default_factory=dict)  # bag topic -> topic to publish on
    publish_clock: bool = True  # publish /clock from the bag's log time (and drop a recorded /clock)
    clock_interval_s: float = 0.01  # wall time between /clock updates while waiting
    ack_timeout_s: float = 1.0  # rate 0: longest wait for subscribers to acknowledge a queue of messages

    def __post_init__(self) -> None:
        if not self.rate >= 0.0:  # also rejects NaN
            raise ValueError(f"rate must be >= 0 (0 = as fast as possible), got {self.rate}")
        if not self.start_offset_s >= 0.0:
            raise ValueError(f"start offset must be >= 0 s, got {self.start_offset_s}")
        if self.end_offset_s is not None and not self.end_offset_s >= self.start_offset_s:
            raise ValueError(f"end offset {self.end_offset_s} s is before the start offset {self.start_offset_s} s")
        if not self.clock_interval_s > 0.0 or not self.ack_timeout_s > 0.0:
            raise ValueError("clock interval and acknowledgement timeout must be > 0 s")


@dataclass
class ReplayProgress:
    """Where a replay stands: messages published so far, bag time covered of the window's span (s)."""

    published: int
    bag_time_s: float
    bag_span_s: float


@dataclass
class ReplayStats:
    """What a finished (or stopped) replay did. Times in seconds."""

    published: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)  # by published (remapped) topic
    wall_time_s: float = 0.0
    bag_span_s: float = 0.0  # log-time span of the published messages
    max_lateness_s: float = 0.0  # worst (actual - intended) send time; 0 for rate 0
    unacknowledged: int = 0  # rate 0: acknowledgement waits that timed out
    stopped: bool = False  # ended early by should_stop


def replay_qos(topic: BagTopic) -> QoSProfile:
    """The QoS to republish a bag topic with (see the module doc)."""
    if topic.name in _TABLE:
        return qos_profile(_TABLE[topic.name].qos)
    offers = topic.offered_qos
    reliable = not offers or all(o.reliable for o in offers)
    latched = bool(offers) and all(o.transient_local for o in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEFAULT_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Replayer:
    """Publishes a bag's messages through ``node``. Creating it checks the options and every type.

    ``run()`` blocks until the bag (or the selected window) is replayed; it may run in a thread
    of its own while the caller spins other nodes.
    """

    def __init__(self, node: Node, bag: BagReader, options: ReplayOptions = ReplayOptions()):
        self.node, self.bag, self.options = node, bag, options
        self.topics = self._select_topics()
        unknown = []
        classes = {}
        for topic in self.topics.values():
            try:
                classes[topic.name] = installed_message_class(topic.msg_type)
            except UnknownMessageType as error:
                unknown.append(f"{topic.name} ({error})")
        if unknown:
            raise BagError(f"cannot publish {'; '.join(unknown)}; leave such topics out with a topic filter")
        profiles = {name: replay_qos(topic) for name, topic in self.topics.items()}
        #: Publishers by bag topic name (each publishes on the remapped name).
        self.publishers = {name: node.create_publisher(classes[name], options.remap.get(name, name), profiles[name])
                           for name in self.topics}
        self._reliable = {name: profile.reliability == ReliabilityPolicy.RELIABLE for name, profile in profiles.items()}
        self._depth = {name: profile.depth for name, profile in profiles.items()}
        self._unacknowledged = dict.fromkeys(self.topics, 0)  # rate 0: published since the last acknowledgement
        #: The /clock publisher (None with publish_clock off); not waited for by wait_for_subscribers.
        self.clock_publisher = create_topic_publisher(node, T.CLOCK) if options.publish_clock else None
        start = bag.start_ns + round(options.start_offset_s * _NS_PER_S)
        end = None if options.end_offset_s is None else bag.start_ns + round(options.end_offset_s * _NS_PER_S)
        #: Log-time window replayed (ns since the epoch; end None = to the end).
        self.window_ns = (start, end)
        self._last_clock_ns = -1

    def _select_topics(self) -> dict[str, BagTopic]:
        options, available = self.options, self.bag.topics
        requested = list(options.topics) or list(available)
        missing = [t for t in [*requested, *options.remap] if t not in available]
        if missing:
            raise ValueError(f"no topic {', '.join(dict.fromkeys(missing))} in {self.bag.path}; "
                             f"it has {', '.join(available) or 'none'}")
        targets = [options.remap.get(t, t) for t in requested]
        duplicated = sorted({t for t in targets if targets.count(t) > 1})
        if duplicated:
            raise ValueError(f"several bag topics would be published on {', '.join(duplicated)}")
        if options.publish_clock and CLOCK_TOPIC in targets:
            requested = [t for t in requested if options.remap.get(t, t) != CLOCK_TOPIC]  # replaced by the generated clock
        return {name: available[name] for name in requested}

    def wait_for_subscribers(self, timeout_s: float) -> list[str]:
        """Wait up to ``timeout_s`` until every publisher has a subscriber; returns the topics still without one.

        Once all have matched, it waits ``DISCOVERY_SETTLE_S`` more: discovery is not symmetric in
        time, and a subscriber that has not yet discovered this publisher drops what it sends
        (reliable delivery repairs that, but late).
        """
        deadline = time.monotonic() + timeout_s
        while True:
            lonely = [p.topic_name for p in self.publishers.values() if p.get_subscription_count() == 0]
            if not lonely:
                time.sleep(DISCOVERY_SETTLE_S)
                return lonely
            if time.monotonic() >= deadline:
                return lonely
            time.sleep(0.01)

    def flush(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` until every subscriber acknowledged everything published; True if all did.

        Call before exiting, so the last messages are not lost with the process. (Fast DDS asks for
        acknowledgements with its heartbeat, every 3 s by default, so this can take that long.)
        """
        deadline = time.monotonic() + timeout_s
        return all(publisher.wait_for_all_acked(Duration(nanoseconds=max(0, round((deadline - time.monotonic()) * _NS_PER_S))))
                   for name, publisher in self.publishers.items() if self._reliable[name])

    def run(self, *, should_stop: Callable[[], bool] = lambda: False,
            progress: Callable[[ReplayProgress], None] | None = None, progress_interval_s: float = 1.0) -> ReplayStats:
        """Replay the selected window (again, if called again).

        ``should_stop`` is polled between messages and while waiting; ``progress`` is called every
        ``progress_interval_s`` of wall time and at the end.
        """
        rate = self.options.rate
        self._last_clock_ns = -1
        self._unacknowledged = dict.fromkeys(self.topics, 0)
        start_ns, end_ns = self.window_ns
        stats = ReplayStats(per_topic={p.topic_name: 0 for p in self.publishers.values()})
        first_ns = last_ns = None
        wall_start = next_report = time.monotonic()
        messages = self.bag.messages(list(self.topics), start_ns, end_ns)
        upcoming = next(messages, None)
        while upcoming is not None:
            message, upcoming = upcoming, next(messages, None)
            if first_ns is None:
                first_ns, wall_start = message.log_time_ns, time.monotonic()
                next_report = wall_start + progress_interval_s
            if rate > 0.0:
                target = wall_start + (message.log_time_ns - first_ns) / _NS_PER_S / rate
                if not self._sleep_until(target, wall_start, first_ns, message.log_time_ns, should_stop):
                    stats.stopped = True
                    break
                stats.max_lateness_s = max(stats.max_lateness_s, time.monotonic() - target)
            elif should_stop():
                stats.stopped = True
                break
            publisher = self.publishers[message.topic]
            publisher.publish(message.data)  # raw CDR bytes, exactly as recorded
            if rate == 0.0 and self._reliable[message.topic]:
                stats.unacknowledged += self._pace(message.topic)
            stats.published += 1
            stats.per_topic[publisher.topic_name] += 1
            last_ns = message.log_time_ns
            if upcoming is None or upcoming.log_time_ns > last_ns:
                self._publish_clock(last_ns)  # every message logged at last_ns is out: time may reach it
            if progress and time.monotonic() >= next_report:
                next_report += progress_interval_s
                progress(ReplayProgress(stats.published, (last_ns - first_ns) / _NS_PER_S,
                                        self._span_s(first_ns, end_ns)))
        stats.wall_time_s = time.monotonic() - wall_start
        stats.bag_span_s = 0.0 if first_ns is None else (last_ns - first_ns) / _NS_PER_S
        if progress:
            progress(ReplayProgress(stats.published, stats.bag_span_s, self._span_s(first_ns, end_ns)))
        return stats

    def _pace(self, topic: str) -> int:
        """Rate 0: after a publisher's queue depth of messages, wait for its subscribers' acknowledgements.

        Waiting after every message would be slow: Fast DDS requests acknowledgements with a
        heartbeat every 3 s unless the writer's history is full, when it asks at once (a few ms).
        Waiting when it is full also keeps the writer from overwriting samples a subscriber has not
        received yet. Returns 1 if the acknowledgement timed out, else 0.
        """
        self._unacknowledged[topic] += 1
        if self._unacknowledged[topic] < self._depth[topic]:
            return 0
        self._unacknowledged[topic] = 0
        timeout = Duration(nanoseconds=round(self.options.ack_timeout_s * _NS_PER_S))
        return 0 if self.publishers[topic].wait_for_all_acked(timeout) else 1

    def _sleep_until(self, target: float, wall_start: float, first_ns: int, message_ns: int,
                     should_stop: Callable[[], bool]) -> bool:
        """Sleep until wall time ``target``, advancing /clock meanwhile; False when told to stop."""
        while True:
            if should_stop():
                return False
            remaining = target - time.monotonic()
            if remaining <= 0.0:
                return True
            time.sleep(min(remaining, self.options.clock_interval_s))
            elapsed_ns = round((time.monotonic() - wall_start) * self.options.rate * _NS_PER_S)
            self._publish_clock(min(first_ns + elapsed_ns, message_ns - 1))  # t itself comes after its data

    def _publish_clock(self, stamp_ns: int) -> None:
        if self.clock_publisher is None or stamp_ns <= self._last_clock_ns:
            return
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(stamp_ns, _NS_PER_S)
        self.clock_publisher.publish(clock)
        self._last_clock_ns = stamp_ns

    def _span_s(self, first_ns: int | None, end_ns: int | None) -> float:
        """Log-time span of the selected window, from its first message (s)."""
        if first_ns is None:
            return 0.0
        return ((self.bag.end_ns if end_ns is None else min(end_ns, self.bag.end_ns)) - first_ns) / _NS_PER_S

