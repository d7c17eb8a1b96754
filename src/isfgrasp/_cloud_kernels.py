"""Compiled kernels of :mod:`isfgrasp.views`: local PCA planes of point neighbourhoods."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def smallest_eigenvector(a00, a01, a02, a11, a12, a22):  # type: ignore[no-untyped-def]
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix (closed-form
    eigenvalues, then the eigenvector as the largest cross product of two rows of
    ``A - lambda I``); ``(0, 0, 1)`` for a multiple of the identity."""
    s = max(abs(a00), abs(a01), abs(a02), abs(a11), abs(a12), abs(a22))
    if s == 0.0:
        return 0.0, 0.0, 1.0
    a00, a01, a02, a11, a12, a22 = a00 / s, a01 / s, a02 / s, a11 / s, a12 / s, a22 / s
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    p2 = (a00 - q) ** 2 + (a11 - q) ** 2 + (a22 - q) ** 2 + 2.0 * p1
    if p2 <= 1e-30:
        return 0.0, 0.0, 1.0
    p = np.sqrt(p2 / 6.0)
    b00, b11, b22 = (a00 - q) / p, (a11 - q) / p, (a22 - q) / p
    b01, b02, b12 = a01 / p, a02 / p, a12 / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
               + b02 * (b01 * b12 - b11 * b02))
    r = min(1.0, max(-1.0, r))
    phi = np.arccos(r) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    r0 = (a00 - lam, a01, a02)
    r1 = (a01, a11 - lam, a12)
    r2 = (a02, a12, a22 - lam)
    best = -1.0
    vx, vy, vz = 0.0, 0.0, 1.0
    for u, w in ((r0, r1), (r0, r2), (r1, r2)):
        cx = u[1] * w[2] - u[2] * w[1]
        cy = u[2] * w[0] - u[0] * w[2]
        cz = u[0] * w[1] - u[1] * w[0]
        c2 = cx * cx + cy * cy + cz * cz
        if c2 > best:
            best, vx, vy, vz = c2, cx, cy, cz
    if best < 1e-18:  # A - lambda I has rank <= 1: any vector normal to its largest row
        u = r0
        for w in (r1, r2):
            if w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > u[0] * u[0] + u[1] * u[1] + u[2] * u[2]:
                u = w
        if abs(u[0]) <= abs(u[1]) and abs(u[0]) <= abs(u[2]):
            vx, vy, vz = 0.0, -u[2], u[1]
        elif abs(u[1]) <= abs(u[2]):
            vx, vy, vz = u[2], 0.0, -u[0]
        else:
            vx, vy, vz = -u[1], u[0], 0.0
        if vx * vx + vy * vy + vz * vz == 0.0:
            return 0.0, 0.0, 1.0
    n = np.sqrt(vx * vx + vy * vy + vz * vz)
    return vx / n, vy / n, vz / n


@numba.njit(cache=True)
def local_planes(p, idx, dist, ok, cut_factor):  # type: ignore[no-untyped-def]
    """PCA plane of every point's neighbourhood.

    ``idx``/``dist`` (m, k) are the k nearest neighbours (the point itself first, ``-1``
    for none); a neighbour counts when ``ok`` and within ``cut_factor`` times the distance of the
    point's ``k // 4``-th neighbour (so a neighbourhood straddling a depth jump keeps its
    own side). Returns the unit normal (m, 3), the neighbourhood centroid (m, 3) and the
    number of neighbours used (m,).
    """
    m, k = idx.shape
    normal = np.empty((m, 3))
    centre = np.empty((m, 3))
    count = np.zeros(m, dtype=np.int64)
    q = max(1, k // 4)
    for i in range(m):
        cut = cut_factor * dist[i, q]
        sx = sy = sz = 0.0
        c = 0
        for a in range(k):
            j = idx[i, a]
            if j >= 0 and dist[i, a] <= cut and ok[j]:
                sx += p[j, 0]
                sy += p[j, 1]
                sz += p[j, 2]
                c += 1
        if c == 0:
            normal[i, 0], normal[i, 1], normal[i, 2] = 0.0, 0.0, 1.0
            centre[i, 0], centre[i, 1], centre[i, 2] = p[i, 0], p[i, 1], p[i, 2]
            continue
        mx, my, mz = sx / c, sy / c, sz / c
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for a in range(k):
            j = idx[i, a]
            if j >= 0 and dist[i, a] <= cut and ok[j]:
                dx, dy, dz = p[j, 0] - mx, p[j, 1] - my, p[j, 2] - mz
                a00 += dx * dx
                a01 += dx * dy
                a02 += dx * dz
                a11 += dy * dy
                a12 += dy * dz
                a22 += dz * dz
        nx, ny, nz = smallest_eigenvector(a00, a01, a02, a11, a12, a22)
        normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
        centre[i, 0], centre[i, 1], centre[i, 2] = mx, my, mz
        count[i] = c
    return normal, centre, count


@numba.njit(cache=True)
def grid_knn(p, order, cell_keys, cell_start, cell_xyz, dims, radius, k):  # type: ignore[no-untyped-def]
    """The ``k`` nearest neighbours within ``radius`` of every point (itself included).

    The points are binned in cubic cells of edge ``radius``: ``order`` sorts the points by
    cell, cell ``c`` (increasing ``cell_keys[c]``, integer coordinates ``cell_xyz[c]`` in a
    grid of ``dims``) holds ``order[cell_start[c]:cell_start[c + 1]]``, so the neighbours
    of a point are among the 27 cells around its own. Returns ``idx`` (m, k) int64 (``-1``
    where fewer than ``k`` points lie within ``radius``) and ``dist`` (m, k), increasing
    (``inf`` where missing).
    """
    m = p.shape[0]
    idx = np.full((m, k), -1, dtype=np.int64)
    dist = np.full((m, k), np.inf)
    ncell = cell_keys.shape[0]
    r2 = radius * radius
    lo = np.empty(27, dtype=np.int64)
    hi = np.empty(27, dtype=np.int64)
    bd = np.empty(k)
    bi = np.empty(k, dtype=np.int64)
    for c in range(ncell):
        nr = 0
        for dx in range(-1, 2):
            x = cell_xyz[c, 0] + dx
            if x < 0 or x >= dims[0]:
                continue
            for dy in range(-1, 2):
                y = cell_xyz[c, 1] + dy
                if y < 0 or y >= dims[1]:
                    continue
                for dz in range(-1, 2):
                    z = cell_xyz[c, 2] + dz
                    if z < 0 or z >= dims[2]:
                        continue
                    key = (x * dims[1] + y) * dims[2] + z
                    s = np.searchsorted(cell_keys, key)
                    if s < ncell and cell_keys[s] == key:
                        lo[nr] = cell_start[s]
                        hi[nr] = cell_start[s + 1]
                        nr += 1
        for a in range(cell_start[c], cell_start[c + 1]):
            i = order[a]
            px, py, pz = p[i, 0], p[i, 1], p[i, 2]
            found = 0
            for g in range(nr):
                for b in range(lo[g], hi[g]):
                    j = order[b]
                    ex, ey, ez = p[j, 0] - px, p[j, 1] - py, p[j, 2] - pz
                    d2 = ex * ex + ey * ey + ez * ez
                    if d2 > r2 or (found == k and d2 >= bd[k - 1]):
                        continue
                    pos = found if found < k else k - 1
                    while pos > 0 and bd[pos - 1] > d2:
                        bd[pos] = bd[pos - 1]
                        bi[pos] = bi[pos - 1]
                        pos -= 1
                    bd[pos] = d2
                    bi[pos] = j
                    if found < k:
                        found += 1
            for t in range(found):
                idx[i, t] = bi[t]
                dist[i, t] = np.sqrt(bd[t])
    return idx, dist
