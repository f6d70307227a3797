"""The society election explored exhaustively, on the product's own Society objects (tests/core/explore.py).

Every schedule of deliveries (in any order), duplicates, crashes and partitions up to a bounded depth must
give each term at most one leader and never lower a robot's term; and with the majority counted over the
live robots a robot knows (the election before the roster), the same explorer must find two leaders of one
term: the proof that it looks where a split brain would be.
"""

from __future__ import annotations

import dataclasses
import os

import pytest

from robot_agent.core.society import ElectionTimes, Society

from .explore import Budget, Violation, apply, explore, new_world, settle

#: a patience shorter than usual makes an election a few steps shorter (safety holds for any times)
TIMES = ElectionTimes(grace_s=0.4, window_s=0.2, patience_s=0.1)


def live_majority(monkeypatch) -> None:
    """The mutation: voters are the live robots each robot knows, not the roster."""
    monkeypatch.setattr(Society, "_electorate", lambda self: frozenset(self.members))


#: deeper runs for a look by hand: HWROM_EXPLORE_DEPTH=2 adds two steps to every budget (minutes, not seconds)
MORE = int(os.environ.get("HWROM_EXPLORE_DEPTH", "0"))


@pytest.mark.parametrize("n, settled, budget", [
    (3, False, Budget(depth=8, dups=0, crashes=0, cuts=1)),  # the first election, a partition anywhere in it
    (3, False, Budget(depth=6, dups=1, crashes=1, cuts=0)),  # ... a crash and a duplicate
    (3, True, Budget(depth=6, dups=0, crashes=1, cuts=1)),  # a working leader crashed or cut off: term 2 on
    (5, False, Budget(depth=4, dups=0, crashes=0, cuts=1)),
])
def test_every_schedule_elects_at_most_one_leader_per_term_and_terms_only_grow(n, settled, budget):
    budget = dataclasses.replace(budget, depth=budget.depth + MORE)
    start = settle(new_world(n, TIMES)) if settled else None
    res = explore(n, budget, TIMES, start=start)
    assert res.violation is None, (res.violation, res.trace)
    assert res.worlds > 500  # (it explored something)
    if n == 3:
        assert max(res.terms_led) >= (2 if settled else 1)  # the depth reaches elections won


def test_the_explorer_finds_the_split_brain_of_a_majority_of_the_live_robots(monkeypatch):
    live_majority(monkeypatch)
    res = explore(3, Budget(depth=8, dups=0, crashes=0, cuts=1), TIMES)
    assert res.violation is not None and "two leaders" in res.violation
    assert any(step[0] == "partition" for step in res.trace)  # each side a majority of what it sees


def test_the_split_brain_trace_elects_one_leader_on_the_roster(monkeypatch):
    """The very schedule that splits the live-majority election, replayed on the roster: no second leader."""
    with monkeypatch.context() as m:
        live_majority(m)
        trace = explore(3, Budget(depth=8, dups=0, crashes=0, cuts=1), TIMES).trace
    assert trace
    w = new_world(3, TIMES)
    for step in trace:
        try:
            w = apply(w, step)
        except StopIteration:  # a step the roster's run no longer offers (a message it never sent)
            break
        except Violation as exc:  # pragma: no cover - the failure this test is for
            pytest.fail(str(exc))
    assert all(len(led) == 1 for led in w.leaders.values())
