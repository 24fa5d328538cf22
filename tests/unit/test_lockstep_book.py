"""Lock-step bookkeeping: who is owed, and each missed deadline recorded once."""

from __future__ import annotations

import pytest

from planning_sim.lockstep import LockstepBook, MissedDeadline

MS = 1_000_000


def test_waits_only_for_participants_due():
    book = LockstepBook(["/planner", "/controller"])
    assert book.waiting_for(0) == ("/planner", "/controller")  # nobody announced yet
    book.on_ack("/planner", 0, 100 * MS)
    book.on_ack("/controller", 0, 20 * MS)
    assert book.unannounced() == ()
    assert book.waiting_for(0) == ()
    assert book.waiting_for(20 * MS) == ("/controller",)
    book.on_ack("/controller", 20 * MS, 40 * MS)
    assert book.waiting_for(20 * MS) == ()
    assert book.waiting_for(100 * MS) == ("/planner", "/controller")


def test_a_missed_deadline_is_recorded_once_and_the_run_goes_on():
    book = LockstepBook(["/slow"])
    book.on_ack("/slow", 0, 100 * MS)
    assert book.mark_missed(book.waiting_for(100 * MS), 100 * MS) == [MissedDeadline("/slow", 100 * MS, 100 * MS)]
    assert book.waiting_for(120 * MS) == ()  # not waited for again for the same deadline
    assert book.waiting_for(200 * MS) == ("/slow",)  # but expected again one period later
    book.on_ack("/slow", 100 * MS, 200 * MS)  # the late answer for 100 ms arrives
    assert book.waiting_for(200 * MS) == ("/slow",)
    book.on_ack("/slow", 200 * MS, 300 * MS)
    assert book.waiting_for(200 * MS) == ()
    assert book.missed == [MissedDeadline("/slow", 100 * MS, 100 * MS)]


def test_a_participant_without_a_known_period_is_not_waited_for_again():
    book = LockstepBook(["/n"])
    book.mark_missed(book.waiting_for(0), 0)  # never announced
    assert book.waiting_for(10 * MS) == ()


def test_reordered_old_ack_does_not_move_the_deadline_back():
    book = LockstepBook(["/n"])
    book.on_ack("/n", 200 * MS, 300 * MS)
    book.on_ack("/n", 100 * MS, 200 * MS)
    assert book.waiting_for(250 * MS) == ()


def test_unexpected_senders_are_noted_not_awaited():
    book = LockstepBook(["/a"])
    book.on_ack("/stranger", 0, 0)
    assert book.unexpected == {"/stranger"} and book.names == ("/a",)
    with pytest.raises(ValueError):
        LockstepBook([])


def test_a_retired_participant_is_never_waited_for_again():
    book = LockstepBook(["/planner", "/controller"])
    book.on_ack("/planner", 0, 100)
    assert book.unannounced() == ("/controller",)
    assert book.retire("/controller", 50) and not book.retire("/controller", 60)  # once
    assert book.unannounced() == () and book.waiting_for(200) == ("/planner",)
    assert book.retire("/planner", 200) and book.waiting_for(10_000) == ()
    assert book.retired == {"/controller": 50, "/planner": 200}
    assert not book.retire("/nobody", 0)
