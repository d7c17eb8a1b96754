"""Grasps planned in a cloud's frame, simulated with the true mesh placed in that frame.

``isfgrasp simulate grasps.json --object MESH --object-pose POSE.json``: POSE.json holds
the 4x4 object-to-cloud pose (a JSON list of 4 rows, metres) that places the true mesh
where the cameras saw the part. When the grasps file records a support plane
(``scene.table`` = ``[a, b, c, d]``, unit normal up, ``n . x + d = 0`` on the table),
the part rests on that table and every grasp is executed as the robot would
(:mod:`isfgrasp.sim.cell`): hand at the entry's ``pregrasp_pose`` with its
``open_joints``, straight along the approach to ``pose``, close, lift 10 cm against
gravity (minus the table normal). Before the hand moves the part lies still for
``rest_time``; a part that moves more than 1 mm or 2 degrees then is reported (it does
not rest where it lies: a wrong pose, or a pose that is not stable), and the grasp is
not executed.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from ..errors import GraspFileError, InputError
from ..frames import invert_pose
from .cell import (
    CellSim,
    CellSimConfig,
    ExecGrasp,
    ExecResult,
    build_cell_model,
    check_plane,
    check_pose,
    table_frame,
)
from .config import SimConfig
from .lift import LiftResult

if TYPE_CHECKING:
    from ..gripper import Gripper

__all__ = ["load_object_pose", "file_table", "entry_grasp", "simulate_on_table",
           "lift_result", "object_frame_entries", "contact_gap", "MAX_CONTACT_GAP_M"]

Array = NDArray[np.float64]
MAX_CONTACT_GAP_M = 0.004
"""The grasps' finger contacts lying a median distance further than this from the mesh
as placed: it is not the part they were planned on, in that place (see
:func:`contact_gap`). With the true pose the top five grasps' contacts of single views of
shared parts lay a median 0.2-1.8 mm from the mesh (a completed hidden side is about 1 mm
off); a banana moved 5 cm along its length, 4.6 mm. A part moved along a surface much
like itself is not noticed."""


def load_object_pose(pose: str | os.PathLike[str] | Sequence[Any] | Array) -> Array:
    """The object-to-cloud pose from a JSON file (a list of 4 rows) or an array.

    Raises
    ------
    InputError
        A missing or unparsable file, or not a finite rigid 4x4 (naming file and field).
    """
    if isinstance(pose, str | os.PathLike):
        path = Path(pose)
        try:
            value = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError("the object pose file does not exist.", path=path,
                             fix="write the 4x4 object-to-cloud pose as a JSON list of 4 "
                             "rows") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read the object pose as JSON ({exc}).", path=path,
                             fix="write a JSON list of 4 rows of 4 numbers") from None
        if isinstance(value, Mapping):  # {"pose": [...]} is accepted too
            if "pose" not in value:
                raise InputError("expected a list of 4 rows or an object with key 'pose'.",
                                 path=path, field="pose", fix="write [[...], [...], ...]")
            return check_pose(value["pose"], path=str(path), field_name="pose")
        return check_pose(value, path=str(path), field_name="(the 4x4 list)")
    return check_pose(pose, field_name="object_pose")


def file_table(doc: Mapping[str, Any], source: str | None) -> Array | None:
    """The grasps file's support plane ``scene.table`` (checked), or None."""
    scene = doc.get("scene")
    if scene is None:
        return None
    if not isinstance(scene, Mapping):
        raise GraspFileError("'scene' must be an object.", path=source, field="scene")
    table = scene.get("table")
    if table is None:
        return None
    return check_plane(table, path=source, field_name="scene.table")


def _joints(value: Any, names: tuple[str, ...], source: str | None, field: str) -> Array:
    try:
        if isinstance(value, Mapping):
            if set(value) != set(names):
                raise KeyError(sorted(value))
            q = np.array([float(value[n]) for n in names])
        else:
            q = np.asarray(value, dtype=np.float64).reshape(len(names))
    except (KeyError, TypeError, ValueError):
        raise GraspFileError(f"expected the joints {list(names)}, got {value!r}.", path=source,
                             field=field, fix="re-plan with this gripper") from None
    if not np.all(np.isfinite(q)):
        raise GraspFileError(f"joint values must be finite, got {value!r}.", path=source,
                             field=field)
    return q


def entry_grasp(entry: Mapping[str, Any], gripper: Gripper, world2table: Array, *,
                source: str | None = None, index: int = 0) -> tuple[ExecGrasp, list[str]]:
    """A grasps-file entry (poses in the cloud frame) as a grasp in the table frame, and
    notes; an entry without ``pregrasp_pose`` starts at the grasp pose (no approach)."""
    where = f"grasps[{index}]"
    pose = check_pose(entry.get("pose"), path=source, field_name=f"{where}.pose")
    q = _joints(entry.get("joints"), gripper.joint_names, source, f"{where}.joints")
    notes: list[str] = []
    pre = q_open = None
    if entry.get("pregrasp_pose") is not None:
        pre = check_pose(entry["pregrasp_pose"], path=source,
                         field_name=f"{where}.pregrasp_pose")
        if entry.get("open_joints") is not None:
            q_open = _joints(entry["open_joints"], gripper.joint_names, source,
                             f"{where}.open_joints")
        path = pose[:3, 3] - pre[:3, 3]
        a = entry.get("approach")
        if a is not None and np.linalg.norm(path) > 1e-9:
            try:
                av = np.asarray(a, dtype=np.float64).reshape(3)
            except (TypeError, ValueError):
                raise GraspFileError(f"approach must be 3 numbers, got {a!r}.", path=source,
                                     field=f"{where}.approach") from None
            cos = float(av @ path) / (np.linalg.norm(av) * np.linalg.norm(path) + 1e-300)
            if not math.isfinite(cos) or cos < math.cos(math.radians(5.0)):
                notes.append("the approach recorded differs from the pre-grasp-to-grasp "
                             "direction by more than 5 deg; the hand moves straight from the "
                             "pre-grasp to the grasp")
    return ExecGrasp(world2table @ pose, q, None if pre is None else world2table @ pre,
                     q_open), notes


def lift_result(r: ExecResult, grip_force: float, notes: Sequence[str] = ()) -> LiftResult:
    """An execution as a :class:`LiftResult` (no force margin, no closing motion)."""
    return LiftResult(
        success=r.success, force_margin_n=None, slip_mm=r.slip_mm, slip_deg=r.slip_deg,
        closing_motion_mm=math.nan, sim_time_s=r.sim_time_s, grip_force_n=grip_force,
        reason=r.reason, notes=(*notes, *r.notes), fingers_touching=r.fingers_touching,
        object2gripper_end=None if r.object2gripper_end is None else
        tuple(tuple(float(x) for x in row) for row in r.object2gripper_end),
        joints_end=None if r.joints_end is None else tuple(float(x) for x in r.joints_end))


def simulate_on_table(gripper: Gripper, mesh: trimesh.Trimesh, object2world: Array,
                      plane: Array, entries: Sequence[Mapping[str, Any]], *,
                      config: SimConfig, cell: CellSimConfig | None = None,
                      region: Any = None, free: Any = None, seed: int = 0,
                      cache: bool | str = True, source: str | None = None
                      ) -> tuple[list[LiftResult], dict[str, Any]]:
    """Execute each entry on the table (module docstring); ``(results, decompositions)``.
    ``region`` / ``free``: the object's decomposition region and free points (object
    frame)."""
    W2T = table_frame(plane)
    O2T = W2T @ object2world
    cm = build_cell_model(gripper, [mesh], config=config, regions=[region], frees=[free],
                          seed=seed, cache=cache)
    cell_cfg = (cell or CellSimConfig()).validate()
    out: list[LiftResult] = []
    nan = float("nan")
    for i, e in enumerate(entries):
        try:
            grasp, notes = entry_grasp(e, gripper, W2T, source=source, index=i)
        except InputError as exc:
            out.append(LiftResult(False, None, nan, nan, nan, 0.0, nan,
                                  f"cannot simulate: {exc}",
                                  fingers_touching=(False,) * len(gripper.fingers)))
            continue
        sim = CellSim(cm, config, cell_cfg)
        sim.set_part_pose(0, O2T)
        _, mm, deg = sim.rest_check()
        if mm > cell_cfg.max_rest_mm or deg > cell_cfg.max_rest_deg:
            out.append(LiftResult(
                False, None, nan, nan, nan, 0.0, config.grip_force,
                f"moved before contact: the part does not rest where it lies on the table "
                f"(it moved {mm:.1f} mm / {deg:.1f} deg before the hand came; check the "
                "object pose and the table)", notes=tuple(notes),
                fingers_touching=(False,) * len(gripper.fingers)))
            continue
        r = sim.execute(grasp)  # the part's body frame is the object frame
        out.append(lift_result(r, config.grip_force, notes))
    decs = {name: {"method": d.method, "threshold": d.threshold, "parts": len(d.parts),
                   "fill_mm": d.fill_m * 1e3, "passed": d.passed}
            for name, d in cm.decompositions.items()}
    if "part0" in decs:
        decs["object"] = decs.pop("part0")
    return out, decs


def object_frame_entries(entries: Sequence[Mapping[str, Any]], object2world: Array
                         ) -> list[dict[str, Any]]:
    """Entries with ``pose`` (cloud frame) moved into the object frame (floating mode)."""
    W2O = invert_pose(object2world)
    out = []
    for e in entries:
        d = dict(e)
        try:
            d["pose"] = (W2O @ np.asarray(e["pose"], dtype=np.float64).reshape(4, 4)).tolist()
        except (KeyError, TypeError, ValueError):
            pass
        out.append(d)
    return out


def contact_gap(mesh: trimesh.Trimesh, object2world: Array,
                entries: Sequence[Mapping[str, Any]]) -> float | None:
    """Median distance, metres, of the entries' finger contact centroids (``fingers[].
    contact_centroid``, the grasps' frame) from the surface of ``mesh`` placed by
    ``object2world``; None when no entry records one (a version-1 file)."""
    pts = []
    for e in entries:
        for f in e.get("fingers") or []:
            c = f.get("contact_centroid") if isinstance(f, Mapping) else None
            try:
                p = np.asarray(c, dtype=np.float64).reshape(3)
            except (TypeError, ValueError):
                continue
            if np.isfinite(p).all():
                pts.append(p)
    if not pts:
        return None
    W2O = invert_pose(object2world)
    local = np.asarray(pts) @ W2O[:3, :3].T + W2O[:3, 3]
    _, dist, _ = trimesh.proximity.closest_point(mesh, local)
    return float(np.median(dist))
