"""Sibling teams call at once: a robot awarded in two calls keeps the award whose team loses most without it."""

from __future__ import annotations

import itertools
import random

import numpy as np
import pytest

from robot_agent.core import contractor as contractor_mod
from robot_agent.core.contractor import Contractor
from robot_agent.core.effects import Send
from robot_agent.core.manager import COMMITTED_ELSEWHERE, MAX_REGRET_S, Manager
from robot_agent.core.outbox import Outbox
from robot_agent.simnet import SimNet, make_profile
from schemas import Award, Bid, CallForProposals, Norms, Propose, Reject, Task

from .helpers import clear, records, sends

_n = itertools.count()


def visit(i: int) -> Task:
    return Task(id=f"t{i}", kind="visit", params={"x": 3.0, "y": 4.0})


def call(manager: str, team: str, *tasks: Task) -> CallForProposals:
    return CallForProposals(msg_id=f"{manager}:{next(_n)}", sender=manager, term=1, team=team,
                            auction_id=f"{manager}:a{next(_n)}", items=tasks, deadline_s=0.5)


def award(c: CallForProposals, task: Task, regret: float) -> Award:
    return Award(msg_id=f"{c.sender}:{next(_n)}", sender=c.sender, term=1, team=c.team, to="c",
                 auction_id=c.auction_id, task=task, price=5.0, norms=Norms(), regret=regret)


def bidding_in_two_calls() -> tuple[Contractor, Outbox, CallForProposals, CallForProposals]:
    port = Outbox("c")
    c = Contractor(port, make_profile("c"))
    c.update_body((0.0, 0.0), 1.0, True, 0.0)
    a, b = call("ma", "team-a", visit(1)), call("mb", "team-b", visit(2))
    c.on_cfp(a, 0.0)
    c.on_cfp(b, 0.0)
    assert [s.msg.kind for s in sends(port)] == ["propose", "propose"]
    clear(port)
    return c, port, a, b


def answers(port: Outbox) -> dict[str, tuple[str, str]]:
    """Manager -> (kind, task id) of what the contractor answered."""
    return {s.to: (s.msg.kind, s.msg.task_id) for s in sends(port) if s.msg.kind in ("confirm", "decline")}


@pytest.mark.parametrize("first", ["a", "b"])
def test_awarded_twice_at_once_the_award_with_the_greater_regret_is_kept(first):
    c, port, a, b = bidding_in_two_calls()
    awards = {"a": award(a, visit(1), regret=2.0), "b": award(b, visit(2), regret=7.0)}
    second = "b" if first == "a" else "a"
    c.on_award(awards[first], 0.01)
    assert not sends(port) and not c.held  # held back: the other call it bid in has not decided
    c.on_award(awards[second], 0.02)
    assert answers(port) == {"mb": ("confirm", "t2"), "ma": ("decline", "t1")}
    decline = next(s.msg for s in sends(port) if s.msg.kind == "decline")
    assert decline.reason == COMMITTED_ELSEWHERE
    assert [h.task.id for h in c.held] == ["t2"]
    assert records(port, "declined")[0]["kept_regret"] == 7.0


def test_an_award_is_confirmed_once_the_other_call_is_lost():
    c, port, a, b = bidding_in_two_calls()
    c.on_award(award(a, visit(1), regret=2.0), 0.01)
    assert not sends(port)
    c.on_reject(Reject(msg_id="mb:r", sender="mb", term=1, team="team-b", auction_id=b.auction_id,
                       awarded=("someone",)), 0.02)
    assert answers(port) == {"ma": ("confirm", "t1")}


def test_a_held_award_is_decided_at_its_time_limit_if_the_other_call_never_decides():
    c, port, a, b = bidding_in_two_calls()
    c.on_award(award(a, visit(1), regret=2.0), 0.01)
    limit = c.next_timer()
    assert limit == pytest.approx(0.01 + contractor_mod.HOLD_FRACTION * Norms().award_timeout_s)
    c.handle_timer(limit - 1e-6)
    assert not sends(port)
    c.handle_timer(limit)
    assert answers(port) == {"ma": ("confirm", "t1")}
    assert limit < 0.01 + Norms().award_timeout_s  # well before the manager gives the goal to the next bid


def test_a_reject_from_someone_else_does_not_decide_the_call():
    c, port, a, b = bidding_in_two_calls()
    c.on_award(award(a, visit(1), regret=2.0), 0.01)
    c.on_reject(Reject(msg_id="x:r", sender="mallory", term=1, team="team-b", auction_id=b.auction_id), 0.02)
    assert not sends(port)  # not b's manager: b is still open


def regret_by_enumeration(cost: np.ndarray, robot: int) -> float:
    """Least total of giving every column a different row, without ``robot`` minus with it (enumerated)."""
    def best(rows: list[int]) -> float:
        return min(sum(cost[r, j] for j, r in enumerate(p)) for p in itertools.permutations(rows, cost.shape[1]))
    everyone = list(range(cost.shape[0]))
    return best([r for r in everyone if r != robot]) - best(everyone)


def test_the_manager_sends_each_winner_what_its_team_loses_without_it():
    rng = np.random.default_rng(3)
    cost = rng.uniform(1.0, 20.0, size=(4, 3)).round(3)
    port = Outbox("m")
    m = Manager(port, "team", 1, Norms(parallel_distinct_robots=False))
    robots = ["a", "b", "c", "d"]
    m.members = set(robots)
    for j in range(3):
        m.add_goal(Task(id=f"g{j}", kind="visit", params={"x": 0.0, "y": 0.0}), 0.0, announce=False)
    m.handle_timer(0.0)
    (cfp,) = [e.msg for e in port.drain() if isinstance(e, Send) and e.msg.kind == "cfp"]
    for i, r in enumerate(robots):
        m.on_message(Propose(msg_id=f"{r}:1", sender=r, term=1, team="team", to="m", auction_id=cfp.auction_id,
                             bids=tuple(Bid(task_id=f"g{j}", price=float(cost[i, j])) for j in range(3))), 0.01)
    got = {e.msg.to: e.msg.regret for e in port.drain() if isinstance(e, Send) and e.msg.kind == "award"}
    assert len(got) == 3
    for r, regret in got.items():
        assert regret == pytest.approx(regret_by_enumeration(cost, robots.index(r)), abs=1e-5)


def test_an_award_no_other_bidder_could_take_carries_the_largest_regret():
    port = Outbox("m")
    m = Manager(port, "team", 1, Norms())
    m.members = {"a"}
    m.add_goal(Task(id="g", kind="visit", params={"x": 0.0, "y": 0.0}), 0.0)
    (cfp,) = [e.msg for e in port.drain() if isinstance(e, Send) and e.msg.kind == "cfp"]
    m.on_message(Propose(msg_id="a:1", sender="a", term=1, team="team", to="m", auction_id=cfp.auction_id,
                         bids=(Bid(task_id="g", price=3.0),)), 0.01)
    (a,) = [e.msg for e in port.drain() if isinstance(e, Send) and e.msg.kind == "award"]
    assert a.regret == MAX_REGRET_S


def sweep_society(hold: float) -> SimNet:
    """A 5-level sweep among 19 robots whose sibling teams compete for the same robots (seeded)."""
    saved = contractor_mod.HOLD_FRACTION
    contractor_mod.HOLD_FRACTION = hold
    try:
        rng = random.Random(2)
        net = SimNet(seed=2, codec=False)
        for i in range(19):
            net.add_robot(f"r{i:03d}", (rng.uniform(0, 50), rng.uniform(0, 50)))
        net.run_for(1.0)
        net.submit(Task(id="area", kind="sweep", reward=8.0, params={
            "x0": 10.0, "y0": 20.0, "x1": 42.0, "y1": 36.0, "max_area_alone": 64.0, "split": 2}))
        assert net.run_until(lambda: sum(1 for e in net.log if e.name == "confirmed"
                                         and e.data["task"].count(".") == 3) == 8, net.now + 30.0)
        return net
    finally:
        contractor_mod.HOLD_FRACTION = saved


def test_on_the_simulated_network_double_awards_are_decided_by_regret():
    net = sweep_society(hold=contractor_mod.HOLD_FRACTION)
    chosen = [e.data for e in net.log if e.name == "declined" and "kept_regret" in e.data]
    assert chosen, "no robot was awarded twice at once: the instance no longer tests the rule"
    assert all(d["kept_regret"] >= d["regret"] for d in chosen)
    # every leaf went to a different robot
    leaves = [e for e in net.log if e.name == "confirmed" and e.data["task"].count(".") == 3]
    assert len({e.robot for e in leaves}) == 8
    first_come = sweep_society(hold=0.0)
    assert not any(e.name == "award_held" for e in first_come.log)  # without the rule nothing is held back


def test_a_flood_of_calls_and_awards_grows_nothing_and_holds_nothing_long():
    port = Outbox("c")
    c = Contractor(port, make_profile("c"))
    c.update_body((0.0, 0.0), 1.0, True, 0.0)
    for i in range(500):
        forged = call(f"m{i}", f"team{i}", visit(i)).model_copy(update={"deadline_s": 1e9})
        c.on_cfp(forged, 0.0)
    assert len(c.open_bids) <= contractor_mod.MAX_OPEN_BIDS
    assert max(until for _, until in c.open_bids.values()) <= 2 * contractor_mod.MAX_CALL_S
    greedy = Norms(award_timeout_s=1e6)
    for i in range(500):
        a = call(f"m{i}", f"team{i}", visit(i))
        c.on_award(award(a, visit(1000 + i), regret=1.0).model_copy(update={"norms": greedy}), 0.0)
    assert len(c.waiting) <= contractor_mod.MAX_OPEN_BIDS
    assert c.wait_until is not None and c.wait_until <= contractor_mod.MAX_HOLD_S


def test_an_award_held_back_then_withdrawn_leaves_no_wake_up_in_the_past():
    """The manager cancels an award the contractor holds back (its call's other bid still open): nothing is
    left waiting, so no timer may stay due, or the driver would wake it at the same instant forever (the
    hypothesis state machine hung on exactly this)."""
    from schemas import Cancel

    c, port, a, b = bidding_in_two_calls()
    c.on_award(award(a, visit(1), regret=1.0), 0.1)
    assert c.waiting, "the award was not held back: the instance no longer tests this"
    (task_id,) = c.waiting
    c.on_cancel(Cancel(msg_id="ma:x", sender="ma", term=1, team="team-a", to="c", task_id=task_id,
                       reason="award withdrawn"), 0.2)
    assert not c.waiting
    c.handle_timer(1.0)  # past the hold: a due timer must be gone once handled
    t = c.next_timer()
    assert t is None or t > 1.0, t
