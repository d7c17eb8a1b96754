"""The grasps in 3-D: one self-contained HTML file (``isfgrasp view``).

:func:`write_viewer` reads a grasps file (``isfgrasp.grasps/1`` or ``/2``), loads the object and
the gripper it names, and writes one HTML page that needs no network: the geometry is
embedded as base64 arrays and drawn by a small WebGL renderer shipped with the package
(``data/viewer/viewer.js``, no third-party code). The page shows

- the part (shaded mesh, or points for a cloud), in millimetres, object frame;
- the gripper at one grasp, palm dark grey and fingers light grey, contact patches red,
  dark red where a patch vertex lies within the coverage distance of the part (what the
  coverage percentages count);
- for grasps files of the robot cell: the support plane ``scene.table`` as a translucent
  square with a grid, each of ``scene.viewpoints`` as a small camera aimed at the part,
  and the pre-grasp hand (``pregrasp_pose``) ghosted in green;
- a panel with rank, fit error, coverage per finger, hold force, width and the flags of
  the grasp, and buttons, a slider and keys to step through the grasps.

The URL hash selects what is shown: ``#grasp=3`` (the third grasp of the file, 1-based),
``az``/``el`` (camera azimuth and elevation, degrees), e.g. ``#grasp=2&az=-90&el=0``. See
``docs/viewer.md`` for the camera and the data layout.
"""

from __future__ import annotations

import base64
import json
import logging
import math
import os
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import GraspFileError, InputError, ObjectFormatError

if TYPE_CHECKING:
    from .gripper import Gripper
    from .objects import ObjectData

__all__ = ["write_viewer", "viewer_data", "viewer_html", "VIEWER_FORMAT"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
VIEWER_FORMAT = "isfgrasp.viewer/1"
#: Camera defaults (degrees); the page reads them from the data, the hash overrides them.
AZIMUTH_DEG, ELEVATION_DEG, FOV_DEG = -60.0, 25.0, 30.0
#: Cloud points this close to the table (m) are drawn as table, and not framed as the part.
TABLE_BAND = 0.003


def _b64(a: NDArray[Any], dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _mm_pose(T: Array) -> Array:
    """A pose with its translation in millimetres, column-major (WebGL's order)."""
    M = np.array(T, dtype=np.float64)
    M[:3, 3] *= 1e3
    return M.T.reshape(-1)


def _finite_pose(value: Any, source: str | None, field: str) -> Array:
    try:
        pose = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        pose = np.zeros(0)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise GraspFileError("must be a finite 4x4 matrix (rows)", path=source, field=field,
                             fix="re-run 'isfgrasp plan'")
    if not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0]) or not np.allclose(
            pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-4):
        raise GraspFileError("is not a rigid transform (rotation and last row [0, 0, 0, 1])",
                             path=source, field=field, fix="re-run 'isfgrasp plan'")
    return pose


def _joints(value: Any, gripper: Gripper, source: str | None, field: str) -> Array:
    if not isinstance(value, dict):
        raise GraspFileError("must be an object of joint name -> value", path=source,
                             field=field, fix="re-run 'isfgrasp plan'")
    q = []
    for name in gripper.joint_names:
        v = value.get(name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise GraspFileError(f"joint {name!r} of gripper {gripper.name!r} must be a finite "
                                 f"number, got {v!r}", path=source, field=field,
                                 fix="view the grasps with the gripper they were planned for "
                                 "(--gripper)")
        q.append(float(v))
    return np.array(q)


def _number(entry: dict[str, Any], key: str, source: str | None, field: str) -> float | None:
    v = entry.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise GraspFileError(f"must be a finite number or null, got {v!r}", path=source,
                             field=f"{field}.{key}", fix="re-run 'isfgrasp plan'")
    return float(v)


def _table(value: Any, source: str | None) -> Array | None:
    """``scene.table`` [a, b, c, d] (a x + b y + c z + d = 0, metres) -> unit normal and
    offset; None when absent."""
    if value is None:
        return None
    try:
        plane = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        plane = np.zeros(0)
    if plane.shape != (4,) or not np.all(np.isfinite(plane)) or \
            np.linalg.norm(plane[:3]) < 1e-12:
        raise GraspFileError(f"must be a plane [a, b, c, d] of 4 finite numbers with (a, b, c) "
                             f"not zero, got {value!r}", path=source, field="scene.table",
                             fix="re-run 'isfgrasp plan' with --table")
    return plane / np.linalg.norm(plane[:3])


def _viewpoints(value: Any, source: str | None) -> Array:
    """``scene.viewpoints``: a list of ``[x, y, z]`` or of ``{"position": [x, y, z]}``."""
    if value is None:
        return np.zeros((0, 3))
    if isinstance(value, list):
        value = [v.get("position") if isinstance(v, dict) else v for v in value]
    try:
        pts = np.asarray(value, dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError, OverflowError):
        pts = np.full((1, 3), np.nan)
    if not isinstance(value, list) or not np.all(np.isfinite(pts)) or \
            any(np.size(v) != 3 for v in value):
        raise GraspFileError(f"must be a list of [x, y, z] positions, got {value!r}",
                             path=source, field="scene.viewpoints",
                             fix="re-run 'isfgrasp plan' with --viewpoint")
    return pts


def _camera_basis(up: Array) -> tuple[Array, Array]:
    """``e1, e2`` with ``(e1, e2, up)`` right-handed: azimuth 0 looks from ``+e1``."""
    x = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = x - (x @ up) * up
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(up, e1)


def _table_geometry(plane: Array, target_mm: Array, radius_mm: float) -> dict[str, Any]:
    """The table square (2 triangles) and its grid lines, millimetres."""
    n, d_mm = plane[:3], plane[3] * 1e3
    centre = target_mm - (n @ target_mm + d_mm) * n  # foot of the target on the plane
    e1, e2 = _camera_basis(n)
    half = 1.5 * radius_mm
    corners = np.array([centre + sx * half * e1 + sy * half * e2
                        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    step = 10.0 ** math.floor(math.log10(half / 2.0))  # 5-20 lines each way
    if half / step > 10:
        step *= 5 if half / (5 * step) > 2 else 2
    ticks = np.arange(-math.floor(half / step), math.floor(half / step) + 1) * step
    segments = []
    for t in ticks:
        segments += [centre + t * e1 - half * e2, centre + t * e1 + half * e2,
                     centre - half * e1 + t * e2, centre + half * e1 + t * e2]
    return {"plane": [float(v) for v in (*n, d_mm)], "corners": _b64(corners, "<f4"),
            "grid": _b64(np.array(segments), "<f4"), "grid_step_mm": float(step)}


def _camera_segments(viewpoints_mm: Array, target_mm: Array, size: float) -> Array:
    """Line segments drawing each viewpoint as a small pyramid aimed at the target."""
    segments = []
    for eye in viewpoints_mm:
        f = target_mm - eye
        dist = float(np.linalg.norm(f))
        if dist < 1e-9:
            continue
        f /= dist
        e1, e2 = _camera_basis(f)
        apex_to_base = f * size
        corners = [eye + apex_to_base + size * 0.6 * (sx * e1 + sy * e2)
                   for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        for i, c in enumerate(corners):
            segments += [eye, c, c, corners[(i + 1) % 4]]
        segments += [eye + apex_to_base, target_mm]  # line of sight
    return np.array(segments, dtype=np.float64).reshape(-1, 3)


def _object_geometry(obj: ObjectData, *, max_faces: int, max_points: int,
                     plane: Array | None = None) -> tuple[dict[str, Any], Array]:
    """The part for drawing (mm) and the points its distances are measured to (m); a
    cloud's points within :data:`TABLE_BAND` of the table ``plane`` are flagged."""
    from ._drawing import decimate
    from .objects import voxel_downsample
    from .planner import dense_surface_samples

    if obj.mesh is not None:
        v, f = decimate(obj.mesh, max_faces, split_long_edges=False)
        data = {"kind": "mesh", "positions": _b64(v * 1e3, "<f4"), "indices": _b64(f, "<u4"),
                "count": int(len(f))}
        return data, dense_surface_samples(obj.mesh, 0.0008)
    pts = np.asarray(obj.points, dtype=np.float64)
    shown = pts
    if len(pts) > max_points:
        extent = float(np.max(np.ptp(pts, axis=0)))
        spacing = extent / math.sqrt(max_points)
        while len(shown := pts[voxel_downsample(pts, spacing)]) > max_points:
            spacing *= 1.25
        logger.info("drawing %d of the cloud's %d points (voxel %.3g m)", len(shown),
                    len(pts), spacing)
    data = {"kind": "cloud", "positions": _b64(shown * 1e3, "<f4"), "indices": None,
            "count": int(len(shown)), "total": int(len(pts)), "on_table": None}
    if plane is not None:
        data["on_table"] = _b64(np.abs(shown @ plane[:3] + plane[3]) <= TABLE_BAND, "u1")
    return data, pts


def _load_views(record: dict[str, Any], scale: float | None, base: Path,
                source: str, viewpoints: Array, camera_poses: Any = None
                ) -> tuple[ObjectData, str]:
    """The clouds of a robot-cell grasps file (``object.views``, one per viewpoint) in
    the world frame, fused into one cloud; with its display name. A view with a recorded
    camera pose (``scene.camera_poses``) is read as a camera-frame cloud with that pose:
    :func:`~isfgrasp.views.load_view` composes it with the file's own VIEWPOINT, so a
    camera-frame file (identity VIEWPOINT) is moved into the world and a world-frame file
    whose VIEWPOINT is that pose stays where it is."""
    from .objects import object_from_points
    from .views import load_view

    factor = record.get("scale", 1.0) if scale is None else scale
    if isinstance(factor, bool) or not isinstance(factor, int | float) or not (
            math.isfinite(factor) and factor > 0):
        raise GraspFileError(f"object scale must be a positive number, got {factor!r}",
                             path=source, field="object.scale", fix="pass --scale S")
    views = record["views"]
    if not views:
        raise GraspFileError("lists no cloud", path=source, field="object.views",
                             fix="pass the object (--object PATH)")
    points = []
    for i, recorded in enumerate(views):
        field = f"object.views[{i}]"
        if not isinstance(recorded, str) or not recorded:
            raise GraspFileError(f"must be a file path, got {recorded!r}", path=source,
                                 field=field, fix="pass the object (--object PATH)")
        p = Path(recorded).expanduser()
        if not p.is_absolute():
            p = base / p
        if not p.is_file():
            raise ObjectFormatError(f"the cloud {str(p)!r} recorded in the grasps file does "
                                    "not exist", path=source, field=field,
                                    fix="pass the object (--object PATH)")
        vp = viewpoints[i] if i < len(viewpoints) else None
        pose = camera_poses[i] if isinstance(camera_poses, list) and i < len(camera_poses) \
            else None
        if pose is not None:
            view = load_view(p, frame="camera", camera_pose=pose, scale=float(factor))
        else:
            view = load_view(p, viewpoint=vp, scale=float(factor))
        points.append(view.points)
    name = Path(views[0]).name + (f" (+{len(views) - 1} views)" if len(views) > 1 else "")
    return object_from_points(np.vstack(points)), name


def viewer_data(grasps: str | os.PathLike[str], *, object_path: str | os.PathLike[str] | None
                = None, scale: float | None = None, gripper: Gripper | str | None = None,
                top: int | None = None, max_faces: int = 50_000, max_points: int = 100_000
                ) -> dict[str, Any]:
    """Everything the page draws, as a JSON-ready dict (see ``docs/viewer.md``).

    Parameters
    ----------
    grasps : path
        A grasps file written by ``isfgrasp plan``.
    object_path, scale : optional
        Override the object file and scale recorded in the grasps file.
    gripper : Gripper, path or built-in name, optional
        Override the gripper recorded in the grasps file.
    top : int, optional
        Show only the first ``top`` grasps.
    max_faces, max_points : int
        The part's mesh is decimated to at most ``max_faces`` triangles, a cloud
        voxel-downsampled to at most ``max_points`` points.

    Raises
    ------
    GraspFileError
        If the grasps file is missing or malformed, or does not fit the gripper.
    InputError
        For a missing or unreadable object or gripper, or bad parameters.
    """
    from ._drawing import decimate
    from .io import planned_on_clouds, read_grasps
    from .objects import load_object
    from .quality import SurfaceDistance
    from .sim.simulate import _resolve_object, resolve_gripper

    for name, value in (("top", top), ("max_faces", max_faces), ("max_points", max_points)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or value < 1):
            raise InputError(f"{name} must be a positive integer, got {value!r}", field=name)
    source = str(Path(grasps).resolve())
    base = Path(source).parent
    doc = read_grasps(grasps)
    entries = doc.get("grasps")
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise GraspFileError("must be a list of grasp objects", path=source, field="grasps",
                             fix="give a grasps file written by 'isfgrasp plan'")
    if top is not None:
        entries = entries[:top]
    scene = doc.get("scene") or {}
    if not isinstance(scene, dict):
        raise GraspFileError("must be an object", path=source, field="scene",
                             fix="re-run 'isfgrasp plan'")
    plane = _table(scene.get("table"), source)
    viewpoints = _viewpoints(scene.get("viewpoints"), source)

    g, _ = resolve_gripper(gripper, doc, base)
    record = doc["object"] if isinstance(doc.get("object"), dict) else {}
    if object_path is None and planned_on_clouds(doc) and isinstance(record.get("views"), list):
        obj, part_name = _load_views(record, scale, base, source, viewpoints,
                                     scene.get("camera_poses"))
    else:
        path, factor = _resolve_object(object_path, scale, doc, base, source)
        obj, part_name = load_object(path, scale=factor), Path(path).name
    frame_points = obj.points
    if plane is not None:
        # the table's up side: where the cameras are, else where the part's points are
        probe = viewpoints.mean(axis=0) if len(viewpoints) else obj.points.mean(axis=0)
        if plane[:3] @ probe + plane[3] < 0:
            plane = -plane
        above = obj.points @ plane[:3] + plane[3] > TABLE_BAND
        if above.any():  # frame the parts, not the whole table a camera saw
            frame_points = obj.points[above]
    config: dict[str, Any] = doc["config"] if isinstance(doc.get("config"), dict) else {}
    cov_m = config.get("coverage_distance_m", 0.0015)
    if isinstance(cov_m, bool) or not isinstance(cov_m, int | float) or not cov_m > 0:
        raise GraspFileError(f"must be a positive number, got {cov_m!r}", path=source,
                             field="config.coverage_distance_m", fix="re-run 'isfgrasp plan'")

    # per grasp: poses and joints, checked before any geometry work
    parsed = []
    for i, e in enumerate(entries):
        where = f"grasps[{i}]"
        T = _finite_pose(e.get("pose"), source, f"{where}.pose")
        q = _joints(e.get("joints"), g, source, f"{where}.joints")
        pre = None
        if e.get("pregrasp_pose") is not None:
            key = next((k for k in ("open_joints", "pregrasp_joints") if e.get(k) is not None),
                       None)  # the hand at the pre-grasp: opened, else as at the grasp
            pre_q = q if key is None else _joints(e.get(key), g, source, f"{where}.{key}")
            pre = (_finite_pose(e.get("pregrasp_pose"), source, f"{where}.pregrasp_pose"),
                   pre_q)
        parsed.append((e, where, T, q, pre))

    obj_data, surface_points = _object_geometry(obj, max_faces=max_faces,
                                                max_points=max_points, plane=plane)
    surface = SurfaceDistance(surface_points)
    finger_links = {f.link for f in g.fingers}
    link_names = [n for n in g.table.link_names if n in g.link_meshes or n in finger_links]
    links = []
    for name in link_names:
        if name in g.link_meshes:
            verts, faces = decimate(g.link_meshes[name], 20_000, split_long_edges=False)
        else:
            verts, faces = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        links.append({"name": name, "finger": name in finger_links,
                      "positions": _b64(verts * 1e3, "<f4"), "indices": _b64(faces, "<u4")})
    patches = [{"name": f.link, "link": link_names.index(f.link),
                "positions": _b64(f.patch.vertices * 1e3, "<f4"),
                "indices": _b64(f.patch.faces, "<u4")} for f in g.fingers]

    lo, hi = frame_points.min(axis=0), frame_points.max(axis=0)
    target = 0.5 * (lo + hi)
    reach = float(np.max(np.linalg.norm(frame_points - target, axis=1)))
    corners = {n: np.array(np.meshgrid(*zip(*g.link_meshes[n].bounds, strict=True)))
               .reshape(3, -1).T if n in g.link_meshes else np.zeros((1, 3))
               for n in link_names}
    shown: list[dict[str, Any]] = []
    for e, where, T, q, pre in parsed:
        link2base = g.link_poses(q)
        poses = [T @ link2base[n] for n in link_names]
        for n, P in zip(link_names, poses, strict=True):
            reach = max(reach, float(np.max(np.linalg.norm(
                corners[n] @ P[:3, :3].T + P[:3, 3] - target, axis=1))))
        touch = []
        for f in g.fingers:
            P = T @ link2base[f.link]
            verts = f.patch.vertices @ P[:3, :3].T + P[:3, 3]
            touch.append(_b64(surface(verts, upper=cov_m) <= cov_m, "u1"))
        pre_poses = None
        if pre is not None:
            pre_link2base = g.link_poses(pre[1])
            pre_list = [pre[0] @ pre_link2base[n] for n in link_names]
            for n, P in zip(link_names, pre_list, strict=True):
                reach = max(reach, float(np.max(np.linalg.norm(
                    corners[n] @ P[:3, :3].T + P[:3, 3] - target, axis=1))))
            pre_poses = _b64(np.concatenate([_mm_pose(P) for P in pre_list]), "<f4")
        cov = e.get("coverage")
        coverage = ({str(k): float(v) for k, v in cov.items()
                     if isinstance(v, int | float) and not isinstance(v, bool)
                     and math.isfinite(v)} if isinstance(cov, dict) else {})
        shown.append({
            "rank": e.get("rank") if isinstance(e.get("rank"), int) else len(shown) + 1,
            "fit_error_mm": _number(e, "fit_error_mm", source, where),
            "hold_force_n": _number(e, "hold_force_n", source, where),
            "width_mm": None if _number(e, "width", source, where) is None
            else 1e3 * float(e["width"]),
            "aperture_mm": None if _number(e, "aperture", source, where) is None
            else 1e3 * float(e["aperture"]),
            "coverage": coverage,
            "executable": e.get("executable") if isinstance(e.get("executable"), bool) else None,
            "collision_free": e.get("collision_free")
            if isinstance(e.get("collision_free"), bool) else None,
            "poses": _b64(np.concatenate([_mm_pose(P) for P in poses]), "<f4"),
            "pregrasp": pre_poses, "touch": touch,
        })
    target_mm, radius_mm = target * 1e3, reach * 1e3
    up = np.array([0.0, 0.0, 1.0])
    table = None
    if plane is not None:
        up = plane[:3]
        table = _table_geometry(plane, target_mm, radius_mm)
    e1, e2 = _camera_basis(up)
    cameras = _camera_segments(viewpoints * 1e3, target_mm, 0.08 * radius_mm)
    summary: dict[str, Any] = doc["summary"] if isinstance(doc.get("summary"), dict) else {}
    gripper_record: dict[str, Any] = (doc["gripper"] if isinstance(doc.get("gripper"), dict)
                                      else {})
    return {
        "format": VIEWER_FORMAT,
        "title": f"{part_name} - {g.name}",
        "planned_for": gripper_record.get("name"),
        "object": obj_data, "links": links, "patches": patches, "grasps": shown,
        "total_grasps": len(doc["grasps"]),
        "summary": {k: summary[k] for k in ("samples", "collision_free", "executable",
                                            "object_mass_kg") if k in summary},
        "coverage_distance_mm": float(cov_m) * 1e3,
        "scene": {"table": table, "viewpoints": (viewpoints * 1e3).tolist(),
                  "camera_lines": _b64(cameras, "<f4") if len(cameras) else None},
        "view": {"target": target_mm.tolist(), "radius": radius_mm, "up": up.tolist(),
                 "e1": e1.tolist(), "e2": e2.tolist(), "azimuth_deg": AZIMUTH_DEG,
                 "elevation_deg": ELEVATION_DEG, "fov_deg": FOV_DEG},
    }


def viewer_html(data: dict[str, Any]) -> str:
    """The page for :func:`viewer_data`'s dict: template, style, script and data inlined."""
    folder = resources.files("isfgrasp") / "data" / "viewer"
    template = (folder / "viewer.html").read_text(encoding="utf-8")
    script = (folder / "viewer.js").read_text(encoding="utf-8")
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    title = (data.get("title") or "isfgrasp").replace("&", "&amp;").replace("<", "&lt;")
    return (template.replace("{{TITLE}}", title).replace("{{DATA}}", payload)
            .replace("{{SCRIPT}}", script.replace("</script", "<\\/script")))


def write_viewer(grasps: str | os.PathLike[str], output: str | os.PathLike[str], *,
                 object_path: str | os.PathLike[str] | None = None, scale: float | None = None,
                 gripper: Gripper | str | None = None, top: int | None = None,
                 max_faces: int = 50_000, max_points: int = 100_000) -> Path:
    """Write the HTML viewer of a grasps file to ``output``; returns its path.

    Everything is read and checked before anything is written; the file is written
    atomically, so a failure leaves no file (and an existing one untouched). See
    :func:`viewer_data` for the parameters and the errors.
    """
    from .io import atomic_write_text

    out = Path(output)
    if out.is_dir() or not out.name:
        raise InputError("is a directory", path=out, field="-o",
                         fix="give a file name, e.g. grasps.html")
    data = viewer_data(grasps, object_path=object_path, scale=scale, gripper=gripper,
                       top=top, max_faces=max_faces, max_points=max_points)
    try:
        return atomic_write_text(out, viewer_html(data))
    except OSError as e:
        raise InputError(f"cannot write the page ({e.strerror or e})", path=out, field="-o",
                         fix="give a path in a folder you can write to") from None
