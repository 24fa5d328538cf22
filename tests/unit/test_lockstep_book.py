"""Lock-step bookkeeping: who is owed, and each missed deadline recorded once."""

from __future__ import annotations

import pytest

from planning_sim.lockstep import LockstepBook, MissedDeadline, Wiring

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


def _wiring(inputs: dict[str, int], outputs: dict[str, int]) -> Wiring:
    return Wiring(tuple(inputs), tuple(inputs.values()), tuple(outputs), tuple(outputs.values()))


def test_the_start_waits_until_every_endpoint_says_it_matched_everyone_it_talks_to():
    """The fallback's plan goes to the supervision, the switch and the simulator's process (its recorder):
    the fallback must have matched all three, and each reader the fallback (CI's start-up race)."""
    book = LockstepBook(["/fallback", "/supervision", "/switch"])
    local_subscriptions, local_publishers = {"/planning/fallback": 1}, {"/env/ego_state": 1}
    book.on_ack("/fallback", 0, 100 * MS, _wiring({"/env/ego_state": 1}, {"/planning/fallback": 2}))
    book.on_ack("/supervision", 0, 100 * MS, _wiring({"/env/ego_state": 1, "/planning/fallback": 1},
                                                     {"/planning/supervised": 1}))
    book.on_ack("/switch", 0, 100 * MS, _wiring({"/planning/fallback": 0, "/planning/supervised": 1}, {}))
    assert book.publishers_expected("/planning/fallback") == 1
    assert book.unmatched(local_subscriptions, local_publishers) == [
        "/fallback publishes /planning/fallback to 2 of 3 subscriptions",
        "/switch subscribes to /planning/fallback from 0 of 1 publishers"]
    # The same announcements again once the counts moved (the same stamp: the deadlines do not change).
    book.on_ack("/fallback", 0, 100 * MS, _wiring({"/env/ego_state": 1}, {"/planning/fallback": 3}))
    book.on_ack("/switch", 0, 100 * MS, _wiring({"/planning/fallback": 1, "/planning/supervised": 1}, {}))
    assert book.unmatched(local_subscriptions, local_publishers) == []
    assert book.waiting_for(0) == ()


def test_a_retired_participant_is_not_wired_for_and_an_older_announcement_does_not_undo_a_match():
    book = LockstepBook(["/fallback", "/switch"])
    book.on_ack("/switch", 0, 100 * MS, _wiring({"/planning/fallback": 1}, {}))
    book.on_ack("/fallback", 100 * MS, 200 * MS, _wiring({}, {"/planning/fallback": 1}))
    book.on_ack("/fallback", 0, 100 * MS, _wiring({}, {"/planning/fallback": 0}))  # reordered, older
    assert book.unmatched() == []
    book.on_ack("/fallback", 200 * MS, 300 * MS, _wiring({}, {"/planning/fallback": 0}))  # the switch went
    assert book.unmatched() == ["/fallback publishes /planning/fallback to 0 of 1 subscriptions"]
    book.retire("/switch", 200 * MS)
    assert book.unmatched() == []  # nobody left to talk to
