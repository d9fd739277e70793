"""Optimal assignment (the Hungarian problem) in NumPy, for matching bodies to people.

:func:`linear_sum_assignment` solves min Σ cost[i, σ(i)] over one-to-one matchings of a rectangular
cost matrix by shortest augmenting paths with potentials (Jonker–Volgenant / the e-maxx
formulation): O(n² m), exact, no SciPy needed; small problems (a camera's few bodies) are solved by
trying every matching. :func:`gated_assignment` adds gating: pairs whose
cost exceeds the gate are never matched (they stay unassigned on both sides).
"""

from __future__ import annotations

from functools import lru_cache
from itertools import permutations

import numpy as np

from ..errors import InputValueError, ShapeError

#: Up to this many rows and columns (after putting the smaller side first) every matching is tried
#: directly (at most 6·5·4 = 120): faster than augmenting paths for the few bodies one camera sees.
SMALL_ROWS, SMALL_COLS = 3, 6


@lru_cache(maxsize=None)
def _small_permutations(n: int, m: int) -> np.ndarray:
    """int64[P, n]: every injective map of n rows into m columns."""
    return np.array(list(permutations(range(m), n)), dtype=np.int64).reshape(-1, n)


def linear_sum_assignment(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of a minimum-cost matching of float[N,M] ``cost`` (min(N, M) pairs).

    Returns ``(rows int64[P], cols int64[P])`` sorted by row, like ``scipy.optimize.linear_sum_assignment``.
    Costs must be finite (use :func:`gated_assignment` for forbidden pairs).
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ShapeError(f"cost: expected a 2-D matrix, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise InputValueError("cost: every entry must be finite (forbid pairs with gated_assignment)")
    transposed = c.shape[0] > c.shape[1]
    if transposed:
        c = c.T
    n, m = c.shape
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if n <= SMALL_ROWS and m <= SMALL_COLS:  # a few bodies per camera: try every matching at once
        cols = _small_permutations(n, m)
        best = cols[int(np.argmin(c[np.arange(n), cols].sum(axis=1)))]
        rows = np.arange(n, dtype=np.int64)
        if transposed:
            order = np.argsort(best)
            return best[order], rows[order]
        return rows, best
    u, v = np.zeros(n + 1), np.zeros(m + 1)
    match_of_col = np.zeros(m + 1, np.int64)  # 1-based row matched to column j; 0 = free
    way = np.zeros(m + 1, np.int64)
    for i in range(1, n + 1):
        match_of_col[0] = i
        j0 = 0
        min_to = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, bool)
        while True:
            used[j0] = True
            i0 = match_of_col[j0]
            free = ~used[1:]
            reduced = c[i0 - 1] - u[i0] - v[1:]
            better = free & (reduced < min_to[1:])
            min_to[1:][better] = reduced[better]
            way[1:][better] = j0
            candidates = np.where(free, min_to[1:], np.inf)
            j1 = int(np.argmin(candidates)) + 1
            delta = candidates[j1 - 1]
            used_cols = np.flatnonzero(used)
            u[match_of_col[used_cols]] += delta
            v[used_cols] -= delta
            min_to[1:][free] -= delta
            j0 = j1
            if match_of_col[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            match_of_col[j0] = match_of_col[j1]
            j0 = j1
    cols = np.flatnonzero(match_of_col[1:])
    rows = match_of_col[1:][cols] - 1
    if transposed:
        rows, cols = cols, rows
    order = np.argsort(rows)
    return rows[order].astype(np.int64), cols[order].astype(np.int64)


def gated_assignment(cost: np.ndarray, gate: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost matching that never pairs entries with ``cost > gate`` (or non-finite cost).

    Forbidden pairs get a cost above any sum of allowed ones, so the optimum uses them only when
    nothing else is left; they are then removed from the result.
    """
    c = np.asarray(cost, dtype=np.float64)
    if c.ndim != 2:
        raise ShapeError(f"cost: expected a 2-D matrix, got shape {c.shape}")
    if c.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    allowed = np.isfinite(c) & (c <= gate)
    big = (np.abs(c[allowed]).sum() if allowed.any() else 0.0) * 2 + 1.0
    rows, cols = linear_sum_assignment(np.where(allowed, c, big))
    keep = allowed[rows, cols]
    return rows[keep], cols[keep]
