"""Least-total assignment of bidders to goals, in pure Python: the manager's joint selection rule.

A manager closes a call with a robots x goals matrix of prices, where a robot
may have bid on some goals only. The answer takes as many real bids as
possible (each robot and each goal at most once) and, among those, the least
total price, as an exact solver over the matrix with a prohibitive price on
every missing bid would.

The solver is the shortest augmenting path method of Jonker and Volgenant in
the form of Crouse (2016, "On implementing 2D rectangular assignment
algorithms", the method behind ``scipy.optimize.linear_sum_assignment``), on
the smaller side: every row first takes its cheapest column if no earlier row
took it, then each row left is placed by one Dijkstra search,
O(rows^2 x columns) at worst. It is plain Python so that a robot process maps
neither numpy nor a compiled solver. A call is tens of goals by up to a few
hundred bidders; ``hwrom bench startup`` prints the solve times beside the
compiled solvers' (docs/performance.md).
"""

from __future__ import annotations

import math
from typing import Sequence

NO_BID = math.inf  #: the price of a pair that may not be assigned (no bid, or a bid the manager forbids)
_HUGE = 1e100  #: prices above this are scaled down first (a schema-valid bid may be 1e308)


def least_total(cost: Sequence[Sequence[float]]) -> list[tuple[int, int]]:
    """The assignment with the most real bids, and among those the least total price.

    Args:
        cost: ``cost[r][c]`` is row ``r``'s price for column ``c`` (any finite
            float), or :data:`NO_BID`. Rows and columns may differ in number;
            either may be zero.

    Returns:
        ``(row, col)`` pairs sorted by row, each row and each column at most
        once, never on a :data:`NO_BID` cell. Of equal totals, the same one on
        every run (the order of the input decides).

    Raises:
        ValueError: rows of different lengths, or a NaN or ``-inf`` price.
    """
    rows = [list(row) for row in cost]
    n = len(rows)
    m = len(rows[0]) if n else 0
    if any(len(row) != m for row in rows):
        raise ValueError(f"every row must have {m} prices: got lengths {sorted({len(row) for row in rows})}")
    real = [x for row in rows for x in row if x != NO_BID]
    if not math.isfinite(sum(map(abs, real))):  # one pass in C; the exact check only when it fails
        bad = next((x for x in real if not math.isfinite(x)), None)
        if bad is not None:
            raise ValueError(f"a price must be finite or NO_BID, got {bad!r}")
    if not real:
        return []
    top = max(map(abs, real))
    if top > _HUGE:  # scaled, so that the prohibitive price and the duals stay finite
        rows = [[x / top for x in row] for row in rows]
        top = 1.0
    if m == 1:  # one goal: the cheapest bid (the first of equals)
        col = [row[0] for row in rows]
        return [(col.index(min(col)), 0)]
    if n == 1:
        return [(0, rows[0].index(min(rows[0])))]
    flipped = n > m
    if flipped:  # search from the smaller side
        rows = [list(col) for col in zip(*rows)]
    # A missing bid costs more than any two sets of real bids can differ by, so
    # the fewest of them are used: most real bids first, then the least total.
    big = (2.0 * top + 1.0) * (min(n, m) + 1)
    dense = [[big if x == NO_BID else x for x in row] if NO_BID in row else row for row in rows]
    pairs = [(c, r) if flipped else (r, c) for r, c in enumerate(_augment_all(dense))]
    return sorted((r, c) for r, c in pairs if cost[r][c] != NO_BID)


def _augment_all(cost: list[list[float]]) -> list[int]:
    """The column of each row in a least-total assignment of a dense ``n x m`` matrix, ``n <= m``.

    Dual prices ``u`` (rows) and ``v`` (columns: never positive, zero while a
    column is free) keep every reduced cost ``cost[i][j] - u[i] - v[j]`` at
    or above zero, and at zero on every assigned pair; an assignment of every
    row that keeps them is optimal. Each row first takes its cheapest column
    (``u`` its price, ``v`` zero) if no earlier row took it. Each row left is
    then placed by a Dijkstra search over reduced costs for the cheapest path
    to a free column through assigned ones; the duals of what the search
    settled are updated and the path flipped. Ties prefer a free column, then
    the column met first.
    """
    n, m = len(cost), len(cost[0])
    inf = math.inf
    u = [0.0] * n
    v = [0.0] * m
    col4row = [-1] * n
    row4col = [-1] * m
    free = []
    for i, row in enumerate(cost):
        u[i] = least = min(row)
        j = row.index(least)
        if row4col[j] < 0:
            col4row[i], row4col[j] = j, i
        else:
            free.append(i)
    for cur in free:
        shortest = [inf] * m
        path = [-1] * m
        remaining = list(range(m - 1, -1, -1))
        rows_seen = [cur]
        cols_seen = []
        min_val = 0.0
        i = cur
        sink = -1
        while sink < 0:
            ci, base = cost[i], min_val - u[i]
            lowest, index = inf, -1
            for k, j in enumerate(remaining):
                r = base + ci[j] - v[j]
                s = shortest[j]
                if r < s:
                    path[j] = i
                    shortest[j] = s = r
                if s < lowest or (s == lowest and row4col[j] < 0):
                    lowest, index = s, k
            min_val = lowest
            j = remaining[index]
            cols_seen.append(j)
            remaining[index] = remaining[-1]
            remaining.pop()
            if row4col[j] < 0:
                sink = j
            else:
                i = row4col[j]
                rows_seen.append(i)
        u[cur] += min_val
        for i in rows_seen[1:]:
            u[i] += min_val - shortest[col4row[i]]
        for j in cols_seen:
            v[j] -= min_val - shortest[j]
        j = sink
        while True:
            i = path[j]
            row4col[j] = i
            col4row[i], j = j, col4row[i]
            if i == cur:
                break
    return col4row
