"""Objects to grasp: loading meshes and point clouds, and preparing surface samples.

:func:`load_object` reads a mesh (STL, OBJ, PLY with faces, OFF, GLB/GLTF) or a point
cloud (PLY without faces, PCD, XYZ/TXT, NPY) into an :class:`ObjectData` in metres.
:func:`prepare_object` turns it into a :class:`PreparedObject`: surface samples about
``spacing`` apart with unit normals.

Normals point out of the object. For meshes, every connected patch of faces is wound
consistently and then flipped as a whole so that its outward flux
``sum_f area_f (x_f - c) . n_f`` about the surface centroid ``c`` is positive; for a
closed surface that flux is three times the enclosed volume whatever ``c`` is (divergence
theorem), so this is "positive volume" for watertight meshes and a near-exact
generalisation for meshes with small holes. Point clouds get the same test after their
normals are made consistent over a minimum spanning tree (Hoppe et al. 1992), unless a
``viewpoint`` (the camera) is given: then every normal faces it.
"""

from __future__ import annotations

import io
import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import scipy.sparse as sp
import trimesh
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree
from scipy.sparse import csgraph

from . import _pointcloud_io as pio
from ._mesh_headers import check_mesh_header
from .errors import InputError, ObjectFormatError
from .validate import MAX_COORDINATE_M, MAX_FACES, MAX_POINTS, input_file

__all__ = [
    "ObjectData",
    "PreparedObject",
    "load_object",
    "object_from_mesh",
    "object_from_points",
    "prepare_object",
    "estimate_normals",
    "orient_normals",
    "check_scale",
    "voxel_downsample",
]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
Units = Literal["m", "cm", "mm"]

UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
CLOUD_SUFFIXES = (".pcd", ".xyz", ".txt", ".npy")
_OVERSAMPLE = 8.0  # area samples per spacing**2 before the voxel step (empty voxels ~e^-8)
_MAX_SAMPLES = 10_000_000
_UNORIENTED = 0.25  # share of disagreeing neighbour pairs above which given normals are redone


@dataclass(frozen=True, eq=False)
class ObjectData:
    """An object as loaded, already in metres.

    Attributes
    ----------
    path : Path or None
        The file it came from.
    scale : float
        The factor from file units to metres that was applied.
    points : (n, 3) float, metres
        Mesh vertices (duplicates merged) or cloud points.
    normals : (n, 3) float or None
        Unit normals given with a cloud, as signed in the file; ``None`` for meshes and
        for clouds without normals.
    mesh : trimesh.Trimesh or None
        The mesh in metres (a copy; the caller's mesh is never changed): duplicate vertices
        merged, faces of zero area dropped, every face wound outward (see the module
        docstring), so its volume, collision samples and normals do not depend on how the
        file was wound; ``None`` for point clouds.
    """

    path: Path | None
    scale: float
    points: Array
    normals: Array | None
    mesh: trimesh.Trimesh | None

    @property
    def is_mesh(self) -> bool:
        """Whether the object is a mesh (else a point cloud)."""
        return self.mesh is not None

    def __repr__(self) -> str:
        kind = f"mesh, {len(self.mesh.faces)} faces" if self.mesh is not None else "cloud"
        normals = "" if self.normals is None else ", with normals"
        return (f"ObjectData({str(self.path)!r}, {kind}, {len(self.points)} points{normals}, "
                f"scale={self.scale:g})")


@dataclass(frozen=True, eq=False)
class PreparedObject:
    """Surface samples of an object, ready for fitting.

    Attributes
    ----------
    data : ObjectData
    points : (m, 3) float, metres
        Surface samples, at most two per voxel of edge ``spacing`` (two only where
        opposite sides of a wall thinner than a voxel meet): about 1.2 points per
        ``spacing**2`` of surface, median nearest-neighbour distance about
        ``0.65 * spacing``.
    normals : (m, 3) float
        Unit normals pointing out of the object.
    spacing : float, metres
    observed : (m,) bool or None
        Which samples were seen; the others complete a cloud's hidden side
        (:func:`isfgrasp.completion.complete_single_view`). ``None``: every sample was seen
        (meshes, clouds planned as they are).
    """

    data: ObjectData
    points: Array
    normals: Array
    spacing: float
    observed: NDArray[np.bool_] | None = None

    def __repr__(self) -> str:
        unseen = "" if self.observed is None else f", {int((~self.observed).sum())} completed"
        return (f"PreparedObject({len(self.points)} points{unseen}, spacing={self.spacing:g} "
                f"m, from {self.data!r})")


# ----------------------------------------------------------------------------- loading


def load_object(
    path: str | Path, *, scale: float | None = None, units: Units | None = None
) -> ObjectData:
    """Read a mesh or point cloud and convert it to metres.

    Parameters
    ----------
    path : str or Path
        A mesh (``.stl .obj .ply .off .glb .gltf``; scenes are concatenated) or a point
        cloud (``.ply`` without faces, ``.pcd`` ascii/binary, ``.xyz``/``.txt`` columns
        ``x y z [nx ny nz]``, ``.npy`` ``(n, 3)`` or ``(n, 6)``).
    scale : float, optional
        Multiplies the file coordinates to give metres.
    units : {"m", "cm", "mm"}, optional
        The file's units, the same as ``scale`` 1, 0.01, 0.001. Give at most one of
        ``scale`` and ``units``; with neither the file is taken to be in metres.

    Returns
    -------
    ObjectData

    Raises
    ------
    ObjectFormatError
        The file is missing, unreadable, of an unknown type, empty, has non-finite
        coordinates or bad normals, is a mesh format without faces, or the scale is bad.
    """
    path = Path(path)
    factor = _resolve_scale(scale, units, path)
    input_file(path, error=ObjectFormatError, fix="check the path to the object file.")
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        return _cloud_from_file(pio.read_pcd(path), factor, path)
    if suffix in (".xyz", ".txt"):
        return _cloud_from_file(pio.read_xyz(path), factor, path)
    if suffix == ".npy":
        return _cloud_from_file(pio.read_npy(path), factor, path)
    if suffix not in MESH_SUFFIXES:
        raise ObjectFormatError(
            f"unknown file type {suffix or '(no extension)'!r}.", path=path,
            fix=f"use a mesh ({' '.join(MESH_SUFFIXES)}) or a point cloud "
                f"({' '.join(CLOUD_SUFFIXES)}, .ply without faces).")
    check_mesh_header(path, error=ObjectFormatError)
    relative = _obj_with_absolute_indices(path) if suffix == ".obj" else None
    try:
        loaded = (trimesh.load(path, process=False) if relative is None else
                  trimesh.load(io.BytesIO(relative), file_type="obj", process=False,
                               resolver=trimesh.resolvers.FilePathResolver(str(path))))
        if isinstance(loaded, trimesh.Scene):
            if not loaded.geometry:
                raise ValueError("the file holds no geometry")
            loaded = loaded.to_mesh()
    except Exception as exc:  # trimesh raises anything from KeyError to struct.error
        raise ObjectFormatError(f"trimesh cannot read it ({type(exc).__name__}: {exc}).",
                                path=path, fix=f"check that it is a valid {suffix[1:]} "
                                "file, e.g. by opening it in a mesh viewer.") from exc
    faces = getattr(loaded, "faces", None)
    if suffix == ".ply" and (faces is None or len(faces) == 0):
        raw = getattr(loaded, "metadata", {}).get("_ply_raw")
        if raw is None:
            raise ObjectFormatError("trimesh gave no raw PLY data for this point cloud.",
                                    path=path, fix="save the cloud as .xyz or .npy.")
        return _cloud_from_file(pio.cloud_from_ply_raw(raw, path), factor, path)
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ObjectFormatError(
            f"{suffix} is a mesh format but the file has no faces (trimesh read a "
            f"{type(loaded).__name__}).", path=path, field="faces",
            fix="for a point cloud use .ply without faces, .pcd, .xyz or .npy.")
    return object_from_mesh(loaded, scale=factor, path=path)


_OBJ_RELATIVE = re.compile(rb"^[ \t]*[fl][ \t][^\n]*?(?<![^ \t/])-[0-9]", re.MULTILINE)


def _obj_with_absolute_indices(path: Path) -> bytes | None:
    """The OBJ file's text with relative (negative) indices of ``f`` and ``l`` lines made
    absolute, or ``None`` when it has none. OBJ counts ``-1`` from the last ``v`` (``vt``,
    ``vn``) line *before* the face; trimesh counts it from the end of the file, which
    joins the wrong vertices wherever vertices follow the first face."""
    raw = path.read_bytes()
    if not _OBJ_RELATIVE.search(raw):
        return None
    counts = {b"v": 0, b"vt": 0, b"vn": 0}
    kinds = (b"v", b"vt", b"vn")
    lines = raw.split(b"\n")
    for n, line in enumerate(lines):
        words = line.split()
        if not words:
            continue
        if words[0] in counts:
            counts[words[0]] += 1
        elif words[0] in (b"f", b"l"):
            refs = []
            for word in words[1:]:
                parts = word.split(b"/")
                for k, part in enumerate(parts[:3]):
                    if part.startswith(b"-") and part[1:].isdigit():
                        index = counts[kinds[k]] + 1 + int(part)
                        if index < 1:
                            raise ObjectFormatError(
                                f"line {n + 1} refers to {part.decode()} but only "
                                f"{counts[kinds[k]]} {kinds[k].decode()} lines come before "
                                "it.", path=path, field=f"{words[0].decode()} line {n + 1}",
                                fix="export the mesh again (absolute indices are safest).")
                        parts[k] = b"%d" % index
                refs.append(b"/".join(parts))
            lines[n] = b" ".join([words[0], *refs])
    return b"\n".join(lines)


def _cloud_from_file(cloud: pio.Cloud, factor: float, path: Path) -> ObjectData:
    """:func:`object_from_points` of a cloud read from ``path``. Non-finite points are
    refused with a fix for the file's user: depth cameras (and isfgrasp's own) write NaN
    where a pixel saw nothing, and the camera path (:func:`isfgrasp.views.load_view`,
    ``plan`` with ``--table``) drops those."""
    points = np.asarray(cloud[0])
    if points.ndim == 2 and points.shape[1] == 3 and points.dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
        if len(bad):
            raise ObjectFormatError(
                f"{len(bad)} of {len(points)} rows are NaN or infinite (the first at index "
                f"{bad[0]}), as a depth camera writes pixels that saw nothing.", path=path,
                field="points",
                fix="plan it as a camera view, which drops them: add --table auto (a table "
                    "in view) or --table none (a part on its own), with --viewpoint X Y Z "
                    "if the file records no viewpoint (Python: isfgrasp.views.load_view); "
                    "or remove those rows from the file.")
    return object_from_points(*cloud, scale=factor, path=path)


def object_from_mesh(
    mesh: trimesh.Trimesh, *, scale: float = 1.0, path: str | Path | None = None
) -> ObjectData:
    """Wrap a mesh (coordinates times ``scale`` are metres): in a copy, duplicate
    vertices are merged, faces of zero area dropped and faces wound outward.

    Raises
    ------
    ObjectFormatError
        Not a ``Trimesh``, no faces, face indices out of range, non-finite vertices, no
        face of non-zero area, bad scale.
    """
    where = None if path is None else Path(path)
    factor = _check_scale_value(scale, where)
    if not isinstance(mesh, trimesh.Trimesh):
        raise ObjectFormatError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}.",
                                path=where, fix="pass trimesh.Trimesh(vertices, faces).")
    vertices = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise ObjectFormatError("the mesh has no faces.", path=where, field="faces",
                                fix="pass its points to object_from_points instead.")
    if len(faces) > MAX_FACES or len(vertices) > MAX_POINTS:
        raise ObjectFormatError(f"the mesh has {len(faces)} faces and {len(vertices)} vertices; "
                                f"the limits are {MAX_FACES} and {MAX_POINTS} "
                                "(docs/limits.md).", path=where, field="faces",
                                fix="simplify the mesh (e.g. quadric decimation).")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ObjectFormatError(
            f"face indices run from {faces.min()} to {faces.max()} but there are "
            f"{len(vertices)} vertices.", path=where, field="faces",
            fix="repair the mesh so that faces index existing vertices.")
    _check_finite(vertices, where, "vertices")
    _check_coordinates(vertices, factor, where, "vertices")
    scaled = trimesh.Trimesh(vertices * factor, faces, process=True)  # merges duplicates
    proper = scaled.nondegenerate_faces()  # no area: they would only split edges
    if not proper.any():
        raise ObjectFormatError(f"all {len(faces)} faces have zero area.", path=where,
                                field="faces", fix="export the part's surface, not its edges "
                                "or points.")
    v = np.asarray(scaled.vertices, dtype=np.float64)
    wound = trimesh.Trimesh(v, _outward_faces(v, np.asarray(scaled.faces[proper], np.int64)),
                            process=False)
    wound.remove_unreferenced_vertices()
    points = np.array(wound.vertices, dtype=np.float64)
    return ObjectData(path=where, scale=factor, points=points, normals=None, mesh=wound)


def object_from_points(
    points: ArrayLike,
    normals: ArrayLike | None = None,
    *,
    scale: float = 1.0,
    path: str | Path | None = None,
) -> ObjectData:
    """Wrap a point cloud (coordinates times ``scale`` are metres).

    Parameters
    ----------
    points : (n, 3) float, file units
    normals : (n, 3) float, optional
        Normalised on the way in; their signs are kept.

    Raises
    ------
    ObjectFormatError
        Wrong shape, no points, non-finite coordinates, normals of the wrong shape,
        non-finite or of zero length, bad scale.
    """
    where = None if path is None else Path(path)
    factor = _check_scale_value(scale, where)
    pts = _as_points(points, where, "points")
    if len(pts) == 0:
        raise ObjectFormatError("the point cloud is empty.", path=where, field="points",
                                fix="give at least a few hundred surface points.")
    if len(pts) > MAX_POINTS:
        raise ObjectFormatError(f"the cloud has {len(pts)} points; the limit is {MAX_POINTS} "
                                "(docs/limits.md).", path=where, field="points",
                                fix="downsample it first (e.g. to a 1 mm voxel grid).")
    _check_coordinates(pts, factor, where, "points")
    nrm = None
    if normals is not None:
        nrm = _as_points(normals, where, "normals")
        if nrm.shape != pts.shape:
            raise ObjectFormatError(f"normals have shape {nrm.shape} but points {pts.shape}.",
                                    path=where, field="normals",
                                    fix="give one normal per point, or none.")
        length = np.linalg.norm(nrm, axis=1)
        bad = np.flatnonzero(~(length > 1e-12))
        if len(bad):
            raise ObjectFormatError(
                f"{len(bad)} normals have zero length (the first at index {bad[0]}).",
                path=where, field="normals",
                fix="drop the normals to have them estimated, or fix those rows.")
        nrm = nrm / length[:, None]
    return ObjectData(path=where, scale=factor, points=pts * factor, normals=nrm, mesh=None)


def _resolve_scale(scale: float | None, units: str | None, path: Path | None) -> float:
    if scale is not None and units is not None:
        raise ObjectFormatError(f"both scale={scale!r} and units={units!r} were given.",
                                path=path, field="units", fix="give only one of them.")
    if units is not None:
        if units not in UNITS:
            raise ObjectFormatError(f"units={units!r} is not one of {', '.join(UNITS)}.",
                                    path=path, field="units",
                                    fix="use units 'm', 'cm' or 'mm', or a numeric scale.")
        return UNITS[units]
    return 1.0 if scale is None else _check_scale_value(scale, path)


def _check_scale_value(scale: float, path: Path | None) -> float:
    try:
        value = float(scale)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise ObjectFormatError(f"scale={scale!r} is not a positive finite number.",
                                path=path, field="scale",
                                fix="pass the factor from file units to metres, e.g. 0.001 "
                                    "for millimetres.")
    return value


def _as_points(a: ArrayLike, path: Path | None, field: str) -> Array:
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ObjectFormatError(f"{field} are not numbers ({exc}).", path=path, field=field,
                                fix=f"pass {field} as an (n, 3) float array.") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ObjectFormatError(f"{field} have shape {arr.shape}, expected (n, 3).",
                                path=path, field=field, fix=f"pass {field} as (n, 3).")
    _check_finite(arr, path, field)
    return arr


def _check_coordinates(arr: Array, factor: float, path: Path | None, field: str) -> None:
    """Coordinates after scaling must lie within +-MAX_COORDINATE_M metres."""
    biggest = float(np.abs(arr).max()) * factor if arr.size else 0.0
    if not biggest <= MAX_COORDINATE_M:
        raise ObjectFormatError(
            f"a coordinate is {biggest:.3g} m after scaling by {factor:g}; the limit is "
            f"+-{MAX_COORDINATE_M:g} m (docs/limits.md).", path=path, field=field,
            fix="check the units / scale, and move the part near the origin.")


def _check_finite(arr: Array, path: Path | None, field: str) -> None:
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if len(bad):
        raise ObjectFormatError(
            f"{len(bad)} of {len(arr)} rows are NaN or infinite (the first at index "
            f"{bad[0]}).", path=path, field=field,
            fix="remove those rows (e.g. keep a[np.isfinite(a).all(axis=1)]) and pass the "
                "rest to object_from_points.")


# ------------------------------------------------------------------------- preparation


def prepare_object(
    obj: ObjectData,
    *,
    spacing: float = 0.0015,
    k_normals: int = 30,
    viewpoint: ArrayLike | None = None,
    seed: int = 0,
) -> PreparedObject:
    """Sample the object's surface about ``spacing`` apart, with outward unit normals.

    Meshes: ``8 * area / spacing**2`` points are drawn uniformly by area (so the density
    does not depend on the vertex count) with ``numpy.random.default_rng(seed)``, each
    with the oriented normal of its face (see the module docstring), then thinned by
    :func:`voxel_downsample`. Clouds: thinned by :func:`voxel_downsample`; normals as
    given, or estimated by :func:`estimate_normals` over ``k_normals`` neighbours among
    the kept points and oriented by :func:`orient_normals` (towards ``viewpoint`` if
    given). Given normals are trusted unless a ``viewpoint`` is given (then they are
    flipped to face it) or more than a quarter of neighbouring pairs disagree in sign
    (then they are re-oriented, with a warning); if they point inwards by the flux test
    they are flipped, with a warning.

    Parameters
    ----------
    obj : ObjectData
    spacing : float, metres
        Voxel edge of the downsampling.
    k_normals : int
        Neighbours for normal estimation of clouds.
    viewpoint : (3,) float, metres, optional
        Camera position of a single-view cloud. Ignored for meshes.
    seed : int
        Seed of the surface sampling of meshes.

    Raises
    ------
    ObjectFormatError
        Bad ``spacing``, ``k_normals`` or ``viewpoint``; a mesh with no area or so large
        for ``spacing`` that it would need over ten million samples.
    """
    spacing = float(spacing)
    if not (math.isfinite(spacing) and spacing > 0):
        raise ObjectFormatError(f"spacing={spacing!r} is not a positive finite length.",
                                path=obj.path, field="spacing",
                                fix="pass the sample spacing in metres, e.g. 0.0015.")
    if int(k_normals) < 3:
        raise ObjectFormatError(f"k_normals={k_normals!r} is below 3.", path=obj.path,
                                field="k_normals", fix="use about 30 neighbours.")
    view = None
    if viewpoint is not None:
        view = np.asarray(viewpoint, dtype=np.float64)
        if view.shape != (3,) or not np.isfinite(view).all():
            raise ObjectFormatError(f"viewpoint {viewpoint!r} is not a finite (3,) point.",
                                    path=obj.path, field="viewpoint",
                                    fix="pass the camera position in metres, or None.")
    if obj.mesh is not None:
        points, normals = _sample_mesh(obj.mesh, spacing, np.random.default_rng(seed), obj)
        keep = voxel_downsample(points, spacing, normals)
        return PreparedObject(obj, points[keep], normals[keep], spacing)

    keep = voxel_downsample(obj.points, spacing, obj.normals)
    points = obj.points[keep]
    if obj.normals is None:
        normals = orient_normals(points, estimate_normals(points, k=int(k_normals)),
                                 viewpoint=view)
    elif view is not None:
        normals = orient_normals(points, obj.normals[keep], viewpoint=view)
    else:
        normals = obj.normals[keep]
        disagree = _disagreement(points, normals)
        if disagree > _UNORIENTED:
            logger.warning("%s: %.0f%% of neighbouring given normals disagree in sign; "
                           "re-orienting them", obj.path, 100 * disagree)
            normals = orient_normals(points, normals)
        elif _flux(points, normals, np.ones(len(points))) < 0:
            logger.warning("%s: the given normals point into the object; flipping them",
                           obj.path)
            normals = -normals
    return PreparedObject(obj, points, normals, spacing)


def voxel_downsample(points: ArrayLike, spacing: float,
                     normals: ArrayLike | None = None) -> NDArray[np.int64]:
    """Indices of the points kept by a voxel grid of edge ``spacing``.

    From every occupied voxel the point nearest the voxel centre is kept (of equally near
    ones the first, so repeated points do not change the choice). With
    ``normals``, a voxel's points whose normals point against that point's normal are
    a second group with its own representative, so both sides of a wall thinner than
    a voxel survive.

    Parameters
    ----------
    points : (n, 3) float, metres
    spacing : float, metres
    normals : (n, 3) float, optional

    Returns
    -------
    (m,) int64
        Increasing indices into ``points``; take ``points[idx]`` (and ``normals[idx]``).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not (math.isfinite(spacing) and spacing > 0):
        raise ObjectFormatError(f"need (n, 3) points and a positive spacing, got shape "
                                f"{p.shape} and spacing {spacing!r}.", field="spacing",
                                fix="pass points as (n, 3) and the spacing in metres.")
    if len(p) == 0:
        return np.zeros(0, dtype=np.int64)
    scaled = (p - p.min(axis=0)) / spacing
    cell = np.floor(scaled).astype(np.int64)
    d2 = ((scaled - cell - 0.5) ** 2).sum(axis=1)
    dims = cell.max(axis=0) + 1
    if float(np.prod(dims.astype(np.float64))) < 2.0**60:
        key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    else:  # a grid too large for one int64 key
        key = np.unique(cell, axis=0, return_inverse=True)[1].reshape(-1).astype(np.int64)
    first, group = _group_firsts(d2, key)
    if normals is not None:
        n = np.asarray(normals, dtype=np.float64)
        against = np.einsum("ij,ij->i", n, n[first[group]]) < 0
        first, _ = _group_firsts(d2, 2 * key + against)
    return np.sort(first)


def _group_firsts(d2: Array, key: NDArray[np.int64]) -> tuple[NDArray[np.int64],
                                                              NDArray[np.int64]]:
    """Per group of equal ``key`` the index with the smallest ``d2`` (the lowest of
    equals), and each point's group number."""
    if len(key) and key.max() < 2**41:  # one int64 sort key: the group, then d2 in 21 bits
        rank = np.minimum(d2 * (2**21 / 0.75), 2**21 - 1).astype(np.int64)
        order = np.argsort(key * 2**21 + rank, kind="stable")  # ties: the first point
    else:
        order = np.lexsort((d2, key))
    sorted_key = key[order]
    new = np.r_[True, sorted_key[1:] != sorted_key[:-1]]
    group = np.empty(len(order), dtype=np.int64)
    group[order] = np.cumsum(new) - 1
    return order[new], group


def estimate_normals(points: ArrayLike, *, k: int = 30) -> Array:
    """Unit normals by principal component analysis of each point's ``k`` nearest
    neighbours (the point included): the eigenvector of the smallest eigenvalue of the
    neighbourhood covariance. Signs are arbitrary; see :func:`orient_normals`.

    Parameters
    ----------
    points : (n, 3) float, metres, n >= 3

    Returns
    -------
    (n, 3) float
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise ObjectFormatError(f"need (n, 3) points with n >= 3 to estimate normals, got "
                                f"shape {p.shape}.", field="points",
                                fix="give more points.")
    k = min(int(k), len(p))
    _, idx = KDTree(p).query(p, k=k)
    nb = p[idx.astype(np.int64)]
    nb -= nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vecs = np.linalg.eigh(cov)
    return np.ascontiguousarray(vecs[:, :, 0])


def orient_normals(
    points: ArrayLike, normals: ArrayLike, *, viewpoint: ArrayLike | None = None, k: int = 10
) -> Array:
    """Flip normals to a consistent outward orientation.

    With ``viewpoint`` every normal is flipped to face it (``n . (viewpoint - p) >= 0``).
    Otherwise signs are propagated over a minimum spanning tree of the ``k``-nearest-
    neighbour graph (Hoppe et al. 1992). Edge weights are ``1 - |n_i . n_j|`` plus how far
    each normal is from perpendicular to the edge, so the tree follows smooth surfaces
    rather than jumping across thin walls. Each connected part is then flipped so that its
    flux ``sum_i a_i (p_i - c) . n_i`` is positive (``c`` the centroid, ``a_i`` the area
    per point from the distance to the ``k``-th neighbour): for a closed surface it is
    three times the volume, positive exactly when the normals point out.

    Parameters
    ----------
    points : (n, 3) float, metres
    normals : (n, 3) float, unit, any signs
    viewpoint : (3,) float, metres, optional
    k : int

    Returns
    -------
    (n, 3) float
        ``normals`` with some rows negated.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = np.array(normals, dtype=np.float64)
    if viewpoint is not None:
        away = np.einsum("ij,ij->i", n, np.asarray(viewpoint, dtype=np.float64) - p) < 0
        n[away] *= -1
        return n
    if len(p) < 2:
        return n
    k = min(int(k) + 1, len(p))
    dist, idx = KDTree(p).query(p, k=k)
    i = np.repeat(np.arange(len(p)), k - 1)
    j = idx[:, 1:].astype(np.int64).ravel()
    e = p[j] - p[i]
    e /= np.maximum(np.linalg.norm(e, axis=1), 1e-300)[:, None]
    dot = np.einsum("ij,ij->i", n[i], n[j])
    w = (1.0 - np.abs(dot) + 0.5 * (np.abs(np.einsum("ij,ij->i", n[i], e))
                                    + np.abs(np.einsum("ij,ij->i", n[j], e))) + 1e-6)
    graph = sp.csr_matrix((w, (i, j)), shape=(len(p), len(p)))
    tree = csgraph.minimum_spanning_tree(graph.maximum(graph.T)).tocoo()
    flip = np.einsum("ij,ij->i", n[tree.row], n[tree.col]) < 0
    labels, parity = _tree_parity(tree.row, tree.col, flip, len(p))
    n[parity] *= -1
    area = dist[:, -1] ** 2 / (k - 1)
    flux = np.bincount(labels, weights=area * np.einsum("ij,ij->i", p - p.mean(axis=0), n))
    n[flux[labels] < 0] *= -1
    return n


def _tree_parity(rows: NDArray, cols: NDArray, flip: NDArray[np.bool_],
                 n: int) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Component labels, and for every node whether an odd number of ``flip`` edges lie
    on its path from its component's root along a spanning tree of the graph
    ``(rows, cols)``.

    Dijkstra from the roots with edge weights ``1 + K * flip``, ``K = n + 1`` larger
    than any path's edge count, returns ``depth + K * flips`` along the shortest-path
    tree, so ``dist // K`` counts the flips on the tree path.
    """
    lo, hi = np.minimum(rows, cols).astype(np.int64), np.maximum(rows, cols).astype(np.int64)
    _, once = np.unique(lo * n + hi, return_index=True)  # duplicates would add up
    K = float(n + 1)
    weights = 1.0 + K * flip[once].astype(np.float64)
    graph = sp.csr_matrix((weights, (lo[once], hi[once])), shape=(n, n))
    ncomp, labels = csgraph.connected_components(graph, directed=False)
    roots = np.unique(labels, return_index=True)[1]
    dist = csgraph.dijkstra(graph, directed=False, indices=roots, min_only=True)
    return labels, (np.floor(dist / K + 0.5 / K).astype(np.int64) % 2).astype(bool)


def _disagreement(points: Array, normals: Array, k: int = 10) -> float:
    """Share of k-nearest-neighbour pairs whose normals point against each other."""
    k = min(k + 1, len(points))
    if k < 2:
        return 0.0
    _, idx = KDTree(np.ascontiguousarray(points)).query(np.ascontiguousarray(points), k=k)
    nb = normals[idx[:, 1:].astype(np.int64)]
    return float(np.mean(np.einsum("nkj,nj->nk", nb, normals) < 0))


def _flux(points: Array, normals: Array, weights: Array) -> float:
    return float(weights @ np.einsum("ij,ij->i", points - points.mean(axis=0), normals))


def _sample_mesh(mesh: trimesh.Trimesh, spacing: float, rng: np.random.Generator,
                 obj: ObjectData) -> tuple[Array, Array]:
    """Area-uniform surface samples and the outward normals of their faces."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)  # wound outward by object_from_mesh
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    double_area = np.linalg.norm(cross, axis=1)
    cum = np.cumsum(double_area)
    total = 0.5 * float(cum[-1])
    count = math.ceil(_OVERSAMPLE * total / spacing**2)
    if not total > 0 or count > _MAX_SAMPLES:
        raise ObjectFormatError(
            f"the mesh surface is {total:.3g} m^2, which at spacing {spacing:g} m needs "
            f"{count} samples.", path=obj.path, field="spacing",
            fix="check the units (see check_scale) or use a larger spacing.")
    face = np.minimum(np.searchsorted(cum, rng.random(count) * cum[-1], side="right"),
                      len(f) - 1)
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    a, b, c = v[f[face, 0]], v[f[face, 1]], v[f[face, 2]]
    points = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
    unit = cross / np.maximum(double_area, 1e-300)[:, None]
    return points, unit[face]


def _outward_faces(v: Array, f: NDArray[np.int64]) -> NDArray[np.int64]:
    """Faces rewound so each connected patch is consistent and has positive flux.

    Two faces sharing an edge (used by exactly those two) agree when they traverse it
    in opposite directions; :func:`_tree_parity` gives the faces to reverse relative to
    each patch's root, then patches with negative flux about the centroid are reversed.
    """
    nv = len(v)
    proper = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])
    half = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    owner = np.repeat(np.arange(len(f)), 3)
    half, owner = half[np.repeat(proper, 3)], owner[np.repeat(proper, 3)]
    key = np.minimum(half[:, 0], half[:, 1]) * nv + np.maximum(half[:, 0], half[:, 1])
    order = np.argsort(key, kind="stable")
    ks = key[order]
    start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
    size = np.diff(np.r_[start, len(ks)])
    pair = start[size == 2]  # manifold interior edges
    h0, h1 = order[pair], order[pair + 1]
    same_dir = half[h0, 0] == half[h1, 0]
    labels, parity = _tree_parity(owner[h0], owner[h1], same_dir, len(f))
    f = f.copy()
    f[parity] = f[parity][:, ::-1]
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    area = np.linalg.norm(cross, axis=1)
    middle = v[f].mean(axis=1)
    centroid = area @ middle / max(float(area.sum()), 1e-300)
    flux = np.bincount(labels, weights=np.einsum("ij,ij->i", middle - centroid, cross))
    inward = flux[labels] < 0
    f[inward] = f[inward][:, ::-1]
    if parity.any() or inward.any():
        logger.debug("rewound %d of %d faces (%d patches)", int((parity ^ inward).sum()),
                     len(f), int(labels.max()) + 1)
    return f


# ------------------------------------------------------------------------------ checks


def check_scale(obj: ObjectData, *, jaw_min: float, jaw_max: float,
                warn: bool = True) -> str | None:
    """Warn when the object's size does not fit a jaw opening ``jaw_min``-``jaw_max``.

    The size is the box of ``obj.points`` along their principal axes: O(n) and within
    about 30 % of the minimum-volume box on the benchmark objects (which takes up to
    0.2 s), ample for a test with a factor-10 margin. The object is
    implausible when even its thinnest side is over ten times ``jaw_max`` or its longest
    side is below ``jaw_min``. The warning suggests the units (m, cm, mm) under which the
    file's thinnest side falls in (or nearest to) the jaw range.

    Returns
    -------
    str or None
        The warning (also logged at WARNING unless ``warn`` is false, so callers need not
        log it again), or ``None`` when the size is plausible.

    Raises
    ------
    InputError
        The jaw range is not ``0 <= jaw_min <= jaw_max``, ``jaw_max > 0``.
    """
    if not (0 <= jaw_min <= jaw_max < math.inf and jaw_max > 0):
        raise InputError(f"jaw range {jaw_min!r}-{jaw_max!r} m is not 0 <= min <= max, "
                         "max > 0.", field="jaw", fix="pass the jaw's opening range in metres.")
    p = obj.points - obj.points.mean(axis=0)
    extent = np.ptp(p @ np.linalg.eigh(p.T @ p)[1], axis=0)
    thin, across = float(extent.min()), float(extent.max())
    if thin <= 10 * jaw_max and across >= jaw_min:
        return None
    raw_thin = thin / obj.scale
    lo = max(jaw_min, jaw_max / 10)  # a jaw that closes fully still grips >= max/10

    def miss(factor: float) -> float:  # log-distance of the thinnest side from the range
        t = raw_thin * factor
        return max(math.log(lo / t), math.log(t / jaw_max), 0.0) if t > 0 else math.inf

    unit = min(UNITS, key=lambda u: miss(UNITS[u]))
    text = (f"object is {across:.3g} m across ({thin:.3g} m at its thinnest) but the jaw "
            f"opens {jaw_min:g}-{jaw_max:g} m")
    if math.isclose(UNITS[unit], obj.scale) or miss(UNITS[unit]) > math.log(10):
        text += ": check the object's units and the gripper"
    else:
        text += (f": its units are probably {unit}; pass --units {unit} or --scale "
                 f"{UNITS[unit]:g}")
    if warn:
        logger.warning("%s: %s", obj.path, text)
    return text
