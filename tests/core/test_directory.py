"""What a robot knows of the others: the bounds on their bids hold wherever they may have gone."""

from __future__ import annotations

import math
import random
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_agent.core.directory import HEARSAY_BUSY_S, Directory
from robot_agent.core.assign import NO_BID, least_total
from robot_agent.core.manager import Auction, Manager
from robot_agent.core.outbox import Outbox
from robot_agent.core.plugins import KindGuard
from robot_agent.kinds import DEFAULT_KINDS
from robot_agent.kinds.base import BidContext
from robot_agent.simnet import make_profile
from schemas import Motion, Norms, Task

GUARD = KindGuard(DEFAULT_KINDS, "me", Counter())


def goals() -> list[Task]:
    sweep = Task(id="s", kind="sweep", params={"x0": 0.0, "y0": 0.0, "x1": 16.0, "y1": 16.0})  # decomposes
    leaf = Task(id="l", kind="sweep", params={"x0": 20.0, "y0": 0.0, "x1": 28.0, "y1": 8.0})  # done alone
    return [sweep, leaf, Task(id="v", kind="visit", params={"x": -5.0, "y": 12.0})]


def bid(profile, pose, task) -> float:
    return GUARD.price(BidContext(profile=profile, pose=pose), task)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_a_bound_is_below_the_bid_from_anywhere_the_robot_may_have_reached(seed):
    rng = random.Random(seed)
    profiles = {f"r{i}": make_profile(f"r{i}", motion=Motion(max_speed=rng.choice([0.5, 1.0, 2.0])),
                                      organisation=rng.choice([0.2, 0.5, 0.9])) for i in range(6)}
    d = Directory("me", GUARD, profiles)
    now = 10.0
    truth = {}
    for r, prof in profiles.items():
        said = (rng.uniform(-20, 40), rng.uniform(-20, 40))
        heard = rng.uniform(0.0, now)
        drift = rng.choice([0.0, 0.3, None])
        d.heard(r, said, drift, heard)
        top = prof.capability.motion.max_speed
        reach = (drift if drift is not None else top) * (now - heard)
        if rng.random() < 0.4:  # it was given work later: it may have driven at its top speed since
            since = rng.uniform(heard, now)
            d.busy(r, since)
            reach = (drift if drift is not None else top) * (since - heard) + top * (now - since)
        angle, dist = rng.uniform(0, 2 * math.pi), rng.uniform(0, 1) * reach
        truth[r] = (said[0] + dist * math.cos(angle), said[1] + dist * math.sin(angle))
    robots = sorted(profiles)
    bound, guess, known = d.lower_bounds(robots, goals(), now)
    assert all(known)
    for i, r in enumerate(robots):
        for j, t in enumerate(goals()):
            assert bound[i][j] <= bid(profiles[r], truth[r], t) + 1e-9


def test_a_robot_that_did_not_move_is_guessed_exactly_and_bounded_just_below():
    prof = make_profile("a")
    d = Directory("me", GUARD, {"a": prof})
    d.heard("a", (3.0, -4.0), 0.0, 1.0)
    bound, guess, known = d.lower_bounds(["a"], goals(), 50.0)
    exact = [bid(prof, (3.0, -4.0), t) for t in goals()]
    assert guess[0] == pytest.approx(exact, rel=1e-9)
    assert all(e - 1e-4 <= b <= e for b, e in zip(bound[0], exact))


def test_what_a_robot_cannot_take_is_infinite_and_what_we_do_not_know_is_asked():
    d = Directory("me", GUARD, {"blind": make_profile("blind", skills=frozenset({"visit"})),
                                "lost": make_profile("lost")})
    d.heard("blind", (0.0, 0.0), 0.0, 0.0)
    bound, guess, known = d.lower_bounds(["blind", "lost", "stranger"], goals(), 1.0)
    assert math.isinf(bound[0][0]) and math.isinf(bound[0][1]) and math.isfinite(bound[0][2])
    assert known == [True, False, False]
    assert bound[2] == [0.0, 0.0, 0.0]  # no CR frame: nothing bounds it, it is called


def test_hearsay_of_work_expires_and_a_bid_or_a_free_clears_it():
    d = Directory("me", GUARD, {"a": make_profile("a")})
    d.busy("a", 1.0)
    assert d.believed_busy("a", "team", 1.0 + HEARSAY_BUSY_S - 0.1)
    assert not d.believed_busy("a", "team", 1.0 + HEARSAY_BUSY_S + 0.1)
    d.busy("a", 50.0, leads="t1")
    assert not d.believed_busy("a", "t1", 50.1)  # a team's leader may bid in its own team's calls
    d.parent["t1.2"] = "t1"
    assert not d.believed_busy("a", "t1.2", 50.1)  # ... and in those of the teams its team formed
    assert d.believed_busy("a", "other", 50.1)
    d.heard("a", (1.0, 1.0), 0.0, 50.2, free=True)
    assert not d.believed_busy("a", "other", 50.3)


def test_the_pruned_solver_finds_what_the_full_one_finds():
    rng = random.Random(1)
    pruned_runs = 0
    for _ in range(300):
        n, k = rng.randint(1, 59), rng.randint(1, 5)
        cost = [[NO_BID if rng.random() < 0.3 else round(rng.uniform(0, 10), 1) for _ in range(k)] for _ in range(n)]
        pruned_runs += n > k * k

        def value(pairs):
            assert all(cost[r][c] != NO_BID for r, c in pairs)
            return len(pairs), round(sum(cost[r][c] for r, c in pairs), 6), len({r for r, _ in pairs})

        full, pruned = value(least_total(cost)), value(Manager._solve(cost))
        assert full == pruned and pruned[0] == pruned[2]
    assert pruned_runs > 100  # most draws take the reduction to the k cheapest rows per goal


def test_a_call_names_the_next_robot_by_likely_bid_beyond_those_already_named():
    """The caller, where nobody knows, is named and likely the cheapest (its bound is the goal's cost
    from its entry point): the margin is then the robot after it, r1, not nobody."""
    profiles = {r: make_profile(r) for r in ("me", "r1", "r2", "r3")}
    d = Directory("me", GUARD, profiles)
    for i, r in enumerate(("r1", "r2", "r3"), start=1):
        d.heard(r, (3.0 * i, 0.0), 0.0, 0.0)
    m = Manager(Outbox("me"), "team", 1, Norms(), directory=d)
    items = [Task(id="v", kind="visit", params={"x": 0.0, "y": 0.0})]
    a = Auction(id="a", items=("v",), bidders=set(), deadline=None, opened=0.0)
    m._callees(a, {"me", "r1", "r2", "r3"}, items, 1.0)
    assert a.bidders == {"me", "r1"}
    assert a.candidates == ["r2", "r3"] and a.bounds[0][0] < a.bounds[1][0]
