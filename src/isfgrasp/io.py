"""The grasps file (``isfgrasp.grasps/2``, see ``docs/grasp-output.md``): writing and
reading.

Version 2 differs from 1 in ``width``, which is the jaw width only for two fingers and
``null`` otherwise (version 1 gave the largest distance between two patch centroids for
any number of fingers); ``aperture`` and ``fingers`` (per finger: contact centroid,
normal, coverage, gap, joint values) are new. Files of version 1 are still read.

Poses are row-major 4x4 matrices of the gripper base in the object frame (the object file's
coordinates after scaling), plus position and quaternion in ``(x, y, z, w)`` order.
Files are written atomically: a temporary file in the same folder is renamed into place,
so an interrupted run never leaves half a file.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import GraspFileError
from .frames import quaternion_xyzw_from_matrix
from .quality import SurfaceDistance, finger_contacts_report
from .validate import MAX_GRASPS_BYTES, input_file

if TYPE_CHECKING:
    from .gripper import Gripper
    from .planner import Grasp, PlanResult

__all__ = ["FORMAT", "READABLE_FORMATS", "grasps_document", "write_grasps", "read_grasps",
           "check_grasps", "atomic_write_text", "atomic_write_bytes", "planned_on_clouds"]

FORMAT = "isfgrasp.grasps/2"
READABLE_FORMATS = ("isfgrasp.grasps/1", FORMAT)


def planned_on_clouds(doc: Mapping[str, Any]) -> bool:
    """Whether a grasps document was planned on camera clouds (its ``scene`` has
    viewpoints; a mesh planned on a table has none): ``object.views`` are then clouds."""
    scene = doc.get("scene")
    return isinstance(scene, Mapping) and bool(scene.get("viewpoints"))


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file + rename), UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        # mkstemp makes the file private (0600); give it the mode a plain open() would
        # (or the mode of the file it replaces)
        os.chmod(tmp, path.stat().st_mode & 0o7777 if path.exists() else 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _vec(v: Any) -> list[float] | None:
    return None if v is None else [float(x) for x in v]


def _fingers_entry(grasp: Grasp, gripper: Gripper, surface: SurfaceDistance | None,
                   distance: float) -> list[dict[str, Any]]:
    """Per finger: link, coverage, contact centroid and normal, gap, its joints' values."""
    joints = gripper.finger_joint_values(grasp.joints)
    if surface is None:
        return [{"link": f.link, "coverage": float(c), "joints": j}
                for f, c, j in zip(gripper.fingers, grasp.coverage, joints, strict=True)]
    report = finger_contacts_report(surface, gripper, grasp.gripper2object, grasp.joints,
                                    distance=distance)
    return [{"link": r.link, "coverage": r.coverage, "contact_centroid": _vec(r.centroid),
             "contact_normal": _vec(r.normal),
             "gap_mm": float(r.gap * 1e3) if np.isfinite(r.gap) else None, "joints": j}
            for r, j in zip(report, joints, strict=True)]


def _grasp_entry(rank: int, grasp: Grasp, gripper: Gripper, executable: bool,
                 surface: SurfaceDistance | None = None,
                 distance: float = 0.0015) -> dict[str, Any]:
    T = grasp.gripper2object
    return {
        "rank": rank,
        "pose": [[float(x) for x in row] for row in T],
        "position": [float(x) for x in T[:3, 3]],
        "quaternion_xyzw": [float(x) for x in quaternion_xyzw_from_matrix(T)],
        "joints": {n: float(v) for n, v in zip(gripper.joint_names, grasp.joints, strict=True)},
        "width": float(gripper.width(grasp.joints)) if gripper.has_width else None,
        "aperture": float(gripper.aperture(grasp.joints)),
        "fit_error_mm": float(grasp.fit_error * 1e3),
        "contact_score_mm": float(grasp.contact_score * 1e3),
        "contact_error_mm": {f.link: float(e * 1e3) for f, e in zip(
            gripper.fingers, grasp.contact_errors, strict=True)} if len(grasp.contact_errors)
        else None,
        "isf_fit_error_mm": (float(grasp.isf_fit_error * 1e3) if np.isfinite(grasp.isf_fit_error)
                             else None),
        "isf_converged": bool(grasp.fit.converged),
        "coverage": {f.link: float(c) for f, c in zip(gripper.fingers, grasp.coverage,
                                                      strict=True)},
        "collision_free": bool(grasp.collision_free),
        "executable": bool(executable),
        "opposition": float(grasp.opposition),
        "cluster": int(grasp.cluster),
        "sample": int(grasp.sample),
        "kept_fraction": float(grasp.kept_fraction),
        "penetration_mm": float(grasp.depth * 1e3),
        "isf_iterations": int(grasp.fit.iterations),
        "hold_force_n": float(grasp.hold_force) if np.isfinite(grasp.hold_force) else None,
        "fingers": _fingers_entry(grasp, gripper, surface, distance),
    } | ({} if grasp.placement is None else grasp.placement.to_json(gripper))


def grasps_document(result: PlanResult, gripper: Gripper, *, object_path: str | None,
                    scale: float, builtin: str | None = None, include_colliding: bool = False,
                    total_s: float | None = None) -> dict[str, Any]:
    """The grasps file as a dict (see module docstring)."""
    cfg = result.config
    grasps = list(result.grasps)
    if include_colliding:
        chosen = {id(g) for g in grasps}
        rest = [g for g in result.samples if id(g) not in chosen and np.isfinite(g.fit_error)]
        rest.sort(key=lambda g: (not g.collision_free, g.contact_score))
        grasps += rest
    n_free = result.n_collision_free
    plan_s = result.timing["plan_s"]
    from . import __version__
    from .settings import config_to_dict

    observed = result.scene.prepared.observed
    completed = 0 if observed is None else int(np.count_nonzero(~observed))

    def held(g: Grasp) -> bool:
        # the ranked grasps are executable; the cell's CellConfig.unheld="fallback" adds
        # ones that fail the hold check when none pass it
        return bool(g.hold_force <= cfg.max_hold_force)

    return {
        "format": FORMAT,
        "isfgrasp_version": __version__,
        "object": {"path": object_path, "scale": float(scale),
                   "frame": "object file coordinates after scale",
                   "completed_points": completed},
        "gripper": {"name": gripper.name,
                    "path": None if gripper.path is None else str(Path(gripper.path).resolve()),
                    "builtin": builtin},
        "config": {"samples": cfg.samples, "clusters": cfg.clusters, "alpha": cfg.fit.alpha,
                   "seed": cfg.seed, "outlier_distance_m": cfg.fit.outlier_distance,
                   "gamma": cfg.gamma, "levels": cfg.fit.levels,
                   "max_iterations": cfg.fit.max_iterations, "tolerance": cfg.fit.tolerance,
                   "delta_e": cfg.fit.delta_e, "penetration_weight": cfg.fit.penetration_weight,
                   "spacing_m": cfg.spacing, "clearance_m": cfg.clearance,
                   "min_coverage": cfg.min_coverage,
                   "preferred_coverage": cfg.preferred_coverage,
                   "coverage_distance_m": cfg.coverage_distance,
                   "grip_force_n": cfg.grip_force, "hold_safety": cfg.hold_safety,
                   "friction": cfg.friction, "contact_distance_m": cfg.contact_distance,
                   "rank_by": cfg.rank_by, "score_truncation_m": cfg.score_truncation},
        # every setting that changes the result: 'isfgrasp plan --replan FILE' repeats the run
        "settings": {"plan": config_to_dict(cfg),
                     "output": {"include_colliding": bool(include_colliding)}},
        "timing": {"preprocess_s": result.timing["preprocess_s"], "plan_s": plan_s,
                   "total_s": total_s if total_s is not None else
                   result.timing["preprocess_s"] + plan_s,
                   "per_collision_free_grasp_s": plan_s / n_free if n_free else None},
        "summary": {"samples": len(result.samples), "collision_free": n_free,
                    "executable": sum(held(g) for g in result.grasps),
                    "object_mass_kg": float(result.scene.mass)},
        "grasps": [_grasp_entry(i + 1, g, gripper, i < len(result.grasps) and held(g),
                                result.scene.surface, cfg.coverage_distance)
                   for i, g in enumerate(grasps)],
    }


def write_grasps(path: str | os.PathLike[str], document: dict[str, Any]) -> Path:
    """Write a grasps document as JSON, atomically."""
    return atomic_write_text(path, json.dumps(document, indent=1) + "\n")


def _real(value: Any) -> float | None:
    """``value`` as a finite float, or None if it is not a finite JSON number."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        x = float(value)
    except OverflowError:
        return None
    return x if np.isfinite(x) else None


def _pose(value: Any) -> NDArray[np.float64] | None:
    """A 4x4 list of finite numbers as an array, else None."""
    if not (isinstance(value, list) and len(value) == 4
            and all(isinstance(r, list) and len(r) == 4 for r in value)):
        return None
    rows = [[_real(x) for x in r] for r in value]
    if any(x is None for r in rows for x in r):
        return None
    return np.array(rows, dtype=np.float64)


def read_grasps(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a grasps file; raises :class:`GraspFileError` naming what is wrong.

    Checked: a readable JSON file of at most :data:`isfgrasp.validate.MAX_GRASPS_BYTES`,
    an object with ``format`` ``isfgrasp.grasps/1``, ``object`` and ``gripper`` objects,
    ``grasps`` a list of objects each with a finite 4x4 ``pose`` and ``joints`` mapping
    names to finite numbers.
    """
    fix = "give a grasps file written by 'isfgrasp plan'."
    p = input_file(path, error=GraspFileError, fix=fix, max_bytes=MAX_GRASPS_BYTES)
    try:
        doc = json.loads(p.read_bytes().decode("utf-8"))
    except RecursionError:
        raise GraspFileError("the JSON is nested too deeply to be a grasps file.", path=p,
                             fix=fix) from None
    except (OSError, UnicodeDecodeError, ValueError) as e:  # JSONDecodeError is a ValueError
        raise GraspFileError(f"cannot read JSON ({e})", path=p, fix=fix) from None
    return check_grasps(doc, path=p)


def check_grasps(doc: Any, *, path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Check a parsed grasps document (see :func:`read_grasps`); returns it unchanged.

    Raises
    ------
    GraspFileError
        Naming ``path`` (if given) and the field that is wrong.
    """
    p = path
    fix = "give a grasps file written by 'isfgrasp plan'."
    if not isinstance(doc, dict) or doc.get("format") not in READABLE_FORMATS:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise GraspFileError(f"format is {str(got)[:80]!r}, expected one of "
                             f"{READABLE_FORMATS!r}", path=p, field="format", fix=fix)
    for key, kind in (("object", dict), ("gripper", dict), ("grasps", list)):
        if key not in doc:
            raise GraspFileError("missing", path=p, field=key,
                                 fix="give a complete file written by 'isfgrasp plan'")
        if not isinstance(doc[key], kind):
            raise GraspFileError(f"must be a JSON {'object' if kind is dict else 'list'}, "
                                 f"got {type(doc[key]).__name__}", path=p, field=key, fix=fix)
    obj = doc["object"]
    if obj.get("path") is not None and not isinstance(obj["path"], str):
        raise GraspFileError("must be a string", path=p, field="object.path", fix=fix)
    if "scale" in obj and not ((s := _real(obj["scale"])) is not None and s > 0):
        raise GraspFileError(f"must be a positive finite number, got {str(obj['scale'])[:40]}",
                             path=p, field="object.scale", fix=fix)
    for key in ("name", "path", "builtin"):
        if doc["gripper"].get(key) is not None and not isinstance(doc["gripper"][key], str):
            raise GraspFileError("must be a string", path=p, field=f"gripper.{key}", fix=fix)
    for i, g in enumerate(doc["grasps"]):
        if not isinstance(g, dict):
            raise GraspFileError(f"must be a JSON object, got {type(g).__name__}", path=p,
                                 field=f"grasps[{i}]", fix="re-run 'isfgrasp plan'")
        if _pose(g.get("pose")) is None:
            raise GraspFileError("pose must be a finite 4x4 matrix", path=p,
                                 field=f"grasps[{i}].pose", fix="re-run 'isfgrasp plan'")
        joints = g.get("joints")
        if not (isinstance(joints, dict) and all(_real(v) is not None
                                                 for v in joints.values())):
            raise GraspFileError("joints must be an object of joint name -> finite number",
                                 path=p, field=f"grasps[{i}].joints",
                                 fix="re-run 'isfgrasp plan'")
    return doc
