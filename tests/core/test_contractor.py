"""The contractor role alone: bid or refuse, confirm or decline, report, withdraw."""

from __future__ import annotations

import itertools

import pytest

from robot_agent.core.contractor import ORPHAN_GRACE_S, Contractor
from robot_agent.core.outbox import Outbox
from robot_agent.simnet import make_profile
from schemas import Award, CallForProposals, Cancel, Norms, Reject, Task

from .helpers import clear, executes, records, sends

_n = itertools.count()


def task(i: int, kind: str = "visit", **params) -> Task:
    return Task(id=f"t{i}", kind=kind, params=params or {"x": 3.0, "y": 4.0})


def cfp(*tasks: Task, term: int = 1, bidders=(), bid_while_busy=False) -> CallForProposals:
    return CallForProposals(msg_id=f"m:{next(_n)}", sender="m", term=term, team="society", auction_id=f"a{next(_n)}",
                            items=tasks, deadline_s=0.5, bidders=bidders, bid_while_busy=bid_while_busy)


def award(t: Task, auction: str = "a1", term: int = 1, price: float = 5.0) -> Award:
    return Award(msg_id=f"m:{next(_n)}", sender="m", term=term, team="society", to="c", auction_id=auction,
                 task=t, price=price, norms=Norms())


def contractor(skills=frozenset({"visit"}), pose=(0.0, 0.0)) -> tuple[Contractor, Outbox]:
    port = Outbox("c")
    c = Contractor(port, make_profile("c", skills=skills))
    if pose is not None:
        c.update_body(pose, 1.0, True, 0.0)
    return c, port


def reply_kind(port: Outbox) -> str:
    (s,) = [x for x in sends(port) if x.msg.kind != "free"]  # a robot that holds nothing any more says so
    assert s.channel == "inbox" and s.to == "m"
    return s.msg.kind


# state of the contractor x what arrives -> what it answers
CASES = [
    ("idle", "cfp", "propose"),
    ("busy", "cfp", "refuse"),
    ("busy", "cfp_busy_ok", "propose"),
    ("no_pose", "cfp", "refuse"),
    ("no_skill", "cfp", "refuse"),
    ("broken", "cfp", "refuse"),
    ("idle", "award", "confirm"),
    ("busy", "award", "decline"),
    ("broken", "award", "decline"),
    ("idle", "cfp_unknown_kind", "refuse"),
    ("idle", "cfp_bad_params", "refuse"),
]


@pytest.mark.parametrize("state,incoming,expected", CASES)
def test_reply_table(state, incoming, expected):
    c, port = contractor(skills=frozenset() if state == "no_skill" else frozenset({"visit"}),
                         pose=None if state == "no_pose" else (0.0, 0.0))
    if state == "busy":
        c.on_award(award(task(0)), 0.0)
    if state == "broken":
        c.update_body((0.0, 0.0), 1.0, False, 0.0)
    clear(port)
    msg = {
        "cfp": lambda: cfp(task(1)),
        "cfp_busy_ok": lambda: cfp(task(1), bid_while_busy=True),
        "cfp_unknown_kind": lambda: cfp(task(1, kind="fly")),
        "cfp_bad_params": lambda: cfp(Task(id="t1", kind="visit", params={"x": 1.0})),
        "award": lambda: award(task(1)),
    }[incoming]()
    (c.on_cfp if msg.kind == "cfp" else c.on_award)(msg, 0.1)
    assert reply_kind(port) == expected


def test_bid_price_is_travel_time_and_grows_with_commitments():
    c, port = contractor(pose=(0.0, 0.0))
    first = cfp(task(1, x=3.0, y=4.0))
    c.on_cfp(first, 0.0)
    free_price = sends(port)[0].msg.bids[0].price
    assert free_price > 5.0 / 1.0  # 5 m at 1 m/s, plus the time to speed up and slow down
    c.on_reject(Reject(msg_id="m:r", sender="m", term=1, auction_id=first.auction_id, awarded=("x",)), 0.0)
    c.on_award(award(task(0, x=-10.0, y=0.0)), 0.0)
    clear(port)
    c.on_cfp(cfp(task(1, x=3.0, y=4.0), bid_while_busy=True), 0.0)
    assert sends(port)[0].msg.bids[0].price > free_price + 10.0


def test_not_named_bidders_stay_silent_and_stale_terms_are_dropped():
    c, port = contractor()
    c.on_cfp(cfp(task(1), bidders=("x", "y")), 0.0)
    assert not sends(port)
    c.on_award(award(task(1), term=5), 0.0)  # a term moves by what the robot takes on, not by a call
    c.finished("t1", True, "", {}, 0.5)
    clear(port)
    c.on_cfp(cfp(task(2), term=4), 1.0)
    assert not sends(port) and port.stats["dropped.stale"] == 1


def test_a_forged_far_term_is_refused_and_does_not_make_real_calls_stale():
    c, port = contractor()
    c.on_cfp(cfp(task(1), term=10**12), 0.0)
    c.on_award(award(task(1), term=10**12), 0.0)
    assert not sends(port) and port.stats["refused.term_ahead"] == 2 and not c.held
    c.on_cfp(cfp(task(2), term=1), 1.0)
    assert reply_kind(port) == "propose"


def test_a_call_does_not_move_the_term_so_a_forged_near_term_cannot_silence_the_manager():
    c, port = contractor()
    c.on_cfp(cfp(task(1), term=9), 0.0)
    clear(port)
    c.on_cfp(cfp(task(2), term=1), 1.0)
    assert reply_kind(port) == "propose"


def test_an_award_for_another_robot_is_refused_never_confirmed_or_executed():
    c, port = contractor()
    other = award(task(1)).model_copy(update={"to": "r03"})
    c.on_award(other, 0.0)
    assert not sends(port) and not c.held and not executes(port) and port.stats["refused.not_addressed"] == 1


def test_confirmed_task_is_executed_and_its_done_reported_once_but_repeatable():
    c, port = contractor()
    t = task(1)
    c.on_award(award(t, "a9"), 0.0)
    assert executes(port) == ["t1"]
    clear(port)
    c.finished("t1", True, "", {"x": 3.0}, 1.0)
    assert reply_kind(port) == "done" and c.income == 5.0
    clear(port)
    c.on_award(award(t, "a9"), 2.0)  # the manager did not hear the done: it asks again
    assert reply_kind(port) == "done"
    clear(port)
    c.on_award(award(t, "a9"), 2.0)
    assert c.income == 5.0  # paid once


def test_duplicate_award_confirms_again_but_holds_once():
    c, port = contractor()
    c.on_award(award(task(1)), 0.0)
    c.on_award(award(task(1)), 0.1)
    assert [s.msg.kind for s in sends(port)] == ["confirm", "confirm"] and len(c.held) == 1


@pytest.mark.parametrize(("t", "why"), [
    (task(2, "transport", box="b"), "params.x"),  # a kind that plans: its params are checked to plan
    (task(3, "push", box="b", x=1.0, y=1.0, gx=2.0, gy=2.0, slot=5), "slot 5 of 3"),  # one that does not
    (task(4, "encircle", target="e", x=1.0, y=1.0, angle=0.0, bounds=[0, 0, 1e309, 1]), "params.bounds"),
])
def test_an_award_of_a_malformed_task_is_declined_never_executed(t: Task, why: str):
    c, port = contractor(skills=frozenset({"visit", "push", "capture"}))
    c.on_award(award(t), 0.0)
    (reply,) = sends(port)
    assert reply.msg.kind == "decline" and why in reply.msg.reason
    assert not c.held and not executes(port)


def test_breakdown_withdraws_everything_held():
    c, port = contractor()
    c.on_award(award(task(1)), 0.0)
    clear(port)
    c.update_body((0.0, 0.0), 0.01, True, 1.0)
    assert reply_kind(port) == "withdraw" and not c.held
    assert "battery" in sends(port)[0].msg.reason


def test_cancel_from_the_manager_stops_the_work():
    c, port = contractor()
    c.on_award(award(task(1)), 0.0)
    clear(port)
    c.on_cancel(Cancel(msg_id="m:x", sender="m", term=1, team="society", to="c", task_id="t1", reason="deadline"), 1.0)
    assert not c.held and any(getattr(e, "task_id", None) == "t1" for e in port.effects)


def test_a_holder_whose_manager_was_lost_waits_past_the_successors_supervision_before_it_lets_go():
    """The successor's first award can be refused (it arrived before the successor's ``elected``); its
    supervision re-sends it after ``supervise_s``. The holder keeps the work that long and a grace more:
    before, it let go after 1.5 s, 0.5 s before the award came again, and its whole team was dissolved."""
    c, port = contractor()
    c.on_award(award(task(1)), 0.0)
    clear(port)
    c.manager_lost("m", 1.0, successor=lambda h: True)
    supervise = Norms().supervise_s
    c.handle_timer(1.0 + supervise)  # supervision's re-sent award is due about now: still held
    assert [h.task.id for h in c.held] == ["t1"]
    assert c.next_timer() == pytest.approx(1.0 + supervise + ORPHAN_GRACE_S)
    c.handle_timer(1.0 + supervise + ORPHAN_GRACE_S)
    assert not c.held  # no successor came: the contract is void


def test_an_award_naming_parts_of_another_task_done_keeps_only_its_own_and_refuses_the_rest():
    """An award's done parts make the team formed for it skip work: only the task's own parts may be named
    (``t10`` is not a part of ``t1``); the rest is refused and counted, the award itself is taken."""
    c, port = contractor()
    c.on_award(award(task(1)).model_copy(update={"done_parts": ("t1.2", "t1.3.1", "t9.1", "t10")}), 0.0)
    (held,) = c.held
    assert held.done_parts == {"t1.2", "t1.3.1"}
    assert port.stats["refused.not_a_part"] == 1 and reply_kind(port) == "confirm"


def test_a_cancel_from_a_member_that_may_have_succeeded_our_manager_in_a_newer_term_is_obeyed():
    """A successor elected where we did not hear it (a partition) gave our goal to another: its cancel, in a
    newer term, comes from a member of the team's state we keep (a successor is one of them). Before, only
    the manager we knew could cancel: we worked on beside the new holder (simulated sweep with a partition,
    seed 67). A cancel from anyone else, or not in a newer term, is not ours to obey."""
    from schemas import Cancel

    c, port = contractor()
    c.may_succeed = lambda team, robot: team == "society" and robot == "s"
    c.on_award(award(task(1)), 0.0)
    cancel = lambda sender, term: Cancel(msg_id=f"{sender}:{next(_n)}", sender=sender, term=term, team="society",
                                         to="c", task_id="t1", reason="award withdrawn: held by x")
    c.on_cancel(cancel("x", 2), 1.0)  # no member of the team
    c.on_cancel(cancel("s", 1), 1.0)  # not newer than our award
    assert [h.task.id for h in c.held] == ["t1"] and port.stats["dropped.not_held"] == 2
    c.on_cancel(cancel("s", 2), 1.0)
    assert not c.held


def test_an_award_of_a_team_task_we_passed_on_to_our_successor_is_declined_naming_it():
    """Replaced as a team's leader while cut off, we let the team's task go to the successor; the parent's
    successor, not knowing, gave it back to us and asked again: taking it formed a second team for the task
    beside the successor's (simulated sweep with a partition, seed 94). It is declined, naming the successor."""
    from schemas import Decline, TeamState

    c, port = contractor(skills=frozenset({"sweep"}))
    c.start = lambda h, now: True  # we lead a team for it
    area = Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 4, "y1": 4})
    c.on_award(award(area, auction="a1"), 0.0)
    state = TeamState(msg_id="s:1", sender="s", term=2, team="area", to="c", version=1, task=area, parent="m",
                      parent_team="society", parent_term=1, auction_id="a1", price=5.0, members=("c", "s"))
    c.superseded("area", state, 1.0)
    assert not c.held
    clear(port)
    c.on_award(award(area, auction="a1"), 2.0)
    (decline,) = [s.msg for s in sends(port) if isinstance(s.msg, Decline)]
    assert decline.successor == "s" and decline.reason.startswith("superseded") and not c.held
    clear(port)
    c.on_award(award(area, auction="a2"), 3.0)  # a new award of it (another auction) is a new contract
    assert [h.task.id for h in c.held] == ["area"]


def test_a_done_the_teams_state_still_waits_for_is_said_again_to_the_states_sender():
    """Our done left while our manager's radio was cut (or it was frozen): its team's state goes on naming us
    the goal's holder, confirmed. We say the done again, to the state's sender in its term, on each such
    state, until the state shows the goal done. Before, the report was said again only on a repeated award,
    which a manager cut off never sent: a new team did the work again (a capture ring closed while its
    leader's radio was cut, formed anew; the evader got away and the run timed out)."""
    from schemas import Done, GoalRecord, TeamState

    c, port = contractor()
    t1 = task(1)
    c.on_award(Award(msg_id="m:1", sender="m", term=3, team="area", to="c", auction_id="a1", task=t1, price=5.0,
                     norms=Norms()), 0.0)
    c.finished("t1", True, "", {}, 1.0)
    assert [s.to for s in sends(port) if isinstance(s.msg, Done)] == ["m"]
    clear(port)
    area = Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 4, "y1": 4})

    def state(sender: str, term: int, st: str, holder: str = "c", team: str = "area") -> TeamState:
        return TeamState(msg_id=f"{sender}:{next(_n)}", sender=sender, term=term, team=team, to="c", version=1,
                         task=area, parent="p", parent_team="society", parent_term=1, auction_id="x", price=1.0,
                         members=("c", sender), goals=(GoalRecord(task=t1, state=st, holder=holder, auction_id="a1"),))

    c.team_state(state("m", 3, "confirmed"), 2.0)
    (again,) = [s for s in sends(port) if isinstance(s.msg, Done)]
    assert (again.to, again.msg.team, again.msg.term, again.msg.task_id) == ("m", "area", 3, "t1")
    clear(port)
    c.team_state(state("s", 4, "confirmed"), 3.0)  # the team's successor, in its term: to it
    assert [(s.to, s.msg.term) for s in sends(port) if isinstance(s.msg, Done)] == [("s", 4)]
    clear(port)
    for quiet in (state("s", 4, "done"), state("s", 4, "confirmed", holder="d"), state("s", 4, "confirmed", team="b")):
        c.team_state(quiet, 4.0)  # done already, another's now, or another team's goal of that id
    assert not [s for s in sends(port) if isinstance(s.msg, Done)]


def test_an_award_of_a_task_we_did_under_another_award_is_answered_with_our_done():
    """We held a team's task as its successor, under the lost leader's award (its auction id), and reported
    it done; the report was lost (the parent was frozen). The parent's award of it again names its own
    auction. Before, it was taken as a new contract: a second team for the task was formed, in a term the
    task's other team had meanwhile (sweep under a fault every 10 s, seed 9). Now our done goes again."""
    from schemas import Done

    c, port = contractor()
    t1 = task(1)
    c.on_award(award(t1, auction="old"), 0.0)
    c.finished("t1", True, "", {}, 1.0)
    clear(port)
    c.on_award(award(t1, auction="new", term=2), 2.0)
    (again,) = [s for s in sends(port) if s.msg.kind != "free"]
    assert isinstance(again.msg, Done) and again.to == "m" and again.msg.term == 2 and not c.held


def test_a_slot_of_a_target_the_world_took_out_is_done_at_once_not_chased():
    # a ring closed while one holder was frozen: its slot, given again, went to a robot that chased the
    # captured evader (gone from the world) until the run timed out (pursuit under a fault every 10 s, seed 9)
    slot = task(5, "encircle", target="e3", x=1.0, y=1.0, angle=0.0)
    for gone, done in ((set(), False), ({"e3"}, True)):
        c, port = contractor(skills=frozenset({"capture"}))
        c.gone = gone
        c.on_award(award(slot), 0.0)
        kinds = [s.msg.kind for s in sends(port)]
        assert kinds == (["confirm", "done", "free"] if done else ["confirm"]), kinds  # done, and free again
        assert bool(executes(port)) is not done  # never handed to the body when its target is gone
        assert not c.held if done else c.held
        if done:
            assert sends(port)[1].msg.result == {"captured": "e3"} and c.income == 5.0


def test_a_robot_core_tells_its_contractor_what_the_world_took_out():
    from .helpers import society

    core = society(1).robots["r01"].core
    core.world_event("capture", "e3", 1.0)
    assert "e3" in core.contractor.gone


def test_a_part_let_go_for_a_newer_instance_of_its_team_is_not_taken_again_from_the_old_one():
    # a partition: the part's leader was cut off, the team was formed anew in term 6 and called for the part;
    # at the heal the old leader's supervision sent its award again (before, it was taken as a new one: two
    # leaders of a sweep's part in one team term, seed 594 of 1000)
    def in_team(msg, sender: str, term: int):
        return msg.model_copy(update={"team": "area", "sender": sender, "term": term})

    c, port = contractor()
    part = task(1)
    c.on_award(in_team(award(part), "m", 1), 0.0)
    assert c.held
    c.on_cfp(in_team(cfp(part, bidders=("x",)), "n", 6), 1.0)
    assert not c.held  # "offered again by n: the team formed without us"
    clear(port)
    c.on_award(in_team(award(part, auction="a1"), "m", 1), 2.0)
    assert not c.held and not [s for s in sends(port) if s.msg.kind == "confirm"]
    assert port.stats["dropped.stale"] == 1
    c.on_award(in_team(award(part, auction="a9"), "n", 6), 3.0)  # the new instance's award is taken
    assert c.held and c.held[0].manager == "n"


def test_a_successor_awaiting_its_hand_overs_receipt_obeys_the_society_leaders_cancel():
    # the successor holds the team's task from the leader it replaced (frozen) and hands it over to the
    # society's leader, whose book names another instance of the team: that leader's cancel must stop it
    # (before, it was refused as not from its manager: transport with a partition, seed 449 of 1000)
    from robot_agent.core.contractor import Held

    port = Outbox("c")
    c = Contractor(port, make_profile("c"), elected=lambda msg: msg.team == "society")
    h = Held(task(1), "old", "society", 1, "a0", 3.0, Norms(), leading=True)
    c.take_over(h)
    h.awaiting_parent = True
    stranger = Cancel(msg_id="m:y", sender="leader", term=4, team="area", to="c", task_id="t1", reason="held by x")
    c.on_cancel(stranger, 1.0)  # another team's cancel: not ours
    assert c.held
    c.on_cancel(stranger.model_copy(update={"team": "society"}), 1.0)
    assert not c.held and records(port, "released")[0]["reason"] == "cancelled: held by x"
