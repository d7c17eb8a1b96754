"""Compiled rounds of :func:`isfgrasp.quality.settle`: the fingers' gaps from the link
grids, the linearised gap equations and their least-squares step, all in one call.

The Python side (:func:`isfgrasp.quality.settle`) gathers the arrays once per gripper
and object; this module only computes. Same arithmetic as the rounds it replaces: the
gap of a finger is the least trilinear signed distance of the object points near the
hand to its link grid, the witness point's outward link normal is the grid's
gradient there, and each round solves ``gap_f - a_f . (R J_f dq + dt) = clearance`` by
least squares (LAPACK ``gelsd``, the cut-off of ``numpy.linalg.lstsq``'s default).
"""

from __future__ import annotations

import numba
import numpy as np

from ._collision_kernels import least_grid_value, sdf_gradient
from ._kinematics import chain_jacobian, chain_pose, matmul

__all__ = ["settle_rounds"]

NO_POINT_GAP = 0.002  # a finger with no object point in its grid moves as if this far
REGATHER = 0.005  # gather the points near the hand again after the palm moved this far
SLACK = 0.003  # a finger's own points: those within this of its grid box (link frame)


@numba.njit(cache=True)
def _gather(T, q, origins, axes, types, act, mult, off, cstart, links, centres, radii,
            margin):  # type: ignore[no-untyped-def]
    """The spheres around the hand whose cloud points the fingers consider: radius
    ``radii + margin`` about each posed link's bounding-box centre (``centres``, link
    frames)."""
    n = links.shape[0]
    c = np.empty((n, 3))
    r = np.empty(n)
    for i in range(n):
        L = links[i]
        M = matmul(T, chain_pose(origins, axes, types, act, mult, off, cstart[L], cstart[L + 1],
                                 q))
        for a in range(3):
            c[i, a] = (M[a, 0] * centres[i, 0] + M[a, 1] * centres[i, 1]
                       + M[a, 2] * centres[i, 2] + M[a, 3])
        r[i] = radii[i] + margin
    return c, r


@numba.njit(cache=True)
def _box_points(M, pts, o, h, shape, slack, c, r, out):  # type: ignore[no-untyped-def]
    """Copy into ``out`` the points of ``pts`` (in order) whose link-frame coordinates at
    link pose ``M`` lie within ``slack`` of the grid box (corner ``o``, pitch ``h``,
    ``shape`` nodes) and that lie in one of the spheres ``c``, ``r`` (:func:`_gather`);
    return their count."""
    lo0 = o[0] - slack
    lo1 = o[1] - slack
    lo2 = o[2] - slack
    hi0 = o[0] + h * (shape[0] - 1) + slack
    hi1 = o[1] + h * (shape[1] - 1) + slack
    hi2 = o[2] + h * (shape[2] - 1) + slack
    n = 0
    for s in range(pts.shape[0]):
        dx = pts[s, 0] - M[0, 3]
        dy = pts[s, 1] - M[1, 3]
        dz = pts[s, 2] - M[2, 3]
        a = M[0, 0] * dx + M[1, 0] * dy + M[2, 0] * dz
        if a < lo0 or a > hi0:
            continue
        b = M[0, 1] * dx + M[1, 1] * dy + M[2, 1] * dz
        if b < lo1 or b > hi1:
            continue
        e = M[0, 2] * dx + M[1, 2] * dy + M[2, 2] * dz
        if e < lo2 or e > hi2:
            continue
        inside = False
        for i in range(c.shape[0]):
            ex = pts[s, 0] - c[i, 0]
            ey = pts[s, 1] - c[i, 1]
            ez = pts[s, 2] - c[i, 2]
            if ex * ex + ey * ey + ez * ez <= r[i] * r[i]:
                inside = True
                break
        if not inside:
            continue
        out[n, 0] = pts[s, 0]
        out[n, 1] = pts[s, 1]
        out[n, 2] = pts[s, 2]
        n += 1
    return n


@numba.njit(cache=True)
def _box_drift(M, M0, o, h, shape):  # type: ignore[no-untyped-def]
    """Bound on how far any point of the grid box (corner ``o``, pitch ``h``, ``shape``
    nodes, link frame) moved between link poses ``M0`` and ``M``: the centre's shift
    plus the rotation change (Frobenius norm) times the box's half diagonal."""
    r2 = 0.0
    for a in range(3):
        for c in range(3):
            d = M[a, c] - M0[a, c]
            r2 += d * d
    half = 0.0
    mid = np.empty(3)
    for a in range(3):
        e = 0.5 * h * (shape[a] - 1)
        half += e * e
        mid[a] = o[a] + e
    shift = 0.0
    for a in range(3):
        d = 0.0
        for c in range(3):
            d += (M[a, c] - M0[a, c]) * mid[c]
        d += M[a, 3] - M0[a, 3]
        shift += d * d
    return np.sqrt(shift) + np.sqrt(r2) * np.sqrt(half)


@numba.njit(cache=True)
def _lstsq(A, b):  # type: ignore[no-untyped-def]
    """Minimum-norm least squares with ``numpy.linalg.lstsq``'s default cut-off."""
    rcond = np.finfo(np.float64).eps * max(A.shape[0], A.shape[1])
    return np.linalg.lstsq(np.ascontiguousarray(A), np.ascontiguousarray(b), rcond)[0]


@numba.njit(cache=True)
def settle_rounds(T, q, origins, axes, types, act, mult, off, cstart, links, sdf, sdf_start,
                  sdf_origin, sdf_pitch, sdf_shape, sdf_low, low_start, centres, radii, cloud,
                  slots, finger_link,
                  centroids, patch_normals, scale, lower, upper, basis, clearance, iterations,
                  tolerance, max_step, out_gaps):  # type: ignore[no-untyped-def]
    """Settle in place: ``T`` (4, 4, only its translation moves) and ``q`` (k,) are
    updated; ``out_gaps`` (F,) receives each finger's last gap. See
    :func:`isfgrasp.quality.settle` for the equations."""
    k = q.shape[0]
    nf = slots.shape[0]
    nb = basis.shape[1]
    # The fingers consider the cloud points in the spheres about the links (``near``,
    # gathered again when the palm has moved REGATHER). Per finger, ``own`` holds those
    # within SLACK of its grid box at the pose ``own_at`` they were taken at, in cloud
    # order: while no point of the box has moved SLACK since, they include every
    # considered point inside the grid, so the least grid value over them is the one over
    # all, attained first by the same point.
    near = _gather(T, q, origins, axes, types, act, mult, off, cstart, links, centres, radii,
                   0.01)
    near_at = T[:3, 3].copy()
    own = np.empty((nf, cloud.shape[0], 3))
    own_n = np.full(nf, -1, dtype=np.int64)
    own_at = np.empty((nf, 4, 4))
    best_worst = np.inf
    A = np.empty((nf, k + nb))
    b = np.empty(nf)
    J = np.zeros((1, 3, k))
    for it in range(iterations + 1):  # the last round only measures the returned pose
        moved = np.sqrt(((T[:3, 3] - near_at) ** 2).sum())
        if moved > REGATHER:
            near = _gather(T, q, origins, axes, types, act, mult, off, cstart, links, centres,
                           radii, 0.01)
            near_at = T[:3, 3].copy()
            own_n[:] = -1
        for fi in range(nf):
            s = slots[fi]
            L = finger_link[fi]
            M = matmul(T, chain_pose(origins, axes, types, act, mult, off, cstart[L], cstart[L + 1],
                                 q))
            R = np.ascontiguousarray(M[:3, :3])
            if own_n[fi] < 0 or _box_drift(M, own_at[fi], sdf_origin[s], sdf_pitch[s],
                                           sdf_shape[s]) > 0.5 * SLACK:
                own_n[fi] = _box_points(M, cloud, sdf_origin[s], sdf_pitch[s], sdf_shape[s],
                                        SLACK, near[0], near[1], own[fi])
                own_at[fi] = M
            pts = own[fi, :own_n[fi]]
            val, arg = least_grid_value(M, pts, sdf, sdf_start[s], sdf_origin[s],
                                         sdf_pitch[s], sdf_shape[s, 0], sdf_shape[s, 1],
                                         sdf_shape[s, 2], sdf_low, low_start[s])
            if arg < 0:
                gap = NO_POINT_GAP
                a_world = R @ patch_normals[fi]
                witness = centroids[fi].copy()
            else:
                gap = val
                y = pts[arg]
                witness = R.T @ (y - M[:3, 3])
                a_world = R @ sdf_gradient(sdf, sdf_start[s], sdf_origin[s], sdf_pitch[s],
                                           sdf_shape[s], witness)
            out_gaps[fi] = gap
            J[:] = 0.0
            chain_jacobian(origins, axes, types, act, mult, off, cstart[L], cstart[L + 1], q,
                           witness.reshape(1, 3), J)
            aR = a_world @ np.ascontiguousarray(T[:3, :3])
            for j in range(k):
                A[fi, j] = -(aR[0] * J[0, 0, j] + aR[1] * J[0, 1, j] + aR[2] * J[0, 2, j]) \
                    * scale[j]
            for j in range(nb):
                A[fi, k + j] = -(a_world[0] * basis[0, j] + a_world[1] * basis[1, j]
                                 + a_world[2] * basis[2, j])
            b[fi] = clearance - gap
        worst = np.abs(b).max()
        if worst < tolerance or it == iterations:
            break
        if it >= 3 and worst > 0.8 * best_worst:  # not converging: leave it to the checks
            break
        best_worst = min(best_worst, worst)
        x = _lstsq(A, b)
        step = np.abs(x).max()
        if step > max_step:  # the linear model holds only near the witness points
            x *= max_step / step
        q_new = np.empty(k)
        clipped = False
        for j in range(k):
            want = q[j] + x[j] * scale[j]
            q_new[j] = min(max(want, lower[j]), upper[j])
            if abs(q_new[j] - want) > 1e-8 + 1e-5 * abs(want):  # numpy.allclose's test
                clipped = True
        if clipped:
            done = np.zeros(nf)
            for fi in range(nf):
                for j in range(k):
                    done[fi] += A[fi, j] * ((q_new[j] - q[j]) / scale[j])
            x[k:] = _lstsq(A[:, k:], b - done)
        q[:] = q_new
        for a in range(3):
            for j in range(nb):
                T[a, 3] += basis[a, j] * x[k + j]
