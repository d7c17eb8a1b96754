"""Parts lying on a table, seen in a point cloud: the support plane, the parts' segments and
their masses (the hidden side of each part: :mod:`isfgrasp.completion`).

- :func:`fit_plane`: the dominant plane of a cloud by RANSAC (three-point hypotheses, the most
  inliers within a band), refined by a least-squares fit of its inliers; the normal is turned
  to face the cameras.
- :func:`segment`: the points above the table split into parts by Euclidean clustering
  (connected components of the graph joining points closer than a distance).
- :func:`segment_mass`: the mass and centre of mass of a segment from a height map of its
  seen and completed points over the table (the part rests on it; its underside is never
  seen).

Planes are ``(a, b, c, d)`` with ``(a, b, c)`` a unit normal pointing up, away from the
table, and ``n . x + d = 0`` on it; ``n . x + d`` is a point's height above it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .errors import ObjectFormatError

__all__ = ["fit_plane", "plane_from_coefficients", "Segments", "segment", "segment_mass",
           "height", "plane_basis"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]


def height(plane: Array, points: Array) -> Array:
    """Signed height of ``points`` above ``plane`` (metres)."""
    return np.asarray(points) @ plane[:3] + plane[3]


def plane_from_coefficients(coefficients: ArrayLike, *, up_towards: ArrayLike | None = None,
                            field: str = "table") -> Array:
    """``(a, b, c, d)`` normalised to a unit normal, turned to face ``up_towards`` if given."""
    p = np.asarray(coefficients, dtype=np.float64).ravel()
    if p.shape != (4,) or not np.isfinite(p).all() or np.linalg.norm(p[:3]) < 1e-9:
        raise ObjectFormatError(f"the plane {coefficients!r} is not four finite numbers "
                                "A B C D with a non-zero normal (A, B, C).", field=field,
                                fix="give the table as A B C D with A x + B y + C z + D = 0, "
                                    "or 'auto' to find it in the cloud.")
    p = p / np.linalg.norm(p[:3])
    if up_towards is not None and height(p, np.asarray(up_towards, np.float64)) < 0:
        p = -p
    return p


def fit_plane(points: Array, *, band: float = 0.002, iterations: int = 300, seed: int = 0,
              up_towards: ArrayLike | None = None, min_inliers: float = 0.05,
              path: str | None = None) -> tuple[Array, NDArray[np.bool_]]:
    """The dominant plane of ``points`` and its inlier mask.

    RANSAC: ``iterations`` planes through three random points; the one with the most points
    within ``band`` wins and is refit by least squares (total, through its inliers' centroid)
    to the points within ``band`` of it, twice. The normal is turned towards ``up_towards``
    (the cameras) when given.

    Raises
    ------
    ObjectFormatError
        Fewer than ``min_inliers`` of the points (or fewer than 100) lie on any plane.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 100:
        raise ObjectFormatError(f"only {len(pts)} points: too few to find the table.",
                                path=path, field="table",
                                fix="give the table plane as --table A B C D, or a fuller cloud.")
    rng = np.random.default_rng(seed)
    sub = pts[rng.choice(len(pts), size=min(len(pts), 20000), replace=False)]
    tri = sub[rng.integers(0, len(sub), size=(iterations, 3))]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    n = n[ok] / norm[ok, None]
    d = -np.einsum("ij,ij->i", n, tri[ok, 0])
    counts = np.zeros(len(n), dtype=np.int64)
    for s in range(0, len(n), 32):
        counts[s:s + 32] = (np.abs(sub @ n[s:s + 32].T + d[s:s + 32]) < band).sum(axis=0)
    best = int(np.argmax(counts))
    plane = np.append(n[best], d[best])
    for _ in range(2):
        inl = np.abs(height(plane, pts)) < band
        if inl.sum() < 3:
            break
        c = pts[inl].mean(axis=0)
        _, _, vt = np.linalg.svd(pts[inl] - c, full_matrices=False)
        normal = vt[2]
        plane = np.append(normal, -normal @ c)
    inl = np.abs(height(plane, pts)) < band
    if inl.sum() < max(100, min_inliers * len(pts)):
        raise ObjectFormatError(f"no plane found: the best holds {int(inl.sum())} of "
                                f"{len(pts)} points within {band * 1e3:g} mm.", path=path,
                                field="table", fix="give the table plane as --table A B C D, "
                                                   "or --table none if there is no table.")
    if up_towards is not None and height(plane, np.asarray(up_towards, np.float64)) < 0:
        plane = -plane
    return plane, inl


@dataclass(frozen=True, eq=False)
class Segments:
    """Parts found above the table.

    ``labels`` (n,) gives each input point its segment (``-1``: dropped, too small a
    segment); segment ``i`` has ``sizes[i]`` points.
    """

    labels: NDArray[np.int64]
    sizes: NDArray[np.int64]

    @property
    def count(self) -> int:
        return len(self.sizes)


def segment(points: Array, *, distance: float = 0.004, min_points: int = 50) -> Segments:
    """Euclidean clustering: connected components of the graph joining points closer than
    ``distance``; components of fewer than ``min_points`` are dropped (label ``-1``),
    the rest numbered by decreasing size."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    n = len(pts)
    if n == 0:
        return Segments(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    k = min(12, n)
    dist, idx = KDTree(pts).query(pts, k=k)
    dist = dist.reshape(n, k)
    idx = idx.reshape(n, k).astype(np.int64)
    close = dist < distance
    rows = np.repeat(np.arange(n), k)[close.ravel()]
    cols = idx.ravel()[close.ravel()]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    counts = np.bincount(comp)
    order = np.argsort(-counts, kind="stable")
    order = order[counts[order] >= min_points]
    remap = np.full(len(counts), -1, dtype=np.int64)
    remap[order] = np.arange(len(order))
    return Segments(remap[comp], counts[order].astype(np.int64))


def plane_basis(plane: Array) -> tuple[Array, Array]:
    """Two unit vectors spanning the plane, orthogonal to each other and to its normal
    (``b1 x b2 = n``)."""
    up = np.asarray(plane[:3], dtype=np.float64)
    b1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    b1 /= np.linalg.norm(b1)
    return b1, np.cross(up, b1)


def segment_mass(points: Array, plane: Array, *, density: float, cell: float = 0.001
                 ) -> tuple[float, Array, float]:
    """``(mass kg, centre of mass (3,), volume m^3)`` of one part lying on the table from
    a height map of ``points`` (seen and completed): the points are rasterised onto the
    plane in ``cell`` squares, each square is solid from the table up to its highest
    point (the underside is never seen), gaps as wide as the points' median spacing on the
    map are closed, and a square on the map's rim counts half (its points lie anywhere in
    it: a box's edge falls on average half a cell into its rim squares). Unlike a convex
    hull it does not bridge the space between two touching parts, or under a banana's
    curve. Raises :class:`ObjectFormatError` for a flat segment."""
    from scipy import ndimage

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    flat = ObjectFormatError(f"a part of {len(pts)} points has no volume (it lies flat on the "
                             "table).", field="mass", fix="pass the part's mass with --mass.")
    if len(pts) < 3:
        raise flat
    up = np.asarray(plane[:3], dtype=np.float64)
    h = np.clip(height(plane, pts), 0.0, None)
    b1, b2 = plane_basis(plane)
    uv = np.stack([pts @ b1, pts @ b2], axis=1)
    spacing = float(np.median(KDTree(uv).query(uv, k=2)[0][:, 1]))
    r = max(1, int(np.ceil(spacing / cell)))
    ij = np.floor(uv / cell).astype(np.int64)
    origin = ij.min(axis=0) - (r + 1)
    ij -= origin
    top = np.zeros(tuple(int(x) for x in ij.max(axis=0) + r + 2))
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), h)
    occ = top > 0.0
    square = np.ones((2 * r + 1, 2 * r + 1), dtype=np.bool_)
    filled = ndimage.binary_closing(occ, structure=square) & ~occ
    top = np.where(filled, ndimage.grey_dilation(top, footprint=square), top)
    occ |= filled
    rim = occ & ~ndimage.binary_erosion(occ, structure=ndimage.generate_binary_structure(2, 1))
    col = top * np.where(rim, 0.5, 1.0) * cell * cell
    vol = float(col.sum())
    if vol <= 0.0:
        raise flat
    ii, jj = np.nonzero(col)
    w = col[ii, jj] / vol
    u = (ii + origin[0] + 0.5) * cell
    v = (jj + origin[1] + 0.5) * cell
    mid = 0.5 * top[ii, jj] - float(plane[3])
    com = (w @ u) * b1 + (w @ v) * b2 + (w @ mid) * up
    return density * vol, np.asarray(com), vol
