"""Compiled kernels of :mod:`isfgrasp.collision` (and of the settle rounds, which share
the link-grid lookups): signed distances of link samples to the object's surface samples,
least values of the link grids over object points, the grids' gradients.

Array conventions are those of :class:`isfgrasp.collision.LinkGeometry` (link samples and
grids) and :class:`isfgrasp._nn.CandidateGrid` (``g_*``: the object's nearest-neighbour
grid); ``T`` is gripper2object (4, 4), ``q`` the actuated joints, the kinematic arrays
those of :class:`isfgrasp._kinematics.KinematicTable`.
"""

from __future__ import annotations

import numba
import numpy as np

from ._kinematics import chain_pose, matmul
from ._nn import nearest_one

LOW_BLOCK = 4  # cells per axis of the blocks of ``LinkGeometry.sdf_low``


@numba.njit(cache=True)
def _signed_distance(  # type: ignore[no-untyped-def]
    g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p, obj_n, rho, x, y, z
):
    """(signed distance, distance to the nearest sample, nearest sample) of one point.

    Each object sample stands for a disc ("surfel") of radius ``rho`` in its tangent
    plane; the distance is to that disc, signed by the side of the plane.
    """
    b, d2 = nearest_one(g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p, x, y, z)
    dx = x - obj_p[b, 0]
    dy = y - obj_p[b, 1]
    dz = z - obj_p[b, 2]
    s = dx * obj_n[b, 0] + dy * obj_n[b, 1] + dz * obj_n[b, 2]
    d = np.sqrt(d2)
    tang = np.sqrt(max(d2 - s * s, 0.0))
    over = max(tang - rho, 0.0)
    mag = np.sqrt(s * s + over * over)
    return (mag if s >= 0.0 else -mag), d, b


@numba.njit(cache=True)
def link_samples_sd(  # type: ignore[no-untyped-def]
    T, q, origins, axes, types, act, mult, off, cstart, links, samples, owner, g_origin,
    g_cell, g_shape, g_start, g_index, g_cdist, obj_p, obj_n, rho, block, b_centre, b_radius,
    g_exact, g_band, within, out_sd, out_d, out_nn
):
    """Signed distance to the object of every link sample at pose ``T``, joints ``q``,
    with the distance to the nearest object sample and its index.

    With a finite ``within``, the samples of a block (``block``, ``b_centre``,
    ``b_radius``) that lies wholly farther than ``within`` from every object sample get
    ``inf``, ``inf``, -1 instead. A lower bound of the block centre's distance to the
    samples, less the block radius, bounds its samples' from below: in a cell whose list
    is exact (``g_exact``) the nearest-sample distance; in any other cell of the grid
    ``g_band`` + 0.1 cell (no sample lies within ``g_band`` + 1 cell of its centre, at
    most 0.87 cell away)."""
    W = np.empty((links.shape[0], 4, 4))
    for i in range(links.shape[0]):
        L = links[i]
        W[i] = matmul(T, chain_pose(origins, axes, types, act, mult, off, cstart[L],
                                   cstart[L + 1], q))
    skip = np.zeros(b_radius.shape[0], dtype=np.int8)  # 0 not yet known, 1 skip, 2 compute
    for s in range(samples.shape[0]):
        M = W[owner[s]]
        if within < np.inf:
            bk = block[s]
            if skip[bk] == 0:
                skip[bk] = 2
                c = b_centre[bk]
                cx = M[0, 0] * c[0] + M[0, 1] * c[1] + M[0, 2] * c[2] + M[0, 3]
                cy = M[1, 0] * c[0] + M[1, 1] * c[1] + M[1, 2] * c[2] + M[1, 3]
                cz = M[2, 0] * c[0] + M[2, 1] * c[1] + M[2, 2] * c[2] + M[2, 3]
                i = int(np.floor((cx - g_origin[0]) / g_cell))
                j = int(np.floor((cy - g_origin[1]) / g_cell))
                k = int(np.floor((cz - g_origin[2]) / g_cell))
                if 0 <= i < g_shape[0] and 0 <= j < g_shape[1] and 0 <= k < g_shape[2]:
                    if g_exact[(i * g_shape[1] + j) * g_shape[2] + k]:
                        _, d2 = nearest_one(g_origin, g_cell, g_shape, g_start, g_index,
                                            g_cdist, obj_p, cx, cy, cz)
                        low = np.sqrt(d2)
                    else:  # no sample within band + cell of the cell's centre
                        low = g_band + 0.1 * g_cell
                    if low - b_radius[bk] - 1e-9 > within:
                        skip[bk] = 1
            if skip[bk] == 1:
                out_sd[s] = np.inf
                out_d[s] = np.inf
                out_nn[s] = -1
                continue
        x = M[0, 0] * samples[s, 0] + M[0, 1] * samples[s, 1] + M[0, 2] * samples[s, 2] + M[0, 3]
        y = M[1, 0] * samples[s, 0] + M[1, 1] * samples[s, 1] + M[1, 2] * samples[s, 2] + M[1, 3]
        z = M[2, 0] * samples[s, 0] + M[2, 1] * samples[s, 1] + M[2, 2] * samples[s, 2] + M[2, 3]
        sd, d, b = _signed_distance(g_origin, g_cell, g_shape, g_start, g_index, g_cdist,
                                    obj_p, obj_n,
                                    rho, x, y, z)
        out_sd[s] = sd
        out_d[s] = d
        out_nn[s] = b


@numba.njit(cache=True)
def _trilinear(sdf, base, nx, ny, nz, u, v, w):  # type: ignore[no-untyped-def]
    a = int(u)
    b = int(v)
    c = int(w)
    fu = u - a
    fv = v - b
    fw = w - c
    val = 0.0
    for da in range(2):
        for db in range(2):
            for dc in range(2):
                wt = (fu if da else 1 - fu) * (fv if db else 1 - fv) * (fw if dc else 1 - fw)
                val += wt * sdf[base + ((a + da) * ny + (b + db)) * nz + (c + dc)]
    return val


@numba.njit(cache=True)
def points_in_links(  # type: ignore[no-untyped-def]
    T, q, origins, axes, types, act, mult, off, cstart, links, sdf, sdf_start, sdf_origin,
    sdf_pitch, sdf_shape, sdf_low, low_start, pts, active, out_min, out_arg
):
    """Per link, the least signed distance to that link (negative = inside) of object
    points ``pts`` (object frame), by trilinear interpolation in the link's grid, and the
    point attaining it; +inf / -1 if no point lies within the grid or the link is not
    ``active``."""
    for i in range(links.shape[0]):
        out_min[i] = np.inf
        out_arg[i] = -1
        if not active[i]:
            continue
        L = links[i]
        M = matmul(T, chain_pose(origins, axes, types, act, mult, off, cstart[L], cstart[L + 1],
                                 q))
        out_min[i], out_arg[i] = least_grid_value(M, pts, sdf, sdf_start[i], sdf_origin[i],
                                                  sdf_pitch[i], sdf_shape[i, 0],
                                                  sdf_shape[i, 1], sdf_shape[i, 2], sdf_low,
                                                  low_start[i])


@numba.njit(cache=True)
def least_grid_value(M, pts, sdf, base, o, h, nx, ny, nz, low,  # type: ignore[no-untyped-def]
                     lbase):
    """Least trilinear value of the link grid at ``sdf[base:]`` (corner ``o``, pitch ``h``,
    ``nx, ny, nz`` nodes) over ``pts`` (object frame) at link pose ``M``, and the point
    attaining it (``inf``, -1 when none lies inside the grid).

    Each link-frame coordinate is tested against the grid's extent (grown by a hair
    against rounding) as soon as it is known, so most points outside are skipped before
    the other coordinates and the divisions; the exact test on the grid coordinates
    decides for the rest. A point whose block floor (``low[lbase:]``, see
    :class:`LinkGeometry`) is not below the best value so far, less 1e-12 for the
    rounding of the interpolation, cannot improve on it and is not interpolated."""
    my = (ny - 2) // LOW_BLOCK + 1
    mz = (nz - 2) // LOW_BLOCK + 1
    best = np.inf
    arg = -1
    ex = h * (nx - 1) * (1.0 + 1e-9) + 1e-12
    ey = h * (ny - 1) * (1.0 + 1e-9) + 1e-12
    ez = h * (nz - 1) * (1.0 + 1e-9) + 1e-12
    for s in range(pts.shape[0]):
        dx = pts[s, 0] - M[0, 3]
        dy = pts[s, 1] - M[1, 3]
        dz = pts[s, 2] - M[2, 3]
        # link frame: R^T (p - t)
        a = M[0, 0] * dx + M[1, 0] * dy + M[2, 0] * dz - o[0]
        if a < -1e-12 or a > ex:
            continue
        b = M[0, 1] * dx + M[1, 1] * dy + M[2, 1] * dz - o[1]
        if b < -1e-12 or b > ey:
            continue
        c = M[0, 2] * dx + M[1, 2] * dy + M[2, 2] * dz - o[2]
        if c < -1e-12 or c > ez:
            continue
        u = a / h
        v = b / h
        w = c / h
        if u < 0 or v < 0 or w < 0 or u >= nx - 1 or v >= ny - 1 or w >= nz - 1:
            continue
        floor = low[lbase + ((int(u) // LOW_BLOCK) * my + int(v) // LOW_BLOCK) * mz
                    + int(w) // LOW_BLOCK]
        if floor - 1e-12 >= best:
            continue
        val = _trilinear(sdf, base, nx, ny, nz, u, v, w)
        if val < best:
            best = val
            arg = s
    return best, arg


@numba.njit(cache=True)
def sdf_gradient(sdf, base, origin, h, shape, p):  # type: ignore[no-untyped-def]
    """Unit gradient (link frame) of a link's grid at link-frame point ``p``."""
    g = np.zeros(3)
    nx, ny, nz = shape[0], shape[1], shape[2]
    lim = np.array([nx - 1.0, ny - 1.0, nz - 1.0])
    for k in range(3):
        pp = p.copy()
        pm = p.copy()
        pp[k] += 0.5 * h
        pm[k] -= 0.5 * h
        up = (pp - origin) / h
        um = (pm - origin) / h
        for j in range(3):
            up[j] = min(max(up[j], 0.0), lim[j] - 1e-9)
            um[j] = min(max(um[j], 0.0), lim[j] - 1e-9)
        g[k] = (_trilinear(sdf, base, nx, ny, nz, up[0], up[1], up[2])
                - _trilinear(sdf, base, nx, ny, nz, um[0], um[1], um[2])) / h
    n = np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
    if n > 0:
        g /= n
    return g


@numba.njit(cache=True)
def _most_clear_block(  # type: ignore[no-untyped-def]
    g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p, obj_n, rho, p, size
):
    """A block stops as soon as its running minimum is no larger than the best block's
    minimum so far: it can no longer be the first largest."""
    best = -np.inf
    arg = 0
    for blk in range(p.shape[0] // size):
        low = np.inf
        for s in range(blk * size, (blk + 1) * size):
            sd = _signed_distance(g_origin, g_cell, g_shape, g_start, g_index, g_cdist,
                                  obj_p, obj_n, rho, p[s, 0], p[s, 1], p[s, 2])[0]
            low = min(low, sd)
            if blk > 0 and low <= best:
                break
        if blk == 0 or low > best:
            best = low
            arg = blk
    return arg


@numba.njit(cache=True)
def _sd_many(  # type: ignore[no-untyped-def]
    g_origin, g_cell, g_shape, g_start, g_index, g_cdist, obj_p, obj_n, rho, p, out
):
    for s in range(p.shape[0]):
        out[s] = _signed_distance(g_origin, g_cell, g_shape, g_start, g_index, g_cdist,
                                  obj_p, obj_n,
                                  rho, p[s, 0], p[s, 1], p[s, 2])[0]
