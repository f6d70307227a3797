"""What wakes every robot process: the society's book goes out as changes, and a first call only to the
robots it names (``hwrom bench formation``: at 50 processes each broadcast cost about 10 ms of the round).

The book must still reach every robot whole (a new leader continues from it), and a call for work some
robot held must still reach every robot (it is how an orphaned holder learns it was superseded)."""

from __future__ import annotations

from robot_agent.core import manager as manager_mod
from robot_agent.core import node as node_mod
from robot_agent.core.effects import Send
from robot_agent.simnet import SimNet
from schemas import GoalRecord, SocietyBook, Task

from .helpers import society


def record_sends(net: SimNet) -> list[tuple[float, str, Send]]:
    """Every Send effect from now on: (time, sender, effect)."""
    sent: list[tuple[float, str, Send]] = []
    real = net._send

    def spy(sender: str, eff: Send) -> None:
        sent.append((net.now, sender, eff))
        real(sender, eff)

    net._send = spy
    return sent


def visit(i: int) -> Task:
    return Task(id=f"v{i}", kind="visit", params={"x": 2.0 + i, "y": 3.0})


def by_id(records) -> dict[str, GoalRecord]:
    return {r.task.id: r for r in records}


def test_the_book_goes_out_as_changes_and_every_follower_ends_with_the_leaders_whole_book() -> None:
    net = society(6, seed=4)
    (boss,) = net.leaders()
    sent = record_sends(net)
    for i in range(3):
        net.submit(visit(i))
    assert net.run_until(lambda: all(net.task_state(f"v{i}") == "done" for i in range(3)), 60.0)
    net.run_for(2.0)  # the whole book follows a heartbeat after the last change
    books = [e.msg for _, s, e in sent if s == boss and e.msg.kind == "book"]
    deltas = [b for b in books if b.base is not None]
    assert any(len(b.goals) < 3 for b in deltas)  # a change carries what changed, not the whole book
    assert any(b.base is None for b in books[books.index(deltas[-1]):])
    want = by_id(net.robots[boss].core.managers["society"].records())
    assert {g.state for g in want.values()} == {"done"}
    for rid, r in net.robots.items():
        if rid != boss:
            assert by_id(r.core.book.goals) == want, rid


def test_a_new_tasks_record_leaves_with_its_accepted_and_later_changes_wait_a_little() -> None:
    """The accept is what a client relies on (it may exit on `accepted`): its record leaves at once, and so
    does a new holder's (a new leader keeps the goal with it). A change that names neither (a confirmation,
    a team's members) waits BOOK_DELAY_S for the next ones."""
    net = society(4, seed=1)
    (boss,) = net.leaders()
    sent = record_sends(net)
    net.submit(visit(1))
    assert net.run_until(lambda: net.task_state("v1") == "done", 30.0)
    net.run_for(2.0)
    mine = [(t, e.msg) for t, s, e in sent if s == boss]
    accepted_at = next(t for t, m in mine if m.kind == "accepted")
    books = [(t, m) for t, m in mine if m.kind == "book"]
    assert books[0][0] == accepted_at and "v1" in by_id(books[0][1].goals)
    holders: dict[str, str | None] = {}
    waited = 0
    last = None
    for t, m in books:
        news = [r for r in m.goals if r.task.id not in holders or holders[r.task.id] != r.holder]
        if m.base is not None and not news:
            assert t >= last + node_mod.BOOK_DELAY_S - 1e-9  # it waited for later changes
            waited += 1
        holders.update((r.task.id, r.holder) for r in m.goals)
        last = t
    assert waited >= 1
    states = [by_id(m.goals)["v1"].state for _, m in books if "v1" in by_id(m.goals)]
    assert states[0] in ("pending", "announced") and states[-1] == "done"


def test_a_follower_that_missed_a_change_keeps_the_newer_records_and_catches_up_on_the_whole_book() -> None:
    net = society(3, seed=2)
    (boss,) = net.leaders()
    follower = next(r for r in sorted(net.robots) if r != boss)
    core = net.robots[follower].core
    term = core.society.leader_term
    rec = lambda tid, state: GoalRecord(task=Task(id=tid, kind="visit", params={"x": 1.0, "y": 1.0}), state=state)

    def book(n: int, version: int, goals, base=None) -> SocietyBook:
        return SocietyBook(msg_id=f"{boss}:test.{n}", sender=boss, term=term, version=version, goals=goals,
                           base=base)

    core.receive(book(1, 50, (rec("a", "pending"),)), net.now)
    core.receive(book(2, 51, (rec("a", "confirmed"), rec("b", "pending")), base=50), net.now)
    assert by_id(core.book.goals) == {"a": rec("a", "confirmed"), "b": rec("b", "pending")}
    assert core.book.version == 51
    # version 52 is lost (it finished a): the change on top of it still holds the newest record of b
    core.receive(book(3, 53, (rec("b", "done"),), base=52), net.now)
    assert core.stats["book_gap"] == 1 and core.book.version == 53
    assert by_id(core.book.goals) == {"a": rec("a", "confirmed"), "b": rec("b", "done")}
    core.receive(book(4, 53, (rec("a", "done"), rec("b", "done"))), net.now)  # the whole book, a heartbeat on
    assert core.book.version == 53 and {g.state for g in core.book.goals} == {"done"}
    core.receive(book(5, 52, (rec("a", "failed"),), base=51), net.now)  # a change older than what we hold
    assert core.stats["dropped.stale"] >= 1 and by_id(core.book.goals)["a"].state == "done"
    # a robot that missed the leadership's whole book starts one from its changes
    other = net.robots[next(r for r in sorted(net.robots) if r not in (boss, follower))].core
    other.book = None
    other.receive(book(6, 60, (rec("c", "pending"),), base=59), net.now)
    assert other.book is not None and by_id(other.book.goals) == {"c": rec("c", "pending")}
    # a change from anybody but the leader is refused as before
    forged = SocietyBook(msg_id="mallory:1", sender="mallory", term=term, version=54, goals=(rec("a", "failed"),),
                         base=53)
    core.receive(forged, net.now)
    assert by_id(core.book.goals)["a"].state == "done"


def calls(sent, sender: str | None = None) -> list[tuple[str, Send]]:
    return [(s, e) for _, s, e in sent if e.msg.kind == "cfp" and (sender is None or s == sender)]


def test_a_first_call_goes_to_the_inboxes_of_the_robots_it_names_and_its_losers_hear_the_reject() -> None:
    net = society(12, seed=3)
    sent = record_sends(net)
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "split": 4}))
    assert net.run_until(lambda: net.task_state("area") == "done", 300.0)
    first = calls(sent)
    assert first, "no call was made"
    by_auction: dict[str, list[Send]] = {}
    for _, e in first:
        by_auction.setdefault(e.msg.auction_id, []).append(e)
    direct = {a: es for a, es in by_auction.items() if all(e.channel == "inbox" for e in es)}
    assert direct, "every call was broadcast"
    for a, es in direct.items():
        named = {r for e in es for r in e.msg.bidders} - {es[0].msg.sender}  # (its own copy stays in-process)
        assert {e.to for e in es} == named  # one copy per named robot, none to anybody else
        assert len(named) * 2 <= 12
    for _, s, e in sent:
        if e.msg.kind == "reject" and e.msg.auction_id in direct:
            assert e.channel == "inbox" and e.to not in e.msg.awarded


def test_a_call_for_work_some_robot_held_is_broadcast() -> None:
    """Its holder was lost: the call for the orphaned goal must reach every robot (a holder waiting for a
    successor releases its copy on it), so it is a broadcast whatever it names."""
    net = society(8, seed=5)
    (boss,) = net.leaders()
    sent = record_sends(net)
    net.submit(Task(id="far", kind="visit", params={"x": 60.0, "y": 1.0}))
    assert net.run_until(lambda: any(e.name == "confirmed" and e.data.get("task") == "far" for e in net.log), 30.0)
    holder = next(e.robot for e in net.log if e.name == "confirmed" and e.data.get("task") == "far")
    assert holder != boss  # (the leader's own loss is an election, not what this test is about)
    before = len(calls(sent, boss))
    net.crash(holder)
    assert net.run_until(lambda: len(calls(sent, boss)) > before, 30.0)
    again = calls(sent, boss)[before:]
    assert again and all(e.channel == "bcast" for _, e in again)
    assert net.run_until(lambda: net.task_state("far") == "done", 300.0)


def test_with_direct_calls_off_every_call_is_broadcast(monkeypatch) -> None:
    monkeypatch.setattr(manager_mod, "DIRECT_CALLS", False)
    net = society(10, seed=3)
    sent = record_sends(net)
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "split": 4}))
    assert net.run_until(lambda: net.task_state("area") == "done", 300.0)
    assert calls(sent) and all(e.channel == "bcast" for _, e in calls(sent))
