"""A dense two-phase simplex for the small linear programmes of :mod:`isfgrasp.hold`.

``min c.x  s.t.  A x = b,  x >= 0`` with a handful of rows (6 wrench rows plus one per
finger) and up to a few hundred columns. Dantzig's rule, switching to Bland's rule on
degenerate stalls (the finger rows start degenerate). A general LP library spends about
1.4 ms per call on set-up alone at this size; this kernel some microseconds. Checked
against ``scipy.optimize.linprog`` in the tests. The callers live in this file too:
numba's on-disk cache of a function is invalidated only by changes to its own file.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["simplex", "unit_grip"]

OPTIMAL, INFEASIBLE, UNBOUNDED, ITERATIONS = 0, 1, 2, 3


@numba.njit(cache=True)
def _pivot(T, r, j):  # type: ignore[no-untyped-def]
    """Divide row ``r`` by ``T[r, j]`` and subtract ``T[i, j]`` times it from every other
    row, element by element in place (no temporary row)."""
    piv = T[r, j]
    n = T.shape[1]
    for k in range(n):
        T[r, k] /= piv
    for i in range(T.shape[0]):
        if i != r:
            f = T[i, j]
            if f != 0.0:
                for k in range(n):
                    T[i, k] -= f * T[r, k]


@numba.njit(cache=True)
def _run(T, basis, n_allowed, eps, max_iter):  # type: ignore[no-untyped-def]
    """Pivot on the last row's reduced costs until none is below ``-eps`` among the first
    ``n_allowed`` columns: Dantzig's rule (most negative reduced cost), switching to
    Bland's rule (first negative, no cycling) after 50 degenerate pivots in a row.
    0 optimal, 2 unbounded, 3 out of iterations."""
    m = T.shape[0] - 1
    degenerate = 0
    for _ in range(max_iter):
        j = -1
        if degenerate < 50:
            most = -eps
            for k in range(n_allowed):
                if T[m, k] < most:
                    most = T[m, k]
                    j = k
        else:
            for k in range(n_allowed):
                if T[m, k] < -eps:
                    j = k
                    break
        if j < 0:
            return OPTIMAL
        r = -1
        best = np.inf
        for i in range(m):
            if T[i, j] > eps:
                ratio = T[i, -1] / T[i, j]
                if ratio < best - 1e-15 or (abs(ratio - best) <= 1e-15 and r >= 0
                                            and basis[i] < basis[r]):
                    best = ratio
                    r = i
        if r < 0:
            return UNBOUNDED
        degenerate = degenerate + 1 if best <= 1e-15 else 0
        _pivot(T, r, j)
        basis[r] = j
    return ITERATIONS


@numba.njit(cache=True)
def simplex(A, b, c, eps=1e-10, max_iter=5000):  # type: ignore[no-untyped-def]
    """``(status, x)`` of ``min c.x, A x = b, x >= 0``; status 0 optimal, 1 infeasible,
    2 unbounded, 3 iteration limit."""
    m, n = A.shape
    T = np.zeros((m + 1, n + m + 1))
    basis = np.empty(m, dtype=np.int64)
    for i in range(m):
        s = -1.0 if b[i] < 0 else 1.0
        T[i, :n] = s * A[i]
        T[i, n + i] = 1.0
        T[i, -1] = s * b[i]
        basis[i] = n + i
    for i in range(m):  # phase 1: minimise the sum of the artificials
        T[m, :n] -= T[i, :n]
        T[m, -1] -= T[i, -1]
    x = np.zeros(n)
    status = _run(T, basis, n, eps, max_iter)
    if status != OPTIMAL:
        return status, x
    scale = 1.0
    for i in range(m):
        scale = max(scale, abs(b[i]))
    if -T[m, -1] > 1e-8 * scale:
        return INFEASIBLE, x
    for i in range(m):  # drive artificials at level zero out of the basis
        if basis[i] >= n:
            for j in range(n):
                if abs(T[i, j]) > eps:
                    _pivot(T, i, j)
                    basis[i] = j
                    break
    T[m, :] = 0.0
    T[m, :n] = c
    for i in range(m):
        bi = basis[i]
        if bi < n and T[m, bi] != 0.0:
            T[m, :] -= T[m, bi] * T[i, :]
    status = _run(T, basis, n, eps, max_iter)
    for i in range(m):
        if basis[i] < n:
            x[basis[i]] = T[i, -1]
    return status, x


@numba.njit(cache=True)
def unit_grip(W, G, s, fing, n_f, kappa, dirs):  # type: ignore[no-untyped-def]
    """Grip force per finger holding a unit weight in every direction of ``dirs``, given
    edge wrenches ``W`` (6, n), drive rows ``G`` (r, n) with per-unit-force right-hand
    sides ``s`` (r,), and the finger ``fing`` (n,) of each column, whose total normal force
    is at most ``kappa`` times the grip force (see :mod:`isfgrasp.hold`): the largest over
    the directions of the least force. inf if the squeeze alone is not in equilibrium or a
    direction cannot be held; nan if a programme ran out of pivots."""
    nv = W.shape[1]
    r = G.shape[0]
    m = 6 + r + n_f
    # Squeeze alone: W l = 0, G l = s, finger sums + slack = kappa.
    A0 = np.zeros((m, nv + n_f))
    A0[:6, :nv] = W
    A0[6:6 + r, :nv] = G
    for k in range(nv):
        A0[6 + r + fing[k], k] = 1.0
    for i in range(n_f):
        A0[6 + r + i, nv + i] = 1.0
    b0 = np.zeros(m)
    b0[6:6 + r] = s
    b0[6 + r:] = kappa
    status, x = simplex(A0, b0, np.zeros(nv + n_f))
    if status == INFEASIBLE:
        return np.inf
    if status != OPTIMAL:
        return np.nan
    # Least F per direction: W l = -g, G l - s F = 0, finger sums + slack - kappa F = 0.
    A = np.zeros((m, nv + 1 + n_f))
    A[:6, :nv] = W
    A[6:6 + r, :nv] = G
    A[6:6 + r, nv] = -s
    for k in range(nv):
        A[6 + r + fing[k], k] = 1.0
    for i in range(n_f):
        A[6 + r + i, nv] = -kappa
        A[6 + r + i, nv + 1 + i] = 1.0
    c = np.zeros(nv + 1 + n_f)
    c[nv] = 1.0
    worst = 0.0
    b = np.zeros(m)
    for k in range(dirs.shape[0]):
        b[:3] = -dirs[k]
        status, x = simplex(A, b, c)
        if status == INFEASIBLE:
            return np.inf
        if status != OPTIMAL:
            return np.nan
        worst = max(worst, x[nv])
    return worst
