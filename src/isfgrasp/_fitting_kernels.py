"""Compiled kernels of ISF and IPFO (numba). See :mod:`isfgrasp.fitting` for the maths.

Array conventions: object samples ``obj_p``/``obj_n`` (m, 3); finger samples in their link
frames ``fp``/``fn`` (n, 3) concatenated over fingers, finger ``f`` owning rows
``fstart[f]:fstart[f + 1]`` and riding on link ``flink[f]``; ``T`` is gripper2object
(4, 4); ``q`` the actuated joint values (k,). The kinematic arrays are those of
:class:`isfgrasp._kinematics.KinematicTable`.
"""

from __future__ import annotations

import numba
import numpy as np

from ._kinematics import chain_jacobian, chain_pose, matmul
from ._nn import nearest_one


@numba.njit(cache=True)
def exp_so3(r):  # type: ignore[no-untyped-def]
    theta = np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    K = np.zeros((3, 3))
    K[0, 1] = -r[2]
    K[0, 2] = r[1]
    K[1, 0] = r[2]
    K[1, 2] = -r[0]
    K[2, 0] = -r[1]
    K[2, 1] = r[0]
    R = np.eye(3)
    if theta < 1e-12:
        return R + K
    a = np.sin(theta) / theta
    b = (1.0 - np.cos(theta)) / (theta * theta)
    return R + a * K + b * matmul(K, K)


@numba.njit(cache=True)
def solve_spd(H, g):  # type: ignore[no-untyped-def]
    """Solve ``H x = g`` for small symmetric positive semi-definite ``H`` (Cholesky with a
    tiny relative damping; rank-deficient directions get a zero component)."""
    n = H.shape[0]
    tr = 0.0
    for i in range(n):
        tr += H[i, i]
    lam = 1e-12 * (tr / n) + 1e-300
    L = np.zeros((n, n))
    for j in range(n):
        d = H[j, j] + lam
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if d <= lam * 1e-3:
            d = lam
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = H[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    y = np.empty(n)
    for i in range(n):
        v = g[i]
        for k in range(i):
            v -= L[i, k] * y[k]
        y[i] = v / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]
    return x


@numba.njit(cache=True)
def box_qp(H, g, lo, hi):  # type: ignore[no-untyped-def]
    """Minimise ``0.5 x'Hx - g'x`` subject to ``lo <= x <= hi`` (small dense, H PSD).

    Active-set method: solve on the free variables, clamp, release bounds whose
    multiplier has the wrong sign, repeat. With one variable it is exactly the clamped
    closed form ``clip(g / H, lo, hi)``.
    """
    k = H.shape[0]
    x = np.zeros(k)
    fixed = np.zeros(k, dtype=np.bool_)
    for _ in range(4 * k + 4):
        free = np.flatnonzero(~fixed)
        if len(free) > 0:
            Hf = np.empty((len(free), len(free)))
            gf = np.empty(len(free))
            for a in range(len(free)):
                gf[a] = g[free[a]]
                for c in range(k):
                    if fixed[c]:
                        gf[a] -= H[free[a], c] * x[c]
                for b in range(len(free)):
                    Hf[a, b] = H[free[a], free[b]]
            xf = solve_spd(Hf, gf)
            for a in range(len(free)):
                x[free[a]] = xf[a]
        changed = False
        for i in range(k):
            if not fixed[i]:
                if x[i] < lo[i]:
                    x[i] = lo[i]
                    fixed[i] = True
                    changed = True
                elif x[i] > hi[i]:
                    x[i] = hi[i]
                    fixed[i] = True
                    changed = True
        if changed:
            continue
        # release bounds whose Lagrange multiplier says the optimum is inside
        grad = np.empty(k)  # H @ x - g, written out: H may be a strided view
        for i in range(k):
            acc = -g[i]
            for j in range(k):
                acc += H[i, j] * x[j]
            grad[i] = acc
        for i in range(k):
            if fixed[i]:
                if (x[i] <= lo[i] and grad[i] < 0.0) or (x[i] >= hi[i] and grad[i] > 0.0):
                    fixed[i] = False
                    changed = True
        if not changed:
            break
    for i in range(k):
        x[i] = min(max(x[i], lo[i]), hi[i])
    return x


@numba.njit(cache=True)
def palm_solve(pw, npw, qq, nq, w, alpha, centre):  # type: ignore[no-untyped-def]
    """Palm step: linearised least squares for ``x = [r, t]``.

    Rows: ``w_i * [((p_i - c) x n_i)', n_i'] x = w_i * (q_i - p_i)'n_i`` (point-to-plane) and
    ``alpha * [(np_i x n_i)', 0] x = -alpha * (np_i'n_i + 1)`` (normal alignment), for the
    motion ``p -> c + exp(r) (p - c) + t``. Returns the 6-vector x.
    """
    H = np.zeros((6, 6))
    g = np.zeros(6)
    a = np.empty(6)
    a2 = alpha * alpha
    for i in range(pw.shape[0]):
        px = pw[i, 0] - centre[0]
        py = pw[i, 1] - centre[1]
        pz = pw[i, 2] - centre[2]
        nx, ny, nz = nq[i, 0], nq[i, 1], nq[i, 2]
        a[0] = py * nz - pz * ny
        a[1] = pz * nx - px * nz
        a[2] = px * ny - py * nx
        a[3] = nx
        a[4] = ny
        a[5] = nz
        b = (qq[i, 0] - pw[i, 0]) * nx + (qq[i, 1] - pw[i, 1]) * ny + (qq[i, 2] - pw[i, 2]) * nz
        wi = w[i] * w[i]
        for u in range(6):
            g[u] += wi * a[u] * b
            for v in range(6):
                H[u, v] += wi * a[u] * a[v]
        if alpha > 0.0:
            c0 = npw[i, 1] * nz - npw[i, 2] * ny
            c1 = npw[i, 2] * nx - npw[i, 0] * nz
            c2 = npw[i, 0] * ny - npw[i, 1] * nx
            bn = -(npw[i, 0] * nx + npw[i, 1] * ny + npw[i, 2] * nz + 1.0)
            g[0] += a2 * c0 * bn
            g[1] += a2 * c1 * bn
            g[2] += a2 * c2 * bn
            H[0, 0] += a2 * c0 * c0
            H[0, 1] += a2 * c0 * c1
            H[0, 2] += a2 * c0 * c2
            H[1, 0] += a2 * c1 * c0
            H[1, 1] += a2 * c1 * c1
            H[1, 2] += a2 * c1 * c2
            H[2, 0] += a2 * c2 * c0
            H[2, 1] += a2 * c2 * c1
            H[2, 2] += a2 * c2 * c2
    return solve_spd(H, g)


@numba.njit(cache=True)
def apply_palm(T, x, centre):  # type: ignore[no-untyped-def]
    """``T <- M @ T`` with ``M: p -> c + exp(r)(p - c) + t``."""
    R = exp_so3(x[:3])
    M = np.eye(4)
    M[:3, :3] = R
    for u in range(3):
        M[u, 3] = centre[u] + x[3 + u] - (R[u, 0] * centre[0] + R[u, 1] * centre[1]
                                          + R[u, 2] * centre[2])
    return matmul(M, T)


@numba.njit(cache=True)
def pose_fingers(  # type: ignore[no-untyped-def]
    T, q, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel, pw, npw
):
    """World (object-frame) positions/normals of finger rows ``sel`` into ``pw``/``npw``.

    ``sel`` holds (row, finger) pairs as a (s, 2) int array.
    """
    F = flink.shape[0]
    W = np.empty((F, 4, 4))
    for f in range(F):
        L = flink[f]
        W[f] = matmul(T, chain_pose(origins, axes, types, act, mult, off, cstart[L],
                                   cstart[L + 1], q))
    for s in range(sel.shape[0]):
        i = sel[s, 0]
        f = sel[s, 1]
        for u in range(3):
            pw[s, u] = (W[f, u, 0] * fp[i, 0] + W[f, u, 1] * fp[i, 1] + W[f, u, 2] * fp[i, 2]
                        + W[f, u, 3])
            npw[s, u] = W[f, u, 0] * fn[i, 0] + W[f, u, 1] * fn[i, 1] + W[f, u, 2] * fn[i, 2]


@numba.njit(cache=True)
def finger_solve(  # type: ignore[no-untyped-def]
    T, q, lower, upper, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel,
    pw, npw, qq, nq, w, alpha
):
    """Finger step: bounded linearised least squares for the joint values.

    Rows ``w_i * n_i' R J_i dq = -w_i * (p_i - q_i)'n_i``, ``J_i`` the Jacobian of the
    finger point w.r.t. the actuated joints, plus ``alpha * n_i' R Jn_i dq =
    -alpha (np_i'n_i + 1)`` with ``Jn_i`` the Jacobian of the finger normal (zero for
    prismatic fingers), subject to ``lower <= q + dq <= upper``. ``pw``/``npw`` are the
    current world points/normals of the rows ``sel``. Returns the new joint vector.
    """
    k = q.shape[0]
    H = np.zeros((k, k))
    g = np.zeros(k)
    R = T[:3, :3]
    a2 = alpha * alpha
    for f in range(flink.shape[0]):
        cnt = 0
        for s in range(sel.shape[0]):
            if sel[s, 1] == f:
                cnt += 1
        if cnt == 0:
            continue
        pts = np.empty((cnt, 3))
        tip = np.empty((cnt, 3))
        rows = np.empty(cnt, dtype=np.int64)
        c = 0
        for s in range(sel.shape[0]):
            if sel[s, 1] == f:
                for u in range(3):
                    pts[c, u] = fp[sel[s, 0], u]
                    tip[c, u] = fp[sel[s, 0], u] + fn[sel[s, 0], u]
                rows[c] = s
                c += 1
        L = flink[f]
        J = np.zeros((cnt, 3, k))
        chain_jacobian(origins, axes, types, act, mult, off, cstart[L], cstart[L + 1], q, pts, J)
        turns = False  # only revolute joints turn the finger normals
        for j in range(cstart[L], cstart[L + 1]):
            if types[j] == 2 and act[j] >= 0:
                turns = True
        Jt = J.copy()
        if turns:
            Jt[:] = 0.0
            chain_jacobian(origins, axes, types, act, mult, off, cstart[L], cstart[L + 1], q, tip,
                           Jt)
        row = np.empty(k)
        rown = np.empty(k)
        for c in range(cnt):
            s = rows[c]
            nx, ny, nz = nq[s, 0], nq[s, 1], nq[s, 2]
            for j in range(k):
                dx = R[0, 0] * J[c, 0, j] + R[0, 1] * J[c, 1, j] + R[0, 2] * J[c, 2, j]
                dy = R[1, 0] * J[c, 0, j] + R[1, 1] * J[c, 1, j] + R[1, 2] * J[c, 2, j]
                dz = R[2, 0] * J[c, 0, j] + R[2, 1] * J[c, 1, j] + R[2, 2] * J[c, 2, j]
                row[j] = nx * dx + ny * dy + nz * dz
                # d(normal)/dq = d(p + n)/dq - dp/dq (the link motion is affine in the point)
                ex = (R[0, 0] * (Jt[c, 0, j] - J[c, 0, j]) + R[0, 1] * (Jt[c, 1, j] - J[c, 1, j])
                      + R[0, 2] * (Jt[c, 2, j] - J[c, 2, j]))
                ey = (R[1, 0] * (Jt[c, 0, j] - J[c, 0, j]) + R[1, 1] * (Jt[c, 1, j] - J[c, 1, j])
                      + R[1, 2] * (Jt[c, 2, j] - J[c, 2, j]))
                ez = (R[2, 0] * (Jt[c, 0, j] - J[c, 0, j]) + R[2, 1] * (Jt[c, 1, j] - J[c, 1, j])
                      + R[2, 2] * (Jt[c, 2, j] - J[c, 2, j]))
                rown[j] = nx * ex + ny * ey + nz * ez
            b = -((pw[s, 0] - qq[s, 0]) * nx + (pw[s, 1] - qq[s, 1]) * ny
                  + (pw[s, 2] - qq[s, 2]) * nz)
            bn = -(npw[s, 0] * nx + npw[s, 1] * ny + npw[s, 2] * nz + 1.0)
            wi = w[s] * w[s]
            for u in range(k):
                g[u] += wi * row[u] * b + a2 * rown[u] * bn
                for v in range(k):
                    H[u, v] += wi * row[u] * row[v] + a2 * rown[u] * rown[v]
    dq = box_qp(H, g, lower - q, upper - q)
    return q + dq


@numba.njit(cache=True)
def fit_error(pw, npw, qq, nq, w, alpha):  # type: ignore[no-untyped-def]
    """``(E, mean |r|)``: weighted sum of squares (point-to-plane + alpha^2 normal) per pair,
    and the mean unweighted point-to-plane distance."""
    E = 0.0
    d = 0.0
    m = pw.shape[0]
    for i in range(m):
        r = ((pw[i, 0] - qq[i, 0]) * nq[i, 0] + (pw[i, 1] - qq[i, 1]) * nq[i, 1]
             + (pw[i, 2] - qq[i, 2]) * nq[i, 2])
        c = npw[i, 0] * nq[i, 0] + npw[i, 1] * nq[i, 1] + npw[i, 2] * nq[i, 2] + 1.0
        E += w[i] * w[i] * r * r + alpha * alpha * c * c
        d += abs(r)
    if m == 0:
        return np.inf, np.inf
    return E / m, d / m


@numba.njit(cache=True)
def one_sided_weights(pw, qq, nq, pen_weight, w):  # type: ignore[no-untyped-def]
    """Weight ``pen_weight`` for pairs whose finger point lies behind the object's tangent
    plane (inside the object), 1 otherwise."""
    for i in range(pw.shape[0]):
        r = ((pw[i, 0] - qq[i, 0]) * nq[i, 0] + (pw[i, 1] - qq[i, 1]) * nq[i, 1]
             + (pw[i, 2] - qq[i, 2]) * nq[i, 2])
        w[i] = pen_weight if r < 0.0 else 1.0


@numba.njit(cache=True)
def ipfo(  # type: ignore[no-untyped-def]
    T, q, lower, upper, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel,
    qq, nq, alpha, pen_weight, delta_e, max_iter
):
    """IPFO (paper Alg. 1) on fixed correspondences: alternate palm and finger steps until
    the stopping error ``sqrt(E / m)`` (root mean of the weighted objective, ``alpha`` as
    metres) drops by less than ``delta_e`` (metres). A step that raises the error
    is undone. Returns ``(T, q, rms_error, iterations)``."""
    m = sel.shape[0]
    pw = np.empty((m, 3))
    npw = np.empty((m, 3))
    w = np.ones(m)
    pose_fingers(T, q, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel, pw, npw)
    one_sided_weights(pw, qq, nq, pen_weight, w)
    E, _ = fit_error(pw, npw, qq, nq, w, alpha)
    e = np.sqrt(E)
    it = 0
    while it < max_iter:
        it += 1
        centre = np.zeros(3)
        for i in range(m):
            centre += pw[i]
        centre /= m
        x = palm_solve(pw, npw, qq, nq, w, alpha, centre)
        T_new = apply_palm(T, x, centre)
        pose_fingers(T_new, q, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel,
                     pw, npw)
        q_new = finger_solve(T_new, q, lower, upper, origins, axes, types, act, mult, off,
                             cstart, flink, fp, fn, sel, pw, npw, qq, nq, w, alpha)
        pose_fingers(T_new, q_new, origins, axes, types, act, mult, off, cstart, flink, fp, fn,
                     sel, pw, npw)
        one_sided_weights(pw, qq, nq, pen_weight, w)
        E_new, _ = fit_error(pw, npw, qq, nq, w, alpha)
        e_new = np.sqrt(E_new)
        if e_new > e:
            break
        T = T_new
        q = q_new
        done = e - e_new <= delta_e
        e = e_new
        if done:
            break
    return T, q, e, it


@numba.njit(cache=True)
def correspond(  # type: ignore[no-untyped-def]
    pw, npw, g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p, obj_n, max_dist,
    normal_cos, owner, keep, target
):
    """Nearest neighbours with outlier and duplicate rejection.

    A pair is dropped when farther than ``max_dist``, when the normals cannot face each
    other (``np . nq > normal_cos``), or when another finger point claims the same object
    sample at a smaller distance. ``owner`` (m,) must be all -1 on entry and is restored.
    Fills ``keep`` (bool) and ``target`` (object sample index); returns the kept count.
    """
    n = pw.shape[0]
    dist = np.empty(n)
    md2 = max_dist * max_dist
    for s in range(n):
        b, d2 = nearest_one(g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p, pw[s, 0],
                            pw[s, 1], pw[s, 2])
        target[s] = b
        dist[s] = d2
        ok = d2 <= md2
        if ok:
            c = npw[s, 0] * obj_n[b, 0] + npw[s, 1] * obj_n[b, 1] + npw[s, 2] * obj_n[b, 2]
            ok = c <= normal_cos
        keep[s] = ok
    for s in range(n):
        if keep[s]:
            b = target[s]
            o = owner[b]
            if o < 0:
                owner[b] = s
            elif dist[s] < dist[o]:
                keep[o] = False
                owner[b] = s
            else:
                keep[s] = False
    kept = 0
    for s in range(n):
        owner[target[s]] = -1
        if keep[s]:
            kept += 1
    return kept


@numba.njit(cache=True)
def isf(  # type: ignore[no-untyped-def]
    T, q, lower, upper, origins, axes, types, act, mult, off, cstart, flink, fp, fn,
    rows_finger, level_rows, level_start, obj_p, obj_n, g_origin, g_cell, g_shape, g_start,
    g_index, g_cdist, n_levels, I0, eps0, alpha, pen_weight, delta_e, outlier0, normal_cos,
    ipfo_max, min_pairs, hist
):
    """ISF (paper Alg. 2) with the multi-resolution pyramid.

    Level ``l`` (coarsest first) uses the finger rows ``level_rows[level_start[l]:
    level_start[l + 1]]``, at most ``I0 / 2**l`` iterations, tolerance ``eps0 * 2**l`` on
    the ratio ``eta`` of successive displacement norms, and outlier distance
    ``outlier0 * 2**l``. ``hist`` (H, 4) receives per iteration (level, mean point-to-plane
    distance of the kept pairs, kept pairs, IPFO iterations). Returns ``(T, q, n_hist,
    ok, converged)``; ``ok`` is False when some iteration had fewer than ``min_pairs``
    pairs; ``converged`` is True when ``ok`` and the finest level stopped because ``eta``
    came within its tolerance of 1 (not on its iteration cap).
    """
    owner = -np.ones(obj_p.shape[0], dtype=np.int64)
    nh = 0
    ok = True
    converged = False
    for l in range(n_levels - 1, -1, -1):
        rows = level_rows[level_start[l]:level_start[l + 1]]
        n = rows.shape[0]
        sel = np.empty((n, 2), dtype=np.int64)
        for s in range(n):
            sel[s, 0] = rows[s]
            sel[s, 1] = rows_finger[rows[s]]
        scale = 2.0**l
        I_l = max(1, int(I0 / scale))
        eps_l = eps0 * scale
        max_dist = outlier0 * scale
        P0 = np.empty((n, 3))
        N0 = np.empty((n, 3))
        pose_fingers(T, q, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel, P0,
                     N0)
        P = P0.copy()
        N = N0.copy()
        keep = np.zeros(n, dtype=np.bool_)
        target = np.zeros(n, dtype=np.int64)
        e_s = np.inf
        eta = 0.0
        it = 0
        while (eta < 1.0 - eps_l or eta > 1.0 + eps_l) and it < I_l:
            it += 1
            e_sp = e_s
            kept = correspond(P, N, g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p,
                              obj_n, max_dist, normal_cos, owner, keep, target)
            if kept < min_pairs:
                ok = False
                break
            selk = np.empty((kept, 2), dtype=np.int64)
            qq = np.empty((kept, 3))
            nq = np.empty((kept, 3))
            c = 0
            for s in range(n):
                if keep[s]:
                    selk[c, 0] = sel[s, 0]
                    selk[c, 1] = sel[s, 1]
                    qq[c] = obj_p[target[s]]
                    nq[c] = obj_n[target[s]]
                    c += 1
            T, q, _, n_ipfo = ipfo(T, q, lower, upper, origins, axes, types, act, mult, off,
                                   cstart, flink, fp, fn, selk, qq, nq, alpha, pen_weight,
                                   delta_e, ipfo_max)
            pose_fingers(T, q, origins, axes, types, act, mult, off, cstart, flink, fp, fn, sel,
                         P, N)
            if nh < hist.shape[0]:
                d = 0.0
                c = 0
                for s in range(n):
                    if keep[s]:
                        t = target[s]
                        d += abs((P[s, 0] - obj_p[t, 0]) * obj_n[t, 0]
                                 + (P[s, 1] - obj_p[t, 1]) * obj_n[t, 1]
                                 + (P[s, 2] - obj_p[t, 2]) * obj_n[t, 2])
                        c += 1
                hist[nh, 0] = l
                hist[nh, 1] = d / c
                hist[nh, 2] = kept
                hist[nh, 3] = n_ipfo
                nh += 1
            acc = 0.0
            for s in range(n):
                for u in range(3):
                    dd = P[s, u] - P0[s, u]
                    acc += dd * dd
            e_s = np.sqrt(acc)
            if e_sp == np.inf:
                eta = 0.0
            elif e_sp == 0.0:
                eta = 1.0
            else:
                eta = e_s / e_sp
        if not ok:
            break
        if l == 0:
            converged = 1.0 - eps_l <= eta <= 1.0 + eps_l
    return T, q, nh, ok, converged
