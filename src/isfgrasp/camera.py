"""A synthetic depth camera: see meshes as a depth camera would.

A :class:`Camera` is a pinhole (OpenCV frame: x right, y down, z forward along the optical
axis) with intrinsics ``fx fy cx cy`` in pixels and a pose ``camera2world``. Pixel ``(u, v)``
(column, row) has its centre at ``u, v``; its ray in the camera frame is
``((u - cx) / fx, (v - cy) / fy, 1)``. :func:`render_depth` casts one ray per pixel with
trimesh's embree intersector (embreex) for the first triangle hit, then computes the hit in
float64 on that triangle's plane, so a plane's depth is exact to float error. Depth is
metres along the optical axis (``z``), NaN where a ray hits nothing; optional Gaussian noise
is added to the depth (the point moves along its ray), seeded.

:func:`write_view` writes the image as an organised point cloud: PCD (``WIDTH`` x
``HEIGHT``, NaN points kept, ``VIEWPOINT`` = the camera's pose in the frame of the points,
as PCL defines it) or binary PLY (the same row-major points, with ``comment`` lines giving
width, height and viewpoint). :func:`isfgrasp.views.load_view` reads both back.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ObjectFormatError
from .frames import is_rotation, quaternion_xyzw_from_matrix

__all__ = [
    "Camera",
    "DepthImage",
    "look_at",
    "orbit_camera",
    "render_depth",
    "depth_to_points",
    "write_view",
    "PLY_COMMENT",
    "check_pose",
]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
Frame = Literal["world", "camera"]
PLY_COMMENT = "isfgrasp"
"""First word of the PLY ``comment`` lines written by :func:`write_view`:
``comment isfgrasp width W height H`` and ``comment isfgrasp viewpoint tx ty tz qw qx qy qz``
(the PCD ``VIEWPOINT`` convention)."""


def check_pose(T: ArrayLike, what: str, path: Path | None = None) -> Array:
    """A rigid ``(4, 4)`` pose as float64, or :class:`ObjectFormatError`.

    The rotation may be off orthonormal by up to 1e-4 (a pose written with a few digits);
    it is replaced by the nearest rotation (SVD)."""
    try:
        M = np.array(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ObjectFormatError(f"{what} is not numeric ({exc}).", path=path, field=what,
                                fix="pass a 4x4 rigid transform (rotation + translation)."
                                ) from exc
    ok = (M.shape == (4, 4) and bool(np.isfinite(M).all())
          and np.allclose(M[3], [0, 0, 0, 1], atol=1e-9) and is_rotation(M[:3, :3], tol=1e-4))
    if not ok:
        shown = np.array2string(M, precision=4, separator=",").replace("\n", "")
        raise ObjectFormatError(
            f"{what} {shown} is not a rigid 4x4 pose (orthonormal rotation, det +1, last "
            "row 0 0 0 1, finite).", path=path, field=what,
            fix="pass the camera2world transform as a 4x4 matrix on column vectors.")
    U, _, Vt = np.linalg.svd(M[:3, :3])
    M[:3, :3] = U @ Vt
    M[3] = (0.0, 0.0, 0.0, 1.0)
    return M


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera.

    Attributes
    ----------
    width, height : int, pixels
    fx, fy, cx, cy : float, pixels
        Focal lengths and principal point (pixel centres at integer coordinates).
    camera2world : (4, 4) float
        Pose of the camera frame (OpenCV: x right, y down, z forward) in the world.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    camera2world: Array

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not (isinstance(value, int | np.integer) and value > 0):
                raise InputError(f"camera {name} {value!r} is not a positive integer.",
                                 field=name, fix="give the image size in pixels.")
        for name in ("fx", "fy", "cx", "cy"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or (name in ("fx", "fy") and value <= 0):
                raise InputError(f"camera {name} {value!r} is not valid.", field=name,
                                 fix="focal lengths must be positive, all intrinsics finite.")
        object.__setattr__(self, "camera2world", check_pose(self.camera2world, "camera2world"))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_deg: float,
                 camera2world: ArrayLike) -> Camera:
        """A camera with square pixels, vertical field of view ``fov_y_deg`` and the
        principal point at the image centre."""
        if not 0 < float(fov_y_deg) < 180:
            raise InputError(f"fov_y_deg {fov_y_deg!r} is not in (0, 180).", field="fov_y_deg",
                             fix="give the vertical field of view in degrees, e.g. 60.")
        f = 0.5 * height / math.tan(math.radians(float(fov_y_deg)) / 2)
        return cls(int(width), int(height), f, f, (width - 1) / 2, (height - 1) / 2,
                   np.asarray(camera2world, dtype=np.float64))

    @property
    def position(self) -> Array:
        """The camera centre (viewpoint) in the world."""
        return np.array(self.camera2world[:3, 3])

    def rays(self) -> Array:
        """``(h, w, 3)`` ray directions in the camera frame, ``z = 1``."""
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        out = np.ones((self.height, self.width, 3))
        out[:, :, 0] = u[None, :]
        out[:, :, 1] = v[:, None]
        return out


@dataclass(frozen=True, eq=False)
class DepthImage:
    """A rendered depth image.

    Attributes
    ----------
    depth : (h, w) float, metres along the optical axis; NaN where nothing was hit
    label : (h, w) int64, index of the mesh hit, -1 where nothing was hit
    camera : Camera
    """

    depth: Array
    label: NDArray[np.int64]
    camera: Camera


def _unit(v: ArrayLike, what: str) -> Array:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else math.nan
    if not (math.isfinite(n) and n > 1e-12):
        raise InputError(f"{what} {v!r} is not a non-zero finite 3-vector.", field=what,
                         fix=f"pass {what} as three finite numbers.")
    return a / n


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> Array:
    """``camera2world`` of a camera at ``eye`` looking at ``target`` (OpenCV frame), with
    the image's "up" (``-y``) as close to ``up`` as possible.

    When the viewing direction is parallel to ``up`` the image's up is taken along the
    world axis least aligned with the view, with a warning.
    """
    e = np.asarray(eye, dtype=np.float64)
    z = _unit(np.asarray(target, dtype=np.float64) - e, "target - eye")
    u = _unit(up, "up")
    x = np.cross(z, u)
    if np.linalg.norm(x) < 1e-9:
        alt = np.eye(3)[int(np.argmin(np.abs(z)))]
        logger.warning("look_at: viewing direction %s is parallel to up %s; using up %s",
                       z.round(6).tolist(), u.round(6).tolist(), alt.tolist())
        x = np.cross(z, alt)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, e
    return T


def orbit_camera(target: ArrayLike, distance: float, elevation_deg: float,
                 azimuth_deg: float, width: int = 640, height: int = 480,
                 fov_y_deg: float = 60.0, up: ArrayLike = (0.0, 0.0, 1.0)) -> Camera:
    """A camera ``distance`` from ``target``, looking at it from ``elevation_deg`` above
    the plane normal to ``up`` and ``azimuth_deg`` about ``up`` (azimuth 0 along the world
    axis most perpendicular to ``up``, projected; for ``up = z`` that is ``+x``, azimuth
    90 is ``+y``)."""
    if not (math.isfinite(distance) and distance > 0):
        raise InputError(f"distance {distance!r} is not positive.", field="distance",
                         fix="give the camera's distance from the target in metres.")
    t = np.asarray(target, dtype=np.float64)
    u = _unit(up, "up")
    ref = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = ref - (ref @ u) * u
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
    direction = math.cos(el) * (math.cos(az) * e1 + math.sin(az) * e2) + math.sin(el) * u
    return Camera.from_fov(width, height, fov_y_deg, look_at(t + distance * direction, t, u))


def render_depth(meshes: trimesh.Trimesh | list[trimesh.Trimesh], camera: Camera, *,
                 noise_std: float = 0.0, seed: int = 0) -> DepthImage:
    """Ray-cast a depth image of ``meshes`` (world frame) seen by ``camera``.

    Parameters
    ----------
    meshes : Trimesh or list of Trimesh
    camera : Camera
    noise_std : float, metres
        Standard deviation of Gaussian noise added to every valid depth.
    seed : int
        Seed of ``numpy.random.default_rng`` for the noise.

    Returns
    -------
    DepthImage
    """
    mesh_list = [meshes] if isinstance(meshes, trimesh.Trimesh) else list(meshes)
    if not mesh_list or not all(isinstance(m, trimesh.Trimesh) for m in mesh_list):
        raise InputError("render_depth needs a Trimesh or a non-empty list of them.",
                         field="meshes", fix="pass trimesh.Trimesh objects.")
    if not (math.isfinite(noise_std) and noise_std >= 0):
        raise InputError(f"noise_std {noise_std!r} is not >= 0.", field="noise_std",
                         fix="give the depth noise in metres, e.g. 0.0005.")
    h, w = camera.height, camera.width
    depth = np.full(h * w, np.nan)
    label = np.full(h * w, -1, dtype=np.int64)
    counts = [len(m.faces) for m in mesh_list]
    if sum(counts) == 0:
        return DepthImage(depth.reshape(h, w), label.reshape(h, w), camera)
    vertices = np.concatenate([np.asarray(m.vertices, dtype=np.float64) for m in mesh_list])
    offsets = np.cumsum([0, *[len(m.vertices) for m in mesh_list]])
    faces = np.concatenate([np.asarray(m.faces, dtype=np.int64) + o
                            for m, o in zip(mesh_list, offsets[:-1], strict=True)])
    owner = np.repeat(np.arange(len(mesh_list)), counts)
    scene = trimesh.Trimesh(vertices, faces, process=False, validate=False)
    from trimesh.ray.ray_pyembree import RayMeshIntersector  # needs embreex

    origin = camera.position
    d_world = _rotate(camera.camera2world[:3, :3], camera.rays().reshape(-1, 3))
    tri = RayMeshIntersector(scene).intersects_first(
        np.broadcast_to(origin.astype(np.float32), d_world.shape), d_world.astype(np.float32))
    hit = np.flatnonzero(tri >= 0)
    t = tri[hit]
    # exact hit on the triangle's plane, float64 (embree works in float32)
    v0 = vertices[faces[t, 0]]
    n = np.cross(vertices[faces[t, 1]] - v0, vertices[faces[t, 2]] - v0)
    denom = np.einsum("ij,ij->i", n, d_world[hit])
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.einsum("ij,ij->i", n, v0 - origin) / denom  # the ray has z = 1: z is the depth
    ok = np.isfinite(z) & (z > 0)
    depth[hit[ok]] = z[ok]
    label[hit[ok]] = owner[t[ok]]
    if noise_std > 0:
        valid = np.flatnonzero(ok)
        depth[hit[valid]] += np.random.default_rng(seed).normal(0.0, noise_std, len(valid))
    return DepthImage(depth.reshape(h, w), label.reshape(h, w), camera)


def depth_to_points(depth: ArrayLike, camera: Camera, frame: Frame = "world") -> Array:
    """Back-project a depth image: ``(h, w, 3)`` points, NaN where the depth is NaN."""
    d = np.asarray(depth, dtype=np.float64)
    if d.shape != (camera.height, camera.width):
        raise InputError(f"depth has shape {d.shape} but the camera is "
                         f"{camera.height}x{camera.width}.", field="depth",
                         fix="pass the depth image of this camera.")
    if frame not in ("world", "camera"):
        raise InputError(f"frame {frame!r} is not 'world' or 'camera'.", field="frame",
                         fix="use frame='world' or frame='camera'.")
    pts = camera.rays() * d[:, :, None]
    if frame == "world":
        pts = _rotate(camera.camera2world[:3, :3], pts.reshape(-1, 3)).reshape(pts.shape)
        pts += camera.camera2world[:3, 3]
    return pts


def _rotate(R: Array, v: Array) -> Array:
    """``v @ R.T`` for ``(n, 3)`` ``v`` without BLAS (a tall-skinny matmul is slow on a
    loaded machine with a threaded BLAS)."""
    out = v[:, 0:1] * R[:, 0]
    out += v[:, 1:2] * R[:, 1]
    out += v[:, 2:3] * R[:, 2]
    return out


def _viewpoint_fields(sensor2data: Array) -> list[float]:
    """PCD ``VIEWPOINT`` values ``tx ty tz qw qx qy qz`` of a pose."""
    x, y, z, w = quaternion_xyzw_from_matrix(sensor2data)
    return [*map(float, sensor2data[:3, 3]), float(w), float(x), float(y), float(z)]


def write_view(path: str | Path, image: DepthImage, frame: Frame = "world") -> Path:
    """Write ``image`` as an organised cloud (``.pcd`` binary or ``.ply`` binary), NaN
    points kept, row-major.

    ``frame="world"``: points in the world, viewpoint = ``camera2world``;
    ``frame="camera"``: points in the camera frame, viewpoint = identity (pass the camera
    pose to :func:`isfgrasp.views.load_view` as ``camera_pose``). The file is written
    atomically.
    """
    from .io import atomic_write_bytes

    path = Path(path)
    cam = image.camera
    pts = depth_to_points(image.depth, cam, frame).reshape(-1, 3).astype("<f4")
    pose = cam.camera2world if frame == "world" else np.eye(4)
    vp = " ".join(f"{v:.9g}" for v in _viewpoint_fields(pose))
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
                  "SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                  f"WIDTH {cam.width}\nHEIGHT {cam.height}\nVIEWPOINT {vp}\n"
                  f"POINTS {cam.width * cam.height}\nDATA binary\n")
    elif suffix == ".ply":
        header = ("ply\nformat binary_little_endian 1.0\n"
                  f"comment {PLY_COMMENT} width {cam.width} height {cam.height}\n"
                  f"comment {PLY_COMMENT} viewpoint {vp}\n"
                  f"element vertex {cam.width * cam.height}\n"
                  "property float x\nproperty float y\nproperty float z\nend_header\n")
    else:
        raise ObjectFormatError(f"unknown cloud type {suffix or '(no extension)'!r}.",
                                path=path, fix="write the view as .pcd or .ply.")
    return atomic_write_bytes(path, header.encode("ascii") + pts.tobytes())

