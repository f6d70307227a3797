"""Calls that stay local, on the simulated network: who a call reaches, what happens when the society's
knowledge is stale, and what a call costs as the society grows."""

from __future__ import annotations

import random

from robot_agent.cost import route_time
from robot_agent.simnet import SimNet, make_profile
from schemas import Bid, CallForProposals, Free, Motion, Propose, Reject, Task

AT = {"r0": (0.0, 0.0), "r1": (10.0, 0.0), "r2": (12.0, 0.0), "r3": (30.0, 0.0), "r4": (40.0, 0.0), "r5": (50.0, 0.0)}


class Recording(SimNet):
    """A SimNet that keeps every message sent (a broadcast once), in order."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.sent_msgs: list = []

    def _send(self, sender, eff) -> None:
        self.sent_msgs.append(eff.msg)
        super()._send(sender, eff)

    def calls(self, task_id: str) -> list[CallForProposals]:
        """Each call once (a first call goes to each robot it names: one message, several puts)."""
        out = {m.msg_id: m for m in self.sent_msgs if m.kind == "cfp" and any(t.id == task_id for t in m.items)}
        return list(out.values())

    def answered(self, auction: str) -> set[str]:
        return {m.sender for m in self.sent_msgs if m.kind in ("propose", "refuse") and m.auction_id == auction}

    def holder(self, task_id: str) -> str | None:
        return next((e.robot for e in self.log if e.name == "confirmed" and e.data["task"] == task_id), None)


def line_society(skills: dict[str, frozenset[str]] | None = None, seed: int = 0) -> Recording:
    """Six robots on a line; r0 is the best organiser (the society leader) and visits nothing itself."""
    net = Recording(seed=seed, codec=False)
    skills = {"r0": frozenset({"sweep"}), **(skills or {})}
    for rid, at in AT.items():
        kw = {"organisation": 0.9} if rid == "r0" else {}
        if rid in skills:
            kw["skills"] = skills[rid]
        net.add_robot(rid, at, profile=make_profile(rid, **kw))
    net.run_for(1.0)
    assert net.leaders() == ["r0"]
    return net


def visit(task_id: str, x: float, y: float = 0.0) -> Task:
    return Task(id=task_id, kind="visit", params={"x": x, "y": y})


def test_a_call_reaches_only_the_robots_that_can_win_it():
    net = line_society()
    net.submit(visit("v", 11.5))
    assert net.run_until(lambda: net.holder("v") is not None, net.now + 5.0)
    (call,) = net.calls("v")
    # by price from where each said it is: r2 (0.5 m) wins, r1 (1.5 m) is the margin, r0 is the caller itself
    price = {r: route_time(at, [(11.5, 0.0)], Motion()) for r, at in AT.items() if r != "r0"}
    assert sorted(price, key=price.get)[:2] == ["r2", "r1"]
    assert set(call.bidders) == {"r0", "r1", "r2"}
    assert net.answered(call.auction_id) == {"r1", "r2"}  # r0 bids locally: no message
    assert not any(e.name == "cfp_widened" for e in net.log)
    assert net.holder("v") == "r2"


def test_the_call_is_widened_when_a_robot_not_asked_could_still_win():
    net = line_society()
    # r1 and r2 moved away without saying so: what the society knows of them is wrong
    for rid in ("r1", "r2"):
        net.robots[rid].pose = (200.0, 0.0)
        net.robots[rid].core.update_body((200.0, 0.0), 1.0, True, net.now)
    net.submit(visit("v", 11.5))
    assert net.run_until(lambda: net.holder("v") is not None, net.now + 5.0)
    first, *widened = net.calls("v")
    assert set(first.bidders) == {"r0", "r1", "r2"}
    assert widened and widened[0].auction_id == first.auction_id and "r3" in widened[0].bidders
    # the award is the one a call to everyone would make: r3 (18.5 m away) is the nearest now
    assert not {"r4", "r5"} & set(widened[0].bidders)  # their bounds say they cannot beat r3's bid
    assert net.holder("v") == "r3"


def test_a_robot_believed_busy_that_is_free_still_staffs_the_task():
    only_r4 = {r: frozenset() for r in AT if r != "r4"}  # nobody but r4 can visit
    net = line_society(skills=only_r4)
    # hearsay: another team's call awarded r4 (the reject every robot hears), so r4 is believed busy
    net.inject(Reject(msg_id="m9:1", sender="m9", term=1, team="elsewhere", auction_id="m9:0", awarded=("r4",)),
               sender="m9")
    net.run_for(0.01)
    assert net.robots["r0"].core.directory.believed_busy("r4", "society", net.now)
    net.submit(visit("v", 11.5))
    assert net.run_until(lambda: net.holder("v") is not None, net.now + 5.0)
    first = next(e for e in net.log if e.name == "cfp" and e.data["items"] == ["v"])
    assert first.data["bidders"] == 1  # not asked at first (it is believed busy): r0 calls itself, in-process
    assert any(e.name == "cfp_widened" and e.data["auction"] == first.data["auction"] for e in net.log)
    assert [c.bidders for c in net.calls("v")] == [("r4",)]  # nobody free could take it: the believed busy are asked
    assert net.holder("v") == "r4"
    assert not net.robots["r0"].core.directory.believed_busy("r4", "society", net.now)  # it bid: free


def test_a_free_robot_says_where_it_is_and_is_believed_free_again():
    net = line_society()
    net.submit(visit("v", 41.0))
    assert net.run_until(lambda: net.task_state("v") == "done", net.now + 120.0)
    net.run_for(0.1)  # its broadcast is on the way
    frees = [m for m in net.sent_msgs if m.kind == "free"]
    assert [(m.sender, m.at, m.drift) for m in frees] == [("r4", (41.0, 0.0), 0.0)]
    for rid in AT:
        if rid != "r4":
            k = net.robots[rid].core.directory.known["r4"]
            assert k.at == (41.0, 0.0) and k.busy_since is None


def test_a_called_robot_that_dies_does_not_stall_the_close():
    net = line_society()
    net.submit(visit("v", 11.5))
    assert net.run_until(lambda: bool(net.calls("v")), net.now + 1.0)
    net.crash("r2")  # the likely winner, before it answers (its answer is still on the way: lost)
    t0 = net.now
    assert net.run_until(lambda: net.holder("v") is not None, net.now + 5.0)
    assert net.holder("v") == "r1"
    assert net.now - t0 < net.norms.cfp_timeout_s  # closed when the others answered, not at the deadline


def test_an_answer_from_a_robot_not_called_teaches_nothing():
    net = line_society()
    net.submit(visit("v", 11.5))
    assert net.run_until(lambda: bool(net.calls("v")), net.now + 1.0)
    call = net.calls("v")[0]
    assert "r5" not in call.bidders
    lie = Propose(msg_id="r5:x", sender="r5", term=call.term, team="society", to="r0", auction_id=call.auction_id,
                  bids=(Bid(task_id="v", price=0.0),), at=(11.5, 0.0), drift=0.0)
    net.inject(lie, to="r0", sender="r5")
    assert net.run_until(lambda: net.holder("v") is not None, net.now + 5.0)
    assert net.robots["r0"].core.directory.known["r5"].at == AT["r5"]  # still what its hello said
    assert net.robots["r0"].core.stats["dropped.late"] >= 1
    assert net.holder("v") == "r2"


def test_messages_per_subtask_stay_bounded_at_200_robots():
    rng = random.Random(7)
    net = Recording(seed=7, codec=False)
    for i in range(200):
        net.add_robot(f"r{i:03d}", (rng.uniform(0, 50), rng.uniform(0, 50)))
    net.run_for(1.0)
    side = 8.0 * 4  # a sweep split twice into quadrants: 4 teams of 4 leaves, 21 tasks in the tree
    net.submit(Task(id="area", kind="sweep", reward=16.0,
                    params={"x0": 10.0, "y0": 10.0, "x1": 10.0 + side, "y1": 10.0 + side, "max_area_alone": 64.0}))
    start = len(net.sent_msgs)

    def leaves_confirmed() -> int:
        return sum(1 for e in net.log if e.name == "confirmed" and e.data["task"].count(".") == 2)

    assert net.run_until(lambda: leaves_confirmed() == 16, net.now + 30.0)
    subtasks = sum(1 for e in net.log if e.name == "confirmed" and e.data["task"].startswith("area"))
    sent = net.sent_msgs[start:]
    answers = sum(1 for m in sent if m.kind in ("propose", "refuse"))
    assert subtasks >= 21
    # every put counted: a first call and its reject go to each robot they name (a broadcast would be one put,
    # but 199 deliveries); the figure is flat in N (``hwrom bench quality`` shows 10 to 1000 robots)
    # (14.5: the leader is one of the roster's five voters, no longer the best of the 200, and its place
    # shapes the tree: 14.05 at this seed)
    assert len(sent) / subtasks <= 14.5, str(({k: sum(1 for m in sent if m.kind == k) for k in {m.kind for m in sent}}, subtasks))
    assert answers / subtasks <= 4.0  # every robot answering every call would be about 200 per call


def test_what_strangers_say_of_themselves_or_of_others_is_not_kept():
    net = line_society()
    before = {rid: len(r.core.directory.known) for rid, r in net.robots.items()}
    for i in range(200):
        net.inject(Free(msg_id=f"x{i}:1", sender=f"x{i}", at=(1.0, 1.0), drift=0.0), sender=f"x{i}")
        net.inject(Reject(msg_id=f"y{i}:1", sender=f"y{i}", term=1, team="t", auction_id="a", awarded=(f"z{i}",)),
                   sender=f"y{i}")
    net.run_for(0.1)
    assert {rid: len(r.core.directory.known) for rid, r in net.robots.items()} == before


def test_a_robot_whose_token_went_and_came_back_is_still_bounded_by_its_frame():
    """A session that misses its Zenoh lease under load sees every token of the society go and come back,
    with no new hello. The frames it had must stay, or every later call names every robot (seen: 100
    processes at start, a society leader calling all 100 on every call)."""
    net = line_society()
    for rid in AT:
        if rid != "r0":
            net._membership("r0", rid, False)
            net._membership("r0", rid, True, delay=0.05)
    net.run_for(0.2)
    net.submit(visit("v", 11.5))
    assert net.run_until(lambda: net.holder("v") is not None, net.now + 5.0)
    (call,) = net.calls("v")
    assert set(call.bidders) == {"r0", "r1", "r2"}  # as without the flap: by their frames and places


def test_frames_of_strangers_are_not_kept_beyond_the_bound():
    from robot_agent.core import society as society_mod
    from schemas import Hello

    net = line_society()
    core = net.robots["r1"].core
    for i in range(society_mod.MAX_PROFILES + 50):
        sid = f"x{i}"
        core.receive(Hello(msg_id=f"{sid}:1", sender=sid, term=0, team="society", profile=make_profile(sid),
                           to="r1"), net.now)
    assert len(core.society.profiles) <= society_mod.MAX_PROFILES + 1
    assert set(AT) <= set(core.society.profiles)  # the members' frames are kept
