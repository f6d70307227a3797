"""The robot's assignment solver (LAPJV, ``lap``) against scipy's exact one, the benchmarks' independent optimum.

Random square and rectangular bid matrices, with ties, negative prices and the
manager's 1e12 no-bid entries (where LAPJV alone loses precision): the solver
must take as many real bids as scipy and cost the same total.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from robot_agent.core.manager import _NO_BID, _least_total


def real_score(cost: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> tuple[int, float]:
    """(number of real bids taken, their total), checking each row and column is used at most once."""
    assert len(set(rows.tolist())) == len(rows) and len(set(cols.tolist())) == len(cols)
    v = cost[rows, cols]
    taken = v < _NO_BID
    return int(taken.sum()), float(v[taken].sum())


def random_cost(rng: np.random.Generator) -> np.ndarray:
    m, k = int(rng.integers(1, 40)), int(rng.integers(1, 14))
    style = rng.integers(0, 3)
    if style == 0:
        cost = rng.uniform(0.0, 300.0, (m, k))
    elif style == 1:
        cost = rng.integers(0, 4, (m, k)).astype(float)  # many ties
    else:
        cost = rng.uniform(-50.0, 50.0, (m, k)).round(1)
    cost[rng.random((m, k)) < rng.uniform(0.0, 0.9)] = _NO_BID
    return cost


@pytest.mark.parametrize("seed", range(4))
def test_lapjv_finds_the_same_optimum_as_scipy(seed):
    rng = np.random.default_rng(seed)
    for _ in range(1500):
        cost = random_cost(rng)
        want = real_score(cost, *linear_sum_assignment(cost))
        got = real_score(cost, *_least_total(cost))
        assert got[0] == want[0], cost
        assert got[1] == pytest.approx(want[1], abs=1e-6), cost


def test_a_matrix_without_a_single_bid_takes_nothing():
    rows, cols = _least_total(np.full((5, 3), _NO_BID))
    assert real_score(np.full((5, 3), _NO_BID), rows, cols) == (0, 0.0)


def test_more_goals_than_robots_gives_each_robot_one_goal():
    cost = np.array([[5.0, 1.0, 3.0], [2.0, 9.0, 1.0]])
    rows, cols = _least_total(cost)
    assert sorted(zip(rows.tolist(), cols.tolist())) == [(0, 1), (1, 2)]


def test_a_robot_process_never_imports_scipy_not_even_in_its_first_close():
    code = ("import sys, numpy, robot_agent.agent, robot_agent.__main__; "
            "from robot_agent.core.manager import _least_total; _least_total(numpy.ones((3, 3))); "
            "print(any(m == 'scipy' or m.startswith('scipy.') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"
