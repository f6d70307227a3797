"""The manager's pure-Python assignment solver against scipy's exact one (the benchmarks' independent optimum).

The contract: as many real bids as possible (each row and column at most
once, never a NO_BID cell), and among those the least total. The reference is
``scipy.optimize.linear_sum_assignment`` on the same matrix with every
missing bid at a price (1e9) no set of real bids can make up for, its count
checked by ``scipy.sparse.csgraph.maximum_bipartite_matching``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from robot_agent.core.assign import NO_BID, least_total

REFERENCE_BIG = 1e9  #: prices here stay within +-1000 on at most 60 x 60: totals differ by < 1.2e5


def score(cost: list[list[float]], pairs: list[tuple[int, int]]) -> tuple[int, float]:
    """(real bids taken, their total), after checking the pairs are an assignment on real bids."""
    assert len({r for r, _ in pairs}) == len(pairs) and len({c for _, c in pairs}) == len(pairs)
    assert all(cost[r][c] != NO_BID for r, c in pairs)
    return len(pairs), math.fsum(cost[r][c] for r, c in pairs)


def reference(cost: list[list[float]]) -> tuple[int, float]:
    a = np.array(cost, dtype=float).reshape(len(cost), len(cost[0]) if cost else 0)
    real = np.isfinite(a)
    if not real.any():
        return 0, 0.0
    rows, cols = linear_sum_assignment(np.where(real, a, REFERENCE_BIG))
    taken = real[rows, cols]
    most = int((maximum_bipartite_matching(csr_matrix(real.astype(np.int8)), perm_type="column") >= 0).sum())
    assert int(taken.sum()) == most  # the reference itself takes as many real bids as there can be
    return most, math.fsum(a[rows[taken], cols[taken]].tolist())


def assert_optimal(cost: list[list[float]]) -> None:
    got = score(cost, least_total(cost))
    want = reference(cost)
    assert got[0] == want[0], (cost, got, want)
    assert got[1] == pytest.approx(want[1], abs=1e-6), (cost, got, want)


prices = st.one_of(st.just(NO_BID), st.integers(-3, 3).map(float),  # many ties
                   st.floats(-1000.0, 1000.0, allow_nan=False).map(lambda x: round(x, 3)))


@st.composite
def matrices(draw) -> list[list[float]]:
    n, m = draw(st.integers(0, 9)), draw(st.integers(0, 9))
    return [[draw(prices) for _ in range(m)] for _ in range(n)]


@settings(max_examples=600, deadline=None)
@given(matrices())
def test_hypothesis_matrices_take_the_most_bids_at_the_least_total(cost):
    assert_optimal(cost)


@pytest.mark.parametrize("seed", range(3))
def test_random_rectangular_matrices_with_forbidden_cells_match_scipy(seed):
    rng = np.random.default_rng(seed)
    for _ in range(300):
        n, m = int(rng.integers(1, 60)), int(rng.integers(1, 60))
        style = rng.integers(0, 3)
        if style == 0:
            a = rng.uniform(0.0, 300.0, (n, m))
        elif style == 1:
            a = rng.integers(0, 4, (n, m)).astype(float)  # ties everywhere
        else:
            a = rng.uniform(-50.0, 50.0, (n, m)).round(1)
        a[rng.random((n, m)) < rng.uniform(0.0, 0.95)] = NO_BID
        assert_optimal(a.tolist())


@pytest.mark.parametrize("cost", [[], [[]], [[], [], []], [[NO_BID, NO_BID], [NO_BID, NO_BID]]])
def test_nothing_to_assign_assigns_nothing(cost):
    assert least_total(cost) == []


def test_one_row_and_one_column_take_the_cheapest_real_bid():
    assert least_total([[5.0, NO_BID, 2.0, 2.0]]) == [(0, 2)]  # the first of equals
    assert least_total([[NO_BID], [4.0], [1.0], [1.0]]) == [(2, 0)]
    assert least_total([[NO_BID, NO_BID, 7.0]]) == [(0, 2)]


def test_more_goals_than_robots_gives_each_robot_one_goal():
    assert least_total([[5.0, 1.0, 3.0], [2.0, 9.0, 1.0]]) == [(0, 1), (1, 2)]


def test_a_missing_bid_is_never_taken_even_when_the_only_full_assignment_needs_it():
    # Taking (0, 0) at 1 would leave robot 1 nothing; two real bids at 100 + 100 win over one at 1.
    assert least_total([[1.0, 100.0], [100.0, NO_BID]]) == [(0, 1), (1, 0)]


def test_ties_are_broken_the_same_way_every_time():
    cost = [[1.0] * 6 for _ in range(6)]
    first = least_total(cost)
    assert len(first) == 6 and all(least_total(cost) == first for _ in range(5))


def test_huge_valid_prices_still_give_the_optimum():
    cost = [[1e308, 1.0, NO_BID], [1e308, 1e308, 2.0], [3.0, 1e308, 1e308]]
    assert least_total(cost) == [(0, 1), (1, 2), (2, 0)]


def test_rows_may_be_any_sequence():
    assert least_total(((3.0, 1.0), (1.0, 3.0))) == least_total(np.array([[3.0, 1.0], [1.0, 3.0]])) == [(0, 1), (1, 0)]


@pytest.mark.parametrize("cost", [[[math.nan, 1.0]], [[-math.inf]], [[1.0, 2.0], [3.0]]])
def test_a_nan_a_minus_infinity_or_a_ragged_matrix_is_refused(cost):
    with pytest.raises(ValueError):
        least_total(cost)
