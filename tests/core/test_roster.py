"""The society's roster: who votes, who stands, how it changes, and what a partition can no longer do."""

from __future__ import annotations

import pytest

from robot_agent.core.outbox import Outbox
from robot_agent.core.roster import Quorum, Roster, plan_change
from robot_agent.core.society import ElectionTimes, Role, Society
from robot_agent.simnet import SimNet, make_profile
from schemas import Ack, Candidacy, Vote

from .helpers import clear, records, sends, sent

TIMES = ElectionTimes()


def soc_of(me: str, voters: str = "abc", members: str = "abcde") -> tuple[Society, Outbox]:
    port = Outbox(me)
    soc = Society(port, make_profile(me), TIMES, Quorum(voters=tuple(voters)))
    for r in members:
        if r != me:
            soc.member_up(r, 0.0)
            soc.profiles[r] = make_profile(r)
    soc.start(0.0)
    return soc, port


def candidacy(sender: str, term: int = 1, state=(0, 0, 0, 0)) -> Candidacy:
    return Candidacy(msg_id=f"{sender}:c{term}", sender=sender, term=term, score=0.5, state=state)  # (as b's)


def test_a_voter_that_sees_nobody_cannot_elect_itself():
    """Its token view says the others are gone (a partition): a majority of what it sees is itself alone,
    but a majority of the roster is two."""
    soc, port = soc_of("a", members="abc")
    soc.member_down("b", 0.1)
    soc.member_down("c", 0.1)
    for t in (0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 2.0, 3.0):
        soc.handle_timer(t)
    assert sent(port, "candidacy") and soc.role is not Role.LEADER


def test_a_majority_of_the_roster_elects_even_with_most_of_the_society_gone():
    soc, port = soc_of("a", voters="abc", members="abcdefg")
    for r in "cdefg":
        soc.member_down(r, 0.1)
    soc.handle_timer(0.4)  # it stands
    soc.on_vote(Vote(msg_id="b:1", sender="b", term=1, to="a"), 0.5)
    soc.handle_timer(0.8)  # its own vote (a started robot votes a window and a patience after its start)
    assert soc.role is Role.LEADER and soc.leader_term == 1


def test_a_member_without_a_vote_neither_stands_nor_votes():
    soc, port = soc_of("d")
    for t in (0.4, 0.6, 0.8, 1.0, 1.5, 2.5):
        soc.handle_timer(t)
    soc.on_candidacy(candidacy("a"), 1.0)
    soc.handle_timer(2.0)
    assert not sent(port, "candidacy") and not sent(port, "vote")
    assert soc.role is Role.FOLLOWER and soc.term == 1  # it follows the terms, whoever wins


def test_a_candidacy_from_a_member_without_a_vote_gets_none():
    soc, port = soc_of("b")
    soc.on_candidacy(candidacy("d"), 1.0)
    soc.handle_timer(1.3)
    assert not sent(port, "vote") and port.stats["dropped.not_voter"] == 1


def test_no_vote_for_a_candidate_whose_replicated_state_is_older():
    soc, port = soc_of("b")
    soc.book_key = lambda: (1, 7)  # it holds book version 7 of term 1
    soc.on_candidacy(candidacy("a", 2, state=(0, 0, 1, 6)), 1.0)
    soc.handle_timer(1.3)
    assert not [v for v in sent(port, "vote") if v.to == "a"] and port.stats["dropped.not_up_to_date"] == 1
    assert sent(port, "candidacy")  # it stands itself in that term: it could win it
    soc2, port2 = soc_of("c")
    soc2.book_key = lambda: (1, 7)
    soc2.on_candidacy(candidacy("a", 2, state=(0, 0, 1, 7)), 1.0)
    soc2.handle_timer(1.3)
    assert [v for v in sent(port2, "vote") if v.to == "a"]


def test_a_restarted_voter_waits_out_any_election_it_may_have_voted_in():
    soc, port = soc_of("b")
    soc.on_candidacy(candidacy("a"), 0.05)
    soc.handle_timer(0.25)  # the voting window is over, but the robot started 0.25 s ago
    assert not sent(port, "vote")
    soc.handle_timer(TIMES.window_s + TIMES.patience_s)
    assert [v.to for v in sent(port, "vote")] == ["a"]


def leader_a(voters: str = "abc", members: str = "abcd") -> tuple[Society, Outbox, str]:
    soc, port = soc_of("a", voters, members)
    soc.handle_timer(0.4)
    soc.on_vote(Vote(msg_id="b:1", sender="b", term=1, to="a"), 0.5)
    soc.handle_timer(0.8)
    assert soc.role is Role.LEADER
    beat = heartbeats(port)[-1]
    clear(port)
    return soc, port, beat.msg_id


def heartbeats(port: Outbox) -> list:
    return [e.msg for e in sends(port, "elected") if e.channel == "bcast"]


def ack(r: str, beat: str, key=(0, 0), n=iter(range(10**6))) -> Ack:
    return Ack(msg_id=f"{r}:a{next(n)}", sender=r, term=1, to="a", beat=beat, roster=key)


def test_a_change_is_committed_by_a_majority_of_the_old_and_of_the_new_roster():
    soc, port, beat = leader_a(members="abcdf")  # (two members without a vote: the roster grows to five)
    soc.on_ack(ack("b", beat), 0.81)  # the lease: a and b of a, b, c
    assert soc.has_quorum(0.81)
    soc.handle_timer(soc.timer)  # a heartbeat: d, a member without a vote, is added
    (change,) = records(port, "roster_change")
    assert change["op"] == "add" and change["robot"] == "d" and soc.roster.voters == set("abcd")
    beat2 = heartbeats(port)[-1]
    assert beat2.voters == ("a", "b", "c", "d") and beat2.committed == (0, 0)
    clear(port)
    new = soc.roster.key
    soc.on_ack(ack("d", beat2.msg_id, new), 1.9)  # a and d: a majority of neither a, b, c nor a, b, c, d
    assert soc.committed == (0, 0)
    soc.on_ack(ack("b", beat2.msg_id, new), 1.91)  # a, b, d: three of four, two of three
    assert soc.committed == new and records(port, "roster_committed")
    (change,) = records(port, "roster_change")  # the next at once: f, the fifth
    assert change["robot"] == "f" and len(soc.roster.voters) == 5


def test_the_roster_grows_two_at_a_time_from_an_odd_size():
    """With one member without a vote, a roster of three stays three: four would tolerate no more lost
    voters, and a society scaled down by two again would hold two of its four."""
    soc, port, beat = leader_a(members="abcd")
    soc.on_ack(ack("b", beat), 0.81)
    soc.handle_timer(soc.timer)
    assert soc.has_quorum(soc.timer - TIMES.heartbeat_s) and not records(port, "roster_change")


def test_the_roster_never_grows_beyond_its_bound_and_a_gone_voter_is_replaced():
    r = Roster(frozenset("abc"))
    q = Quorum(voters=tuple("abc"), max_voters=3, replace_after_s=10.0)
    members = set("abde")  # c's token is gone
    rank = lambda x: (0, x)  # noqa: E731
    ok = lambda x: True  # noqa: E731
    assert plan_change(r, "a", members, ok, {"c": 0.0}, 5.0, q, rank) is None  # gone 5 s: it keeps its seat
    assert plan_change(r, "a", members, ok, {"c": 0.0}, 10.0, q, rank) == ("remove", "c")
    r2 = r.with_change(("remove", "c"), 2)
    assert r2.key == (2, 1) and plan_change(r2, "a", members, ok, {}, 10.0, q, rank)[0] == "add"
    assert plan_change(r, "a", set("abc"), ok, {}, 10.0, q, rank) is None  # nobody to take a seat


@pytest.mark.parametrize("kw, field", [(dict(voters=tuple("abcdef")), "voters"), (dict(max_voters=0), "max_voters"),
                                       (dict(voters=("a", "a")), "voters")])
def test_a_bad_quorum_names_its_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}: "):
        Quorum(**kw)


def test_a_minority_side_never_elects_and_the_majority_goes_on():
    net = SimNet(seed=3)
    ids = [f"r{i:02d}" for i in range(1, 8)]
    for i, r in enumerate(ids):
        net.add_robot(r, (1.5 * i, 0.0))
    assert net.run_until(lambda: len(net.leaders()) == 1, 5.0)
    (old,) = net.leaders()
    minority = {old, *[r for r in net.roster if r != old][:1], "r07"}  # the leader and one more voter
    net.partition(set(ids) - minority, minority)
    net.run_for(10.0)
    majority_leaders = {e.data["leader"] for e in net.log if e.name == "elected" and e.term > 1}
    assert majority_leaders and not majority_leaders & minority
    assert not net.robots[old].core.society.has_quorum(net.now)  # it keeps its side, and gives no work
    net.heal()
    net.run_for(5.0)
    assert len(net.leaders()) == 1 and net.leaders()[0] not in minority
    assert net.leader_overlaps() == []


def test_robots_whose_routers_meet_late_never_elect_two_leaders():
    """Two hosts, each starting its share of the society's first roster apart: only the side with a majority
    of the roster elects; when the routers meet, everyone follows that leader."""
    net = SimNet(seed=4)
    ids = [f"r{i:02d}" for i in range(1, 7)]
    for i, r in enumerate(ids):
        net.add_robot(r, (1.5 * i, 0.0))
    a, b = {"r01", "r02", "r06"}, {"r03", "r04", "r05"}  # the roster is r01..r05: b holds three of it
    net.partition(a, b)
    net.run_for(4.0)
    assert net.leaders() and set(net.leaders()) <= b
    net.heal()
    net.run_for(4.0)
    (leader,) = net.leaders()
    assert all(r.core.society.leader == leader for r in net.robots.values())
    assert net.leader_overlaps() == []


def test_the_launcher_passes_the_scenarios_first_ids_and_a_bad_roster_is_a_one_line_error(monkeypatch, capsys):
    from pathlib import Path

    import robot_agent.__main__ as robot_main
    from hwrom.cli.run import RunOptions, robot_args
    from schemas.scenario import Scenario

    args = robot_args("r07", Scenario(robots=8, voters=3), "tcp/127.0.0.1:1", Path("/tmp"), RunOptions())
    assert args[args.index("--voters") + 1] == "r01,r02,r03" and args[args.index("--max-voters") + 1] == "3"
    got = []
    monkeypatch.setattr(robot_main, "run_robot", lambda profile, net, keys, norms, opts, **kw: got.append(opts) or 0)
    assert robot_main.main(["--id", "r07", *args[args.index("--voters"):args.index("--voters") + 4]]) == 0
    assert got[0].quorum == Quorum(voters=("r01", "r02", "r03"), max_voters=3)
    assert robot_main.main(["--id", "r01", "--voters", "r01,r02,r03", "--max-voters", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: robot r01: --voters: 3 ids, more than max_voters (2)"]


def test_a_candidate_with_older_state_votes_for_an_up_to_date_one_not_for_itself():
    """a ranks first but holds an older book than c: no voter up to date votes for a, so a voting for
    itself left c without a majority in every term (four voters standing at once, no leader for ever)."""
    soc, port = soc_of("a", voters="abcde")
    soc.book_key = lambda: (2, 1)
    soc.handle_timer(0.4)  # it stands in term 1
    soc.on_candidacy(candidacy("c", 1, state=(0, 0, 2, 5)), 0.45)
    soc.handle_timer(TIMES.window_s + TIMES.patience_s)
    assert [v.to for v in sent(port, "vote")] == ["c"]


def test_a_voter_votes_for_the_candidate_with_the_newest_state_before_the_best_ranked():
    """e (a restarted voter, no book) hears b and d stand: d holds the newer book. Voting by rank alone gave
    b its vote, b voted for d, and d had two of the three live voters' votes in every term."""
    soc, port = soc_of("e", voters="abcde")
    soc.on_candidacy(candidacy("b", 1, state=(0, 0, 3, 18)), 0.7)
    soc.on_candidacy(candidacy("d", 1, state=(0, 0, 3, 19)), 0.7)
    soc.handle_timer(0.7 + TIMES.window_s)
    assert [v.to for v in sent(port, "vote")] == ["d"]
