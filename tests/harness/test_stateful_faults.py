"""Hypothesis drives the core on the simulated network through kills, freezes, radio silence,
partitions and their healing, newcomers, drops, duplicates and delays; the harness's checker judges
the history.

After every step: the safety invariants (one leader per term, terms never go back). At the
end, every fault healed and time given: every invariant, the time-bounded ones included.
"""

from __future__ import annotations

import random

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule

from hwrom.harness.check import Limits, check, one_leader_per_term, terms_monotonic
from hwrom.harness.sim import SIM_EPOCH, HarnessSimNet, history
from robot_agent.simnet import Faults, make_profile
from schemas import Task


class FaultySociety(RuleBasedStateMachine):
    #: each kind of fault on or off (the classes below: kills alone, with freezes and drops, everything)
    FREEZES = True
    SILENCE = True  #: radio silence (partitions of one)
    DROPS = True
    JOINS = True  #: newcomers join while others are frozen or silent
    PARTITIONS = True  #: the society cut in two and healed
    EXEMPT: frozenset[str] = frozenset()  #: invariants not judged at the end

    @initialize(seed=st.integers(0, 10_000), drop=st.sampled_from([0.0, 0.02]), dup=st.sampled_from([0.0, 0.1]))
    def start(self, seed, drop, dup):
        drop = drop if self.DROPS else 0.0
        self.net = HarnessSimNet(seed=seed, faults=Faults(drop=drop, duplicate=dup, delay=(0.0002, 0.02)))
        self.faults: list[dict] = []
        self.tasks: list[str] = []
        self.n = 0
        for _ in range(4):
            self._add()

    def _add(self) -> None:
        self.n += 1
        rid = f"r{self.n:02d}"
        self.net.add_robot(rid, (3.0 * self.n, 0.0), profile=make_profile(rid))

    def _record(self, action: str, target: str, **data) -> None:
        self.faults.append({"ts": SIM_EPOCH + self.net.now, "robot": "harness", "term": 0, "name": "fault",
                            "data": {"action": action, "target": target, **data}})

    def running(self) -> list[str]:
        return [r for r, v in self.net.robots.items() if v.alive]

    def history(self) -> list[dict]:
        return history(self.net, self.faults)

    def keeps_voters(self, robot: str) -> bool:
        """Does every roster a live robot holds keep a live majority without ``robot``? Kills here are for
        good, and a society that lost most of its voters for good elects nobody (and must not)."""
        live = set(self.running()) - {robot}
        rosters = {r.core.society.roster for r in self.net.robots.values() if r.alive}
        return all(ro is not None and len(ro.voters & live) >= ro.majority() for ro in rosters)

    @precondition(lambda self: len(self.running()) > 2)
    @rule(which=st.integers(0, 100))
    def kill(self, which):
        live = self.running()
        rid = live[which % len(live)]
        if not self.keeps_voters(rid):
            return
        self._record("kill", rid)
        self.net.crash(rid)

    @precondition(lambda self: self.FREEZES and len(self.running()) > 2)
    @rule(which=st.integers(0, 100))
    def pause(self, which):
        live = self.running()
        rid = live[which % len(live)]
        self._record("pause", rid)
        self.net.pause(rid)

    @precondition(lambda self: bool(self.net.frozen))
    @rule(which=st.integers(0, 100))
    def resume(self, which):
        frozen = sorted(self.net.frozen)
        rid = frozen[which % len(frozen)]
        self._record("resume", rid)
        self.net.resume(rid)

    @precondition(lambda self: self.SILENCE)
    @rule(which=st.integers(0, 100), on=st.booleans())
    def radio(self, which, on):
        ids = sorted(self.net.robots)
        rid = ids[which % len(ids)]
        self._record("radio", rid, active=on)
        (self.net.silent.add if on else self.net.silent.discard)(rid)

    @precondition(lambda self: self.PARTITIONS)
    @rule(which=st.integers(0, 2**16), minority=st.booleans())
    def partition(self, which, minority):
        """Cut the society in two (the radio's groups: tokens stay, as on real processes); a new cut
        replaces the last."""
        ids = sorted(self.net.robots)
        size = max(1, (len(ids) - 1) // 2) if minority else len(ids) // 2 + 1
        side = set(random.Random(which).sample(ids, size))
        self.heal()
        for rid in sorted(side):
            self._record("partition", rid, active=True, value=1)
            self.net.groups[rid] = 1

    @precondition(lambda self: self.PARTITIONS)
    @rule()
    def heal(self):
        for rid in sorted(self.net.groups):
            self._record("partition", rid, active=False)
        self.net.groups.clear()

    @precondition(lambda self: self.JOINS or not self.FREEZES)
    @rule()
    def join(self):
        self._add()

    @rule(x=st.floats(0, 30), y=st.floats(0, 30))
    def submit(self, x, y):
        tid = f"t{len(self.tasks)}"
        self.tasks.append(tid)
        self.net.submit(Task(id=tid, kind="visit", params={"x": x, "y": y}))

    @rule(seconds=st.floats(0.01, 4.0))
    def advance(self, seconds):
        self.net.run_for(seconds)

    @invariant()
    def safety(self):
        h = self.history()
        assert one_leader_per_term(h) == [], one_leader_per_term(h)[0].message
        assert terms_monotonic(h) == [], terms_monotonic(h)[0].message

    def teardown(self):
        if not hasattr(self, "net"):
            return
        for rid in sorted(self.net.frozen):
            self._record("resume", rid)
            self.net.resume(rid)
        self.net.silent.clear()
        self.heal()
        self.net.run_until(lambda: all(self.net.task_state(t) in ("done", "failed") for t in self.tasks), 600)
        self.net.run_for(10.0)  # past every bound, so nothing is left pending
        h = self.history()
        # orphans judged as "eventually": with few robots all busy, a re-award waits for a free one
        span = float(h[-1]["ts"]) - float(h[0]["ts"]) if h else 1.0
        res = check(h, Limits(settle_s=2.0, reaward_s=span + 1.0))
        assert res.pending_orphans == 0 or "orphans_reawarded" in self.EXEMPT, "an orphan never taken up again"
        found = [v for v in res.violations if v.invariant not in self.EXEMPT]
        assert not found, [(v.message, [(round(w["ts"] - SIM_EPOCH, 3), w["robot"], w["name"], w["data"])
                                        for w in v.witnesses]) for v in found[:3]]


class Crashes(FaultySociety):
    """Kills, joins, duplicates and delays: every invariant."""

    FREEZES = False
    SILENCE = False
    DROPS = False
    PARTITIONS = False


Crashes.TestCase.settings = settings(max_examples=50, stateful_step_count=25, deadline=None,
                                     suppress_health_check=[HealthCheck.too_slow])
test_crashes_joins_duplicates_and_delays = Crashes.TestCase


class FreezesAndDrops(FaultySociety):
    """Kills, freezes past the lease and back, dropped, duplicated and delayed messages: every invariant."""

    SILENCE = False
    JOINS = False
    PARTITIONS = False


FreezesAndDrops.TestCase.settings = settings(max_examples=30, stateful_step_count=25, deadline=None,
                                             suppress_health_check=[HealthCheck.too_slow])
test_kills_freezes_drops_duplicates_and_delays = FreezesAndDrops.TestCase


# Everything at once: kills, freezes, radio silence, partitions (the radio's groups) and their healing,
# newcomers joining beside frozen or silent robots, drops, duplicates and delays.
class TestFreezesSilencePartitionsAndDrops(FaultySociety.TestCase):
    settings = settings(max_examples=40, stateful_step_count=25, deadline=None,
                        suppress_health_check=[HealthCheck.too_slow])


def _replay(steps: list[tuple[str, dict]]) -> None:
    state = FreezesAndDrops()
    for name, kw in steps:
        getattr(state, name)(**kw)
        state.safety()
    state.teardown()


def test_kills_and_freezes_that_split_every_election_found_by_the_machine():
    """Two examples the machine found on the core before a vote went to the newest replicated state (each
    replayed as hypothesis printed it): voters with older state voted by rank alone, themselves first, no
    candidate had a majority in any term, and a task was never done (a) or an orphan never taken up (b)."""
    adv = lambda s: ("advance", dict(seconds=s))  # noqa: E731
    _replay([("start", dict(seed=291, drop=0.0, dup=0.0)), adv(2.2140240353844898), adv(0.01), adv(0.3),
             ("submit", dict(x=6.712929024030293, y=1.0376136357933439)), ("pause", dict(which=13)), adv(0.01),
             adv(2.9308266325819488), adv(0.01), adv(0.01), adv(0.01), adv(0.01), ("resume", dict(which=0)),
             ("kill", dict(which=0)), adv(0.01), adv(2.3605694435052422), ("kill", dict(which=97)),
             ("submit", dict(x=4.818321733064087, y=0.0)), ("kill", dict(which=95)), adv(0.5599137555724032),
             ("kill", dict(which=75)), adv(1.71340054352436), ("kill", dict(which=63)), ("pause", dict(which=41))])
    _replay([("start", dict(seed=2405, dup=0.1, drop=0.0)), adv(0.01), ("pause", dict(which=77)),
             ("kill", dict(which=0)), adv(0.01), ("submit", dict(x=2.0, y=0.0)), adv(0.01),
             ("submit", dict(x=0.0, y=0.0)), ("resume", dict(which=99)), adv(2.645613326650237),
             ("submit", dict(x=3.04864147460799, y=0.001)), adv(0.01), adv(0.01),
             ("submit", dict(x=3.7366473968465637, y=0.0)), adv(0.01), ("kill", dict(which=0)),
             ("submit", dict(x=15.978286001104228, y=3.7407927242287418)), ("kill", dict(which=50)),
             ("submit", dict(x=29.77037161054858, y=29.999999999999996)), adv(0.14974774945812389),
             adv(0.9339106129196131), adv(0.010000000000000002), ("pause", dict(which=50))])
