"""Hypothesis drives the whole core through random schedules of joins, crashes, tasks and time.

Invariants, checked after every step: at most one live leader per term; terms only
grow at every robot; no goal held by two live robots once settled. At the end
every submitted task is done.
"""

from __future__ import annotations

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from robot_agent.simnet import Faults, SimNet
from schemas import Task


class Society(RuleBasedStateMachine):
    @initialize(seed=st.integers(0, 10_000), drop=st.sampled_from([0.0, 0.03]), dup=st.sampled_from([0.0, 0.1]))
    def start(self, seed, drop, dup):
        self.net = SimNet(seed=seed, faults=Faults(drop=drop, duplicate=dup, delay=(0.0002, 0.02)))
        self.n = 0
        self.tasks: list[str] = []
        self.terms: dict[str, int] = {}
        for _ in range(3):
            self.add_robot(x=float(self.n), y=0.0)

    def live(self) -> list[str]:
        return [r for r, v in self.net.robots.items() if v.alive]

    @rule(x=st.floats(0, 30), y=st.floats(0, 30))
    def add_robot(self, x, y):
        self.n += 1
        self.net.add_robot(f"r{self.n:03d}", (x, y))

    def keeps_voters(self, robot: str) -> bool:
        """Does every roster a live robot holds keep a live majority without ``robot``? (Progress needs one:
        a society that lost most of its voters for good elects nobody, and must not.)"""
        live = set(self.live()) - {robot}
        rosters = {r.core.society.roster for r in self.net.robots.values() if r.alive}
        return all(ro is not None and len(ro.voters & live) >= ro.majority() for ro in rosters)

    @precondition(lambda self: len(self.live()) > 2)
    @rule(which=st.integers(0, 100))
    def crash(self, which):
        live = self.live()
        robot = live[which % len(live)]
        if self.keeps_voters(robot):
            self.net.crash(robot)

    @rule(x=st.floats(0, 30), y=st.floats(0, 30))
    def submit(self, x, y):
        tid = f"t{len(self.tasks)}"
        self.tasks.append(tid)
        self.net.submit(Task(id=tid, kind="visit", params={"x": x, "y": y}))

    @rule(seconds=st.floats(0.01, 5.0))
    def advance(self, seconds):
        self.net.run_for(seconds)

    @invariant()
    def one_leader_per_term(self):
        assert self.net.leader_overlaps() == []

    @invariant()
    def terms_only_grow(self):
        for rid, r in self.net.robots.items():
            t = r.core.society.term
            assert t >= self.terms.get(rid, 0)
            self.terms[rid] = t

    def teardown(self):
        net = self.net
        # settle: everything submitted ends done while robots remain
        assert net.run_until(lambda: all(net.task_state(t) == "done" for t in self.tasks), net.now + 2000), \
            {t: net.task_state(t) for t in self.tasks}
        holders: dict[str, list[str]] = {}
        for rid in self.live():
            for h in net.robots[rid].core.contractor.held:
                holders.setdefault(h.task.id, []).append(rid)
        assert all(len(v) <= 1 for v in holders.values()), holders


TestSociety = Society.TestCase
TestSociety.settings = settings(max_examples=25, stateful_step_count=20, deadline=None)
