"""Clouds as depth cameras give them: loading views and preparing them for planning.

A :class:`View` is one camera's cloud in the world frame with the camera's position (the
viewpoint). :func:`load_view` reads PCD or PLY files, organised (``WIDTH`` x ``HEIGHT``,
NaN for pixels without depth) or not, in the world frame (with a viewpoint, from the
argument or the PCD ``VIEWPOINT`` header) or in the camera frame (with the camera's pose);
:func:`view_from_depth` wraps a rendered :class:`~isfgrasp.camera.DepthImage`.

:func:`preprocess_views` fuses several views into one :class:`CloudPrep`:

1. crop to a box (optional) and thin with :func:`isfgrasp.objects.voxel_downsample`;
   keep only the points a ``select`` hook chooses (optional);
2. statistical outlier removal: a point whose mean distance to its ``outlier_k`` nearest
   neighbours exceeds the mean of that figure over the cloud by ``outlier_std`` standard
   deviations (PCL's filter of the same name) and that has fewer than ``outlier_k / 4``
   neighbours within three voxels is dropped (the second condition keeps the edges and
   thin walls of parts, which a cloud dominated by the table would otherwise flag);
3. the PCA plane of each point's ``k_normals`` nearest inlier neighbours (neighbours beyond
   twice the distance of the ``k/4``-th are left out, so a neighbourhood at a depth jump
   keeps to its own side) gives a frame in which a quadric is fitted to them (second-order
   moving least squares); with ``smooth`` the point is moved onto the quadric, which
   removes most depth noise on smooth surfaces. The normal is the quadric's at the point
   (``normal_fit="quadric"``) or the PCA plane's (``"plane"``): near a silhouette or a rim
   a point's neighbours lie to one side of it and their plane tilts toward them (on the
   shared parts seen from one camera, points seen at more than 60 degrees from their
   surface normal: median error 13.0 degrees with the plane, 7.6 with the quadric);
4. each normal is flipped to face the viewpoint of the view the point came from (a camera
   sees only surfaces that face it), which is exact where the normal is right and needs no
   propagation over the cloud.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from . import _pointcloud_io as pio
from ._cloud_kernels import grid_knn, local_surfaces, mean_capped
from .camera import PLY_COMMENT, DepthImage, check_pose, depth_to_points
from .errors import InputError, ObjectFormatError
from .objects import UNITS, Units, _resolve_scale, voxel_downsample
from .validate import CAMERA_RANGE_M

__all__ = ["View", "CloudPrep", "load_view", "view_from_depth", "preprocess_views"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
Frame = Literal["world", "camera"]
VIEW_SUFFIXES = (".pcd", ".ply", ".xyz", ".txt", ".npy")
_CUT_FACTOR = 2.0
_RADIUS = 3.0  # neighbour search radius, in voxel spacings


@dataclass(frozen=True, eq=False)
class View:
    """One camera's cloud.

    Attributes
    ----------
    points : (n, 3) float, metres, world frame; finite rows only
    viewpoint : (3,) float, the camera centre in the world
    normals : (n, 3) float or None, as given in the file
    path : Path or None
    camera2world : (4, 4) float or None, the camera's pose when known
    image_shape : (h, w) or None, for an organised cloud
    pixel : (n,) int64 or None, flat pixel index (row-major) of each point
    """

    points: Array
    viewpoint: Array
    normals: Array | None = None
    path: Path | None = None
    camera2world: Array | None = None
    image_shape: tuple[int, int] | None = None
    pixel: NDArray[np.int64] | None = None

    def __repr__(self) -> str:
        shape = "" if self.image_shape is None else f", organised {self.image_shape}"
        return (f"View({str(self.path)!r}, {len(self.points)} points{shape}, viewpoint "
                f"{np.round(self.viewpoint, 4).tolist()})")


@dataclass(frozen=True, eq=False)
class CloudPrep:
    """Fused, cleaned views.

    Attributes
    ----------
    points : (m, 3) float, world frame (smoothed when asked)
    normals : (m, 3) float, unit, each facing the viewpoint of the view that saw the point
    view_index : (m,) int64, index into the list of views
    spacing : float, metres, the voxel edge used
    """

    points: Array
    normals: Array
    view_index: NDArray[np.int64]
    spacing: float

    def __repr__(self) -> str:
        return f"CloudPrep({len(self.points)} points, spacing={self.spacing:g} m)"


def _as_viewpoint(viewpoint: ArrayLike, path: Path | None) -> Array:
    try:
        v = np.asarray(viewpoint, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ObjectFormatError(f"viewpoint {viewpoint!r} is not 3 finite numbers.", path=path,
                                field="viewpoint",
                                fix="give the camera position in world coordinates (metres), "
                                    "e.g. --viewpoint 0.3 0 0.4.")
    return v


def load_view(
    path: str | Path,
    *,
    viewpoint: ArrayLike | None = None,
    camera_pose: ArrayLike | None = None,
    frame: Frame = "world",
    scale: float | None = None,
    units: Units | None = None,
) -> View:
    """Read one camera's cloud.

    Parameters
    ----------
    path : str or Path
        ``.pcd`` (ascii or binary, organised or not), ``.ply`` without faces (organised
        when it carries the ``comment isfgrasp width W height H`` line that
        :func:`isfgrasp.camera.write_view` writes), or ``.xyz``/``.txt``/``.npy``.
        Points with a NaN or infinite coordinate (pixels without depth) are dropped.
    viewpoint : (3,) float, metres, world frame, optional
        The camera centre. Default: the file's viewpoint (PCD ``VIEWPOINT`` or the PLY
        comment, in file units) for ``frame="world"``, the pose's translation for
        ``frame="camera"``.
    camera_pose : (4, 4) float, optional
        camera2world (metres); required for ``frame="camera"``.
    frame : {"world", "camera"}
        The frame of the file's points.
    scale, units
        File units to metres, as in :func:`isfgrasp.objects.load_object` (applies to the
        points and to the file's viewpoint, not to ``viewpoint``/``camera_pose``).

    Raises
    ------
    ObjectFormatError
        Missing, empty or unreadable file; no finite point; a viewpoint that is not 3
        finite numbers; a camera pose that is not rigid; no viewpoint at all.
    """
    path = Path(path)
    factor = _resolve_scale(scale, units, path)
    if frame not in ("world", "camera"):
        raise ObjectFormatError(f"frame {frame!r} is not 'world' or 'camera'.", path=path,
                                field="frame", fix="use frame='world' or frame='camera'.")
    if not path.is_file():
        what = "is a directory" if path.is_dir() else "does not exist"
        raise ObjectFormatError(f"the file {what}.", path=path,
                                fix="check the path to the point cloud.")
    if path.stat().st_size == 0:
        raise ObjectFormatError("the file is empty (0 bytes).", path=path,
                                fix="write the cloud again; the capture may have failed.")
    given_vp = None if viewpoint is None else _as_viewpoint(viewpoint, path)
    pose = None if camera_pose is None else check_pose(camera_pose, "camera_pose", path)
    cloud = _read_cloud(path)
    pts = cloud.points * factor
    finite = np.isfinite(pts).all(axis=1)
    if len(pts) == 0:
        raise ObjectFormatError("the cloud has no points.", path=path, field="points",
                                fix="capture the view again; the camera saw nothing.")
    if not finite.any():
        raise ObjectFormatError(
            f"all {len(pts)} points are NaN or infinite (the camera saw nothing in range).",
            path=path, field="points",
            fix="check the camera's depth range and that it looks at the part.")
    keep = np.flatnonzero(finite)
    normals = None
    if cloud.normals is not None:
        nrm = cloud.normals[keep]
        length = np.linalg.norm(nrm, axis=1)
        if np.all(np.isfinite(length) & (length > 1e-12)):
            normals = nrm / length[:, None]
        else:
            logger.warning("%s: some normals are NaN or zero; ignoring the file's normals",
                           path)
    file_pose = None
    if cloud.viewpoint is not None:
        file_pose = cloud.viewpoint.copy()
        file_pose[:3, 3] *= factor
    points = pts[keep]
    if frame == "camera":
        if pose is None:
            raise ObjectFormatError("frame='camera' needs the camera's pose.", path=path,
                                    field="camera_pose",
                                    fix="pass camera_pose (4x4 camera2world), or give the "
                                        "points in the world frame with a viewpoint.")
        if file_pose is not None and not np.allclose(file_pose, np.eye(4), atol=1e-9):
            # PCD VIEWPOINT is the sensor's pose in the points' frame: compose
            pose = pose @ np.linalg.inv(file_pose)
            logger.info("%s: camera-frame points with a VIEWPOINT; composing it with "
                        "camera_pose", path)
        R, t = pose[:3, :3], pose[:3, 3]
        points = points @ R.T + t
        if normals is not None:
            normals = normals @ R.T
        vp = t.copy() if file_pose is None else (pose @ file_pose)[:3, 3]
        if given_vp is not None:
            if np.linalg.norm(given_vp - vp) > 1e-3:
                raise ObjectFormatError(
                    f"viewpoint {given_vp.tolist()} is not the camera pose's position "
                    f"{vp.tolist()}.", path=path, field="viewpoint",
                    fix="give only camera_pose for a camera-frame cloud.")
        camera2world = pose if file_pose is None else pose @ file_pose
    else:
        if pose is not None:
            camera2world = pose
            vp = pose[:3, 3].copy() if given_vp is None else given_vp
        elif given_vp is not None:
            vp, camera2world = given_vp, None
            if file_pose is not None and not np.allclose(file_pose, np.eye(4)) and \
                    np.linalg.norm(file_pose[:3, 3] - given_vp) > 1e-3:
                logger.warning("%s: the viewpoint given, %s, is %.3g m from the file's "
                               "VIEWPOINT %s; planning with the one given (leave it out to "
                               "use the file's)", path, np.round(given_vp, 4).tolist(),
                               float(np.linalg.norm(file_pose[:3, 3] - given_vp)),
                               np.round(file_pose[:3, 3], 4).tolist())
        elif file_pose is not None:
            vp, camera2world = file_pose[:3, 3].copy(), file_pose
            if np.allclose(file_pose, np.eye(4)):
                logger.warning("%s: no viewpoint given; using the file's VIEWPOINT, the "
                               "origin (the default many writers put there)", path)
        else:
            raise ObjectFormatError(
                "no viewpoint: the file records none and none was given.", path=path,
                field="viewpoint",
                fix="pass the camera position (viewpoint=(x, y, z) / --viewpoint X Y Z), or "
                    "camera_pose with frame='camera' for a cloud in the camera frame.")
    _check_range(points, np.asarray(vp, dtype=float), factor, path,
                 scaled_viewpoint=frame == "camera" or (given_vp is None and pose is None))
    return View(points=np.ascontiguousarray(points), viewpoint=np.asarray(vp, dtype=float),
                normals=normals, path=path, camera2world=camera2world,
                image_shape=cloud.shape, pixel=keep if cloud.shape is not None else None)


def _check_range(points: Array, viewpoint: Array, factor: float, path: Path,
                 scaled_viewpoint: bool) -> None:
    """A view whose points lie a median distance from its camera outside
    :data:`~isfgrasp.validate.CAMERA_RANGE_M` is in other units than assumed (a cloud in
    millimetres read as metres lies hundreds of metres away), or its viewpoint is wrong:
    :class:`ObjectFormatError` naming the units that would place it in range.
    ``scaled_viewpoint``: the viewpoint came from the file (or the points are in the
    camera's frame), so it scales with the points."""
    lo, hi = CAMERA_RANGE_M

    def median_range(unit_factor: float) -> float:
        if scaled_viewpoint:
            return rng * unit_factor / factor
        d = points * (unit_factor / factor) - viewpoint
        return float(np.median(np.linalg.norm(d, axis=1)))

    rng = float(np.median(np.linalg.norm(points - viewpoint, axis=1)))
    if lo <= rng <= hi:
        return
    ranges = {u: median_range(f) for u, f in UNITS.items() if not math.isclose(f, factor)}
    middle = math.sqrt(lo * hi)  # 0.45 m: the units that bring the range nearest it
    fits = sorted((u for u, r in ranges.items() if lo <= r <= hi),
                  key=lambda u: abs(math.log(ranges[u] / middle)))
    also = f" (or {' or '.join(fits[1:])})" if len(fits) > 1 else ""
    hint = (f"the file is probably in {fits[0]}{also}: pass --units {fits[0]} (units="
            f"{fits[0]!r}); " if fits else "check the file's units, and ")
    raise ObjectFormatError(
        f"its points lie a median {rng:.3g} m from the camera at "
        f"{np.round(viewpoint, 4).tolist()} (read with scale {factor:g}); a depth camera "
        f"over a table sees them {lo:g}-{hi:g} m away.", path=path, field="units",
        fix=f"{hint}check that the viewpoint is the camera's position in the points' "
            "frame, in metres.")


def _read_cloud(path: Path) -> pio.CloudFile:
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        return pio.read_pcd_file(path)
    if suffix in (".xyz", ".txt"):
        return pio.CloudFile(*pio.read_xyz(path), None, None)
    if suffix == ".npy":
        return pio.CloudFile(*pio.read_npy(path), None, None)
    if suffix != ".ply":
        raise ObjectFormatError(f"unknown cloud type {suffix or '(no extension)'!r}.",
                                path=path, fix=f"use one of {' '.join(VIEW_SUFFIXES)}.")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises anything from KeyError to struct.error
        raise ObjectFormatError(f"trimesh cannot read it ({type(exc).__name__}: {exc}).",
                                path=path, fix="check that it is a valid PLY file.") from exc
    faces = getattr(loaded, "faces", None)
    if faces is not None and len(faces):
        raise ObjectFormatError("the PLY has faces: it is a mesh, not a camera's cloud.",
                                path=path, field="face",
                                fix="load meshes with load_object; a view is a point cloud.")
    raw = getattr(loaded, "metadata", {}).get("_ply_raw")
    if raw is None:
        raise ObjectFormatError("trimesh gave no raw PLY data for this point cloud.",
                                path=path, fix="save the cloud as .pcd.")
    points, normals = pio.cloud_from_ply_raw(raw, path)
    shape, viewpoint = None, None
    for words in pio.ply_header_comments(path):
        if words[:1] != [PLY_COMMENT]:
            continue
        if words[1:2] == ["width"] and len(words) == 5 and words[3] == "height":
            try:
                w, h = int(words[2]), int(words[4])
            except ValueError as exc:
                raise ObjectFormatError(f"comment {' '.join(words)!r} has no integer sizes.",
                                        path=path, field="comment",
                                        fix="write 'comment isfgrasp width W height H'."
                                        ) from exc
            if w * h != len(points):
                raise ObjectFormatError(f"width x height = {w} x {h} but the file has "
                                        f"{len(points)} vertices.", path=path, field="comment",
                                        fix="an organised cloud has width * height vertices.")
            shape = (h, w) if h > 1 else None
        elif words[1:2] == ["viewpoint"]:
            viewpoint = pio.parse_viewpoint(words[2:], path, "comment viewpoint")
    return pio.CloudFile(points, normals, shape, viewpoint)


def view_from_depth(image: DepthImage) -> View:
    """The world-frame :class:`View` of a rendered depth image (organised)."""
    cam = image.camera
    pts = depth_to_points(image.depth, cam, "world").reshape(-1, 3)
    keep = np.flatnonzero(np.isfinite(pts).all(axis=1))
    if len(keep) == 0:
        raise ObjectFormatError("the depth image has no valid pixel (the camera saw "
                                "nothing).", field="depth",
                                fix="point the camera at the meshes (look_at / orbit_camera).")
    return View(points=pts[keep], viewpoint=cam.position, normals=None, path=None,
                camera2world=cam.camera2world.copy(), image_shape=(cam.height, cam.width),
                pixel=keep.astype(np.int64))


def preprocess_views(
    views: View | Sequence[View],
    *,
    spacing: float = 0.0015,
    crop: tuple[ArrayLike, ArrayLike] | None = None,
    outlier_k: int = 16,
    outlier_std: float = 2.0,
    smooth: bool = True,
    k_normals: int = 20,
    select: Callable[[Array], NDArray[np.bool_]] | None = None,
    normal_fit: Literal["plane", "quadric"] = "quadric",
) -> CloudPrep:
    """Fuse, thin, clean, smooth and orient views (see the module docstring).

    Parameters
    ----------
    views : View or sequence of View
    spacing : float, metres
        Voxel edge of the thinning.
    crop : (lo (3,), hi (3,)), optional
        Keep only points inside this world box.
    outlier_k : int
        Neighbours of the statistical outlier test; 0 turns it off.
    outlier_std : float
        Threshold in standard deviations of the mean neighbour distance.
    smooth : bool
        Move points onto their local quadric.
    k_normals : int
        Neighbours of the PCA planes and quadrics.
    normal_fit : "quadric" or "plane"
        Whose normal each point gets (see the module docstring).
    select : callable, optional
        Given the thinned points ``(n, 3)``, a mask of those to keep; the rest are dropped
        before the outlier test and the smoothing (the robot cell drops the support
        plane's points here: they are most of a view and none of the part).

    Raises
    ------
    InputError
        No views, bad parameters, or fewer than 3 points left after cropping.
    """
    vlist = [views] if isinstance(views, View) else list(views)
    if not vlist or not all(isinstance(v, View) for v in vlist):
        raise InputError("preprocess_views needs a View or a non-empty list of Views.",
                         field="views", fix="load views with load_view or view_from_depth.")
    if not (math.isfinite(spacing) and spacing > 0):
        raise InputError(f"spacing {spacing!r} is not positive.", field="spacing",
                         fix="give the voxel edge in metres, e.g. 0.0015.")
    if int(outlier_k) < 0 or int(k_normals) < 3 or not outlier_std > 0:
        raise InputError(f"outlier_k={outlier_k}, k_normals={k_normals}, "
                         f"outlier_std={outlier_std} are not valid.", field="outlier_k",
                         fix="use outlier_k >= 0 (0: off), k_normals >= 3, outlier_std > 0.")
    if normal_fit not in ("quadric", "plane"):
        raise InputError(f"normal_fit {normal_fit!r} is neither 'quadric' nor 'plane'.",
                         field="normal_fit", fix="use normal_fit='quadric' (default) or 'plane'.")
    points = np.concatenate([v.points for v in vlist])
    view_index = np.repeat(np.arange(len(vlist), dtype=np.int64),
                           [len(v.points) for v in vlist])
    all_normals = all(v.normals is not None for v in vlist)
    given = (np.concatenate([v.normals for v in vlist if v.normals is not None])
             if all_normals else None)
    if crop is not None:
        lo, hi = (np.asarray(c, dtype=np.float64).reshape(-1) for c in crop)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise InputError(f"crop {crop!r} is not (lo, hi) with lo < hi.", field="crop",
                             fix="pass two 3-vectors, the box's low and high corners.")
        inside = np.flatnonzero(np.all((points >= lo) & (points <= hi), axis=1))
        points, view_index = points[inside], view_index[inside]
        given = None if given is None else given[inside]
    keep = voxel_downsample(points, spacing)
    points, view_index = points[keep], view_index[keep]
    given = None if given is None else given[keep]
    if len(points) < 3:
        where = vlist[0].path if len(vlist) == 1 else None
        raise ObjectFormatError(f"only {len(points)} points are left after cropping.",
                                path=where, field="crop",
                                fix="widen the crop box or check the views' frame.")
    if select is not None:
        chosen = np.flatnonzero(np.asarray(select(points), dtype=np.bool_))
        points, view_index = points[chosen], view_index[chosen]
        given = None if given is None else given[chosen]
        if len(points) < 3:
            return CloudPrep(points=np.zeros((0, 3)), normals=np.zeros((0, 3)),
                             view_index=np.zeros(0, dtype=np.int64), spacing=float(spacing))
    k = max(int(outlier_k), int(k_normals)) + 1
    radius = _RADIUS * spacing
    idx, dist = neighbours(points, radius, k)
    ok = np.ones(len(points), dtype=bool)
    if outlier_k > 0:
        # statistical test on the mean distance to the outlier_k nearest, relative to the
        # points of the same surface kind: a point is an outlier when its mean distance
        # exceeds the cloud's by outlier_std deviations AND it has fewer than a quarter of
        # outlier_k neighbours within the radius (edges and thin parts of a surface have
        # fewer neighbours than the table, but not that few)
        ko = int(outlier_k)
        mean_d, count = mean_capped(dist, ko, 4 * radius, radius)
        ok = (mean_d <= mean_d.mean() + outlier_std * mean_d.std()) | (count >= max(3, ko // 4))
    kn = min(int(k_normals) + 1, k)
    # the quadric is fitted when either the smoothing or its normals are asked for
    normals, height, count, qnormals = local_surfaces(points, idx[:, :kn], dist[:, :kn], ok,
                                                      _CUT_FACTOR,
                                                      bool(smooth) or normal_fit == "quadric")
    sel = np.flatnonzero(ok & (count >= 3))  # no plane through fewer than 3 points
    points, view_index = points[sel], view_index[sel]
    if smooth:  # the height is measured along the PCA plane's normal, so move along it
        points = points + height[sel, None] * normals[sel]
    normals = (qnormals if normal_fit == "quadric" else normals)[sel]
    if given is not None:
        normals = given[sel]
    viewpoints = np.stack([v.viewpoint for v in vlist])
    away = np.einsum("ij,ij->i", normals, viewpoints[view_index] - points) < 0
    normals[away] *= -1.0
    return CloudPrep(points=np.ascontiguousarray(points), normals=np.ascontiguousarray(normals),
                     view_index=view_index, spacing=float(spacing))


def neighbours(points: Array, radius: float, k: int) -> tuple[NDArray[np.int32], Array]:
    """The ``k`` nearest neighbours of every point (the point itself first) within
    ``radius``, or within 2 or 4 times ``radius`` for points that find fewer than ``k // 2``
    there (a cloud sparser than the voxels): ``idx`` (m, k), ``-1`` where fewer lie within
    the last radius tried, and ``dist`` (m, k), ``inf`` there. A grid of cells of edge
    ``radius``; each point scans the 27 cells around its own."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    idx = np.empty((len(p), k), dtype=np.int32)  # every row is written by the first pass
    dist = np.empty((len(p), k))
    need = np.ones(len(p), dtype=bool)
    for factor in (1.0, 2.0, 4.0):
        r = radius * factor
        cell = np.floor((p - p.min(axis=0)) / r).astype(np.int64)
        dims = cell.max(axis=0) + 1
        if float(np.prod(dims.astype(np.float64))) >= 2.0**62:
            raise InputError(f"the cloud spans {np.ptp(p, axis=0).tolist()} m, too large "
                             f"for a neighbour grid of {r:g} m.", field="points",
                             fix="crop the cloud to the workspace (crop=(lo, hi)).")
        key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        first = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
        starts = np.r_[first, len(p)].astype(np.int64)
        grid_knn(p, order.astype(np.int64), sorted_key[first], starts, cell[order[first]],
                 dims.astype(np.int64), float(r), int(k), need, idx, dist)
        need = idx[:, k // 2] < 0
        if not need.any():
            break
    return idx, dist
