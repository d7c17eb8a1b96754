"""Collision of the posed gripper with the object.

Two complementary tests, both on every link of the gripper at its final joint values:

- **Meshes** (exact): python-fcl BVH-BVH collision of each link's collision mesh with the
  object mesh. Surface intersection tests miss a link buried wholly inside the object, so
  a guard also tests the link's surface samples against the object's signed distance.
- **Point clouds**: the cloud points are looked up in each link's signed-distance grid
  (link frame, precomputed once per gripper); a point deeper than ``tolerance`` inside a
  link is a collision. A link poking through the seen surface leaves that surface's
  points inside it, so it is caught too; unseen space is not presumed occupied.

``depth`` is always the deepest object point (dense mesh samples or cloud points) inside
any link, from the link grids.

Signed distance to the object (positive outside) treats each object sample ``q`` as a
disc of radius ``surfel_radius`` in its tangent plane: the distance to the nearest
sample's disc, signed by the side of its plane. Only values within ``NEAR`` (3 mm) of a
sample are trusted for depths.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import fcl
import numba
import numpy as np
import trimesh
from numpy.typing import NDArray
from pykdtree.kdtree import KDTree

from ._kinematics import chain_pose, matmul
from ._nn import nearest_one
from ._urdf import winding_numbers

if TYPE_CHECKING:
    from .fitting import ObjectIndex
    from .gripper import Gripper

log = logging.getLogger(__name__)

__all__ = ["LinkGeometry", "CollisionReport", "Collider", "link_geometry", "object_signed_distance",
           "most_clear_block"]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LinkGeometry:
    """Per-link collision data of a gripper, built once.

    ``samples``/``sample_link`` are surface samples of every link (link frames) and the
    link index they belong to; ``sdf`` holds, flattened, one signed-distance grid per
    link (negative inside), grid ``i`` at ``sdf[sdf_start[i]:]`` with corner
    ``sdf_origin[i]``, node pitch ``sdf_pitch[i]`` and ``sdf_shape[i]`` nodes.
    ``sdf_low`` holds, flattened from ``low_start[i]``, the least node value of each
    ``LOW_BLOCK``-cube of cells of grid ``i`` (``(n - 2) // LOW_BLOCK + 1`` blocks per axis
    of ``n`` nodes), a floor under every trilinear value in the block.
    ``sample_block`` puts every sample in a block of its link (a ``BLOCK``-sized cube of
    the link frame) with centre ``block_centre`` and radius ``block_radius`` enclosing
    its samples, so that whole blocks far from the object can be skipped.
    """

    links: NDArray[np.int64]  # link indices (into the kinematic table) with geometry
    names: tuple[str, ...]
    bvh: tuple[fcl.BVHModel, ...]
    samples: Array
    sample_normals: Array
    sample_link: NDArray[np.int64]  # position in ``links``
    sdf: Array
    sdf_start: NDArray[np.int64]
    sdf_origin: Array
    sdf_pitch: Array
    sdf_shape: NDArray[np.int64]
    sample_block: NDArray[np.int64]
    block_centre: Array
    block_radius: Array
    sdf_low: Array
    low_start: NDArray[np.int64]


BLOCK = 0.0015  # edge of the link-frame cubes grouping link samples, metres


def _blocks(samples: Array, owner: NDArray[np.int64]) -> tuple[NDArray[np.int64], Array, Array]:
    """``(block of each sample, block centres, block radii)``: samples grouped by link
    and ``BLOCK`` cube; a block's radius (grown by a hair) encloses its samples."""
    cube = np.floor(samples / BLOCK).astype(np.int64)
    keys = np.column_stack([owner, cube])
    _, first, block = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    block = block.reshape(-1).astype(np.int64)
    centre = (cube[first] + 0.5) * BLOCK
    radius = np.zeros(len(first))
    np.maximum.at(radius, block, np.linalg.norm(samples - centre[block], axis=1))
    return block, np.ascontiguousarray(centre), radius * (1.0 + 1e-9) + 1e-9


LOW_BLOCK = 4  # cells per axis of the blocks of ``LinkGeometry.sdf_low``


def _block_minima(grid: Array) -> Array:
    """Least node value of each ``LOW_BLOCK``-cube of cells of a 3-D node grid (block
    ``b`` of an axis covers nodes ``b * LOW_BLOCK`` to ``(b + 1) * LOW_BLOCK``), flat."""
    out = grid
    for axis in range(3):
        n = out.shape[axis]
        nb = (n - 2) // LOW_BLOCK + 1
        pad = [(0, 0)] * 3
        pad[axis] = (0, nb * LOW_BLOCK + 1 - n)
        full = np.pad(out, pad, constant_values=np.inf)
        take = [np.take(full, np.arange(k, k + nb * LOW_BLOCK, LOW_BLOCK), axis=axis)
                for k in range(LOW_BLOCK + 1)]
        out = np.minimum.reduce(take)
    return np.ascontiguousarray(out, dtype=np.float64).reshape(-1)


def _bvh(mesh: trimesh.Trimesh) -> fcl.BVHModel:
    m = fcl.BVHModel()
    m.beginModel(len(mesh.vertices), len(mesh.faces))
    m.addSubModel(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32))
    m.endModel()
    return m


def _sdf_grid(mesh: trimesh.Trimesh, pitch: float, margin: float,
              max_nodes: int = 300_000) -> tuple[Array, Array, float, NDArray[np.int64]]:
    """Signed distance on a node grid: distance to dense surface samples, sign from the
    nearest sample's outward normal."""
    lo = mesh.bounds[0] - margin
    hi = mesh.bounds[1] + margin
    pitch = max(pitch, float(np.prod(hi - lo) / max_nodes) ** (1.0 / 3.0))
    shape = np.ceil((hi - lo) / pitch).astype(np.int64) + 1
    n_dense = int(min(100_000, max(2000, mesh.area / (0.5 * pitch) ** 2)))
    pts, fi = trimesh.sample.sample_surface(mesh, n_dense, seed=7)
    nrm = mesh.face_normals[fi]
    axes = [lo[i] + np.arange(shape[i]) * pitch for i in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    d, j = KDTree(np.ascontiguousarray(pts)).query(nodes)
    j = j.astype(np.int64)
    if mesh.is_watertight:
        # inside/outside by the generalised winding number: exact for closed meshes, unlike
        # the nearest sample's normal, which misleads beside edges
        tris = np.ascontiguousarray(mesh.triangles, dtype=np.float64)
        inside = winding_numbers(tris, np.ascontiguousarray(nodes)) > 0.5
    else:
        inside = np.einsum("ij,ij->i", nodes - pts[j], nrm[j]) < 0.0
    sign = np.where(inside, -1.0, 1.0)
    return (d * sign).astype(np.float64), lo, pitch, shape


_GEOMETRY_CACHE: weakref.WeakKeyDictionary[Gripper, LinkGeometry] = weakref.WeakKeyDictionary()

NEAR = 0.003
"""Within this distance of the nearest object sample, signed distances are point-to-plane
and reliable; beyond it they are point-to-point with the sign of the nearest normal."""


def _cache_dir() -> Path:
    root = os.environ.get("ISFGRASP_CACHE")
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "isfgrasp") / "links"


def _link_data(mesh: trimesh.Trimesh, sample_spacing: float,
               sdf_pitch: float) -> dict[str, Array]:
    """Surface samples and distance grid of one link mesh, cached on disk by content."""
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, np.int64).tobytes())
    h.update(np.array([sample_spacing, sdf_pitch, 2.0]).tobytes())  # 2.0: format version
    path = _cache_dir() / f"{h.hexdigest()}.npz"
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, KeyError):
        pass
    n = int(max(50, mesh.area / sample_spacing**2))
    p, fi = trimesh.sample.sample_surface(mesh, n, seed=3)
    g, lo, pitch, shape = _sdf_grid(mesh, sdf_pitch, margin=0.002)
    data = {"samples": np.asarray(p, np.float64), "normals": mesh.face_normals[fi],
            "sdf": g, "origin": lo, "pitch": np.array(pitch), "shape": shape}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz")
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **data)
        os.replace(tmp, path)
    except OSError:  # a read-only home is no reason to fail
        log.debug("cannot write link cache %s", path)
    return data


def link_geometry(gripper: Gripper, *, sample_spacing: float = 0.0008,
                  sdf_pitch: float = 0.0004) -> LinkGeometry:
    """Collision data for ``gripper`` (memoised per gripper object, grids cached on disk
    under ``$ISFGRASP_CACHE/links`` or ``~/.cache/isfgrasp/links``)."""
    cached = _GEOMETRY_CACHE.get(gripper)
    if cached is not None:
        return cached
    names = tuple(n for n in gripper.table.link_names if n in gripper.link_meshes)
    links = np.array([gripper.table.link_index(n) for n in names], dtype=np.int64)
    bvh, samples, normals, owner = [], [], [], []
    sdf, start, origin, pitch, shape = [], [0], [], [], []
    for i, name in enumerate(names):
        mesh = gripper.link_meshes[name]
        bvh.append(_bvh(mesh))
        d = _link_data(mesh, sample_spacing, sdf_pitch)
        samples.append(d["samples"])
        normals.append(d["normals"])
        owner.append(np.full(len(d["samples"]), i, dtype=np.int64))
        sdf.append(d["sdf"])
        start.append(start[-1] + len(d["sdf"]))
        origin.append(d["origin"])
        pitch.append(float(d["pitch"]))
        shape.append(d["shape"])
    all_samples = np.ascontiguousarray(np.concatenate(samples))
    sample_link = np.concatenate(owner)
    low = [_block_minima(g.reshape(tuple(n))) for g, n in zip(sdf, shape, strict=True)]
    geo = LinkGeometry(
        links, names, tuple(bvh), all_samples,
        np.ascontiguousarray(np.concatenate(normals)), sample_link,
        np.concatenate(sdf), np.array(start, dtype=np.int64), np.array(origin),
        np.array(pitch), np.array(shape, dtype=np.int64), *_blocks(all_samples, sample_link),
        np.concatenate(low), np.cumsum([0] + [len(x) for x in low]).astype(np.int64),
    )
    _GEOMETRY_CACHE[gripper] = geo
    return geo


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


@dataclass(frozen=True)
class CollisionReport:
    """Result of a collision check.

    ``collision`` is the verdict; ``depth`` (metres, >= 0) the deepest penetration seen
    by the sampled tests (object points inside links, link samples inside the object);
    ``link`` the first colliding link or ``None``.
    """

    collision: bool
    depth: float
    link: str | None


def object_signed_distance(index: ObjectIndex, points: Array) -> Array:
    """Signed distance (m, positive outside) of ``points`` (n, 3) to the object samples."""
    g = index.grid
    p = np.ascontiguousarray(points, np.float64)
    out = np.empty(len(p))
    _sd_many(g.origin, g.cell, g.shape, g.start, g.index, g.centre_dist, index.points,
             index.normals,
             index.surfel_radius, p, out)
    return out


def most_clear_block(index: ObjectIndex, points: Array, blocks: int) -> int:
    """Split ``points`` (n, 3) into ``blocks`` equal consecutive blocks; the first block
    whose least signed distance to the object samples is largest (``argmax`` of the
    blocks' minima of :func:`object_signed_distance`)."""
    g = index.grid
    p = np.ascontiguousarray(points, np.float64)
    return int(_most_clear_block(g.origin, g.cell, g.shape, g.start, g.index, g.centre_dist,
                                 index.points, index.normals, index.surfel_radius, p,
                                 len(p) // blocks))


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


class Collider:
    """Collision checks of a gripper against one object.

    Parameters
    ----------
    gripper : Gripper
    index : ObjectIndex
        The object's surface samples (for the signed distance of link samples).
    mesh : trimesh.Trimesh, optional
        The object mesh: enables the exact fcl test. Without it the object is a cloud.
    cloud : (n, 3) float, optional
        Object points tested against the link grids (default: the index samples): the
        cloud itself, or dense samples of a mesh surface.
    tolerance : float, metres
        Penetration allowed before the sampled test (point clouds) calls it a collision.
    """

    def __init__(self, gripper: Gripper, index: ObjectIndex, *, mesh: trimesh.Trimesh | None = None,
                 cloud: Array | None = None, tolerance: float = 0.0005) -> None:
        self.gripper = gripper
        self.index = index
        self.geometry = link_geometry(gripper)
        self.tolerance = float(tolerance)
        self.cloud = np.ascontiguousarray(index.points if cloud is None else cloud, np.float64)
        self._object = None
        self._triangles: Array | None = None
        if mesh is not None:
            self._object = fcl.CollisionObject(_bvh(mesh), fcl.Transform())
            self._triangles = np.ascontiguousarray(mesh.triangles, dtype=np.float64)
            self._links = [fcl.CollisionObject(b, fcl.Transform()) for b in self.geometry.bvh]
        t = gripper.table
        self.kinematics = (t.origins, t.axes, t.types, t.actuated, t.multiplier, t.offset,
                           t.chain_start)
        geo = self.geometry
        self.guard_rows = np.concatenate([
            np.flatnonzero(geo.sample_link == i)[
                np.linspace(0, np.count_nonzero(geo.sample_link == i) - 1, 256).astype(np.int64)]
            for i in range(len(geo.links))])

    def link_sample_distances(self, gripper2object: Array, q: Array, *, guard: bool = False,
                              rows: NDArray[np.int64] | slice | None = None,
                              within: float = np.inf,
                              ) -> tuple[Array, Array, NDArray[np.int64]]:
        """Per link sample (or per guard sample, a spread subset of 256 per link, or the
        samples ``rows``): signed distance to the object, distance to the nearest object
        sample (the signed value is trusted below ``NEAR``), and that sample's index.
        Samples shown to lie farther than ``within`` from every object sample may come
        back as ``inf, inf, -1`` (their signed distance exceeds ``within`` less the
        surfel radius in size)."""
        geo = self.geometry
        if rows is None and guard:
            rows = self.guard_rows
        samples = geo.samples if rows is None else geo.samples[rows]
        owner = geo.sample_link if rows is None else geo.sample_link[rows]
        block = geo.sample_block if rows is None else geo.sample_block[rows]
        sd = np.empty(len(samples))
        d = np.empty(len(samples))
        nn = np.empty(len(samples), dtype=np.int64)
        g = self.index.grid
        link_samples_sd(np.ascontiguousarray(gripper2object, np.float64),
                        np.ascontiguousarray(q, np.float64), *self.kinematics, geo.links,
                        np.ascontiguousarray(samples), np.ascontiguousarray(owner),
                        g.origin, g.cell, g.shape, g.start, g.index, g.centre_dist,
                        self.index.points, self.index.normals, self.index.surfel_radius,
                        np.ascontiguousarray(block), geo.block_centre, geo.block_radius,
                        g.exact, g.band, float(within), sd, d, nn)
        return sd, d, nn

    def object_in_links(self, gripper2object: Array, q: Array, *, points: Array | None = None,
                        active: NDArray[np.bool_] | None = None,
                        ) -> tuple[Array, NDArray[np.int64]]:
        """Per link (order of ``geometry.names``), the least signed distance of the object
        points (``points``, default all of ``cloud``) to that link (negative: inside; +inf
        when none is within 2 mm of it, or the link is not in the mask ``active``) and the
        index of the point attaining it (-1 if none)."""
        geo = self.geometry
        out = np.empty(len(geo.links))
        arg = np.empty(len(geo.links), dtype=np.int64)
        pts = self.cloud if points is None else points
        mask = np.ones(len(geo.links), dtype=np.bool_) if active is None else active
        points_in_links(np.ascontiguousarray(gripper2object, np.float64),
                        np.ascontiguousarray(q, np.float64), *self.kinematics, geo.links,
                        geo.sdf, geo.sdf_start, geo.sdf_origin, geo.sdf_pitch, geo.sdf_shape,
                        geo.sdf_low, geo.low_start, pts, mask, out, arg)
        return out, arg

    def fcl_links(self, gripper2object: Array, q: Array, *, first: bool = False) -> list[str]:
        """Names of the links whose mesh intersects the object mesh (exact, meshes only);
        with ``first``, only the first such link (order of ``geometry.names``)."""
        if self._object is None:
            return []
        poses = self.gripper.table.link_poses(q)
        T = np.asarray(gripper2object, np.float64)
        hits = []
        req = fcl.CollisionRequest()
        for name, L, obj in zip(self.geometry.names, self.geometry.links, self._links,
                                strict=True):
            M = T @ poses[L]
            obj.setTransform(fcl.Transform(M[:3, :3], M[:3, 3]))
            res = fcl.CollisionResult()
            if fcl.collide(obj, self._object, req, res):
                hits.append(name)
                if first:
                    break
        return hits

    def _inside_mesh(self, gripper2object: Array, q: Array, link: int,
                     sample: Array) -> bool:
        """Whether one link-frame sample of link ``link`` (index into ``geometry``) lies
        inside the object mesh at the pose (generalised winding number above 1/2)."""
        assert self._triangles is not None
        M = np.asarray(gripper2object) @ self.gripper.link_pose(int(self.geometry.links[link]),
                                                                q)
        p = (M[:3, :3] @ sample + M[:3, 3]).reshape(1, 3)
        return bool(winding_numbers(self._triangles, np.ascontiguousarray(p))[0] > 0.5)

    def check(self, gripper2object: Array, q: Array) -> CollisionReport:
        """Collision verdict of the whole posed gripper (see the module docstring)."""
        geo = self.geometry
        per_link, _ = self.object_in_links(gripper2object, q)
        i_worst = int(np.argmin(per_link))
        depth = max(0.0, -float(per_link[i_worst]))
        if self._object is not None:
            if depth > self.tolerance:  # object points inside a link: no need to ask fcl
                return CollisionReport(True, depth, geo.names[i_worst])
            hits = self.fcl_links(gripper2object, q, first=True)
            if hits:
                return CollisionReport(True, depth, hits[0])
            # No surface crossing: each link is wholly outside or wholly inside. The sign at
            # the link sample nearest the object surface tells which; beyond NEAR that
            # sign is not trusted (beside an edge the nearest sample's plane can put an
            # outside point inside), so the mesh's winding number decides.
            sd, d, _ = self.link_sample_distances(gripper2object, q, guard=True)
            owner = geo.sample_link[self.guard_rows]
            for i in range(len(geo.links)):
                idx = np.flatnonzero(owner == i)
                j = idx[int(np.argmin(d[idx]))]
                if sd[j] < 0.0 and (d[j] <= NEAR or self._inside_mesh(
                        gripper2object, q, i, geo.samples[self.guard_rows[j]])):
                    return CollisionReport(True, max(depth, -float(sd[j])), geo.names[i])
            return CollisionReport(False, depth, None)
        if depth > self.tolerance:
            return CollisionReport(True, depth, geo.names[i_worst])
        return CollisionReport(False, depth, None)
