"""Simulator side of the lock-step protocol: whom to wait for, and who missed.

Pure bookkeeping over integer nanoseconds (no float rounding can make two
runs differ). The simulator feeds every ``StepAck`` into :meth:`LockstepBook.on_ack`;
before advancing past time ``t`` it asks :meth:`waiting_for` which expected
participants owe an answer for a deadline at or before ``t``; when its
wall-clock patience runs out it calls :meth:`mark_missed`, which records one
missed deadline per participant and deadline, and the run goes on. A participant
whose process has exited is :meth:`retire`-d: nobody waits for it again.
See ``planning_common.ros.lockstep`` for the node side.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping


@dataclass(frozen=True)
class MissedDeadline:
    participant: str
    due_ns: int  # the deadline the participant did not answer for
    step_ns: int  # the simulation time at which the simulator gave up waiting


@dataclass
class _Participant:
    completed_ns: int | None = None  # stamp of the last completed cycle
    next_due_ns: int | None = None  # its announced next deadline
    given_up_on_ns: int | None = None  # a deadline already recorded as missed
    input_topics: tuple[str, ...] = ()  # what it subscribes to, from its announcement
    input_matched: tuple[int, ...] = ()  # per input topic, the publishers its subscription has matched
    output_topics: tuple[str, ...] = ()  # what it publishes
    output_matched: tuple[int, ...] = ()  # per output topic, the subscriptions its publisher has matched


@dataclass(frozen=True)
class Wiring:
    """What one participant's announcement says of its endpoints (``StepAck``'s topic fields)."""

    input_topics: tuple[str, ...] = ()
    input_matched: tuple[int, ...] = ()
    output_topics: tuple[str, ...] = ()
    output_matched: tuple[int, ...] = ()


class LockstepBook:
    def __init__(self, participants: Iterable[str]) -> None:
        self._participants = {name: _Participant() for name in participants}
        if not self._participants:
            raise ValueError("lock-step needs at least one participant")
        self.missed: list[MissedDeadline] = []
        self.unexpected: set[str] = set()  # ack senders nobody asked to wait for
        self.retired: dict[str, int] = {}  # participant -> simulation time (ns) it was found dead

    def retire(self, name: str, now_ns: int) -> bool:
        """Stop waiting for ``name`` (its process exited); False when it was retired already."""
        if name not in self._participants or name in self.retired:
            return False
        self.retired[name] = now_ns
        return True

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._participants)

    def on_ack(self, name: str, completed_ns: int, next_due_ns: int, wiring: Wiring = Wiring()) -> None:
        participant = self._participants.get(name)
        if participant is None:
            self.unexpected.add(name)
            return
        if participant.completed_ns is not None and completed_ns < participant.completed_ns:
            return  # an older, reordered announcement must not move the deadline back (nor its match counts)
        participant.input_topics, participant.input_matched = wiring.input_topics, wiring.input_matched
        participant.output_topics, participant.output_matched = wiring.output_topics, wiring.output_matched
        participant.completed_ns = completed_ns
        participant.next_due_ns = next_due_ns

    def subscribers_expected(self, topic: str) -> int:
        """How many living participants announced that they subscribe to ``topic``."""
        return sum(topic in p.input_topics for n, p in self._participants.items() if n not in self.retired)

    def publishers_expected(self, topic: str) -> int:
        """How many living participants announced that they publish ``topic``."""
        return sum(topic in p.output_topics for n, p in self._participants.items() if n not in self.retired)

    def unmatched(self, local_subscriptions: Mapping[str, int] | None = None,
                  local_publishers: Mapping[str, int] | None = None) -> list[str]:
        """The participants' endpoints that have not matched everyone they will talk to, as the participants
        announce them: each output by every living participant subscribing to it plus ``local_subscriptions``
        (topic -> count: the simulator's process, recorder included), each input by every living participant
        publishing it plus ``local_publishers``. Empty when the wiring is complete.

        Only the participant knows what its own endpoints matched -- DDS makes each side of a match on its
        own, from the other's discovery data -- so this is what it says, re-announced while it changes."""
        local_subscriptions, local_publishers = local_subscriptions or {}, local_publishers or {}
        short = []
        for name, p in self._participants.items():
            if name in self.retired:
                continue
            for topic, matched in zip(p.output_topics, p.output_matched):
                wanted = self.subscribers_expected(topic) + local_subscriptions.get(topic, 0)
                if matched < wanted:
                    short.append(f"{name} publishes {topic} to {matched} of {wanted} subscriptions")
            for topic, matched in zip(p.input_topics, p.input_matched):
                wanted = self.publishers_expected(topic) + local_publishers.get(topic, 0)
                if matched < wanted:
                    short.append(f"{name} subscribes to {topic} from {matched} of {wanted} publishers")
        return short

    def unannounced(self) -> tuple[str, ...]:
        """Participants that never announced a deadline (not yet started, or not lock-step enabled)."""
        return tuple(n for n, p in self._participants.items() if p.next_due_ns is None and n not in self.retired)

    def waiting_for(self, now_ns: int) -> tuple[str, ...]:
        """Participants owing an answer for a deadline at or before ``now_ns``."""
        owing = []
        for name, p in self._participants.items():
            if name in self.retired:
                continue
            if p.next_due_ns is None:
                if p.given_up_on_ns is None:
                    owing.append(name)
            elif p.next_due_ns <= now_ns and p.given_up_on_ns != p.next_due_ns and (
                    p.completed_ns is None or p.completed_ns < p.next_due_ns):
                owing.append(name)
        return tuple(owing)

    def mark_missed(self, names: Iterable[str], now_ns: int) -> list[MissedDeadline]:
        """Record that ``names`` did not answer in time; each deadline is recorded once.

        A participant whose period is known (from its last answer) is then expected again one
        period later, so the simulation does not run away from a node that is only late.
        """
        recorded = []
        for name in names:
            p = self._participants[name]
            due = p.next_due_ns if p.next_due_ns is not None else now_ns
            p.given_up_on_ns = due
            if p.completed_ns is not None and p.next_due_ns is not None and p.next_due_ns > p.completed_ns:
                p.next_due_ns += p.next_due_ns - p.completed_ns
            recorded.append(MissedDeadline(name, due, now_ns))
        self.missed.extend(recorded)
        return recorded
