"""Nearest-neighbour lookup on object surface samples for compiled code.

The object's surface samples are bucketed into a dense grid of cubic cells over the
object's bounding box grown by a margin. Each cell stores a short list of candidate
points; a query takes the closest candidate of its cell.

Exactness: for a cell whose centre ``c`` lies within ``band`` of the surface, the list
holds every sample within ``d_c + sqrt(3) h`` of ``c`` (``d_c`` the distance from ``c``
to its nearest sample, ``h`` the cell size). By the triangle inequality this contains
the true nearest neighbour of every query inside the cell, so queries near the surface
are exact. Cells farther out store one sample of the nearest occupied cell (by a
distance transform of the occupancy); queries there (only far from the surface, where
correspondences are coarse anyway) are approximate, off by a few cell sizes at most.
Queries outside the grid are clamped to it.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt
from scipy.spatial import cKDTree

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CandidateGrid:
    """Cell-candidate lists over a dense grid (see module docstring)."""

    origin: Array  # (3,) corner of cell (0, 0, 0)
    cell: float  # cell edge length, metres
    shape: NDArray[np.int64]  # (3,) cells per axis
    start: NDArray[np.int64]  # (n_cells + 1,) CSR offsets into ``index``
    index: NDArray[np.int64]  # candidate sample indices, per cell by distance to its centre
    band: float  # distance from the surface within which queries are exact
    centre_dist: Array  # distance of each candidate to its cell's centre
    exact: NDArray[np.bool_]  # per cell: its list holds the nearest sample of any point in it

    def query(self, points: Array, samples: Array) -> tuple[NDArray[np.int64], Array]:
        """Nearest sample index and distance for ``points`` (n, 3)."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        idx = np.empty(len(p), dtype=np.int64)
        dist = np.empty(len(p))
        grid_query(self.origin, self.cell, self.shape, self.start, self.index, self.centre_dist,
                   samples, p, idx, dist)
        return idx, dist


def build_candidate_grid(
    samples: Array, *, margin: float, band: float, cell: float | None = None,
    max_cells: int = 4_000_000,
) -> CandidateGrid:
    """Build the grid for surface ``samples`` (m, 3).

    Parameters
    ----------
    samples : (m, 3) float, metres
    margin : float, metres
        How far beyond the samples' bounding box the grid reaches.
    band : float, metres
        Queries closer than this to the nearest sample are exact.
    cell : float, optional
        Cell edge; default 1.4 times the median sample spacing (short candidate lists),
        enlarged if the grid would exceed ``max_cells``.
    """
    samples = np.ascontiguousarray(samples, dtype=np.float64)
    tree = cKDTree(samples)
    if cell is None:
        d, _ = tree.query(samples, k=2)
        cell = 1.4 * float(np.median(d[:, 1]))
    lo = samples.min(axis=0) - margin
    hi = samples.max(axis=0) + margin
    extent = hi - lo
    cell = max(cell, float(np.prod(extent) / max_cells) ** (1.0 / 3.0))
    shape = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
    axes = [lo[i] + (np.arange(shape[i]) + 0.5) * cell for i in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    # every cell's nearest occupied cell (distance transform of the occupancy, in cells)
    ijk = np.clip(np.floor((samples - lo) / cell).astype(np.int64), 0, shape - 1)
    occupied = np.zeros(tuple(shape), dtype=bool)
    occupied[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
    owner = np.full(tuple(shape), -1, dtype=np.int64)
    owner[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = np.arange(len(samples))
    edt, idx = distance_transform_edt(~occupied, return_indices=True)
    nearest = owner[idx[0], idx[1], idx[2]].reshape(-1)  # far cells keep this one sample
    # a sample within ``band + cell`` of a centre lies in a cell whose centre is within
    # ``band + cell + (sqrt(3) / 2) cell`` of it: only those cells can be near
    maybe = np.flatnonzero(edt.reshape(-1) * cell <= band + cell * (1.0 + 0.5 * np.sqrt(3.0))
                           + 1e-12)
    d_m, n_m = tree.query(centres[maybe], distance_upper_bound=band + cell)
    hit = np.isfinite(d_m)
    near = maybe[hit]
    d_near = np.asarray(d_m)[hit]
    nearest[near] = np.asarray(n_m, dtype=np.int64)[hit]
    lists = tree.query_ball_point(centres[near], d_near + np.sqrt(3.0) * cell,
                                  return_sorted=False)
    lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    counts = np.ones(len(centres), dtype=np.int64)
    counts[near] = lens
    start = np.zeros(len(centres) + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    index = np.empty(start[-1], dtype=np.int64)
    cdist = np.empty(start[-1])
    # far cells: one candidate; near cells: their lists sorted by distance to the centre,
    # so a query can stop early
    index[start[:-1]] = nearest
    cdist[start[:-1]] = np.linalg.norm(samples[nearest] - centres, axis=1)
    if len(near):
        flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64,
                           count=int(lens.sum()))
        local = np.repeat(np.arange(len(near)), lens)
        dist = np.linalg.norm(samples[flat] - centres[near][local], axis=1)
        order = np.lexsort((dist, local))
        pos = np.repeat(start[near], lens) + (np.arange(len(flat))
                                              - np.repeat(np.cumsum(lens) - lens, lens))
        index[pos] = flat[order]
        cdist[pos] = dist[order]
    exact = np.zeros(len(centres), dtype=np.bool_)
    exact[near] = True
    return CandidateGrid(lo, float(cell), shape, start, index, float(band), cdist, exact)


@numba.njit(cache=True, inline="always")
def nearest_one(origin, cell, shape, start, index, cdist, samples, x, y, z):  # type: ignore[no-untyped-def]
    """Index of and squared distance to the nearest sample of point (x, y, z).

    Candidates come sorted by their distance ``cdist`` to the cell centre ``c``; since
    ``|x - p| >= cdist(p) - |x - c|``, the scan stops once that bound exceeds the best.
    """
    i = int(np.floor((x - origin[0]) / cell))
    j = int(np.floor((y - origin[1]) / cell))
    k = int(np.floor((z - origin[2]) / cell))
    i = min(max(i, 0), shape[0] - 1)
    j = min(max(j, 0), shape[1] - 1)
    k = min(max(k, 0), shape[2] - 1)
    c = (i * shape[1] + j) * shape[2] + k
    cx = origin[0] + (i + 0.5) * cell - x
    cy = origin[1] + (j + 0.5) * cell - y
    cz = origin[2] + (k + 0.5) * cell - z
    rx = np.sqrt(cx * cx + cy * cy + cz * cz)
    best = -1
    best_d = np.inf
    for s in range(start[c], start[c + 1]):
        lb = cdist[s] - rx
        if lb > 0.0 and lb * lb > best_d:
            break
        q = index[s]
        dx = samples[q, 0] - x
        dy = samples[q, 1] - y
        dz = samples[q, 2] - z
        d = dx * dx + dy * dy + dz * dz
        if d < best_d:
            best_d = d
            best = q
    return best, best_d


@numba.njit(cache=True)
def grid_query(origin, cell, shape, start, index, cdist, samples, pts, out_idx, out_dist):  # type: ignore[no-untyped-def]
    for n in range(pts.shape[0]):
        b, d = nearest_one(origin, cell, shape, start, index, cdist, samples, pts[n, 0],
                           pts[n, 1], pts[n, 2])
        out_idx[n] = b
        out_dist[n] = np.sqrt(d)



@dataclass(frozen=True, eq=False)
class Buckets:
    """Points bucketed by cubic cells of edge ``cell``: ``keys`` the sorted flat indices
    (over ``shape``, corner ``origin``) of the occupied cells, the points of occupied cell
    ``keys[c]`` are ``points[order[start[c]:start[c + 1]]]``; the cells reach at least one
    cell beyond the points on every side."""

    origin: Array
    cell: float
    shape: NDArray[np.int64]
    keys: NDArray[np.int64]
    start: NDArray[np.int64]
    order: NDArray[np.int64]

    def within(self, points: Array, samples: Array, distance: float) -> NDArray[np.bool_]:
        """Whether each of ``points`` (n, 3) lies within ``distance`` (at most ``cell``)
        of one of ``samples``, the points bucketed."""
        p = np.ascontiguousarray(points, dtype=np.float64)
        out = np.empty(len(p), dtype=np.bool_)
        within_any(self.origin, self.cell, self.shape, self.keys, self.start, self.order,
                   samples, p, float(distance), out)
        return out


def build_buckets(samples: Array, cell: float) -> Buckets:
    """:class:`Buckets` of ``samples`` (m, 3) with cells of edge ``cell``."""
    samples = np.ascontiguousarray(samples, dtype=np.float64)
    origin = samples.min(axis=0) - cell
    ijk = np.floor((samples - origin) / cell).astype(np.int64)
    shape = ijk.max(axis=0) + 2
    key = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
    order = np.argsort(key, kind="stable")
    keys, counts = np.unique(key[order], return_counts=True)
    start = np.zeros(len(keys) + 1, dtype=np.int64)
    np.cumsum(counts, out=start[1:])
    return Buckets(origin, float(cell), shape, keys.astype(np.int64), start, order)


@numba.njit(cache=True)
def within_any(origin, cell, shape, keys, start, order, samples, pts, distance, out):  # type: ignore[no-untyped-def]
    """``out[n]``: some sample lies within ``distance`` (<= ``cell``) of ``pts[n]``, i.e. in
    the 27 cells around it; distances as ``sqrt(dx^2 + dy^2 + dz^2)``, like a k-d tree's."""
    for n in range(pts.shape[0]):
        x = pts[n, 0]
        y = pts[n, 1]
        z = pts[n, 2]
        fi = np.floor((x - origin[0]) / cell)
        fj = np.floor((y - origin[1]) / cell)
        fk = np.floor((z - origin[2]) / cell)
        found = False
        if -1 <= fi <= shape[0] and -1 <= fj <= shape[1] and -1 <= fk <= shape[2]:
            i0 = int(fi)
            j0 = int(fj)
            k0 = int(fk)
            for i in range(max(i0 - 1, 0), min(i0 + 2, shape[0])):
                for j in range(max(j0 - 1, 0), min(j0 + 2, shape[1])):
                    base = (i * shape[1] + j) * shape[2]
                    lo = np.searchsorted(keys, base + max(k0 - 1, 0))
                    hi = np.searchsorted(keys, base + min(k0 + 2, shape[2]))
                    for s in range(start[lo], start[hi]):
                        q = order[s]
                        dx = samples[q, 0] - x
                        dy = samples[q, 1] - y
                        dz = samples[q, 2] - z
                        if np.sqrt(dx * dx + dy * dy + dz * dz) <= distance:
                            found = True
                            break
                    if found:
                        break
                if found:
                    break
        out[n] = found
