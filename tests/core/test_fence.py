"""Authority fenced down the chain (robot_agent/core/fence.py, and the society's newest leadership): a
successor gives work anew only under its parent's authority, a call of a newer team term supersedes what we
hold of the older one, and no robot follows a leader older than a leadership it heard of."""

from __future__ import annotations

from robot_agent.core import fence
from robot_agent.core.contractor import Held
from robot_agent.core.manager import HANDOVER_S
from robot_agent.core.roster import Quorum
from robot_agent.core.society import ElectionTimes, Role, Society
from robot_agent.core.outbox import Outbox
from robot_agent.simnet import make_profile
from schemas import Elected, Hello, Task

TASK = Task(id="area.1.3", kind="visit", params={"x": 1.0, "y": 1.0}, level=2)


def held(**kw) -> Held:
    return Held(TASK, "r04", "area.1", 2, "r04:39", 1.0, **kw)


def test_a_successor_gives_work_anew_only_until_the_parent_may_have_given_the_task_to_another():
    h = held(leading=True, awaiting_parent=True)
    assert fence.may_give(h, 10.0, 10.0) and fence.may_give(h, 10.0, 10.0 + HANDOVER_S - 1e-3)
    assert not fence.may_give(h, 10.0, 10.0 + HANDOVER_S)
    h.awaiting_parent = False  # the parent's award came back: its authority
    assert fence.may_give(h, 10.0, 100.0)


def test_a_leader_formed_on_an_award_gives_work_unless_it_suspects_its_parent():
    h = held(leading=True)
    assert fence.may_give(h, None, 1e6)
    h.parent_silent = True
    assert not fence.may_give(h, None, 0.0)


def test_a_call_of_a_newer_term_of_our_team_supersedes_what_we_hold_whoever_calls():
    h = held()
    assert fence.supersedes(h, "area.1", 7) and fence.supersedes(h, "area.1", 7, parent=True)
    assert not fence.supersedes(h, "area.1", 2) and not fence.supersedes(h, "area.2", 7)
    h.orphaned_at = 5.0  # its manager was lost: a call of the team in any term is its successor's
    assert fence.supersedes(h, "area.1", 2)


def test_the_call_of_the_parent_our_hand_over_goes_to_supersedes_nothing():
    h = held(leading=True, awaiting_parent=True, orphaned_at=5.0)
    assert not fence.supersedes(h, "area.1", 3, parent=True) and fence.supersedes(h, "area.1", 4)


def soc_of(me: str) -> tuple[Society, Outbox]:
    port = Outbox(me)
    soc = Society(port, make_profile(me), ElectionTimes(), Quorum(voters=("a", "b", "c")))
    for r in "abcd":
        if r != me:
            soc.member_up(r, 0.0)
            soc.profiles[r] = make_profile(r)
    soc.start(0.0)
    return soc, port


def test_a_robot_started_again_never_follows_a_leader_older_than_one_a_member_named():
    """A restarted robot knows no leader: a member's hello says term 3 was led, so the resumed leader of term
    1 it hears next is deposed (before, it followed it: its society term went back from 3 to 1)."""
    soc, port = soc_of("d")
    soc.on_hello(Hello(msg_id="b:h", sender="b", term=5, to="d", profile=make_profile("b"), leader_term=3), 0.1)
    soc.on_elected(Elected(msg_id="a:e", sender="a", term=1, score=0.5), 0.2)
    assert soc.leader is None and port.stats["dropped.stale"] >= 1
    soc.on_elected(Elected(msg_id="c:e", sender="c", term=3, score=0.5), 0.3)
    soc.handle_timer(ElectionTimes().grace_s)
    assert soc.leader == "c" and soc.leader_term == 3 and soc.role is Role.FOLLOWER


def test_a_hello_names_no_leadership_newer_than_its_own_term():
    soc, _ = soc_of("d")
    soc.on_hello(Hello(msg_id="b:h", sender="b", term=2, to="d", profile=make_profile("b"), leader_term=9), 0.1)
    assert soc.top_leader_term == 2


def test_a_robot_just_started_follows_the_newest_leadership_it_heard_in_its_grace():
    """The first ``elected`` a started robot hears may be a resumed leader's of an old term: it follows none
    before its grace ends, then the newest heard (before, it followed the first, and its terms went back)."""
    soc, port = soc_of("d")
    soc.on_elected(Elected(msg_id="a:e", sender="a", term=1, score=0.5), 0.1)
    assert soc.leader is None and port.stats["dropped.early"] == 1
    soc.on_elected(Elected(msg_id="c:e", sender="c", term=2, score=0.5), 0.2)
    assert soc.next_timer() <= ElectionTimes().grace_s
    soc.handle_timer(ElectionTimes().grace_s)
    assert soc.leader == "c" and soc.leader_term == 2
    soc2, _ = soc_of("d")
    soc2.on_elected(Elected(msg_id="a:e", sender="a", term=1, score=0.5), 0.1)
    soc2.handle_timer(ElectionTimes().grace_s)
    assert soc2.leader == "a" and soc2.leader_term == 1  # the only one heard: followed at the grace's end
