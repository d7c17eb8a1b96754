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
def _cholesky_solve6(H, g, L, y, inv):  # type: ignore[no-untyped-def]
    """First component of the solution of ``H x = g`` (6 x 6, symmetric positive
    semi-definite; :func:`isfgrasp._fitting_kernels.solve_spd` without allocations: a
    Cholesky with a tiny relative damping, rank-deficient directions get a zero
    component; buffers ``L``, ``y``, ``inv``; the whole solution is left in ``y``)."""
    n = 6
    tr = 0.0
    for i in range(n):
        tr += H[i, i]
    lam = 1e-12 * tr / n + 1e-300
    for j in range(n):
        d = H[j, j] + lam
        for t in range(j):
            d -= L[j, t] * L[j, t]
        if d <= lam * 1e-3:
            d = lam
        L[j, j] = np.sqrt(d)
        inv[j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            v = H[i, j]
            for t in range(j):
                v -= L[i, t] * L[j, t]
            L[i, j] = v * inv[j]
    for i in range(n):
        v = g[i]
        for t in range(i):
            v -= L[i, t] * y[t]
        y[i] = v * inv[i]
    for i in range(n - 1, -1, -1):
        v = y[i]
        for t in range(i + 1, n):
            v -= L[t, i] * y[t]
        y[i] = v * inv[i]
    return y[0]


@numba.njit(cache=True)
def local_surfaces(p, idx, dist, ok, cut_factor, quadric):  # type: ignore[no-untyped-def]
    """PCA plane and quadric height of every point's neighbourhood.

    ``idx``/``dist`` (m, k) are the k nearest neighbours (the point itself first, ``-1``
    for none); a neighbour counts when ``ok`` and within ``cut_factor`` times the distance
    of the point's ``k // 4``-th neighbour (so a neighbourhood straddling a depth jump
    keeps its own side). The normal ``n`` is the PCA plane's. With ``quadric``, in the
    frame ``(t1, t2, n)`` at the point, ``w = a + b u + c v + d u^2 + e uv + f v^2`` is
    fitted to the neighbours by least squares (second-order moving least squares; with
    fewer than 10 neighbours, or an ill-posed fit, the PCA plane through their centroid
    instead) and ``a`` is the point's height above that surface. Returns the unit normals
    (m, 3), the heights ``a`` (m,) (the smoothed point is ``p + a n``; zeros without
    ``quadric``), the number of neighbours used (m,) and the quadric's unit normals at
    the smoothed point, ``n - b t1 - c t2`` normalised (m, 3; the PCA normal where no
    quadric was fitted): at a neighbourhood that lies to one side of its point (a
    silhouette, a rim) the plane of the neighbours tilts toward them, and the quadric's
    normal follows the surface's curvature out to the point.
    """
    m, k = idx.shape
    normal = np.empty((m, 3))
    qnormal = np.empty((m, 3))
    height = np.zeros(m)
    count = np.zeros(m, dtype=np.int64)
    q = max(1, k // 4)
    H = np.empty((6, 6))
    L = np.empty((6, 6))
    g = np.empty(6)
    y = np.empty(6)
    inv = np.empty(6)
    ex = np.empty(k)
    ey = np.empty(k)
    ez = np.empty(k)
    for i in range(m):
        cut = cut_factor * dist[i, q]
        c = 0
        sx = sy = sz = 0.0
        for a in range(k):  # neighbours relative to the point
            j = idx[i, a]
            if j >= 0 and dist[i, a] <= cut and ok[j]:
                ex[c] = p[j, 0] - p[i, 0]
                ey[c] = p[j, 1] - p[i, 1]
                ez[c] = p[j, 2] - p[i, 2]
                sx += ex[c]
                sy += ey[c]
                sz += ez[c]
                c += 1
        count[i] = c
        if c == 0:
            normal[i, 0], normal[i, 1], normal[i, 2] = 0.0, 0.0, 1.0
            qnormal[i, 0], qnormal[i, 1], qnormal[i, 2] = 0.0, 0.0, 1.0
            continue
        mx, my, mz = sx / c, sy / c, sz / c
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for b in range(c):
            dx, dy, dz = ex[b] - mx, ey[b] - my, ez[b] - mz
            a00 += dx * dx
            a01 += dx * dy
            a02 += dx * dz
            a11 += dy * dy
            a12 += dy * dz
            a22 += dz * dz
        nx, ny, nz = smallest_eigenvector(a00, a01, a02, a11, a12, a22)
        normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
        qnormal[i, 0], qnormal[i, 1], qnormal[i, 2] = nx, ny, nz
        if not quadric:
            continue
        plane = mx * nx + my * ny + mz * nz
        height[i] = plane
        if c < 10:
            continue
        if abs(nx) < 0.9:  # tangent frame
            tx, ty, tz = 0.0, nz, -ny
        else:
            tx, ty, tz = -nz, 0.0, nx
        tn = np.sqrt(tx * tx + ty * ty + tz * tz)
        tx, ty, tz = tx / tn, ty / tn, tz / tn
        bx, by, bz = ny * tz - nz * ty, nz * tx - nx * tz, nx * ty - ny * tx
        scale = 1.0 / max(dist[i, c - 1] if dist[i, c - 1] < np.inf else cut, 1e-12)
        # moments of the monomials (1, u, v, u^2, uv, v^2): 15 distinct sums, and the
        # right-hand side w times each
        s1 = su = sv = suu = suv = svv = 0.0
        suuu = suuv = suvv = svvv = suuuu = suuuv = suuvv = suvvv = svvvv = 0.0
        gw = gu = gv = guu = guv = gvv = 0.0
        for b in range(c):
            u = (ex[b] * tx + ey[b] * ty + ez[b] * tz) * scale
            v = (ex[b] * bx + ey[b] * by + ez[b] * bz) * scale
            w = ex[b] * nx + ey[b] * ny + ez[b] * nz
            uu, uv, vv = u * u, u * v, v * v
            s1 += 1.0
            su += u
            sv += v
            suu += uu
            suv += uv
            svv += vv
            suuu += uu * u
            suuv += uu * v
            suvv += u * vv
            svvv += vv * v
            suuuu += uu * uu
            suuuv += uu * uv
            suuvv += uu * vv
            suvvv += uv * vv
            svvvv += vv * vv
            gw += w
            gu += w * u
            gv += w * v
            guu += w * uu
            guv += w * uv
            gvv += w * vv
        H[0, 0], H[1, 0], H[2, 0], H[3, 0], H[4, 0], H[5, 0] = s1, su, sv, suu, suv, svv
        H[1, 1], H[2, 1], H[3, 1], H[4, 1], H[5, 1] = suu, suv, suuu, suuv, suvv
        H[2, 2], H[3, 2], H[4, 2], H[5, 2] = svv, suuv, suvv, svvv
        H[3, 3], H[4, 3], H[5, 3] = suuuu, suuuv, suuvv
        H[4, 4], H[5, 4] = suuvv, suvvv
        H[5, 5] = svvvv
        g[0], g[1], g[2], g[3], g[4], g[5] = gw, gu, gv, guu, guv, gvv
        for r in range(6):
            for t in range(r + 1, 6):
                H[r, t] = H[t, r]
        a0 = _cholesky_solve6(H, g, L, y, inv)
        if np.isfinite(a0) and abs(a0) <= 2.0 * abs(plane) + cut:
            height[i] = a0
            du, dv = y[1] * scale, y[2] * scale  # the surface's slope at the point
            qx = nx - du * tx - dv * bx
            qy = ny - du * ty - dv * by
            qz = nz - du * tz - dv * bz
            qn = np.sqrt(qx * qx + qy * qy + qz * qz)
            if np.isfinite(qn) and qn > 0.0:
                qnormal[i, 0], qnormal[i, 1], qnormal[i, 2] = qx / qn, qy / qn, qz / qn
    return normal, height, count, qnormal


@numba.njit(cache=True)
def _find(sorted_keys, key):  # type: ignore[no-untyped-def]
    """Index of ``key`` in the increasing ``sorted_keys``, or -1 (binary search)."""
    lo, hi = 0, sorted_keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo < sorted_keys.shape[0] and sorted_keys[lo] == key:
        return lo
    return -1


@numba.njit(cache=True)
def grid_knn(p, order, cell_keys, cell_start, cell_xyz, dims, radius, k, need, idx, dist):  # type: ignore[no-untyped-def]
    """The ``k`` nearest neighbours within ``radius`` of the points where ``need``
    (itself included), written into rows of ``idx`` (m, k) and ``dist`` (m, k).

    The points are binned in cubic cells of edge ``radius``: ``order`` sorts the points by
    cell, cell ``c`` (increasing ``cell_keys[c]``, integer coordinates ``cell_xyz[c]`` in a
    grid of ``dims``) holds ``order[cell_start[c]:cell_start[c + 1]]``, so the neighbours
    of a point are among the 27 cells around its own; those candidates are copied once per
    cell into a contiguous buffer. A row gets the neighbours in increasing distance, then
    ``-1`` / ``inf`` where fewer than ``k`` points lie within ``radius``.
    """
    m = p.shape[0]
    ncell = cell_keys.shape[0]
    r2 = radius * radius
    bx = np.empty(m)
    by = np.empty(m)
    bz = np.empty(m)
    bj = np.empty(m, dtype=np.int64)
    dd = np.empty(m + 1)
    di = np.empty(m + 1, dtype=np.int64)
    bd = np.empty(k)
    bi = np.empty(k, dtype=np.int64)
    for c in range(ncell):
        wanted = False
        for a in range(cell_start[c], cell_start[c + 1]):
            if need[order[a]]:
                wanted = True
                break
        if not wanted:
            continue
        nb = 0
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
                    s = _find(cell_keys, key)
                    if s >= 0:
                        for b in range(cell_start[s], cell_start[s + 1]):
                            j = order[b]
                            bx[nb] = p[j, 0]
                            by[nb] = p[j, 1]
                            bz[nb] = p[j, 2]
                            bj[nb] = j
                            nb += 1
        for a in range(cell_start[c], cell_start[c + 1]):
            i = order[a]
            if not need[i]:
                continue
            px, py, pz = p[i, 0], p[i, 1], p[i, 2]
            nin = 0
            for b in range(nb):  # distances, keeping those within the radius (branch-free)
                ex, ey, ez = bx[b] - px, by[b] - py, bz[b] - pz
                d2 = ex * ex + ey * ey + ez * ez
                dd[nin] = d2
                di[nin] = b
                nin += d2 <= r2
            found = 0
            worst = r2
            for e in range(nin):
                d2 = dd[e]
                if d2 > worst:
                    continue
                pos = found if found < k else k - 1
                while pos > 0 and bd[pos - 1] > d2:
                    bd[pos] = bd[pos - 1]
                    bi[pos] = bi[pos - 1]
                    pos -= 1
                bd[pos] = d2
                bi[pos] = bj[di[e]]
                if found < k:
                    found += 1
                if found == k:
                    worst = bd[k - 1]
            for t in range(found):
                idx[i, t] = bi[t]
                dist[i, t] = np.sqrt(bd[t])
            for t in range(found, k):
                idx[i, t] = -1
                dist[i, t] = np.inf


@numba.njit(cache=True)
def mean_capped(dist, k, cap, radius):  # type: ignore[no-untyped-def]
    """Per row, the mean of ``min(dist[:, 1:k + 1], cap)`` (the point itself, column 0,
    left out; missing neighbours, ``inf``, count as ``cap``) and how many of those
    ``k`` lie within ``radius``."""
    m = dist.shape[0]
    out = np.empty(m)
    within = np.zeros(m, dtype=np.int64)
    for i in range(m):
        s = 0.0
        c = 0
        for a in range(1, k + 1):
            s += min(dist[i, a], cap)
            c += dist[i, a] <= radius
        out[i] = s / k
        within[i] = c
    return out, within
