"""Well-formed is not trusted: schema-valid messages that used to break a robot or the society.

Each test is a defect that was reproduced (issue 7): the society must refuse with a
reason, count it, and go on working.
"""

from __future__ import annotations

import pytest

from robot_agent.core import Execute, Record
from robot_agent.core.claims import MAX_SIGHTINGS
from robot_agent.kinds import MAX_LANES, Plan, TaskKind, Visit, VisitParams, KindRegistry, DEFAULT_KINDS, kind_of
from robot_agent.simnet import Faults, SimNet
from schemas import Award, CallForProposals, Sighting, Task, TaskSubmit, TeamState



def society(n: int, seed: int = 0) -> SimNet:
    net = SimNet(seed=seed)
    for i in range(1, n + 1):
        net.add_robot(f"r{i}", (2.0 * i, 1.0))
    return net


def first_leader(net: SimNet) -> str:
    """The society's leader, once every robot knows it."""
    assert net.run_until(lambda: len(net.leaders()) == 1 and len(
        {r.core.society.leader for r in net.robots.values()}) == 1, 5.0)
    return net.leaders()[0]


def deep_sweep(level: int = 64, task_id: str = "deep") -> Task:
    return Task(id=task_id, kind="sweep", level=level, params={"x0": 0, "y0": 0, "x1": 20, "y1": 20})


def answers(net: SimNet, task_id: str, client: str = "client") -> list:
    return [m for m in net.clients.get(client, []) if getattr(m, "task_id", None) == task_id]


@pytest.mark.parametrize("task", [
    Task(id="deep", kind="sweep", params={"x0": 0, "y0": 0, "x1": 20, "y1": 20}).model_copy(update={"level": 64}),
    Task(id="x" * 127, kind="sweep", params={"x0": 0, "y0": 0, "x1": 20, "y1": 20}),
], ids=["level-64", "id-127"])
def test_a_submit_whose_plan_cannot_be_built_is_rejected_and_the_society_goes_on(task: Task) -> None:
    net = society(4, seed=3)
    first_leader(net)
    net.submit(task)
    net.run_for(1.0)
    (rejected,) = {m.kind for m in answers(net, task.id)}
    assert rejected == "rejected"
    reason = next(m.reason for m in answers(net, task.id))
    assert ("level 0" in reason) if task.level else ("plan of" in reason and "id" in reason), reason
    ok = Task(id="after", kind="visit", params={"x": 1.0, "y": 1.0})
    net.submit(ok)
    assert net.run_until(lambda: net.task_state("after") == "done", 20.0)


def test_a_call_carrying_an_unplannable_task_is_refused_by_every_bidder_and_nobody_dies() -> None:
    net = society(4, seed=5)
    leader = first_leader(net)
    term = net.robots[leader].core.society.leader_term
    cfp = CallForProposals(msg_id=f"{leader}:forged", sender=leader, term=term, team="society", auction_id="a-x",
                           items=(deep_sweep(),), deadline_s=0.5)
    net.inject(cfp)
    net.run_for(1.0)
    for rid, r in net.robots.items():
        if rid != leader:
            assert r.core.stats["kind_error.plan"] >= 1, rid
    ok = Task(id="after", kind="visit", params={"x": 1.0, "y": 1.0})
    net.submit(ok)
    assert net.run_until(lambda: net.task_state("after") == "done", 20.0)


def test_a_thin_endless_sweep_is_refused_at_its_params_never_driven() -> None:
    thin = Task(id="thin", kind="sweep", params={"x0": 0, "y0": 0, "x1": 0.001, "y1": 60000, "lane_m": 0.2})
    with pytest.raises(ValueError, match="lanes"):
        kind_of(thin).params(thin)
    net = society(3, seed=1)
    first_leader(net)
    net.submit(thin)
    net.run_for(1.0)
    assert {m.kind for m in answers(net, "thin")} == {"rejected"}
    assert f"at most {MAX_LANES}" in answers(net, "thin")[0].reason


def test_an_award_meant_for_another_robot_is_never_confirmed_or_executed() -> None:
    net = society(3, seed=2)
    leader = first_leader(net)
    other = next(r for r in net.robots if r != leader)
    victim = next(r for r in net.robots if r not in (leader, other))
    term = net.robots[leader].core.society.leader_term
    award = Award(msg_id=f"{leader}:forged", sender=leader, term=term, team="society", to=other, auction_id="a-1",
                  task=Task(id="stolen", kind="visit", params={"x": 2.0, "y": 2.0}), price=1.0)
    net.inject(award, to=victim)  # delivered to the wrong inbox
    net.run_for(1.0)
    assert not any(e.name == "confirmed" and e.robot == victim for e in net.log)
    assert net.robots[victim].core.stats["refused.not_addressed"] == 1


def test_a_forged_far_term_is_refused_and_later_real_calls_are_still_answered() -> None:
    net = society(4, seed=4)
    leader = first_leader(net)
    forged = CallForProposals(msg_id=f"{leader}:forged", sender=leader, term=10**12, team="society",
                              auction_id="a-f", items=(Task(id="f", kind="visit", params={"x": 0, "y": 0}),),
                              deadline_s=0.5)
    net.inject(forged)
    net.run_for(0.5)
    assert all(r.core.society.term < 100 for r in net.robots.values())
    assert sum(r.core.stats["refused.society_term"] for r in net.robots.values()) >= 3
    ok = Task(id="after", kind="visit", params={"x": 1.0, "y": 1.0})
    net.submit(ok)
    assert net.run_until(lambda: net.task_state("after") == "done", 20.0)


def test_a_forged_far_term_in_a_team_call_does_not_silence_that_team() -> None:
    net = society(5, seed=6)
    first_leader(net)
    for rid in net.robots:  # a call for a team that does not exist yet, far ahead
        net.inject(CallForProposals(msg_id=f"{rid}:forged", sender="r1", term=10**12, team="area", auction_id="a",
                                    items=(Task(id="z", kind="visit", params={"x": 0, "y": 0}),), deadline_s=0.5),
                   to=rid)
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "max_area_alone": 64}))
    assert net.run_until(lambda: net.task_state("area") == "done", 120.0)
    assert sum(r.core.stats["refused.term_ahead"] for r in net.robots.values()) >= 1


def test_sightings_from_anyone_are_kept_only_for_claimed_targets_and_bounded() -> None:
    net = society(3, seed=7)
    first_leader(net)
    for i in range(MAX_SIGHTINGS + 50):
        net.inject(Sighting(msg_id=f"mallory:{i}", sender="mallory", target=f"ghost{i}", x=1.0, y=1.0))
    net.run_for(0.5)
    for r in net.robots.values():
        assert len(r.core.sightings) == 0
        assert r.core.stats["refused.not_member"] >= MAX_SIGHTINGS
    core = net.robots["r1"].core
    for i in range(MAX_SIGHTINGS + 50):  # our own sensing of many targets: bounded too
        core.target_seen(f"box{i}", "box", 1.0, 1.0, 0.0, 0.0, net.now)
    assert len(core.sightings) == MAX_SIGHTINGS


def test_a_slow_close_does_not_expire_the_award_it_makes() -> None:
    """The close blocks for 0.6 s of the driver's time (a first-time import) before its awards leave; their
    confirmation deadline (0.5 s) runs from when they left, so no subtask gets a second holder."""
    net = society(6, seed=8)
    first_leader(net)

    def call_time(robot: str, effects: list) -> float:
        return 0.6 if any(isinstance(e, Record) and e.name == "auction_closed" for e in effects) else 0.0

    net.call_time = call_time
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "max_area_alone": 64}))
    assert net.run_until(lambda: net.task_state("area") == "done", 240.0)
    holders: dict[str, set[str]] = {}
    for e in net.log:
        if e.name == "confirmed":
            holders.setdefault(e.data["task"], set()).add(e.robot)
    assert holders and all(len(h) == 1 for h in holders.values()), holders
    assert not any(e.name == "released" and "award withdrawn" in e.data.get("reason", "") for e in net.log)


class Faulty(TaskKind):
    """A user's kind whose plug-in code raises: its price, its plan, or builds a broken plan."""

    name = "faulty"
    skill = "visit"
    Params = VisitParams

    def price(self, ctx, task: Task) -> float:
        if task.params.get("x") == 1.0:
            raise ZeroDivisionError("the plug-in's own bug")
        return float("nan") if task.params.get("x") == 2.0 else 1.0

    def plan(self, task: Task, profile, attempt: int = 0) -> Plan | None:
        if task.params.get("x") == 3.0:
            return Plan((task,))  # its own task as its subtask: would loop forever
        return None

    def waypoints(self, task: Task) -> list[tuple[float, float]]:
        return [(float(task.params["x"]), 0.0)]


def test_a_users_kind_registered_without_touching_the_core_runs_and_its_errors_are_refused() -> None:
    kinds = KindRegistry(DEFAULT_KINDS)
    kinds.register(Faulty())
    net = SimNet(seed=9, faults=Faults())
    for i in range(1, 4):
        net.add_robot(f"r{i}", (0.0, float(i)), kinds=kinds)
    first_leader(net)
    for x in (1.0, 2.0, 3.0, 5.0):
        net.submit(Task(id=f"f{int(x)}", kind="faulty", params={"x": x, "y": 0.0}))
    assert net.run_until(lambda: net.task_state("f5") == "done", 20.0)
    assert {m.kind for m in answers(net, "f3")} == {"rejected"}  # the leader could not build its plan
    net.run_for(10.0)
    assert net.task_state("f1") == "failed" and net.task_state("f2") == "failed"  # nobody could price them
    stats = sum((r.core.stats for r in net.robots.values()), start=type(net.robots["r1"].core.stats)())
    assert stats["kind_error.price"] >= 2 and stats["kind_error.plan"] >= 1


def test_a_misbehaving_kind_is_never_executed_as_something_else() -> None:
    kinds = KindRegistry([Visit()])
    net = SimNet(seed=10)
    for i in range(1, 3):
        net.add_robot(f"r{i}", (0.0, float(i)), kinds=kinds)
    first_leader(net)
    net.submit(Task(id="s", kind="sweep", params={"x0": 0, "y0": 0, "x1": 4, "y1": 4}))  # a kind they lack
    net.run_for(1.0)
    assert {m.kind for m in answers(net, "s")} == {"rejected"}
    assert "unknown task kind 'sweep'" in answers(net, "s")[0].reason


def test_a_forged_team_state_is_refused_and_never_taken_over() -> None:
    net = society(3, seed=11)
    first_leader(net)
    forged = TeamState(msg_id="mallory:1", sender="r3", term=1, team="ghost", to="r2", version=1,
                       task=Task(id="ghost", kind="visit", params={"x": 1.0, "y": 1.0}), parent="r1",
                       parent_team="society", parent_term=1, auction_id="a", price=1.0, members=("r2", "r3"))
    net.inject(forged, to="r2", sender="r3")
    net.run_for(0.1)
    net.crash("r3")  # the "leader" of the forged team goes: nobody may take the team over
    net.run_for(5.0)
    r2 = net.robots["r2"].core
    assert r2.stats["refused.not_team_leader"] == 1 and "ghost" not in r2.teams.states
    assert not any(e.name == "team_elected" for e in net.log)


def test_a_team_leader_is_not_deposed_by_a_state_from_outside_its_team_or_for_another_award() -> None:
    net = society(4, seed=11)
    first_leader(net)
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 8, "y1": 8, "max_area_alone": 16}))
    assert net.run_until(lambda: any(e.name == "team_formed" and e.data["team"] == "area" for e in net.log), 10.0)
    net.run_for(1.0)  # its members hold their leaves and have its state
    (formed,) = [e for e in net.log if e.name == "team_formed" and e.data["team"] == "area"]
    boss = net.robots[formed.robot].core
    outsider = "r9"  # never a member of the team
    member = next(r for r in boss.formation.teams["area"].known if r != formed.robot)
    head = dict(team="area", to=formed.robot, version=0, task=boss.formation.teams["area"].held.task,
                parent="r1", parent_team="society", parent_term=1, price=1.0, members=(outsider,))
    net.inject(TeamState(msg_id="mallory:1", sender=outsider, term=formed.term + 1, auction_id=formed.data["award"],
                         **head), to=formed.robot, sender=outsider)
    net.inject(TeamState(msg_id="mallory:2", sender=member, term=formed.term + 1, auction_id="another", **head),
               to=formed.robot, sender=member)
    net.inject(TeamState(msg_id="mallory:3", sender=member, term=formed.term + 100, auction_id=formed.data["award"],
                         **head), to=formed.robot, sender=member)
    net.run_for(0.2)
    assert boss.stats["refused.not_successor"] == 3
    assert "area" in boss.formation.teams and not any(e.name == "stepped_down" for e in net.log)


def test_an_early_book_waits_for_its_leadership_and_a_member_claiming_far_terms_cannot_push_it_out() -> None:
    """A whole book of a leadership a robot has not heard elected yet is kept for it (its Elected can come a
    moment later), one per member: another member's books, of a near or a forged far term, neither replace
    it nor are kept beyond their bound, and a stranger's book is never kept."""
    from robot_agent.core.node import MAX_EARLY_BOOKS
    from robot_agent.core.society import MAX_TERM_AHEAD
    from schemas import Elected, GoalRecord, SocietyBook

    net = society(4, seed=5)
    boss = first_leader(net)
    follower, heir, rogue = [r for r in sorted(net.robots) if r != boss][:3]
    core = net.robots[follower].core
    t = core.society.leader_term
    task = Task(id="kept", kind="visit", params={"x": 1.0, "y": 1.0})

    def book(sender: str, term: int, n: int) -> SocietyBook:
        return SocietyBook(msg_id=f"{sender}:b{n}", sender=sender, term=term, version=n, goals=(
            GoalRecord(task=task, state="confirmed", holder=sender, price=1.0, auction_id=f"a{n}"),))

    kept, refused = core.stats["dropped.book_early"], core.stats["refused.not_society_leader"]
    core.receive(book(heir, t + 1, 7), net.now)
    for n in range(3 * MAX_EARLY_BOOKS):  # a rogue member's newer terms, near and far
        core.receive(book(rogue, t + 2 + n, 100 + n), net.now)
    core.receive(book(rogue, t + MAX_TERM_AHEAD * 10, 999), net.now)
    core.receive(book("mallory", t + 1, 5), net.now)
    assert core.stats["dropped.book_early"] - kept == 1 + 3 * MAX_EARLY_BOOKS
    assert core.stats["refused.not_society_leader"] - refused == 2  # the forged far term and the stranger
    assert len(core._early_books) <= MAX_EARLY_BOOKS
    core.receive(Elected(msg_id=f"{heir}:e", sender=heir, term=t + 1, score=1e9), net.now)
    assert core.society.leader == heir and core.society.leader_term == t + 1
    assert core.book is not None and core.book.sender == heir and core.book.version == 7
    assert heir not in core._early_books and all(b.term > t + 1 for b in core._early_books.values())
