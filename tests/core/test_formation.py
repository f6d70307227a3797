"""Recursive formation on the simulated network: levels, norms, relations, adjustment and escalation."""

from __future__ import annotations

import random

import pytest

from hwrom.cli.org import assemble, levels
from robot_agent.kinds import Plan, TaskKind, Visit, VisitParams, register
from robot_agent.simnet import SimNet
from schemas import Norms, Relation, Task


def society(n: int, seed: int = 0, size: float = 32.0, norms: Norms = Norms()) -> SimNet:
    rng = random.Random(seed)
    net = SimNet(seed=seed, norms=norms)
    for i in range(n):
        net.add_robot(f"r{i:02d}", (rng.uniform(0, size), rng.uniform(0, size)))
    net.run_for(2.0)
    return net


def tree(net: SimNet):
    return assemble([n for r in net.robots.values() if r.alive for n in r.core.org_nodes()])


def held_body_tasks(net: SimNet) -> dict[str, list[str]]:
    return {rid: [h.task.id for h in r.core.contractor.held if not h.leading] for rid, r in net.robots.items()}


class Composite(TaskKind):
    """A test tactic: splits into the given visit subtasks with the given relations."""

    skill = "visit"
    Params = VisitParams
    relation = "parallel"
    sub_kind = "visit"
    parts = 2

    def plan(self, task, profile, attempt=0):
        prefix = f"{task.id}." if attempt == 0 else f"{task.id}.r{attempt}-"
        subs = tuple(Task(id=f"{prefix}{i}", kind=self.sub_kind, params={"x": 1.0 * i, "y": 0.0},
                          parent=task.id, level=task.level + 1) for i in range(self.parts))
        rels = tuple(Relation(kind=self.relation, a=subs[i].id, b=subs[i + 1].id) for i in range(self.parts - 1))
        return Plan(subs, rels)

    def waypoints(self, task):
        p = self.params(task)
        return [(p.x, p.y)]


class PairKind(Composite):
    name = "pair"


class ChainKind(Composite):
    name = "chain"
    relation = "sequence"
    parts = 3


class DiveParams(VisitParams):
    pass


class Dive(Visit):
    name = "dive"
    skill = "dive"  # nobody has it
    Params = DiveParams


class Expedition(Composite):
    name = "expedition"
    sub_kind = "dive"


for k in (PairKind(), ChainKind(), Dive(), Expedition()):
    register(k)


def test_a_large_sweep_forms_at_least_three_levels_and_is_done():
    net = society(20, seed=1)
    net.submit(Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 32, "y1": 32}))
    assert net.run_until(lambda: net.task_state("area") == "confirmed", 30)
    leaves = lambda: sum(1 for e in net.log if e.name == "confirmed" and e.data["task"].count(".") == 2)  # noqa: E731
    assert net.run_until(lambda: leaves() == 16, 60)
    t = tree(net)
    assert levels(t) >= 3
    assert t.level == 0 and t.children[0].level == 1 and t.children[0].children[0].level == 2
    assert net.run_until(lambda: net.task_state("area") in ("done", "failed"), 3000)
    assert net.task_state("area") == "done"
    teams = [e for e in net.log if e.name == "team_formed"]
    assert len(teams) == 5 and {e.data["level"] for e in teams} == {1, 2}
    # leaders also do work: some robot leads a level-2 team and sweeps a leaf of it
    assert any(e.robot == e2.robot for e in teams for e2 in net.log
               if e2.name == "confirmed" and e2.data["task"].startswith(e.data["team"] + "."))


def test_parallel_pair_never_goes_to_one_robot_even_when_busy_robots_may_bid():
    net = society(3, seed=2, norms=Norms(bid_while_busy=True))
    for i in range(4):
        net.submit(Task(id=f"p{i}", kind="pair", params={"x": 1.0, "y": 1.0}))
    assert net.run_until(lambda: all(net.task_state(f"p{i}") == "done" for i in range(4)), 3000)
    for i in range(4):
        doers = {e.robot for e in net.log if e.name == "confirmed" and e.data["task"].startswith(f"p{i}.")}
        assert len(doers) == 2, (i, doers)


def test_busy_winners_do_not_bid_and_never_hold_two_tasks():
    net = society(3, seed=3)
    for i in range(6):
        net.submit(Task(id=f"v{i}", kind="visit", params={"x": 30.0, "y": 1.0 * i}))
    most = 0
    while not all(net.task_state(f"v{i}") == "done" for i in range(6)) and net.now < 3000:
        net.run_for(0.5)
        most = max(most, max(len(v) for v in held_body_tasks(net).values()))
    assert most == 1
    assert any(e.data["bidders"] < 3 for e in net.log if e.name == "cfp")  # holders were not even called


def test_sequence_members_start_after_their_predecessor_is_done():
    net = society(4, seed=4)
    net.submit(Task(id="c", kind="chain", params={"x": 1.0, "y": 1.0}))
    assert net.run_until(lambda: net.task_state("c") == "done", 3000)
    t = {(e.name, e.data.get("task")): e.t for e in net.log if e.name in ("awarded", "goal_done")}
    assert t[("awarded", "c.1")] >= t[("goal_done", "c.0")]
    assert t[("awarded", "c.2")] >= t[("goal_done", "c.1")]


def test_failed_rounds_raise_income_then_escalate_to_the_level_above():
    norms = Norms(max_rounds=2, cfp_timeout_s=0.2)
    net = society(4, seed=5, norms=norms)
    net.submit(Task(id="x", kind="expedition", params={"x": 1.0, "y": 1.0}, reward=1.0))
    assert net.run_until(lambda: net.task_state("x") in ("done", "failed"), 3000)
    assert net.task_state("x") == "failed"
    final = [s for s in net.status if getattr(s, "task_id", "") == "x"][-1]
    assert "lacks skill dive" in final.reason
    adjusted = [e for e in net.log if e.name == "adjusted"]
    assert adjusted and all(e.data["reward"] > 1.0 for e in adjusted)  # step 9: income raised
    replans = [e for e in net.log if e.name == "replanned"]
    failed_teams = [e for e in net.log if e.name == "team_failed"]
    # each leader re-decomposed once, then reported up; the society gave up after its rounds
    assert len(replans) == len(failed_teams) == norms.max_rounds


def test_the_first_finder_organises_and_simultaneous_finders_settle_on_the_lower_id():
    net = society(6, seed=7)
    net.sight("r04", "e1", 10.0, 10.0)
    net.sight("r02", "e1", 10.0, 10.0)  # the same instant: r02 has the lower id
    assert net.run_until(lambda: net.task_state("capture-e1") == "done", 300)
    organisers = {e.robot for e in net.log if e.name == "organising"}
    assert organisers == {"r02"}
    assert any(e.robot == "r04" and e.name == "claim_yielded" for e in net.log)
    slots = {e.data["task"]: e.robot for e in net.log if e.name == "confirmed" and e.data["task"].startswith("capture-e1.")}
    assert len(slots) == 3 and len(set(slots.values())) == 3  # parallel slots, distinct robots
    leader = net.leaders()[0]
    goal = net.robots[leader].core.managers["society"].goals["capture-e1"]
    assert goal.holder == "r02"


def test_several_evaders_give_concurrent_teams():
    net = society(9, seed=8)
    for i, finder in enumerate(["r01", "r04", "r07"]):
        net.sight(finder, f"e{i}", 5.0 * i, 5.0)
    assert net.run_until(lambda: all(net.task_state(f"capture-e{i}") == "done" for i in range(3)), 600)
    teams = {e.data["team"]: e.robot for e in net.log if e.name == "team_formed"}
    assert teams == {"capture-e0": "r01", "capture-e1": "r04", "capture-e2": "r07"}


def test_a_long_lived_leader_forgets_old_finished_teams_but_keeps_recent_ones():
    from robot_agent.core.formation import KEEP_FINISHED_TEAMS

    net = society(4, seed=9)
    n = KEEP_FINISHED_TEAMS + 6
    for i in range(n):  # one after another, as a long-lived society gets its work
        net.submit(Task(id=f"p{i:02d}", kind="pair", params={"x": 1.0, "y": 1.0}))
        assert net.run_until(lambda: net.task_state(f"p{i:02d}") == "done", net.now + 300), i
    led = {rid: set(r.core.formation.teams) for rid, r in net.robots.items()}
    formed = [e for e in net.log if e.name == "team_formed"]
    assert len(formed) == n  # every pair was decomposed and led by someone
    assert all(len(teams) <= KEEP_FINISHED_TEAMS for teams in led.values())
    assert all(set(r.core.managers) - {"society"} <= led[rid] for rid, r in net.robots.items())
    # the most recent team of each leader is still in its organisation view
    last = {e.robot: e.data["team"] for e in formed}
    for rid, team in last.items():
        assert team in led[rid]
        assert any(node.id_ros == f"ros-{team}" for node in net.robots[rid].core.org_nodes())


@pytest.mark.parametrize(("n", "seed"), [(2, 1), (2, 2), (3, 1)])
def test_a_team_short_of_robots_does_its_parts_one_after_another_and_cancels_no_work_under_way(n: int, seed: int):
    """Four parallel parts, two or three robots: a team that cannot staff its parts waits, then runs them in
    sequence. It re-decomposes with fewer parts only before any part began (that starts the team over).
    Before, every staff deadline cancelled the parts under way for a fewer-parts plan, again and again:
    two robots never finished. And a deadline nobody cleared left a timer due for ever: the simulation
    (``MAX_TIMER_STORM``) now calls that an error, as a real process spinning on it is one."""
    net = SimNet(seed=seed)
    for i in range(1, n + 1):
        net.add_robot(f"r{i:02d}", (1.5 * i, 1.0))
    area = Task(id="area", kind="sweep", params={"x0": 0, "y0": 0, "x1": 16, "y1": 16, "max_area_alone": 64})
    net.run_for(2.0)
    net.submit(area)
    assert net.run_until(lambda: net.task_state("area") == "done", 600.0), net.task_state("area")
    cancelled = [e for e in net.log if e.name == "released" and "re-decomposed" in e.data.get("reason", "")]
    assert not cancelled
    assert [e for e in net.log if e.name == "serialised"]
