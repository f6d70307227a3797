"""The manager role alone: the state table, and scripted exchanges with hand-made replies."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.core.manager import SUCCESSION_TERMS, Goal, GoalState, Manager, ProtocolError
from robot_agent.core.teams import MAX_TRIES
from robot_agent.core.outbox import Outbox
from schemas import Bid, Confirm, Decline, Done, Failure, GoalRecord, Handover, Norms, Propose, Refuse, Task, Withdraw

from .helpers import clear, records, sends, sent

NORMS = Norms(cfp_timeout_s=0.5, award_timeout_s=0.5, max_rounds=3, supervise_s=2.0)


def visit(i: int, **kw) -> Task:
    return Task(id=f"t{i}", kind="visit", params={"x": float(i), "y": 0.0}, **kw)


def manager(members=("m", "a", "b", "c"), norms=NORMS, term=1) -> tuple[Manager, Outbox]:
    port = Outbox("m")
    m = Manager(port, "society", term, norms)
    m.members = set(members)
    return m, port


def left(m: Manager, port: Outbox, now: float) -> None:
    """The driver sent what the manager asked for and, since an unarmed deadline makes the next timer
    due at once, called it straight back with a fresh ``now``: deadlines run from here."""
    assert m.unarmed
    clear(port)
    m.handle_timer(now)
    assert not m.unarmed


def head(sender: str, term: int = 1, n=itertools.count()) -> dict:
    return dict(msg_id=f"{sender}:{next(n)}", sender=sender, term=term, team="society", to="m")


def propose(sender: str, auction: str, prices: dict[str, float], term: int = 1) -> Propose:
    return Propose(**head(sender, term), auction_id=auction, bids=tuple(Bid(task_id=t, price=p) for t, p in prices.items()))


def refuse(sender: str, auction: str, reason: str = "busy") -> Refuse:
    return Refuse(**head(sender), auction_id=auction, reason=reason)


def area_held_by_a() -> tuple[Manager, Outbox, Task, str]:
    """A sweep ``area`` called for, won by ``a`` (``b`` bid more) and confirmed: the manager, its port, the
    task and the call's auction id."""
    m, port = manager(members=("m", "a", "b"))
    area = Task(id="area", kind="sweep", params={})
    m.add_goal(area, 0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("a", aid, {"area": 5.0}), 0.1)
    m.on_message(propose("b", aid, {"area": 6.0}), 0.1)
    m.on_message(refuse("m", aid), 0.1)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="area"), 0.2)
    return m, port, area, aid


# --- the state table --------------------------------------------------------------

ALL = list(GoalState)
P, AN, AW, C, D, F = (GoalState.PENDING, GoalState.ANNOUNCED, GoalState.AWARDED, GoalState.CONFIRMED,
                      GoalState.DONE, GoalState.FAILED)
#: The legal moves of a goal, written out from the protocol (docs/protocol.md), not read from the code's table:
LEGAL = {
    (P, AN), (P, C), (P, F),  # called; adopted from its finder; deadline passed
    (AN, AW), (AN, P), (AN, F),  # won; nobody took it; failed
    (AW, C), (AW, AW), (AW, P), (AW, F),  # confirmed; next best bid; declined; failed
    (C, D), (C, P), (C, F),  # done; holder lost or withdrew; failed
}


@pytest.mark.parametrize("old,new", [(a, b) for a in ALL for b in ALL])
def test_every_transition_follows_the_protocol(old, new):
    m, _ = manager()
    goal = Goal(task=visit(1), accepted_at=0.0, deadline_at=None, state=old)
    if (old, new) in LEGAL:
        m._move(goal, new, 0.0)
        assert goal.state is new
    else:
        with pytest.raises(ProtocolError):
            m._move(goal, new, 0.0)
        assert goal.state is old  # an illegal event leaves the state unchanged


def test_final_states_have_no_way_out():
    for final in (D, F):
        for new in ALL:
            with pytest.raises(ProtocolError):
                Manager(Outbox("m"), "society", 1, NORMS)._move(
                    Goal(task=visit(1), accepted_at=0.0, deadline_at=None, state=final), new, 0.0)


# --- scripted exchanges -----------------------------------------------------------


def test_call_goes_to_free_members_and_closes_when_all_answered():
    m, port = manager()
    m.add_goal(visit(1), 0.0)
    (cfp,) = sent(port, "cfp")
    assert set(cfp.bidders) == {"m", "a", "b", "c"} and cfp.term == 1
    aid = cfp.auction_id
    clear(port)
    for r, p in [("m", 5.0), ("a", 3.0), ("b", 4.0)]:
        m.on_message(propose(r, aid, {"t1": p}), 0.1)
    assert m.auction is not None and not sent(port, "award")  # c has not answered yet
    m.on_message(refuse("c", aid), 0.2)
    (award,) = sends(port, "award")
    assert award.to == "a" and award.msg.price == 3.0  # least reward wins
    assert m.goals["t1"].state is GoalState.AWARDED
    (reject,) = sent(port, "reject")
    assert reject.awarded == ("a",)


def test_call_closes_at_its_deadline_without_the_missing_bidder():
    m, port = manager()
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    left(m, port, 0.0)
    m.on_message(propose("b", aid, {"t1": 9.0}), 0.1)
    assert m.next_timer() == pytest.approx(0.5)
    m.handle_timer(0.5)
    assert sends(port, "award")[0].to == "b"
    assert records(port, "auction_closed")[0]["missing"] == 3


def test_decline_goes_to_the_next_best_bid():
    m, port = manager()
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    for r, p in [("m", 5.0), ("a", 3.0), ("b", 4.0), ("c", 6.0)]:
        m.on_message(propose(r, aid, {"t1": p}), 0.1)
    clear(port)
    m.on_message(Decline(**head("a"), auction_id=aid, task_id="t1", reason="battery low"), 0.2)
    assert sends(port, "award")[0].to == "b"
    left(m, port, 0.2)
    m.handle_timer(0.2 + NORMS.award_timeout_s)  # b never confirms
    assert m.goals["t1"].holder == "m"
    assert [x.kind for x in port.local] == ["award"]  # the manager's own bid: delivered locally
    m.on_message(Confirm(**head("m"), auction_id=aid, task_id="t1"), 0.9)
    assert m.goals["t1"].state is GoalState.CONFIRMED


def test_committed_elsewhere_asks_again_instead_of_walking_stale_bids():
    m, port = manager()
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    for r, p in [("m", 5.0), ("a", 3.0), ("b", 4.0), ("c", 6.0)]:
        m.on_message(propose(r, aid, {"t1": p}), 0.1)
    clear(port)
    m.on_message(Decline(**head("a"), auction_id=aid, task_id="t1", reason="committed elsewhere"), 0.2)
    assert not sends(port, "award")
    (cfp,) = sent(port, "cfp")
    assert cfp.auction_id != aid and m.goals["t1"].state is GoalState.ANNOUNCED


def test_late_stale_and_duplicate_replies_are_counted_and_ignored():
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("a", aid, {"t1": 1.0}, term=0), 0.1)  # an older term
    assert port.stats["dropped.stale"] == 1
    m.on_message(propose("a", aid, {"t1": 1.0}), 0.1)
    m.on_message(propose("m", aid, {"t1": 2.0}), 0.1)
    m.on_message(propose("a", aid, {"t1": 0.5}), 0.2)  # after the close
    assert port.stats["dropped.late"] == 1
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.3)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.3)  # duplicate: no change
    assert m.goals["t1"].state is GoalState.CONFIRMED and m.goals["t1"].holder == "a"


def test_done_pays_the_holder_its_price():
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("a", aid, {"t1": 1.5}), 0.1)
    m.on_message(refuse("m", aid), 0.1)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.2)
    m.on_message(Done(**head("a"), task_id="t1"), 3.0)
    assert m.goals["t1"].state is GoalState.DONE and m.income == {"a": 1.5}
    assert [s.state for s in sent(port, "status")][-1] == "done"


def test_busy_members_are_not_called_and_a_freed_robot_triggers_the_next_call():
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("a", aid, {"t1": 1.0}), 0.1)
    m.on_message(refuse("m", aid, "cannot"), 0.1)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.2)
    clear(port)
    m.add_goal(visit(2), 0.3)
    (cfp,) = sent(port, "cfp")
    assert cfp.bidders == ("m",)  # a holds t1 and may not bid (bidding norm)


def test_no_taker_raises_the_income_then_fails_with_a_reason():
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1, reward=2.0), 0.0)
    now = 0.0
    for rnd in range(NORMS.max_rounds):
        (cfp,) = sent(port, "cfp")
        assert cfp.items[0].reward == pytest.approx(2.0 * NORMS.reward_raise ** rnd)
        clear(port)
        m.on_message(refuse("a", cfp.auction_id, "lacks skill visit"), now)
        m.on_message(refuse("m", cfp.auction_id, "lacks skill visit"), now)
        now += NORMS.cfp_timeout_s
        m.handle_timer(now)
    goal = m.goals["t1"]
    assert goal.state is GoalState.FAILED and "lacks skill visit" in goal.reason
    assert goal.rounds == NORMS.max_rounds


@pytest.mark.parametrize("reason", ["busy", "unavailable: actuator fault", "unavailable: battery low"])
def test_a_busy_or_broken_robots_refusal_is_no_failed_round(reason: str):
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1, reward=2.0), 0.0)
    for now in (0.0, 0.5, 1.0, 1.5, 2.0):
        for cfp in sent(port, "cfp"):
            m.on_message(refuse("a", cfp.auction_id, reason), now)
            m.on_message(refuse("m", cfp.auction_id, reason), now)
        clear(port)
        m.handle_timer(now + NORMS.cfp_timeout_s)
    goal = m.goals["t1"]
    assert goal.state in (GoalState.PENDING, GoalState.ANNOUNCED) and goal.rounds == 0 and goal.task.reward == 2.0
    assert not records(port, "adjusted")


def test_holder_lost_puts_the_goal_back_up_for_auction():
    m, port = manager(members=("m", "a", "b"))
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    for r, p in [("m", 5.0), ("a", 1.0), ("b", 2.0)]:
        m.on_message(propose(r, aid, {"t1": p}), 0.1)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.2)
    clear(port)
    m.member_down("a", 1.0)
    (cfp,) = sent(port, "cfp")
    assert set(cfp.bidders) == {"m", "b"} and m.goals["t1"].state is GoalState.ANNOUNCED


def test_withdraw_and_failure_reauction():
    m, port = manager(members=("m", "a", "b"))
    m.add_goal(visit(1), 0.0)
    for sender, msg_cls in [("a", Withdraw), ("b", Failure)]:
        aid = sent(port, "cfp")[-1].auction_id
        for r, p in [("m", 9.0), ("a", 1.0), ("b", 2.0)]:
            m.on_message(propose(r, aid, {"t1": p}), 0.1)
        holder = m.goals["t1"].holder
        m.on_message(Confirm(**head(holder), auction_id=aid, task_id="t1"), 0.2)
        clear(port)
        m.on_message(msg_cls(**head(holder), task_id="t1", reason="broke"), 0.3)
        assert m.goals["t1"].state is GoalState.ANNOUNCED
        assert holder in m.goals["t1"].reason


def test_supervision_re_sends_the_award_to_a_silent_holder():
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("a", aid, {"t1": 1.0}), 0.1)
    m.on_message(refuse("m", aid), 0.1)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.2)
    clear(port)
    assert m.next_timer() == pytest.approx(0.2 + NORMS.supervise_s)
    m.handle_timer(0.2 + NORMS.supervise_s)
    (award,) = sends(port, "award")
    assert award.to == "a" and award.msg.auction_id == aid


def test_deadline_fails_the_goal_and_cancels_the_holder():
    m, port = manager(members=("m", "a"))
    m.add_goal(visit(1, deadline_s=5.0), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("a", aid, {"t1": 1.0}), 0.1)
    m.on_message(refuse("m", aid), 0.1)
    m.on_message(Confirm(**head("a"), auction_id=aid, task_id="t1"), 0.2)
    clear(port)
    m.handle_timer(5.0)
    assert m.goals["t1"].state is GoalState.FAILED and m.goals["t1"].reason == "deadline passed"
    assert sends(port, "cancel")[0].to == "a"


def test_add_goal_is_idempotent():
    m, port = manager()
    assert m.add_goal(visit(1), 0.0)
    assert not m.add_goal(visit(1), 1.0)
    assert len(m.goals) == 1 and len(sent(port, "cfp")) == 1


# --- joint selection ----------------------------------------------------------------


def brute_force_min(cost: np.ndarray) -> float:
    """Least total cost over every way of matching robots to goals one to one."""
    robots, items = cost.shape
    if robots >= items:
        return min(sum(cost[p[j], j] for j in range(items)) for p in itertools.permutations(range(robots), items))
    return min(sum(cost[i, p[i]] for i in range(robots)) for p in itertools.permutations(range(items), robots))


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 4), st.integers(1, 4), st.data())
def test_joint_award_equals_the_optimal_assignment(n_robots, n_items, data):
    prices = data.draw(st.lists(st.lists(st.integers(1, 50), min_size=n_items, max_size=n_items),
                                min_size=n_robots, max_size=n_robots))
    robots = [f"r{i}" for i in range(n_robots)]
    m, port = manager(members=robots)
    for j in range(n_items):
        m.add_goal(visit(j), 0.0, announce=False)
    m._maybe_announce(0.0)
    aid = sent(port, "cfp")[0].auction_id
    for i, r in enumerate(robots):
        m.on_message(propose(r, aid, {f"t{j}": float(prices[i][j]) for j in range(n_items)}), 0.1)
    awards = sends(port, "award")
    assert len(awards) == min(n_robots, n_items)
    assert len({a.to for a in awards}) == len(awards)  # each robot wins at most one goal per call
    total = sum(a.msg.price for a in awards)
    assert total == pytest.approx(brute_force_min(np.array(prices, dtype=float)))


def test_an_award_not_confirmed_in_time_is_withdrawn_from_its_robot():
    """Its confirmation may be what was lost: the first awardee must not work on beside the next."""
    m, port = manager()
    m.add_goal(visit(1), 0.0)
    aid = sent(port, "cfp")[0].auction_id
    for r, p in [("m", 5.0), ("a", 3.0), ("b", 4.0), ("c", 6.0)]:
        m.on_message(propose(r, aid, {"t1": p}), 0.1)
    assert sends(port, "award")[0].to == "a"
    left(m, port, 0.1)
    m.handle_timer(0.1 + NORMS.award_timeout_s)
    (cancel,) = sends(port, "cancel")
    assert cancel.to == "a" and cancel.msg.task_id == "t1" and "not confirmed in time" in cancel.msg.reason
    assert sends(port, "award")[0].to == "b"


def test_bidders_raise_a_goals_team_term_so_a_new_team_starts_above_every_earlier_one_but_not_far():
    m, port = manager()
    m.add_goal(visit(1), 0.0, announce=False)
    m.add_goal(visit(2), 0.0, announce=False)
    m.handle_timer(0.0)
    (cfp,) = sent(port, "cfp")
    aid = cfp.auction_id
    m.on_message(Propose(**head("a"), auction_id=aid, bids=(Bid(task_id="t1", price=3.0),),
                         known_terms={"t1": 4, "elsewhere": 9}), 0.1)
    m.on_message(Refuse(**head("b"), auction_id=aid, reason="busy", known_terms={"t2": 10 ** 9}), 0.1)
    assert m.goals["t1"].team_term == 4 and "elsewhere" not in m.goals
    assert m.goals["t2"].team_term == 8  # a hostile bidder's word raises it at most MAX_TERM_AHEAD // 2
    for r in ("m", "c"):
        m.on_message(refuse(r, aid), 0.1)
    (award,) = [s.msg for s in sends(port, "award") if s.msg.task.id == "t1"]
    # above the terms the team of term 4 may still elect its successor in (one per try): never the same term
    assert award.team_term == 4 + 1 + SUCCESSION_TERMS and SUCCESSION_TERMS >= MAX_TRIES


def test_a_confirm_from_the_lost_holders_successor_waits_for_its_hand_over_and_cancels_nothing():
    """A team's successor may say it holds the team's task (it follows the new manager) a moment before its
    hand-over arrives. Before, that confirm was answered with a cancel ("award withdrawn"), which dissolved
    the successor's whole team just before the hand-over was accepted."""
    m, port = manager(members=("m", "s", "x"))
    record = GoalRecord(task=visit(1), state="confirmed", holder="dead", price=3.0, auction_id="a0",
                        team=("dead", "s", "x"), team_term=2)
    m.load((record,), "dead", 0.0)
    clear(port)
    m.on_message(Confirm(**head("s"), auction_id="a0", task_id="t1"), 0.01)
    assert not sent(port, "cancel")
    m.on_message(Handover(**head("s"), task_id="t1", previous="dead", team_term=3), 0.02)
    goal = m.goals["t1"]
    assert goal.holder == "s" and goal.state is GoalState.CONFIRMED and not sent(port, "cancel")
    assert [a.to for a in sent(port, "award")] == ["s"]


def test_a_hand_over_from_an_older_term_of_the_team_than_its_holder_leads_now_is_cancelled():
    """A successor frozen past its lease (it had replaced ``x``, cut off, in team term 2) resumes after the
    society's new leader gave the task back to ``x``, which formed the team anew in term 6: its hand-over
    names ``x`` as predecessor, but ``x`` leads the team now. Before, it was refused without a word, and the
    successor re-sent it every heartbeat and went on with its parts beside ``x``'s team until its grace ran
    out (3.5 s of two holders: transport nemesis with a partition, seed 35). A hand-over from a robot not in
    the team, and not older than its term, is only refused."""
    m, port = manager(members=("m", "x", "s", "y"))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="x", price=3.0, auction_id="a0",
                       team=("x", "y"), team_term=6),), "m", 0.0)
    clear(port)
    m.on_message(Handover(**head("s"), task_id="t1", previous="x", team_term=2), 0.01)
    (cancel,) = sent(port, "cancel")
    assert cancel.to == "s" and cancel.task_id == "t1" and cancel.holder is None and "team term 6" in cancel.reason
    goal = m.goals["t1"]
    assert goal.holder == "x" and goal.state is GoalState.CONFIRMED and port.stats["refused.handover"] == 1
    clear(port)
    m.on_message(Handover(**head("s"), task_id="t1", previous="x", team_term=7), 0.02)
    assert not sent(port, "cancel") and port.stats["refused.handover"] == 2 and m.goals["t1"].holder == "x"


def test_a_suspected_holder_heard_again_leading_its_team_gets_the_goal_back_at_once():
    """The holder of a team's task was suspected (its radio cut), and the goal waits for a successor's
    hand-over. Its own team state comes first: it still leads the team, so it gets the goal back, as on its
    confirm. Before, its state was taken for a successor's, the goal was called for when the wait ended, and
    a new team did the team's done work again (pursuit under a fault every 10 s: the run timed out)."""
    from schemas import TeamState

    m, port = manager(members=("m", "a", "x", "y"))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="a", price=3.0, auction_id="a0",
                       team=("a", "x"), team_term=2),), "m", 0.0)
    m.suspect("a", 1.0)
    goal = m.goals["t1"]
    assert goal.holder is None and goal.lost_holder == "a" and goal.handover_until is not None
    clear(port)
    m.on_team_state(TeamState(msg_id="a:7", sender="a", term=2, team="t1", to="m", version=3, task=visit(1),
                              parent="m", parent_team="society", parent_term=1, auction_id="a0", price=3.0,
                              members=("a", "x"), parent_waits=True), 1.2)
    assert goal.holder == "a" and goal.state is GoalState.CONFIRMED and goal.handover_until is None
    assert [a.to for a in sent(port, "award")] == ["a"] and not sent(port, "cancel")


def test_a_lost_holders_last_confirm_does_not_give_it_the_goal_back_and_its_token_decides():
    """A holder's confirm can arrive after its token went (sent just before it crashed): the goal was given
    back to the dead robot, and waited for supervision before it was called again. Now the token decides:
    coming back, it gets the goal back; else the call goes on."""
    m, port = manager(members=("m", "a", "b"))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="a", price=3.0, auction_id="a0"),), "m", 0.0)
    m.member_down("a", 0.1)
    assert m.goals["t1"].holder is None and m.goals["t1"].lost_holder == "a"
    clear(port)
    m.on_message(Confirm(**head("a"), auction_id="a0", task_id="t1"), 0.11)
    assert m.goals["t1"].holder is None and port.stats["dropped.not_member"] == 1 and not sent(port, "cancel")
    m.member_up("a", 0.2)
    assert m.goals["t1"].holder == "a" and m.goals["t1"].state is GoalState.CONFIRMED


def test_every_lost_holder_of_a_goal_is_told_to_stop_when_it_comes_back():
    """A holder frozen past its lease; the next holder is lost too. The first, back, still holds the goal:
    it is cancelled (the goal is the last lost holder's to get back, or the next award's)."""
    m, port = manager(members=("m", "a", "b", "c"))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="a", price=3.0, auction_id="a0"),), "m", 0.0)
    m.member_down("a", 0.1)
    goal = m.goals["t1"]
    (cfp,) = sent(port, "cfp")
    left(m, port, 0.1)
    m.on_message(propose("b", cfp.auction_id, {"t1": 4.0}), 0.15)
    m.handle_timer(1.0)  # past the call's deadline
    assert goal.holder == "b"
    m.on_message(Confirm(**head("b"), auction_id=cfp.auction_id, task_id="t1"), 1.05)
    assert goal.state is GoalState.CONFIRMED
    m.member_down("b", 1.1)
    clear(port)
    m.member_up("a", 1.2)
    (cancel,) = sent(port, "cancel")
    assert cancel.to == "a" and cancel.task_id == "t1"
    assert goal.holder is None and goal.lost_holder == "b"


def test_a_hand_over_wait_that_ends_during_a_call_leaves_no_timer_due_for_ever():
    """A goal whose lost holder's team may hand it over waits HANDOVER_S; when that ended while another
    goal's call was open, its past time stayed in ``next_timer``: a timer due at once, for ever (a real
    process at 100 % CPU until the call closed; SimNet's timer storm, sweep nemesis with a partition)."""
    m, port = manager(members=("m", "a", "b", "c"), norms=Norms(cfp_timeout_s=5.0, award_timeout_s=0.5,
                                                                max_rounds=3, supervise_s=20.0))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="a", price=3.0, auction_id="a0",
                       team=("a", "b", "c"), team_term=1),), "m", 0.0)
    m.add_goal(visit(2), 0.0)
    left(m, port, 0.0)
    assert m.auction is not None and m.auction.deadline == 5.0  # t2's call, open for 5 s
    m.member_down("a", 0.1)
    assert m.goals["t1"].handover_until is not None
    m.handle_timer(1.5)  # past the hand-over wait, the call still open
    assert m.auction is not None and m.next_timer() > 1.5


def test_parts_a_holders_team_did_go_out_with_the_goals_next_award_and_in_its_record() -> None:
    """A team formed anew for a task must not do again what an earlier team for it did, nor lead a part in a
    term an earlier team for the part led in: the holder's team state says which parts are done and how far
    their teams' terms went (at any depth), the manager keeps both with the goal, sends them with the goal's
    next award, and its book carries them. A part named that is not below the goal is refused."""
    from schemas import TeamState

    m, port, area, aid = area_held_by_a()
    assert m.goals["area"].state is C
    part = lambda i, state, done=(), term=0, terms=None: GoalRecord(
        task=Task(id=f"area.{i}", kind="sweep", parent="area", level=1), state=state, holder="b", done_parts=done,
        team_term=term, part_terms=terms or {})
    state = TeamState(msg_id="a:9", sender="a", term=1, team="area", to="m", version=3, task=area, parent="m",
                      parent_team="society", parent_term=1, auction_id=m.goals["area"].auction_id, price=5.0,
                      goals=(part(1, "done"), part(2, "confirmed", ("area.2.3",), 3, {"area.2.1": 2}),
                             part(3, "confirmed")),
                      members=("a", "b"))
    clear(port)
    m.on_team_state(state, 0.5)
    assert m.goals["area"].done_parts == {"area.1", "area.2.3"}
    assert m.goals["area"].part_terms == {"area.2": 3, "area.2.1": 2}  # how far the teams for its parts went
    assert port.stats["refused.not_a_part"] == 0
    (record,) = [r for r in m.records() if r.task.id == "area"]
    assert record.done_parts == ("area.1", "area.2.3") and record.part_terms == {"area.2": 3, "area.2.1": 2}
    forged = state.model_copy(update={"msg_id": "a:10", "goals": (part(3, "confirmed", ("other.1",)),)})
    m.on_team_state(forged, 0.6)
    assert port.stats["refused.not_a_part"] == 1 and m.goals["area"].done_parts == {"area.1", "area.2.3"}
    m.goals["area"].team = frozenset()  # nobody left who could hand it over: it is auctioned again
    clear(port)
    m.member_down("a", 1.0)
    m.handle_timer(1.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("b", aid, {"area": 6.0}), 1.1)
    m.on_message(refuse("m", aid), 1.1)
    (award,) = sent(port, "award")
    assert award.to == "b" and award.done_parts == ("area.1", "area.2.3")
    assert award.part_terms == {"area.2": 3, "area.2.1": 2}


@pytest.mark.parametrize("successor,live", [("b", True), ("c", True), ("z", False)])
def test_a_holder_replaced_as_its_teams_leader_passes_the_goal_to_its_successor(successor: str, live: bool):
    """The goal was given back to its old holder (confirmed, its call long closed), which had meanwhile been
    replaced as its team's leader: its decline names the successor. A live member gets the goal on the
    holder's word, as on a hand-over (its award is the receipt), also one the team we know does not name
    (elected by an older state of the team, across a partition: simulated sweep with a partition, seed 57);
    a robot we do not see does not, and the goal is called for again (before, a decline of a confirmed goal
    walked the old call's bids: `ProtocolError` confirmed -> awarded, seed 23)."""
    from schemas import Decline

    m, port = manager(members=("m", "a", "b", "c"))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="a", price=3.0, auction_id="a0",
                       team=("a", "b")),), "x", 0.0)
    goal = m.goals["t1"]
    assert goal.state is GoalState.CONFIRMED and goal.holder == "a"
    goal.offers = [(2.0, "a"), (2.5, "c")]  # the bids of a call it once had
    clear(port)
    m.on_message(Decline(**head("a"), auction_id="a0", task_id="t1", reason="superseded: it leads its team",
                         successor=successor), 1.0)
    if live:
        assert goal.holder == successor and goal.state is GoalState.CONFIRMED
        (award,) = sent(port, "award")
        assert award.to == successor and award.auction_id == "a0" and award.price == 3.0
    else:
        assert goal.holder is None and goal.state is GoalState.ANNOUNCED and not sent(port, "award")
        assert sent(port, "cfp")


def test_a_forged_huge_team_term_in_a_holders_state_does_not_stop_its_goal_being_awarded_again():
    """A holder's team state can name any term for its team and its parts; the goal's next award starts
    above what it heard (``fresh_team_term``). Past the award's bound, the award could not be built and the
    goal was never given out again (a `ValidationError` on every try); the award's term now stops there."""
    from schemas import TeamState
    from schemas.messages import MAX_TEAM_TERM

    m, port, area, aid = area_held_by_a()
    part = GoalRecord(task=Task(id="area.1", kind="sweep"), state="confirmed", holder="b", team_term=10**12,
                      part_terms={"area.1.1": 10**12})
    m.on_team_state(TeamState(msg_id="a:9", sender="a", term=10**12, team="area", to="m", version=3, task=area,
                              parent="m", parent_team="society", parent_term=1, auction_id=aid, price=5.0,
                              goals=(part,), members=("a",)), 0.5)
    clear(port)
    m.member_down("a", 1.0)
    m.handle_timer(1.0)
    aid = sent(port, "cfp")[0].auction_id
    m.on_message(propose("b", aid, {"area": 6.0}), 1.1)
    m.on_message(refuse("m", aid), 1.1)
    (award,) = sent(port, "award")
    assert award.to == "b" and award.team_term == MAX_TEAM_TERM and award.part_terms["area.1"] == 10**12


def test_a_hand_over_from_a_successor_of_another_leader_than_the_holder_is_cancelled():
    """A new society leader's book, from a minority, names the old instance of a team (held by ``x``); the
    majority's instance was led by ``z`` and, ``z`` frozen, by its successor ``s``. ``s``'s hand-over names
    ``z``, a leader this book never had: another instance of the team, which must not go on beside ``x``'s.
    Before, it was refused without a word and ``s``'s team worked on beside ``x``'s (transport with a
    partition, seed 449 of 1000: 7 s of two holders of a crate's part)."""
    m, port = manager(members=("m", "x", "s", "y", "z"))
    m.load((GoalRecord(task=visit(1), state="confirmed", holder="x", price=3.0, auction_id="a0",
                       team=("x", "y"), team_term=1),), "m", 0.0)
    clear(port)
    m.on_message(Handover(**head("s"), task_id="t1", previous="z", team_term=7), 0.01)
    (cancel,) = sent(port, "cancel")
    assert cancel.to == "s" and cancel.task_id == "t1" and "held by x" in cancel.reason
    assert m.goals["t1"].holder == "x" and m.goals["t1"].state is GoalState.CONFIRMED


def test_a_hand_over_naming_the_robot_just_awarded_the_goal_does_not_take_it_back():
    """``x`` (restarted, its old life's team replaced by ``s``) just won the goal's call: awarded, not yet
    confirmed. ``s``'s hand-over names ``x`` as the leader it replaced, but that was another life's team:
    the goal stays with the award. Before, it was handed over to ``s`` and ``x`` cancelled a moment after
    both formed the team in the same term (sweep, generated nemesis seed 4)."""
    m, port = manager(members=("m", "x", "s"))
    m.add_goal(visit(1), 0.0)
    m.handle_timer(0.0)
    aid = sent(port, "cfp")[0].auction_id
    m.goals["t1"].team = frozenset({"x", "s"})  # (as the old life's team state said)
    m.on_message(propose("x", aid, {"t1": 3.0}), 0.1)
    for r in ("m", "s"):
        m.on_message(refuse(r, aid), 0.1)
    assert m.goals["t1"].state is GoalState.AWARDED and m.goals["t1"].holder == "x"
    clear(port)
    m.on_message(Handover(**head("s"), task_id="t1", previous="x", team_term=3), 0.11)
    assert [c.to for c in sent(port, "cancel")] == ["s"] and not [a for a in sent(port, "award") if a.to == "s"]
    assert m.goals["t1"].holder == "x" and m.goals["t1"].state is GoalState.AWARDED
