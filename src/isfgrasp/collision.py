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
import numpy as np
import trimesh
from numpy.typing import NDArray
from pykdtree.kdtree import KDTree

from ._collision_kernels import (
    LOW_BLOCK,
    _most_clear_block,
    _sd_many,
    link_samples_sd,
    points_in_links,
)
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
