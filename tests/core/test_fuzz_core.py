"""Fuzzing the core's entry points, not only the codec: schema-valid but hostile messages.

Hypothesis draws sequences of well-formed messages of every protocol kind with
hostile values (forged senders, wrong ``to``, terms far ahead, unplannable or
unknown tasks, levels and ids at their bounds) and injects them into a small
society on the simulated network while it does a real task. Properties:

* no exception escapes any entry point (``receive``, timers, membership);
* no robot confirms a task unless an award addressed to it arrived (or it awarded it to itself);
* no forged far term is ever believed (terms only move through elections, a step at a time);
* the real task is still accepted and done, and every robot's terms never go backwards.
"""

from __future__ import annotations

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from robot_agent.core.society import MAX_TERM_AHEAD
from robot_agent.simnet import SimNet, make_profile
from schemas import (
    Ack,
    Award,
    Bid,
    CallForProposals,
    Cancel,
    Candidacy,
    Claim,
    Confirm,
    Decline,
    Done,
    Elected,
    Failure,
    Hello,
    Propose,
    Refuse,
    Reject,
    Sighting,
    Task,
    TaskSubmit,
    Vote,
    Withdraw,
)

ROBOTS = ("r1", "r2", "r3")
SENDERS = ROBOTS + ("mallory", "x" * 64)
TERMS = (0, 1, 2, 3, MAX_TERM_AHEAD, MAX_TERM_AHEAD + 5, 10**12, 2**62)
TEAMS = ("society", "goal", "area", "x" * 128)
HOSTILE_TASKS = (
    Task(id="goal", kind="visit", params={"x": 1.0, "y": 1.0}),
    Task(id="v", kind="visit", params={"x": 3.0, "y": 2.0}),
    Task(id="deep", kind="sweep", level=64, params={"x0": 0, "y0": 0, "x1": 20, "y1": 20}),
    Task(id="x" * 127, kind="sweep", params={"x0": 0, "y0": 0, "x1": 20, "y1": 20}),
    Task(id="thin", kind="sweep", params={"x0": 0, "y0": 0, "x1": 0.001, "y1": 60000, "lane_m": 0.2}),
    Task(id="huge", kind="visit", params={"x": 1e300, "y": 0.0}),
    Task(id="nokind", kind="teleport", params={}),
    Task(id="noparams", kind="visit", params={}),
    Task(id="cap", kind="capture", params={"target": "e1", "x": 1.0, "y": 1.0, "pursuers": 16}),
    Task(id="box", kind="transport", params={"box": "b", "x": 1, "y": 1, "gx": 5, "gy": 5, "pushers": 8}),
    Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16}),
)

_n = iter(range(10**9))


@st.composite
def hostile(draw) -> tuple[str | None, object]:
    """(inbox it is put on, or None for the broadcast key; the message)."""
    kind = draw(st.sampled_from([
        "cfp", "propose", "refuse", "award", "reject", "confirm", "decline", "done", "failure", "withdraw",
        "cancel", "hello", "candidacy", "vote", "elected", "ack", "claim", "sighting", "submit"]))
    head = dict(msg_id=f"h:{next(_n)}", sender=draw(st.sampled_from(SENDERS)), term=draw(st.sampled_from(TERMS)),
                team=draw(st.sampled_from(TEAMS)))
    to = draw(st.sampled_from(ROBOTS))
    inbox = draw(st.sampled_from((to, to, None, *ROBOTS)))  # mostly right, sometimes the wrong inbox
    task = draw(st.sampled_from(HOSTILE_TASKS))
    aid = draw(st.sampled_from(("a1", "r1:5", "r2:9", "x" * 100)))
    reason = draw(st.sampled_from(("busy", "committed elsewhere", "battery low", "")))
    build = {
        "cfp": lambda: CallForProposals(**head, auction_id=aid, items=(task,), deadline_s=0.5,
                                        bidders=draw(st.sampled_from(((), ROBOTS, ("mallory",))))),
        "propose": lambda: Propose(**head, to=to, auction_id=aid,
                                   bids=(Bid(task_id=task.id, price=draw(st.sampled_from((0.0, 1.0, 1e300)))),)),
        "refuse": lambda: Refuse(**head, to=to, auction_id=aid, reason=reason),
        "award": lambda: Award(**head, to=to, auction_id=aid, task=task, price=draw(st.sampled_from((0.0, 5.0, 1e300)))),
        "reject": lambda: Reject(**head, auction_id=aid, awarded=draw(st.sampled_from(((), ROBOTS)))),
        "confirm": lambda: Confirm(**head, to=to, auction_id=aid, task_id=task.id),
        "decline": lambda: Decline(**head, to=to, auction_id=aid, task_id=task.id, reason=reason),
        "done": lambda: Done(**head, to=to, task_id=task.id),
        "failure": lambda: Failure(**head, to=to, task_id=task.id, reason=reason),
        "withdraw": lambda: Withdraw(**head, to=to, task_id=task.id, reason=reason),
        "cancel": lambda: Cancel(**head, to=to, task_id=task.id, reason=reason),
        "hello": lambda: Hello(**head, profile=make_profile(draw(st.sampled_from(SENDERS)))),
        "candidacy": lambda: Candidacy(**head, score=draw(st.sampled_from((0.0, 1.0, 1e300, -1e300)))),
        "vote": lambda: Vote(**head, to=to),
        "elected": lambda: Elected(**head, score=draw(st.sampled_from((0.0, 1e300)))),
        # (a beat id like the leader's own: r1's ids are "r1:N"; a forged sender is for signed messages)
        "ack": lambda: Ack(**head, to=to, beat=draw(st.sampled_from(("r1:3", "r2:1", "b" * 128)))),
        "claim": lambda: Claim(**head, task=task, organising=draw(st.booleans())),
        "sighting": lambda: Sighting(**head, target=draw(st.sampled_from(("e1", "b", "ghost"))), x=1.0, y=1.0),
        "submit": lambda: TaskSubmit(**head, task=task),
    }
    return inbox, build[kind]()


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.floats(0.0, 6.0), hostile()), min_size=1, max_size=40), st.integers(0, 10**6))
def test_hostile_messages_never_break_the_society(schedule, seed):
    net = SimNet(seed=seed)
    received: list[tuple[str, object]] = []
    for i, rid in enumerate(ROBOTS):
        r = net.add_robot(rid, (2.0 * i, 0.0))
        receive = r.core.receive

        def spy(msg, now, rid=rid, receive=receive):
            received.append((rid, msg))
            receive(msg, now)
        r.core.receive = spy
    terms = {rid: [] for rid in ROBOTS}
    net.submit(Task(id="goal", kind="visit", params={"x": 4.0, "y": 3.0}))
    start = net.now
    for at, (inbox, msg) in sorted(schedule, key=lambda s: s[0]):
        net.run_until(lambda: False, start + at)
        net.inject(msg, to=inbox, sender=msg.sender)
        for rid, r in net.robots.items():
            terms[rid].append(r.core.society.term)
    assert net.run_until(lambda: net.task_state("goal") == "done", start + 60.0), net.task_state("goal")
    for rid, r in net.robots.items():
        seen = terms[rid] + [r.core.society.term]
        assert seen == sorted(seen), f"{rid}: society terms went backwards {seen}"
        assert r.core.society.term < 10**6 and all(t < 10**6 for t in r.core.contractor.terms.values())
    awarded = {(rid, m.task.id) for rid, m in received if m.kind == "award" and m.to == rid}
    awarded |= {(e.robot, e.data["task"]) for e in net.log if e.name == "awarded" and e.data["robot"] == e.robot}
    for e in net.log:
        if e.name == "confirmed":
            assert (e.robot, e.data["task"]) in awarded, f"{e.robot} confirmed {e.data['task']} never awarded to it"
