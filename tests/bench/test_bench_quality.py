"""Quality benchmark: the core's single call is optimal, the hierarchy and baseline are never below it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hwrom.bench.quality import (
    VARIANTS,
    exhaustive_cost,
    hierarchy_instance,
    leaves_of,
    optimal_cost,
    rules,
    run_quality_bench,
    sequential_cost,
    single_level_instance,
    sweep_for,
)


@pytest.mark.parametrize("seed,n,k", [(1, 5, 3), (2, 6, 4), (3, 12, 7), (4, 30, 30)])
def test_one_call_awards_exactly_the_optimal_assignment(seed, n, k):
    r = single_level_instance(seed, n, k, exhaustive=k <= 4)
    assert math.isclose(r["ratio"], 1.0, rel_tol=1e-6)
    if k <= 4:
        assert r["exhaustive_agrees"]
    assert r["baseline"] >= 1.0 - 1e-9


def test_sequential_baseline_can_lose_to_the_optimum_but_never_beat_it():
    # robot 0 is the cheapest for task 0 but the only good one for task 1
    cost = np.array([[1.0, 2.0], [1.5, 10.0]])
    assert optimal_cost(cost) == exhaustive_cost(cost) == 3.5
    assert sequential_cost(cost) == 11.0
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = rng.uniform(0, 10, size=(6, 4))
        assert sequential_cost(c) >= optimal_cost(c) - 1e-9
        assert math.isclose(optimal_cost(c), exhaustive_cost(c))


@pytest.mark.parametrize("split,depth", [(4, 2), (2, 3)])
def test_sweep_shapes_give_square_leaves(split, depth):
    ls = leaves_of(sweep_for("a", split, depth, (3.0, 7.0)))
    assert len(ls) == split ** depth
    assert all(math.isclose((t.params["x1"] - t.params["x0"]) * (t.params["y1"] - t.params["y0"]), 64.0) for t in ls)


@pytest.mark.parametrize("seed,split,depth,n", [(1, 4, 2, 24), (2, 2, 3, 14)])
def test_hierarchy_ratio_is_finite_and_never_below_the_flat_optimum(seed, split, depth, n):
    r = hierarchy_instance(seed, n, split, depth)
    # bids travel rounded to the microsecond (6 decimals), the optimum is computed unrounded: a hierarchy
    # that finds the optimum itself may come out below it by that rounding, never by more
    assert math.isfinite(r["ratio"]) and r["ratio"] >= 1.0 - 1e-6
    assert r["baseline"] >= 1.0 - 1e-6
    assert r["leaves"] == split ** depth and r["levels"] == depth + 2
    assert r["subtasks"] > r["leaves"] and r["messages"] > 0
    assert hierarchy_instance(seed, n, split, depth) == r  # seeded


def test_bench_json_has_every_key_and_is_deterministic():
    a = run_quality_bench(instances=2, seed=5, message_counts=(10,))
    for key in ("classes", "baseline", "messages_per_subtask", "notes", "cost_model"):
        assert key in a
    single, hier = a["classes"]["single_level"], a["classes"]["hierarchy"]
    assert single["exactly_optimal"] and math.isclose(single["ratio_mean"], 1.0, rel_tol=1e-6)
    for cls in (single, hier):
        for key in ("ratio_mean", "ratio_worst", "baseline", "target", "instances"):
            assert key in cls
        assert cls["baseline"]["ratio_mean"] >= 1.0 - 1e-9
    assert hier["ratio_worst"] >= hier["ratio_mean"] >= 1.0 - 1e-9
    m = a["messages_per_subtask"][0]
    assert m["robots"] == 10 and m["goal"] == 12 and m["one_round_per_subtask"] == 14
    assert m["messages_per_subtask"] > 0
    shipped = a["breakdown"][-1]
    assert [r["rules"] for r in a["breakdown"]] == list(VARIANTS) and "ships" in shipped["rules"]
    assert (shipped["ratio_mean"], shipped["ratio_worst"]) == (hier["ratio_mean"], hier["ratio_worst"])
    assert a["notes"] and isinstance(a["notes"], str)  # prose for people; the numbers above are what is tested
    assert run_quality_bench(instances=2, seed=5, message_counts=(10,)) == a


def test_rules_switch_the_core_and_are_restored_even_on_error():
    from robot_agent.core import contractor, manager

    before = (manager.LOCAL_CALLS, contractor.LEADERS_WORK_BELOW, contractor.HOLD_FRACTION, manager.SIBLING_DEFER_S)
    with pytest.raises(RuntimeError):
        with rules(local=False, leaders_work_below=False, regret=False, defer_s=0.01):
            assert (manager.LOCAL_CALLS, contractor.LEADERS_WORK_BELOW, contractor.HOLD_FRACTION,
                    manager.SIBLING_DEFER_S) == (False, False, 0.0, 0.01)
            raise RuntimeError("a failing instance")
    assert (manager.LOCAL_CALLS, contractor.LEADERS_WORK_BELOW, contractor.HOLD_FRACTION,
            manager.SIBLING_DEFER_S) == before


def test_local_calls_ask_fewer_robots_than_calls_to_every_free_robot():
    local = hierarchy_instance(3, 40, 4, 2)
    with rules(local=False):
        wide = hierarchy_instance(3, 40, 4, 2)
    assert local["by_kind"]["propose"] < wide["by_kind"]["propose"] / 2
    assert local["messages"] < wide["messages"]
