"""Simulate the grasps of a grasps file (``isfgrasp.grasps/1`` or ``/2``) and collect a report."""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from pykdtree.kdtree import KDTree

from ..errors import GraspFileError, InputError, ObjectFormatError
from ..io import planned_on_clouds
from ..validate import input_file, is_file
from .cell import CellSimConfig, pose_change
from .config import SimConfig
from .lift import LiftResult, lift_test
from .mjcf import build_model
from .posed import (
    MAX_CONTACT_GAP_M,
    contact_gap,
    file_table,
    load_object_pose,
    object_frame_entries,
    simulate_on_table,
)
from .report import GraspSimResult, SimReport
from .trial import settle_on_table, setup_grasp, trial_start_joints

if TYPE_CHECKING:
    from ..gripper import Gripper

__all__ = ["simulate_grasps", "resolve_gripper", "contact_region", "free_space",
           "grasp_space"]

logger = logging.getLogger(__name__)

Progress = Callable[[int, int, GraspSimResult], None]


def resolve_gripper(spec: Gripper | str | os.PathLike[str] | None,
                    doc: Mapping[str, Any] | None = None,
                    base: Path | None = None, source: str | None = None
                    ) -> tuple[Gripper, str | None]:
    """A gripper from a Gripper, a ``*.gripper.toml`` path, a built-in name, or (None) the
    grasps file's ``gripper`` record; returns ``(gripper, path or None)``.

    Raises
    ------
    GraspFileError
        If nothing names a gripper that exists.
    """
    from ..builtin import builtin_gripper_path, builtin_names
    from ..gripper import Gripper, load_gripper

    if isinstance(spec, Gripper):
        return spec, None if spec.path is None else str(spec.path)
    if spec is not None:
        text = str(spec)
        path = Path(text).expanduser()
        if is_file(path) or path.suffix == ".toml":
            return load_gripper(path), str(path.resolve())
        if text in builtin_names():
            p = builtin_gripper_path(text)
            return load_gripper(p), str(p)
        raise InputError(f"gripper {text!r} is neither a file nor a built-in gripper.",
                         field="gripper",
                         fix=f"pass a *.gripper.toml or one of {', '.join(builtin_names())}.")
    record = (doc or {}).get("gripper") or {}
    recorded = record.get("path")
    if recorded:
        path = Path(recorded).expanduser()
        if not path.is_absolute() and base is not None:
            path = base / path
        if is_file(path):
            return load_gripper(path), str(path.resolve())
    builtin = record.get("builtin")
    if builtin:
        if builtin not in builtin_names():
            raise GraspFileError(f"the grasps file names the built-in gripper {builtin!r}, "
                                 "which this isfgrasp does not have (known: "
                                 f"{', '.join(builtin_names())}).", path=source,
                                 field="gripper.builtin",
                                 fix="pass the gripper (--gripper PATH or a built-in name).")
        p = builtin_gripper_path(str(builtin))
        return load_gripper(p), str(p)
    raise GraspFileError(f"the gripper recorded in the grasps file ({recorded!r}) does not "
                         "exist and it names no built-in gripper.", path=source,
                         field="gripper.path",
                         fix="pass the gripper (--gripper PATH or a built-in name).")


def _resolve_object(object_path: str | os.PathLike[str] | None, scale: float | None,
                    doc: Mapping[str, Any], base: Path | None, source: str | None
                    ) -> tuple[Path, float]:
    record = doc.get("object") or {}
    if object_path is None:
        recorded = record.get("path")
        if planned_on_clouds(doc):
            raise GraspFileError(
                "the grasps were planned on camera clouds"
                + (f" ({recorded})" if recorded else "") + "; the simulation needs the "
                "part's mesh.", path=source, field="object.views",
                fix="pass the part's mesh with --object MESH, and --object-pose POSE.json "
                    "placing it where the cameras saw it.")
        if not recorded:
            raise GraspFileError("the grasps file records no object path.", path=source,
                                 field="object.path", fix="pass the object (--object PATH).")
        path = Path(recorded).expanduser()
        if not path.is_absolute() and base is not None and is_file(base / path):
            path = base / path
        if not is_file(path):
            raise ObjectFormatError(f"the object mesh {str(path)!r} recorded in the grasps "
                                    "file does not exist.", path=source, field="object.path",
                                    fix="pass the object (--object PATH --scale S).")
    else:
        path = input_file(Path(object_path).expanduser(), error=ObjectFormatError,
                          fix="check the path to the object file.")
    if scale is None:
        scale = record.get("scale", 1.0)
    if (isinstance(scale, bool) or not isinstance(scale, int | float)
            or not np.isfinite(scale) or scale <= 0):
        raise GraspFileError(f"object scale must be a positive number, got {scale!r}.",
                             path=source, field="object.scale", fix="pass --scale S.")
    return path, float(scale)


def _placement_notes(doc: Mapping[str, Any], entries: list[Any], mesh: trimesh.Trimesh,
                     object2world: np.ndarray | None) -> list[str]:
    """Warnings (logged, and returned for the report's notes) about where the mesh is put:
    a cloud-planned file simulated without an object pose, and grasps whose contacts lie
    off the mesh as placed (another part, scale or pose than the one planned on)."""
    notes = []
    if object2world is None and planned_on_clouds(doc):
        notes.append("no --object-pose: the mesh is placed as it lies in its file, taken "
                     "to be the clouds' frame")
    gap = contact_gap(mesh, np.eye(4) if object2world is None else object2world, entries)
    if gap is not None and gap > MAX_CONTACT_GAP_M:
        placed = "placed by the object pose" if object2world is not None else "in its file"
        notes.append(f"the grasps' finger contacts lie a median {gap * 1e3:.1f} mm from the "
                     f"object's surface ({placed}): it is not the part the grasps were "
                     "planned on, in that place; check --object, --scale and --object-pose")
    for note in notes:
        logger.warning(note)
    return notes


def _link_points(gripper: Gripper, T: np.ndarray, q: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, spacing: float) -> np.ndarray | None:
    """Samples of every link's surface at one grasp (object frame) inside the box
    ``lo``-``hi``; None when the grasp cannot be posed."""
    try:
        links = gripper.posed_meshes(T, q)
    except (InputError, ValueError):
        return None
    points = []
    for link in links.values():
        n = int(min(100_000, max(100, link.area / spacing**2)))
        p, _ = trimesh.sample.sample_surface(link, n, seed=0)
        p = np.vstack([np.asarray(p, dtype=np.float64), link.vertices])
        points.append(p[np.all((p >= lo) & (p <= hi), axis=1)])
    return np.vstack(points)


def contact_region(gripper: Gripper, mesh: trimesh.Trimesh, poses: list[np.ndarray],
                   qs: list[np.ndarray], *, distance: float = 2e-3,
                   spacing: float = 5e-4) -> np.ndarray | None:
    """Object surface points (object frame) within ``distance`` of the gripper -- any of
    its links, so a groove's rims and a palm count as well as the patches -- at one of
    the planned grasps: where the object's decomposition must keep its shape. None when
    no grasp comes that near the object."""
    return grasp_space(gripper, mesh, poses, qs, distance=distance, spacing=spacing)[0]


def free_space(gripper: Gripper, mesh: trimesh.Trimesh, poses: list[np.ndarray],
               qs: list[np.ndarray], *, clearance: float = 1e-3, reach: float = 0.02,
               spacing: float = 5e-4) -> np.ndarray | None:
    """Points of the gripper's surface at the planned (collision-free) grasps that lie
    more than ``clearance`` from the object's surface and within ``reach`` of its
    bounding box: space the object does not fill, which its convex parts must leave
    free too (see :func:`isfgrasp.sim.decomposition.decompose`). None if there are none."""
    return grasp_space(gripper, mesh, poses, qs, clearance=clearance, reach=reach,
                       spacing=spacing)[1]


def grasp_space(gripper: Gripper, mesh: trimesh.Trimesh, poses: list[np.ndarray],
                qs: list[np.ndarray], *, clear: list[bool] | None = None,
                distance: float = 2e-3, clearance: float = 1e-3, reach: float = 0.02,
                spacing: float = 5e-4, open_margin: float = 0.0,
                ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """:func:`contact_region` over all grasps and :func:`free_space` over the grasps
    marked ``clear`` (default: all), from one sampling of the object and of the gripper
    at each grasp. With ``open_margin`` (metres), the free space also holds the gripper
    at each clear grasp with its fingers opened by that much (:func:`trial_start_joints`, where
    a trial starts the hand): a convex part must not reach there either."""
    count = int(min(200_000, max(1000, mesh.area / spacing**2)))
    surface, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
    surface = np.vstack([np.asarray(surface, dtype=np.float64), mesh.vertices])
    pad = max(distance, reach)
    lo, hi = surface.min(axis=0) - pad, surface.max(axis=0) + pad
    tree = KDTree(surface)
    near = np.zeros(len(surface), dtype=bool)
    free = []
    for i, (T, q) in enumerate(zip(poses, qs, strict=True)):
        points = _link_points(gripper, T, q, lo, hi, spacing)
        if points is None or not len(points):
            continue
        d, _ = KDTree(points).query(surface)
        near |= d < distance
        if clear is not None and not clear[i]:
            continue
        candidates = [points]
        if open_margin > 0:
            opened = _link_points(gripper, T, trial_start_joints(gripper, q, open_margin)[0], lo,
                                  hi, spacing)
            if opened is not None and len(opened):
                candidates.append(opened)
        for pts in candidates:
            d, _ = tree.query(pts)
            far = np.all((pts >= surface.min(axis=0) - reach)
                         & (pts <= surface.max(axis=0) + reach), axis=1)
            free.append(pts[far & (d > clearance)])
    out = np.vstack(free) if free else np.zeros((0, 3))
    return (surface[near] if near.any() else None), (out if len(out) else None)


def _planned(entry: Mapping[str, Any], joint_names: tuple[str, ...]
             ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """A grasps-file entry's pose (4, 4) and joints (k,), each None if unreadable."""
    pose = q = None
    try:
        pose = np.asarray(entry["pose"], dtype=np.float64).reshape(4, 4)
        if not np.all(np.isfinite(pose)):
            pose = None
    except (KeyError, TypeError, ValueError):
        pass
    try:
        q = np.array([float(entry["joints"][n]) for n in joint_names])
        if not np.all(np.isfinite(q)):
            q = None
    except (KeyError, TypeError, ValueError):
        pass
    return pose, q


def _failed(reason: str, n_fingers: int) -> LiftResult:
    nan = float("nan")
    return LiftResult(success=False, force_margin_n=None, slip_mm=nan, slip_deg=nan,
                      closing_motion_mm=nan, sim_time_s=0.0, grip_force_n=nan, reason=reason,
                      fingers_touching=(False,) * n_fingers)


def simulate_grasps(
    grasps: str | os.PathLike[str] | Mapping[str, Any],
    *,
    object_path: str | os.PathLike[str] | None = None,
    scale: float | None = None,
    gripper: Gripper | str | os.PathLike[str] | None = None,
    top: int | None = None,
    table: bool = False,
    grip_force: float | None = None,
    friction: float | None = None,
    seed: int = 0,
    config: SimConfig | None = None,
    margin: bool = True,
    cache: bool | str = True,
    progress: Progress | None = None,
    geometry: str = "convex",
    object_pose: str | os.PathLike[str] | np.ndarray | None = None,
    cell: CellSimConfig | None = None,
) -> SimReport:
    """Lift-and-shake test of every grasp of a grasps file (see :mod:`isfgrasp.sim.lift`).

    Parameters
    ----------
    grasps : path or dict
        A grasps file (``isfgrasp.grasps/1`` or ``/2``) or its parsed document.
    object_path, scale : optional
        The object mesh and its file-to-metres factor; default: those recorded in the
        grasps file.
    gripper : Gripper, path or built-in name, optional
        Default: the gripper recorded in the grasps file.
    top : int, optional
        Simulate only the first ``top`` grasps.
    table : bool
        Rest the object on a table in its file orientation instead of floating.
    grip_force : float, N, optional
        Operating grip force per finger (default: ``config.grip_force``, 10 N).
    friction : float, optional
        Friction coefficient (default: ``config.friction``, 0.5).
    seed : int
        Seed of the convex decomposition (the simulation has no randomness).
    config : SimConfig, optional
    margin : bool
        Find each successful grasp's force margin by bisection.
    cache : bool or path
        Decomposition cache (see :func:`isfgrasp.sim.decomposition.decompose`).
    progress : callable, optional
        Called as ``progress(i, n, result)`` after each grasp.
    geometry : {"convex", "sdf"}
        Collision geometry, see :func:`isfgrasp.sim.mjcf.build_model` (``"sdf"``: MuJoCo's
        native mesh SDF, the exact but slow cross-check).
    object_pose : path or (4, 4) array, optional
        The object-to-cloud pose (a JSON file holding a list of 4 rows): the grasps'
        poses are in the cloud frame and the true mesh is placed there. When the grasps
        file records a support plane (``scene.table``) the part rests on that table and
        each grasp is executed from its pre-grasp (:mod:`isfgrasp.sim.posed`); ``table``
        is then not needed.
    cell : CellSimConfig, optional
        Execution settings on the file's table (approach speed, rest limits).

    Returns
    -------
    SimReport
        One entry per simulated grasp; a grasp that cannot be simulated (bad joints, in
        collision, unreachable) gets ``success=False`` and a reason.

    Raises
    ------
    GraspFileError
        If the file is malformed or was planned for a gripper with other joints.
    ObjectFormatError
        If the object mesh is missing or is a point cloud.
    MissingExtraError
        If mujoco or coacd is not installed.
    """
    from ..io import check_grasps, read_grasps
    from ..objects import load_object

    t_start = time.perf_counter()
    source: str | None = None
    base: Path | None = None
    if isinstance(grasps, Mapping):
        doc: Mapping[str, Any] = check_grasps(dict(grasps))
    else:
        source = str(Path(grasps).resolve())
        base = Path(source).parent
        doc = read_grasps(grasps)
    entries = doc.get("grasps")
    if not isinstance(entries, list):
        raise GraspFileError("'grasps' must be a list.", path=source, field="grasps")
    if top is not None:
        if not isinstance(top, int) or top < 1:
            raise InputError(f"top must be a positive integer, got {top!r}.", fix="e.g. 5.")
        entries = entries[:top]

    cfg = config or SimConfig()
    if grip_force is not None:
        cfg = dataclasses.replace(cfg, grip_force=grip_force)
    if friction is not None:
        cfg = dataclasses.replace(cfg, friction=friction)
    cfg = cfg.validate()

    g, gripper_path = resolve_gripper(gripper, doc, base, source)
    notes: list[str] = []
    planned_for = (doc.get("gripper") or {}).get("name")
    names = set(g.joint_names)
    if entries and all(set(e.get("joints") or {}) != names for e in entries):
        found = sorted(entries[0].get("joints") or {})
        raise GraspFileError(
            f"the grasps were planned for gripper {planned_for!r} with joints {found}, but "
            f"gripper {g.name!r} has joints {sorted(names)}.", path=source,
            field="grasps[].joints", fix="simulate with the gripper the grasps were planned "
            "for (--gripper).")
    if planned_for and planned_for != g.name:
        notes.append(f"grasps planned for gripper {planned_for!r}, simulated with {g.name!r}")
        logger.warning(notes[-1])

    path, factor = _resolve_object(object_path, scale, doc, base, source)
    obj = load_object(path, scale=factor)
    if obj.mesh is None:
        raise ObjectFormatError("the simulation needs a mesh, this file is a point cloud.",
                                path=path, fix="pass a mesh of the object (--object).")

    plane = file_table(doc, source)
    object2world = None if object_pose is None else load_object_pose(object_pose)
    notes.extend(_placement_notes(doc, entries, obj.mesh, object2world))
    if plane is not None:
        if geometry != "convex":
            raise InputError("a grasps file with a table is simulated with convex geometry.",
                             fix="leave out --sdf")
        return _simulate_cell(doc, entries, g, gripper_path, obj.mesh, path, factor,
                              np.eye(4) if object2world is None else object2world, plane,
                              cfg, cell, seed, cache, progress, source, notes, t_start)
    if object2world is not None:
        entries = object_frame_entries(entries, object2world)

    poses, qs, clear = [], [], []
    for e in entries:
        try:
            pose = np.asarray(e["pose"], dtype=np.float64).reshape(4, 4)
            q_e = np.array([float(e["joints"][n]) for n in g.joint_names])
        except (KeyError, TypeError, ValueError):
            continue
        poses.append(pose)
        qs.append(q_e)
        clear.append(e.get("collision_free") is not False)
    t_model = time.perf_counter()
    region, free = grasp_space(g, obj.mesh, poses, qs, clear=clear,
                               open_margin=cfg.open_margin)
    sm = build_model(g, obj.mesh, config=cfg, table=table, seed=seed, cache=cache,
                     object_region=region, object_free=free, geometry=geometry)
    object2world = settle_on_table(sm, config=cfg) if table else None
    fell: str | None = None
    if object2world is not None:
        limits = cell or CellSimConfig()
        mm, deg = pose_change(np.eye(4), object2world)
        if mm > limits.max_rest_mm or deg > limits.max_rest_deg:
            fell = (f"moved before contact: the part does not rest on the table in its file "
                    f"orientation (it moved {mm:.1f} mm / {deg:.1f} deg while settling); not "
                    "grasped in the pose it fell into")
            notes.append(fell)
            logger.warning(fell)
    model_s = time.perf_counter() - t_model
    for name, dec in sm.decompositions.items():
        if not dec.passed:
            notes.append(f"convex parts of {name} stick out by {dec.fill_m * 1e3:.3f} mm "
                         "(more than max_fill)")

    results: list[GraspSimResult] = []
    for i, e in enumerate(entries):
        rank = int(e.get("rank", i + 1)) if isinstance(e.get("rank", i + 1), int) else i + 1
        planned_pose, planned_q = _planned(e, g.joint_names)
        if fell is not None:
            results.append(GraspSimResult(rank, _failed(fell, len(g.fingers)), planned_pose,
                                          planned_q))
            if progress is not None:
                progress(i, len(entries), results[-1])
            continue
        try:
            joints = e.get("joints") or {}
            if set(joints) != names:
                raise InputError(f"joints {sorted(joints)} do not match the gripper's "
                                 f"{sorted(names)}.")
            q = np.array([float(joints[n]) for n in g.joint_names])
            raw_pose = e.get("pose")
            if raw_pose is None:
                raise InputError("the grasp has no pose.")
            setup = setup_grasp(sm, raw_pose, q, config=cfg, object2world=object2world)
        except InputError as exc:  # one bad grasp entry must not stop the report
            lift = _failed(f"cannot simulate: {exc}", len(g.fingers))
        else:
            # anything raised here is a fault of the simulator or of this code, not a grasp
            # that fails to hold: it surfaces to the caller
            lift = lift_test(sm, setup, config=cfg, table=table, margin=margin)
            if e.get("collision_free") is False:
                lift = dataclasses.replace(
                    lift, notes=(*lift.notes, "the planner marked this grasp as colliding"))
        results.append(GraspSimResult(rank, lift, planned_pose, planned_q))
        if progress is not None:
            progress(i, len(entries), results[-1])

    decomposition = {
        name: {"method": d.method, "threshold": d.threshold, "parts": len(d.parts),
               "fill_mm": d.fill_m * 1e3, "passed": d.passed}
        for name, d in sm.decompositions.items()
    }
    return SimReport(
        grasps=tuple(results), grasps_file=source, object_path=str(path.resolve()),
        scale=factor, object_mass_kg=sm.object_mass, gripper_name=g.name,
        gripper_path=gripper_path, table=table, config=cfg, decomposition=decomposition,
        finger_links=tuple(f.link for f in g.fingers), joint_names=tuple(g.joint_names),
        notes=tuple(notes), model_s=model_s,
        total_s=time.perf_counter() - t_start,
    )


def _simulate_cell(doc: Mapping[str, Any], entries: list[Any], g: Gripper,
                   gripper_path: str | None, mesh: trimesh.Trimesh, path: Path, factor: float,
                   object2world: np.ndarray, plane: np.ndarray, cfg: SimConfig,
                   cell: CellSimConfig | None, seed: int, cache: bool | str,
                   progress: Progress | None, source: str | None, notes: list[str],
                   t_start: float) -> SimReport:
    """:func:`simulate_grasps` for a grasps file with a support plane (cloud frame)."""
    W2O = np.linalg.inv(object2world)
    poses, qs, planned = [], [], []
    for e in entries:
        pose, q = _planned(e, g.joint_names)
        planned.append((None if pose is None else W2O @ pose, q))
        if pose is not None and q is not None:
            poses.append(W2O @ pose)
            qs.append(q)
    t_model = time.perf_counter()
    region, free = grasp_space(g, mesh, poses, qs, open_margin=cfg.open_margin)
    results, decomposition = simulate_on_table(
        g, mesh, object2world, plane, entries, config=cfg, cell=cell, region=region,
        free=free, seed=seed, cache=cache, source=source)
    notes.append("executed on the grasps file's table: pre-grasp, straight approach, close, "
                 f"lift {cfg.lift_height * 100:g} cm along the table normal (no shake, no force "
                 "margin)")
    out: list[GraspSimResult] = []
    for i, (e, lift) in enumerate(zip(entries, results, strict=True)):
        rank = int(e.get("rank", i + 1)) if isinstance(e.get("rank", i + 1), int) else i + 1
        out.append(GraspSimResult(rank, lift, planned[i][0], planned[i][1]))
        if progress is not None:
            progress(i, len(entries), out[-1])
    from ..hold import mass_properties

    mass = mass_properties(mesh, cfg.density, cfg.object_mass)[0]
    return SimReport(
        grasps=tuple(out), grasps_file=source, object_path=str(path.resolve()), scale=factor,
        object_mass_kg=mass, gripper_name=g.name, gripper_path=gripper_path, table=True,
        config=cfg, decomposition=decomposition, finger_links=tuple(f.link for f in g.fingers),
        joint_names=tuple(g.joint_names), notes=tuple(notes),
        model_s=time.perf_counter() - t_model, total_s=time.perf_counter() - t_start)
