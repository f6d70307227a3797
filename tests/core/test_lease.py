"""The society leader's lease, on the society role alone: who counts, for how long, and what ends it."""

from __future__ import annotations

import math

from robot_agent.core.outbox import Outbox
from robot_agent.core.society import ElectionTimes, Role, Society
from robot_agent.simnet import make_profile
from schemas import Ack, Vote

from .helpers import clear, records, sends

TIMES = ElectionTimes()  # heartbeat 1 s, suspicion 3 s: lease 2 s


def leader_of(robots: str = "abcde") -> tuple[Society, Outbox, str]:
    """``a`` elected by ``b`` and ``c`` at 0.6 s among ``robots``; the id of its first heartbeat."""
    port = Outbox("a")
    soc = Society(port, make_profile("a"), TIMES)
    for r in robots[1:]:
        soc.member_up(r, 0.0)
    soc.start(0.0)
    soc.handle_timer(TIMES.grace_s)  # nobody better known: it stands
    for r in "bc":
        soc.on_vote(Vote(msg_id=f"{r}:1", sender=r, term=1, to="a"), 0.5)
    soc.handle_timer(TIMES.grace_s + TIMES.window_s)  # its own vote, after the window
    assert soc.role is Role.LEADER
    (beat,) = beats(port)
    clear(port)
    return soc, port, beat


def beats(port: Outbox) -> list[str]:
    """The heartbeats broadcast (not the copies for clients on the status key)."""
    return [s.msg.msg_id for s in sends(port, "elected") if s.channel == "bcast"]


def ack(robot: str, beat: str, term: int = 1, n=iter(range(10**6))) -> Ack:
    return Ack(msg_id=f"{robot}:{next(n)}", sender=robot, term=term, to="a", beat=beat)


def test_a_new_leader_holds_no_lease_until_a_majority_acknowledged_its_first_heartbeat():
    soc, port, beat = leader_of()
    elected_at = TIMES.grace_s + TIMES.window_s
    assert not soc.has_quorum(elected_at)
    assert not soc.on_ack(ack("b", beat), 0.61)  # two of five: no majority yet
    assert soc.on_ack(ack("c", beat), 0.62)  # three: it holds, from when the beat left
    assert soc.lease_until() == elected_at + TIMES.lease_s
    assert records(port, "lease_held") == [{"acked": 2, "majority": 3}]


def test_the_lease_ends_lease_s_after_the_last_beat_a_majority_acknowledged_and_the_end_is_recorded():
    soc, port, beat = leader_of()
    for r in "bc":
        soc.on_ack(ack(r, beat), 0.61)
    soc.handle_timer(1.6)  # the next heartbeat: only b acknowledges it (c and the rest are cut off)
    (beat2,) = beats(port)
    soc.on_ack(ack("b", beat2), 1.61)
    # the newest beat a majority acknowledged is still the first
    assert soc.lease_until() == TIMES.grace_s + TIMES.window_s + TIMES.lease_s
    assert soc.next_timer() == soc.lease_until()  # (its end is recorded as it ends)
    soc.handle_timer(soc.lease_until())
    assert not soc.has_quorum(soc.lease_until()) and records(port, "lease_lost")
    assert soc.on_ack(ack("d", beat2), 2.7)  # a late ack of a recent beat gives it back
    assert soc.lease_until() == 1.6 + TIMES.lease_s


def test_acks_that_do_not_count():
    soc, port, beat = leader_of()
    soc.on_ack(ack("b", "a:999"), 0.61)  # no beat of ours
    soc.on_ack(ack("c", beat, term=2), 0.61)  # another term
    soc.on_ack(ack("mallory", beat), 0.61)  # no token
    soc.on_ack(Ack(msg_id="d:1", sender="d", term=1, to="e", beat=beat), 0.61)  # to another robot
    assert soc.acked == {} and not soc.has_quorum(0.62)
    assert port.stats["dropped.stale"] == 2 and port.stats["refused.not_member"] == 1
    assert port.stats["refused.not_addressed"] == 1


def test_a_robot_whose_token_goes_stops_counting_and_newcomers_are_members_without_a_vote():
    soc, port, beat = leader_of()
    assert soc.roster is not None and soc.roster.voters == set("abcde")  # the first leader's roster
    for r in "bc":
        soc.on_ack(ack(r, beat), 0.61)
    soc.member_down("c", 0.7)  # its ack no longer counts: b and the leader are two of five voters
    assert not soc.has_quorum(0.7) and "c" not in soc.acked
    soc.on_ack(ack("d", beat), 0.71)
    assert soc.has_quorum(0.71)
    soc.member_up("f", 0.8)
    soc.member_up("g", 0.8)  # members without a vote: the majority is still three of the five voters
    assert soc.has_quorum(0.8) and soc.majority() == 3
    soc.on_ack(ack("f", beat), 0.81)
    soc.member_down("d", 0.82)  # f's ack is no voter's: two of five
    assert not soc.has_quorum(0.82)


def test_alone_the_leader_always_holds_it_and_a_stop_ends_it_until_fresh_acks():
    port = Outbox("a")
    soc = Society(port, make_profile("a"), TIMES)
    soc.start(0.0)
    soc.handle_timer(TIMES.grace_s)
    soc.handle_timer(TIMES.grace_s + TIMES.window_s)
    assert soc.role is Role.LEADER and soc.lease_until() == math.inf
    soc, port, beat = leader_of()
    for r in "bc":
        soc.on_ack(ack(r, beat), 0.61)
    soc.hello_again(0.9)  # resumed after a stop its clock left out: what was acknowledged before is no lease
    assert not soc.has_quorum(0.9) and records(port, "lease_lost")
    (again,) = beats(port)  # a heartbeat at once: its acks decide
    for r in "bc":
        soc.on_ack(ack(r, again), 0.91)
    assert soc.lease_until() == 0.9 + TIMES.lease_s
