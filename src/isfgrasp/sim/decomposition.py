"""Convex decomposition of concave meshes for simulation, checked and cached on disk.

MuJoCo collides every mesh geom as its convex hull, so a concave fingertip (a groove) or a
concave object would lose its shape. :func:`decompose` splits a mesh into convex parts
and checks the result: the *fill* is the largest height, in metres, by which a part's
surface sticks out beyond the original surface (measured along the original surface's
outward normal) inside a region of interest -- the finger's contact patch, or the object
near the planned contacts. Candidates, coarse to fine: the plain convex hull, then CoACD
at decreasing concavity thresholds, each also with its offending parts cut to the back
of the original face planes they stick out over (see :func:`_refine`), which removes the
fill over a concave region that is one hollow (a groove, a V, an inner corner); the
first whose fill is at most ``max_fill`` wins.

CoACD's output is cached per mesh (hash of its vertices and triangles) and threshold, and
the final result per mesh and settings, under :func:`cache_dir` as ``.npz`` files, so a
gripper or an object is decomposed once per machine.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree
from scipy.spatial import ConvexHull, QhullError, cKDTree

from .._progress import log as progress
from ._deps import require_coacd

__all__ = [
    "ConvexDecomposition",
    "decompose",
    "coacd_parts",
    "convex_fill",
    "cache_dir",
    "DEFAULT_THRESHOLDS",
]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: CoACD concavity thresholds tried in order after the plain hull (coarse to fine). On the
#: R10 x 4 mm groove fingers (groove-y10 / groove-r10), CoACD at 0.05 leaves 0.77 / 0.48 mm
#: of fill over the patch, at 0.02 0.07 / 0.13 mm (9 / 6 parts), at 0.01 219 parts and
#: minutes; the cut hull leaves < 0.001 mm with 13 / 11 parts and needs no CoACD.
DEFAULT_THRESHOLDS: tuple[float, ...] = (0.05, 0.02)

_FORMAT_VERSION = 14  # bump when the selection, the fill measure or the cut change
_COACD_VERSION = 1  # bump when the cached CoACD parts change


@dataclass(frozen=True, eq=False)
class ConvexDecomposition:
    """Convex parts of a mesh, in the mesh's own frame.

    Attributes
    ----------
    parts : tuple of ((n, 3) float, (m, 3) int)
        Vertices (metres) and triangles of each convex part.
    method : str
        ``"hull"`` (the mesh's convex hull was close enough) or ``"coacd"``, followed by
        ``"+cut"`` when parts were cut back to face planes and ``"+shell"`` when the
        region's triangles were kept as prisms (see :func:`decompose`).
    threshold : float or None
        CoACD concavity threshold used, ``None`` for the plain hull.
    fill_m : float
        Largest height (metres) of a part's surface above the original surface inside the
        checked region, or, if more, how far the region's surface lies outside every
        part (a hole) or a part reaches into the given free space; ``0`` means the
        parts neither stick out nor leave a hole there.
    passed : bool
        Whether ``fill_m <= max_fill`` (otherwise the finest candidate was kept).
    """

    parts: tuple[tuple[Array, IntArray], ...]
    method: str
    threshold: float | None
    fill_m: float
    passed: bool


def cache_dir() -> Path:
    """Folder of cached decompositions: ``$ISFGRASP_CACHE/coacd``, else
    ``~/.cache/isfgrasp/coacd``."""
    root = os.environ.get("ISFGRASP_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "isfgrasp"
    return base / "coacd"


def _sample_faces(
    vertices: Array, faces: IntArray, face_ids: IntArray, spacing: float, rng: np.random.Generator
) -> tuple[Array, IntArray]:
    """Points on the given faces, about one per ``spacing**2`` of area (at least one each)."""
    tri = vertices[faces[face_ids]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    count = np.maximum(1, np.ceil(area / spacing**2)).astype(np.int64)
    which = np.repeat(np.arange(len(face_ids)), count)
    u = rng.random((len(which), 2))
    flip = u.sum(axis=1) > 1.0
    u[flip] = 1.0 - u[flip]
    t = tri[which]
    points = t[:, 0] + u[:, :1] * (t[:, 1] - t[:, 0]) + u[:, 1:] * (t[:, 2] - t[:, 0])
    return points, face_ids[which]


class _SurfaceProbe:
    """Dense samples of the original surface (inside the region) with outward normals."""

    def __init__(self, mesh: trimesh.Trimesh, region_points: ArrayLike | None, *,
                 radius: float, spacing: float, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.spacing = spacing
        self.radius = radius
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        self.box: tuple[Array, Array] | None = None
        if region_points is None:
            face_ids = np.arange(len(faces), dtype=np.int64)
            self.region_tree = None
        else:
            region = np.asarray(region_points, dtype=np.float64).reshape(-1, 3)
            self.region_tree = KDTree(region)
            self.box = (region.min(axis=0) - radius, region.max(axis=0) + radius)
            d, _ = self.region_tree.query(np.asarray(mesh.triangles_center, dtype=np.float64))
            tri = vertices[faces]
            longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
            face_ids = np.nonzero(d < radius + longest + 1e-3)[0].astype(np.int64)
        self.face_ids = face_ids
        self.free: Array | None = None  # points outside the solid, see decompose
        self.empty = len(face_ids) == 0
        if self.empty:
            return
        self.samples, self.sample_faces = _sample_faces(vertices, faces, face_ids, spacing,
                                                        self.rng)
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self.face_offsets = np.einsum("ij,ij->i", self.face_normals,
                                      np.asarray(mesh.triangles_center, dtype=np.float64))
        self.normals = self.face_normals[self.sample_faces]
        self.tree = KDTree(self.samples)

    def heights(self, vertices: Array, faces: IntArray) -> tuple[Array, IntArray]:
        """Height above the surface of points sampled on one part, and the face under each
        (see :meth:`heights_with_source`)."""
        h, under, _ = self.heights_with_source(vertices, faces)
        return h, under

    def heights_with_source(self, vertices: Array, faces: IntArray
                            ) -> tuple[Array, IntArray, IntArray]:
        """Height above the surface of points sampled on one part, the original face under
        each and the part's triangle each was sampled on (``-1 - k``: the part's vertex
        ``k``).

        A point's height is the lowest over its 8 nearest surface samples of its offset
        along the sample's normal, counting only trustworthy samples: within 1 cm, and
        the point either below the sample's plane or roughly along its normal (not beside
        a sharp edge). Only points inside the region count.
        """
        none = np.zeros(0, dtype=np.int64)
        if self.empty:
            return np.zeros(0), none, none
        face_ids = np.arange(len(faces), dtype=np.int64)
        if self.region_tree is not None:
            tri = vertices[faces]
            longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
            d, _ = self.region_tree.query(np.ascontiguousarray(tri.mean(axis=1)))
            face_ids = face_ids[d < self.radius + longest]
        # parts are sampled at twice the spacing: the height varies smoothly over a face
        points, source = _sample_faces(vertices, faces, face_ids, 2.0 * self.spacing,
                                       self.rng)
        points = np.vstack([points, vertices])
        source = np.concatenate([source, -1 - np.arange(len(vertices), dtype=np.int64)])
        if self.region_tree is not None and self.box is not None:
            inbox = np.all((points >= self.box[0]) & (points <= self.box[1]), axis=1)
            points, source = points[inbox], source[inbox]
            d, _ = self.region_tree.query(points)
            points, source = points[d < self.radius], source[d < self.radius]
        if len(points) == 0:
            return np.zeros(0), none, none
        k = min(8, len(self.samples))
        dist, j = self.tree.query(points, k=k)
        dist, j = dist.reshape(len(points), k), j.reshape(len(points), k).astype(np.int64)
        height = np.einsum("ikj,ikj->ik", points[:, None, :] - self.samples[j], self.normals[j])
        # on-surface points (a prism top) sit at rounding-error heights: count them
        ok = (dist < 1e-2) & ((height <= 1e-9) | (height >= 0.5 * dist))
        # the lowest of the trustworthy heights over the nearest samples: a point on the
        # true surface next to a concave edge is judged by a sample on its own face
        height = np.where(ok, height, np.inf)
        best = np.argmin(height, axis=1)
        rows = np.arange(len(points))
        keep = ok.any(axis=1)
        return (height[rows, best][keep], self.sample_faces[j[rows, best]][keep],
                source[keep])

    def fill(self, part: tuple[Array, IntArray]) -> float:
        h, _ = self.heights(*part)
        return float(max(0.0, h.max())) if len(h) else 0.0


def convex_fill(
    mesh: trimesh.Trimesh,
    parts: tuple[tuple[Array, IntArray], ...] | list[tuple[Array, IntArray]],
    region_points: ArrayLike | None = None,
    *,
    radius: float = 0.003,
    spacing: float = 1e-4,
    seed: int = 0,
) -> float:
    """Largest height (metres) of the parts' surfaces above the original surface.

    Points are sampled on every part's surface (about one per ``spacing**2``) and on the
    original surface; a part point's height is its offset from the nearest original
    sample along that sample's outward face normal, so positive heights stick out of the
    original solid (filling a groove) and points inside (cut faces) are negative.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The original mesh, outward normals.
    parts : sequence of ((n, 3) float, (m, 3) int)
        Convex parts in the mesh's frame.
    region_points : (k, 3) float, metres, optional
        Check only within ``radius`` of these points (e.g. the finger's contact patch).
        Default: the whole surface.
    radius, spacing : float, metres
        Region radius and sampling spacing.
    seed : int
        Seed of the sampling.

    Returns
    -------
    float
        The fill in metres, ``0.0`` when nothing sticks out.
    """
    probe = _SurfaceProbe(mesh, region_points, radius=radius, spacing=spacing, seed=seed)
    return max([probe.fill(p) for p in parts], default=0.0)


def _clip(part: tuple[Array, IntArray], normal: Array, offset: float
          ) -> tuple[Array, IntArray] | None:
    """The convex part cut to the half-space ``normal . x <= offset``."""
    v, f = part
    side = v @ normal - offset
    keep = v[side <= 0.0]
    edges = np.unique(np.sort(np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1),
                      axis=0)
    a, b = side[edges[:, 0]], side[edges[:, 1]]
    cross = (a < 0) != (b < 0)
    ea, eb = edges[cross, 0], edges[cross, 1]
    t = (a[cross] / (a[cross] - b[cross]))[:, None]
    points = np.vstack([keep, v[ea] + t * (v[eb] - v[ea])])
    if len(points) < 4:
        return None
    return _hull_of(points)


def _planes(part: tuple[Array, IntArray]) -> tuple[Array, Array]:
    """Outward unit normals and offsets of a convex part's triangles."""
    v, f = part
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    off = np.einsum("ij,ij->i", n, tri[:, 0])
    flip = n @ v.mean(axis=0) > off
    n[flip], off[flip] = -n[flip], -off[flip]
    return n, off


def _inside(part: tuple[Array, IntArray], points: Array, tol: float = 1e-7) -> NDArray[np.bool_]:
    """Which points lie inside the convex part (within ``tol`` metres)."""
    n, off = _planes(part)
    inside = np.ones(len(points), dtype=bool)
    for start in range(0, len(points), 8192):  # bounded memory
        chunk = points[start:start + 8192]
        inside[start:start + 8192] = np.all(chunk @ n.T - off <= tol, axis=1)
    return inside


MAX_CANDIDATE_PLANES = 256
"""Cap on the cutting planes considered per convex part (memory: samples x planes)."""

_COVER_CHUNK = 16384
"""Samples per block of :func:`_cover_table` (a block's float64 temporaries: at most
``_COVER_CHUNK * MAX_CANDIDATE_PLANES * 8`` bytes = 32 MiB each)."""


def _cover_table(samples: Array, normals: Array, offsets: Array, tol: float
                 ) -> NDArray[np.bool_]:
    """``(samples, planes)`` bool: sample ``i`` lies at most ``tol`` in front of plane ``j``
    (``normals[j] . samples[i] - offsets[j] <= tol``), computed in blocks of samples so
    only the bool table is held whole, never a float64 table of that size."""
    covers = np.empty((len(samples), len(normals)), dtype=bool)
    for start in range(0, len(samples), _COVER_CHUNK):
        stop = start + _COVER_CHUNK
        covers[start:stop] = (samples[start:stop] @ normals.T - offsets) <= tol
    return covers


def _many_planes(probe: _SurfaceProbe, parts: list[tuple[Array, IntArray]],
                 max_fill: float) -> bool:
    """Whether the parts stick out over more distinct original face planes than
    :data:`MAX_CANDIDATE_PLANES`: a scanned, bumpy surface rather than a few hollows,
    which cutting (:func:`_refine`) does not fix."""
    keys: set[tuple[float, ...]] = set()
    for part in parts:
        h, face = probe.heights(*part)
        for fi in np.unique(face[h > 0.1 * max_fill]):
            keys.add((*np.round(probe.face_normals[fi], 4),
                      round(float(probe.face_offsets[fi]) / 1e-6)))
            if len(keys) > MAX_CANDIDATE_PLANES:
                return True
    return False


def _refine(probe: _SurfaceProbe, parts: list[tuple[Array, IntArray]], max_fill: float,
            max_planes: int, *, depth: int = 3, budget: int = 256
            ) -> list[tuple[Array, IntArray]]:
    """Replace every part that sticks out by more than ``max_fill`` with copies of it cut
    to the back of original face planes it sticks out over, recursively.

    Over a concave region that is one hollow (a groove, a V, an inner corner) the original
    surface bounds the hollow from outside, so a copy cut behind one of its face planes
    never enters the hollow. The planes are chosen greedily (set cover) until every
    original surface sample inside the part lies within ``max_fill`` behind some plane,
    i.e. the copies together keep the surface to that depth; at most ``max_planes`` per
    part. A copy that still sticks out (another hollow) is cut again, ``depth`` levels
    deep, while the result has at most ``budget`` parts.
    """
    out: list[tuple[Array, IntArray]] = []
    tol = max_fill
    for i, part in enumerate(parts):
        h, face = probe.heights(*part)
        room = budget - len(out) - (len(parts) - i - 1)
        if not len(h) or h.max() <= max_fill or depth <= 0 or room < 2:
            out.append(part)
            continue
        # candidate planes: one per distinct plane of the faces the part sticks out over
        cand: dict[tuple[float, ...], int] = {}
        for fi in np.unique(face[h > 0.1 * max_fill]):
            key = (*np.round(probe.face_normals[fi], 4),
                   round(float(probe.face_offsets[fi]) / 1e-6))
            cand.setdefault(key, int(fi))
        faces = np.array(sorted(cand.values()), dtype=np.int64)
        if len(faces) > MAX_CANDIDATE_PLANES:
            # scanned meshes have thousands of face planes: keep those the part sticks out
            # over the most, so the (samples x planes) cover table stays small
            stick = np.zeros(len(probe.face_normals))
            np.maximum.at(stick, face, h)
            faces = np.sort(faces[np.argsort(-stick[faces])[:MAX_CANDIDATE_PLANES]])
        normals, offsets = probe.face_normals[faces], probe.face_offsets[faces]
        samples = probe.samples[_inside(part, probe.samples)]
        covers = _cover_table(samples, normals, offsets, tol)  # (samples, planes) bool
        chosen: list[int] = []
        left = np.ones(len(samples), dtype=bool)
        gain = covers.sum(axis=0)  # per plane: samples left that it covers
        while left.any() and len(chosen) < min(max_planes, room):
            k = int(np.argmax(gain))
            if gain[k] == 0:
                break
            chosen.append(k)
            newly = left & covers[:, k]
            gain -= covers[newly].sum(axis=0)
            left &= ~newly
        if left.any():
            logger.debug("cut part: %d of %d surface samples stay more than %.3f mm outside "
                         "every cut copy", int(left.sum()), len(samples), tol * 1e3)
        pieces = [p for p in (_clip(part, normals[k], float(offsets[k])) for k in sorted(chosen))
                  if p is not None]
        if not pieces:  # never drop material without a replacement
            out.append(part)
            continue
        out.extend(_refine(probe, pieces, max_fill, max_planes, depth=depth - 1,
                           budget=room))
    return out


SHELL_THICKNESS = 2e-3
"""Depth (metres) of the prisms of :func:`_shell` below the surface they keep."""

SHELL_GAP = 3e-4
"""How far (metres) :func:`_shell` pushes the other parts' faces below the kept surface,
so that a finger touching the surface meets the prisms, not those faces."""


def _hull_of(points: Array) -> tuple[Array, IntArray] | None:
    """Convex hull of a few points (qhull directly: thousands of prisms), outward faces."""
    try:
        hull = ConvexHull(points)
    except QhullError:
        return None
    if hull.volume <= 1e-15:
        return None
    used = np.unique(hull.simplices)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    tri = remap[hull.simplices].astype(np.int64)
    v = np.ascontiguousarray(points[used], dtype=np.float64)
    n = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    flip = np.einsum("ij,ij->i", n, hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    return v, np.ascontiguousarray(tri)


def _shrink(probe: _SurfaceProbe, part: tuple[Array, IntArray], gap: float,
            rounds: int = 4) -> tuple[Array, IntArray] | None:
    """The convex part with each of its own face planes that lies above (or less than
    ``gap`` below) the probed surface moved inward until it lies ``gap`` below it; the
    rest of the part is unchanged. None when nothing is left."""
    for _ in range(rounds):
        h, _, source = probe.heights_with_source(*part)
        if not len(h) or h.max() <= -0.5 * gap:
            return part
        v, f = part
        n, off = _planes(part)
        need = np.zeros(len(f))
        high = h > -gap
        on_face = high & (source >= 0)
        np.maximum.at(need, source[on_face], h[on_face] + gap)
        # a vertex that sticks out: every triangle around it moves
        at_vertex = high & (source < 0)
        if at_vertex.any():
            vneed = np.zeros(len(v))
            np.maximum.at(vneed, -1 - source[at_vertex], h[at_vertex] + gap)
            need = np.maximum(need, vneed[f].max(axis=1))
        planes: dict[tuple[float, ...], list[float]] = {}
        for t in np.flatnonzero(need > 0):
            key = (*np.round(n[t], 6), round(float(off[t]) / 1e-7))
            entry = planes.setdefault(key, [*n[t], off[t], 0.0])
            entry[4] = max(entry[4], float(need[t]))
        current: tuple[Array, IntArray] | None = part
        for nx, ny, nz, o, s in planes.values():
            if current is None:
                return None
            current = _clip(current, np.array([nx, ny, nz]), o - s)
        if current is None:
            return None
        part = current
    return part


SHELL_PATCH_FACES = 64
"""Most original triangles merged into one prism of :func:`_shell`."""


def _convex_patches(mesh: trimesh.Trimesh, ids: IntArray, tops: Array, bottoms: Array,
                    tol: float, max_faces: int = SHELL_PATCH_FACES) -> list[IntArray]:
    """Group the triangles ``ids`` (indices into ``mesh.faces``) into edge-connected
    patches whose points (``tops`` and ``bottoms``, ``(len(ids), 3, 3)``) all lie at
    most ``tol`` in front of every triangle plane of the patch: the convex hull of such
    a patch keeps each of its triangles to ``tol``. Greedy breadth-first growth from
    each unassigned triangle in order; at most ``max_faces`` per patch. Returns
    positions into ``ids``."""
    pos = np.full(len(mesh.faces), -1, dtype=np.int64)
    pos[ids] = np.arange(len(ids))
    adj = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
    a, b = pos[adj[:, 0]], pos[adj[:, 1]]
    both = (a >= 0) & (b >= 0)
    pairs = np.concatenate([np.stack([a[both], b[both]], 1), np.stack([b[both], a[both]], 1)])
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    start = np.searchsorted(pairs[:, 0], np.arange(len(ids) + 1))
    normals = np.asarray(mesh.face_normals, dtype=np.float64)[ids]
    offsets = np.einsum("ij,ij->i", normals, tops[:, 0])
    points = np.concatenate([tops, bottoms], axis=1)  # (k, 6, 3)
    assigned = np.zeros(len(ids), dtype=bool)
    patches: list[IntArray] = []
    for seed in range(len(ids)):
        if assigned[seed]:
            continue
        assigned[seed] = True
        members = [seed]
        P = points[seed]
        queue = list(pairs[start[seed]:start[seed + 1], 1])
        while queue and len(members) < max_faces:
            c = int(queue.pop(0))
            if assigned[c]:
                continue
            N, off = normals[members], offsets[members]
            if ((points[c] @ N.T - off).max() > tol
                    or (P @ normals[c] - offsets[c]).max() > tol):
                continue
            assigned[c] = True
            members.append(c)
            P = np.vstack([P, points[c]])
            queue.extend(int(n) for n in pairs[start[c]:start[c + 1], 1] if not assigned[n])
        patches.append(np.array(members, dtype=np.int64))
    return patches


def _shell(mesh: trimesh.Trimesh, probe: _SurfaceProbe, parts: list[tuple[Array, IntArray]],
           *, thickness: float = SHELL_THICKNESS, gap: float = SHELL_GAP,
           max_fill: float) -> list[tuple[Array, IntArray]]:
    """The region's surface kept to the original triangles: prisms over the triangles
    inside the probed region, and the other ``parts`` with their faces moved ``gap``
    below the region's surface (:func:`_shrink`) so that they do not cover the prisms.

    A prism is the convex hull of a patch of triangles (:func:`_convex_patches`: convex
    to within half of ``max_fill``; one triangle where the surface is concave) and of
    its corners pushed ``thickness`` inward along the vertex normals. A patch whose
    prism still sticks out by more than half of ``max_fill`` (its sides, beside an
    edge) is split into
    single triangles, and a single triangle's prism that still sticks out (a thin
    feature whose far side is nearer than ``thickness``) is made thinner, halving up to
    eight times.

    Where the solid is thinner than the prisms (a fin, a spike), the prisms are made
    thinner first: until their bottom corners lie behind the surface samples nearest to
    them, at least half their depth away.

    A finger pressing on the region then meets the prisms, whose tops are the original
    triangles: the surface is exact there for any shape. Behind the prisms the solid
    may have hollows (where a part was pushed back by more than ``thickness``); a
    finger sinks into a contact far less than that.
    """
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    fn = np.asarray(mesh.face_normals, dtype=np.float64)
    vn = np.asarray(mesh.vertex_normals, dtype=np.float64)
    ids = probe.face_ids
    tops = vertices[faces[ids]]  # (k, 3, 3)
    down = vn[faces[ids]]  # (k, 3, 3)
    steep = np.einsum("kij,kj->ki", down, fn[ids]) < 0.5
    down[steep] = np.broadcast_to(fn[ids][:, None, :], down.shape)[steep]
    depth = np.full(len(ids), thickness)
    # thin features: a prism's bottom corners must stay inside the solid, at least half
    # their depth from any surface (the nearest surface sample behind them)
    # the far side of a thin feature may lie outside the region: test against samples of
    # the whole surface
    rng = np.random.default_rng(0)
    all_faces = np.arange(len(faces), dtype=np.int64)
    area = float(np.asarray(mesh.area_faces).sum())
    spacing = max(probe.spacing, float(np.sqrt(area / 400_000)))
    whole, whole_faces = _sample_faces(vertices, faces, all_faces, spacing, rng)
    whole_normals = fn[whole_faces]
    tree = KDTree(whole)
    free = probe.free
    free_tree = KDTree(free) if free is not None else None
    # a point inside a prism lies within its top's reach plus its depth of the top's centre
    free_balls = cKDTree(free) if free is not None else None
    centres = tops.mean(axis=1)
    reach = np.linalg.norm(tops - centres[:, None, :], axis=2).max(axis=1)
    for _ in range(8):
        bottoms = (tops - depth[:, None, None] * down).reshape(-1, 3)
        dist, j = tree.query(bottoms, k=1)
        j = np.asarray(j, dtype=np.int64).reshape(-1)
        behind = np.einsum("ij,ij->i", bottoms - whole[j], whole_normals[j]) < 0
        bad = (~behind | (dist.reshape(-1) < 0.5 * np.repeat(depth, 3))).reshape(-1, 3)
        bad = bad.any(axis=1)
        if free is not None and free_tree is not None:
            # a prism must not reach into the gripper's space either
            near, _ = free_tree.query(centres, k=1)
            assert free_balls is not None
            for t in np.flatnonzero(~bad & (near.reshape(-1) < reach + depth)):
                pr = _hull_of(np.vstack([tops[t], tops[t] - depth[t] * down[t]]))
                if pr is None:
                    continue
                close = free_balls.query_ball_point(centres[t], float(reach[t] + depth[t]))
                if close and _intrusion(pr, free[np.asarray(close)]) > 0.5 * max_fill:
                    bad[t] = True
        bad &= depth > probe.spacing
        if not bad.any():
            break
        depth[bad] *= 0.5

    def prism(members: IntArray) -> tuple[Array, IntArray] | None:
        d = depth[members][:, None, None]
        return _hull_of(np.vstack([tops[members].reshape(-1, 3),
                                   (tops[members] - d * down[members]).reshape(-1, 3)]))

    groups = _convex_patches(mesh, ids, tops, tops - thickness * down, 0.5 * max_fill)
    prisms: list[tuple[IntArray, tuple[Array, IntArray] | None]] = [
        (m, prism(m)) for m in groups]
    for _ in range(9):  # a split, then up to 8 halvings (2 mm -> 8 um)
        # half the allowance: the fill is sampled, a re-measure must pass too
        thick = [k for k, (_, p) in enumerate(prisms)
                 if p is not None and probe.fill(p) > 0.5 * max_fill]
        if not thick:
            break
        split: list[tuple[IntArray, tuple[Array, IntArray] | None]] = []
        for k in thick:
            members = prisms[k][0]
            if len(members) > 1:
                split += [(members[i:i + 1], prism(members[i:i + 1]))
                          for i in range(len(members))]
            else:
                depth[members] *= 0.5
                split.append((members, prism(members)))
        drop = set(thick)
        prisms = [pr for k, pr in enumerate(prisms) if k not in drop] + split
    kept = [p for p in (_shrink(probe, part, gap) for part in parts) if p is not None]
    if len(kept) < len(parts):
        logger.info("shell: %d of %d parts lay wholly inside the kept surface's skin and "
                    "were dropped", len(parts) - len(kept), len(parts))
    logger.info("shell: %d triangles in %d prisms", len(ids), len(prisms))
    return kept + [p for _, p in prisms if p is not None]


def _mesh_hash(mesh: trimesh.Trimesh) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()[:32]


def _load_parts(path: Path) -> list[tuple[Array, IntArray]] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            vertices = np.asarray(z["vertices"], dtype=np.float64)
            faces = np.asarray(z["faces"], dtype=np.int64)
            vstart = np.asarray(z["vertex_start"], dtype=np.int64)
            fstart = np.asarray(z["face_start"], dtype=np.int64)
    except (OSError, KeyError, ValueError) as exc:
        logger.warning("ignoring unreadable decomposition cache %s (%s)", path, exc)
        return None
    return [
        (vertices[vstart[i] : vstart[i + 1]], faces[fstart[i] : fstart[i + 1]])
        for i in range(len(vstart) - 1)
    ]


def _save_parts(path: Path, parts: list[tuple[Array, IntArray]], **extra: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(
            tmp,
            vertices=np.vstack([v for v, _ in parts]),
            faces=np.vstack([f for _, f in parts]),
            vertex_start=np.concatenate([[0], np.cumsum([len(v) for v, _ in parts])]).astype(
                np.int64
            ),
            face_start=np.concatenate([[0], np.cumsum([len(f) for _, f in parts])]).astype(
                np.int64
            ),
            **extra,
        )
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _hull_part(vertices: ArrayLike) -> tuple[Array, IntArray] | None:
    try:
        hull = trimesh.convex.convex_hull(np.asarray(vertices, dtype=np.float64))
    except Exception:  # qhull fails on flat or degenerate point sets
        return None
    if len(hull.faces) < 4 or not hull.volume > 1e-15:
        return None
    return (
        np.ascontiguousarray(hull.vertices, dtype=np.float64),
        np.ascontiguousarray(hull.faces, dtype=np.int64),
    )


def coacd_parts(
    mesh: trimesh.Trimesh,
    threshold: float,
    *,
    seed: int = 0,
    folder: Path | None = None,
) -> list[tuple[Array, IntArray]]:
    """CoACD's convex parts of ``mesh`` at one concavity threshold, cached in ``folder``.

    Each part is replaced by the convex hull of its vertices; degenerate parts are dropped.
    """
    path = None
    if folder is not None:
        path = folder / f"{_mesh_hash(mesh)}-t{threshold!r}-s{seed}-v{_COACD_VERSION}.npz"
        if path.exists():
            cached = _load_parts(path)
            if cached is not None:
                return cached
    coacd = require_coacd()
    progress.info("convex decomposition with CoACD (threshold %g, %d faces; not cached yet, "
                  "10 s to a few minutes)", threshold, len(mesh.faces))
    cmesh = coacd.Mesh(
        np.ascontiguousarray(mesh.vertices, dtype=np.float64),
        np.ascontiguousarray(mesh.faces, dtype=np.int32),
    )
    # A watertight mesh is cut as it is; CoACD's manifold preprocessing would remesh it
    # on a voxel grid and move the surface.
    pre = "off" if mesh.is_watertight else "on"
    raw = coacd.run_coacd(cmesh, threshold=threshold, preprocess_mode=pre, seed=seed)
    parts = [p for p in (_hull_part(v) for v, _ in raw) if p is not None]
    if path is not None and parts:
        _save_parts(path, parts)
    return parts


def decompose(
    mesh: trimesh.Trimesh,
    *,
    region_points: ArrayLike | None = None,
    max_fill: float = 1e-4,
    thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS,
    max_planes: int = 48,
    max_cut_parts: int = 16,
    seed: int = 0,
    cache: bool | str | os.PathLike[str] = True,
    shell: bool = True,
    free_points: ArrayLike | None = None,
) -> ConvexDecomposition:
    """Convex parts of ``mesh`` whose fill inside the region is at most ``max_fill``.

    Candidates, in order: the convex hull, then CoACD at each threshold; each one as it
    is, then (if it has at most ``max_cut_parts`` parts) with its offending parts cut to
    the back of the face planes they stick out over (at most ``max_planes`` per part, see
    :func:`_refine`). The first whose fill
    passes wins. A groove is usually done by the cut hull, without running CoACD. When
    none passes and a region is given (``shell``), the least-filling one gets a shell
    over the region: its parts pushed just below the surface there and one prism per
    original triangle on top (:func:`_shell`), which keeps any shape (a scanned object's
    bumps as well as hollows) to the triangles.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Mesh in metres (any frame; the parts are in the same frame).
    region_points : (k, 3) float, metres, optional
        Where the shape matters (the contact patch); default: the whole surface.
    max_fill : float, metres
        Largest allowed fill, see :func:`convex_fill`.
    thresholds : tuple of float
        CoACD concavity thresholds to try, coarse to fine, after the plain hull.
    max_planes : int
        Most cuts per offending part.
    max_cut_parts : int
        Cut only candidates with at most this many parts (cutting is for a few hollows,
        like a groove; on a many-part CoACD result of a complex object it rarely helps
        and costs minutes).
    seed : int
        CoACD's and the sampling's seed.
    cache : bool or path
        Where results are cached: ``True``: :func:`cache_dir`; a path: that folder;
        ``False``: nowhere.
    shell : bool
        Fall back to the region's exact shell when no candidate passes (needs a region).
    free_points : (p, 3) float, metres, optional
        Points known to be outside the solid (the gripper's surface at the planned
        grasps, away from the contacts): a part that holds one deeper than ``max_fill``
        counts as that much fill, so a hull that is exact at the contacts but bridges a
        hollow the gripper reaches into (under a car, between two legs) does not pass.

    Returns
    -------
    ConvexDecomposition
        ``passed`` is False (and a warning is logged) when no candidate passes.

    Raises
    ------
    MissingExtraError
        If CoACD is needed and not installed.
    ValueError
        If the mesh has no triangles or no usable part comes out.
    """
    if len(mesh.faces) == 0:
        raise ValueError("cannot decompose a mesh with no triangles")
    region = None if region_points is None else np.asarray(region_points, dtype=np.float64)
    free = (None if free_points is None
            else np.ascontiguousarray(free_points, dtype=np.float64).reshape(-1, 3))
    if free is not None and not len(free):
        free = None
    folder: Path | None
    if cache is True:
        folder = cache_dir()
    elif cache is False:
        folder = None
    else:
        folder = Path(cache)
    path = None
    if folder is not None:
        region_hash = "all" if region is None else hashlib.sha256(region.tobytes()).hexdigest()
        if free is not None:
            region_hash += hashlib.sha256(free.tobytes()).hexdigest()[:16]
        settings = (f"{max_fill!r};{thresholds!r};{max_planes};{max_cut_parts};{seed};"
                    f"{region_hash};{shell};v{_FORMAT_VERSION}")
        digest = hashlib.sha256(settings.encode()).hexdigest()[:16]
        path = folder / f"{_mesh_hash(mesh)}-result-{digest}.npz"
        cached = _load_result(path)
        if cached is not None:
            return cached

    spacing = 1e-4 if region is not None else 2e-4
    probe = _SurfaceProbe(mesh, region, radius=0.003, spacing=spacing, seed=seed)
    probe.free = free
    tried: list[ConvexDecomposition] = []
    best: ConvexDecomposition | None = None
    shelling = shell and region is not None and not probe.empty
    # with a shell to fall back on, cutting a many-part CoACD result is not worth its
    # minutes; the finest CoACD result is the shell's base (least bridging of hollows
    # the gripper reaches into)
    for threshold in [None, *thresholds]:  # None: the plain hull
        if threshold is None:
            hull = _hull_part(mesh.vertices)
            parts = [] if hull is None else [hull]
        else:
            parts = coacd_parts(mesh, threshold, seed=seed, folder=folder)
        if not parts:
            continue
        method = "hull" if threshold is None else "coacd"
        dec = _result(probe, parts, method, threshold, max_fill)
        if not dec.passed and len(parts) <= max_cut_parts and not (
                shelling and (threshold is not None or _many_planes(probe, parts, max_fill))):
            tried.append(dec)
            dec = _result(probe, _refine(probe, parts, max_fill, max_planes), f"{method}+cut",
                          threshold, max_fill)
        tried.append(dec)
        if dec.passed:
            best = dec
            break
    if best is None:
        if not tried:
            raise ValueError("convex decomposition produced no usable part (degenerate mesh?)")
        best = min(tried, key=lambda d: d.fill_m)
    if not best.passed and shelling:
        base = tried[-1]  # the finest candidate: the closest shape away from the region
        shelled = _result(probe, _shell(mesh, probe, list(base.parts), max_fill=max_fill),
                          f"{base.method}+shell", base.threshold, max_fill)
        # the shell keeps the region; a misfit elsewhere (a hollow the gripper reaches
        # into) stays the base's, so it is taken unless clearly worse
        if shelled.fill_m <= best.fill_m + max_fill:
            best = shelled
    if not best.passed:
        logger.warning(
            "convex parts stick out of the surface by %.3f mm (> %.3f mm) at best",
            best.fill_m * 1e3, max_fill * 1e3,
        )
    if path is not None:
        _save_result(path, best)
    return best


def _intrusion(part: tuple[Array, IntArray], points: Array) -> float:
    """Deepest any of ``points`` lies inside the convex part (metres; 0 if none)."""
    v, f = part
    lo, hi = v.min(axis=0), v.max(axis=0)
    points = points[np.all((points >= lo) & (points <= hi), axis=1)]
    if not len(points):
        return 0.0
    n, off = _planes(part)
    deepest = 0.0
    for start in range(0, len(points), 8192):  # bounded memory
        depth = (off - points[start:start + 8192] @ n.T).min(axis=1)  # > 0 inside
        deepest = max(deepest, float(depth.max()))
    return deepest


def _gap(probe: _SurfaceProbe, parts: list[tuple[Array, IntArray]], tol: float,
         limit: int = 50_000) -> float:
    """How far (metres, a lower bound) the region's surface lies outside every part:
    ``0`` when the parts cover it to ``tol``. A cut that drops the material under the
    region has no fill but leaves a hole, which this measures."""
    if probe.empty or not parts:
        return 0.0 if probe.empty else float("inf")
    samples = probe.samples[:: max(1, len(probe.samples) // limit)]
    planes = [_planes(p) for p in parts]
    boxes = [(p[0].min(axis=0) - tol, p[0].max(axis=0) + tol) for p in parts]
    covered = np.zeros(len(samples), dtype=bool)
    for (n, off), (lo, hi) in zip(planes, boxes, strict=True):
        idx = np.flatnonzero(~covered & np.all((samples >= lo) & (samples <= hi), axis=1))
        if len(idx):
            covered[idx] = np.all(samples[idx] @ n.T - off <= tol, axis=1)
    if covered.all():
        return 0.0
    rest = samples[~covered][:2000]
    gap = np.full(len(rest), np.inf)
    for n, off in planes:
        gap = np.minimum(gap, (rest @ n.T - off).max(axis=1))
    return float(gap.max())


def _result(probe: _SurfaceProbe, parts: list[tuple[Array, IntArray]], method: str,
            threshold: float | None, max_fill: float) -> ConvexDecomposition:
    fill = max([probe.fill(p) for p in parts], default=0.0)
    gap = _gap(probe, parts, max_fill)
    if gap > fill:
        logger.info("decomposition %s: the region's surface lies up to %.3f mm outside "
                    "every part", method, gap * 1e3)
        fill = gap
    free = probe.free
    if free is not None:
        intrusion = max([_intrusion(p, free) for p in parts], default=0.0)
        if intrusion > fill:
            logger.info("decomposition %s: a part reaches %.3f mm into the gripper's space",
                        method, intrusion * 1e3)
            fill = intrusion
    logger.info("decomposition %s threshold=%s: %d parts, fill %.4f mm",
                method, threshold, len(parts), fill * 1e3)
    return ConvexDecomposition(tuple(parts), method, threshold, fill, fill <= max_fill)


def _load_result(path: Path) -> ConvexDecomposition | None:
    if not path.exists():
        return None
    parts = _load_parts(path)
    if parts is None:
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            method = str(z["method"])
            threshold = float(z["threshold"])
            fill = float(z["fill_m"])
            passed = bool(z["passed"])
    except (OSError, KeyError, ValueError):
        return None
    return ConvexDecomposition(tuple(parts), method,
                               None if np.isnan(threshold) else threshold, fill, passed)


def _save_result(path: Path, dec: ConvexDecomposition) -> None:
    _save_parts(path, list(dec.parts), method=np.str_(dec.method),
                threshold=np.float64(np.nan if dec.threshold is None else dec.threshold),
                fill_m=np.float64(dec.fill_m), passed=np.bool_(dec.passed))
