"""The simulation report (``isfgrasp.simreport/1``): result types and JSON output.

One JSON document (UTF-8)::

    {"format": "isfgrasp.simreport/1",
     "grasps_file": "...", "mode": "floating" | "table",
     "object": {"path": ..., "scale": ..., "mass_kg": ...},
     "gripper": {"name": ..., "path": ...},
     "config": {...SimConfig...},
     "decomposition": {"finger_left": {"method": ..., "parts": 9, "fill_mm": 0.07, ...}, ...},
     "summary": {"simulated": 5, "success": 4, "median_force_margin_n": ..., ...},
     "timing": {"model_s": ..., "total_s": ...},
     "notes": [...],
     "grasps": [{"rank": 1, "success": true, "force_margin_n": 0.42, "slip_mm": 0.8,
                 "slip_deg": 1.2, "closing_motion_mm": 0.3, "sim_time_s": 0.5,
                 "grip_force_n": 10.0, "reason": null, "notes": [], ...,
                 "object2gripper_end": [[...4...], ...4 rows...],
                 "joints_end": {"finger_joint": 0.0093}}, ...]}

``object2gripper_end`` is the object frame's pose in the hand base frame (row-major 4x4,
translation in metres) at the end of the lift test at the operating force, or where that
trial stopped; ``joints_end`` the hand's joint values then. Both are null when nothing was
simulated (the start pose was rejected).

Lengths in millimetres where a key says ``_mm``, forces in newtons, times in seconds;
values that could not be measured are ``null``. Everything except the wall-clock times
(``sim_time_s``, ``margin_time_s``, ``timing``) is identical for identical inputs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..io import atomic_write_text
from .config import SimConfig
from .lift import LiftResult

__all__ = ["FORMAT", "GraspSimResult", "SimReport", "report_dict", "write_sim_report"]

FORMAT = "isfgrasp.simreport/1"

_TIMING_KEYS = ("sim_time_s", "margin_time_s")


@dataclass(frozen=True)
class GraspSimResult:
    """The simulation of one grasp of a grasps file.

    Attributes
    ----------
    rank : int
        The grasp's rank in the grasps file.
    lift : LiftResult
    planned_pose : (4, 4) float or None
        The grasps file's gripper pose in the object frame (None if unreadable); not
        written to the report (it is in the grasps file), kept for pictures.
    planned_joints : (k,) float or None
        The grasps file's joint values (``gripper.joint_names`` order), likewise.
    """

    rank: int
    lift: LiftResult
    planned_pose: np.ndarray | None = field(default=None, repr=False, compare=False)
    planned_joints: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def success(self) -> bool:
        return self.lift.success

    @property
    def force_margin_n(self) -> float | None:
        return self.lift.force_margin_n


@dataclass(frozen=True)
class SimReport:
    """Results of :func:`isfgrasp.sim.simulate_grasps`.

    Attributes
    ----------
    grasps : tuple of GraspSimResult
        In grasps-file order.
    grasps_file : str or None
    object_path : str
    scale : float
    object_mass_kg : float
    gripper_name : str
    gripper_path : str or None
    table : bool
    config : SimConfig
    decomposition : dict
        Per link (and ``"object"``): method, threshold, parts, fill_mm, passed.
    finger_links : tuple of str
        Link of each finger, the keys of ``fingers_touching``.
    joint_names : tuple of str
        The gripper's actuated joints, the keys of ``joints_end``.
    notes : tuple of str
    model_s, total_s : float
        Wall-clock time to build the model, and of the whole call.
    """

    grasps: tuple[GraspSimResult, ...]
    grasps_file: str | None
    object_path: str
    scale: float
    object_mass_kg: float
    gripper_name: str
    gripper_path: str | None
    table: bool
    config: SimConfig
    decomposition: dict[str, dict[str, Any]]
    finger_links: tuple[str, ...] = ()
    joint_names: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    model_s: float = 0.0
    total_s: float = 0.0


def _clean(value: Any) -> Any:
    """JSON-safe copy: NaN/inf -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _median(values: list[float]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.median(finite)) if finite else None


def report_dict(report: SimReport, *, timing: bool = True) -> dict[str, Any]:
    """The report as a JSON-ready dict; ``timing=False`` drops the wall-clock times (what
    remains is deterministic)."""
    entries = []
    for g in report.grasps:
        lift = dataclasses.asdict(g.lift)
        fingers = list(report.finger_links)
        if len(fingers) != len(g.lift.fingers_touching):
            fingers = [f"finger_{i}" for i in range(len(g.lift.fingers_touching))]
        entry: dict[str, Any] = {"rank": g.rank}
        entry.update(lift)
        entry["fingers_touching"] = dict(zip(fingers, g.lift.fingers_touching, strict=True))
        joints = g.lift.joints_end
        if joints is not None and len(report.joint_names) == len(joints):
            entry["joints_end"] = dict(zip(report.joint_names, joints, strict=True))
        if not timing:
            for key in _TIMING_KEYS:
                entry.pop(key)
        entries.append(entry)
    ok = [g for g in report.grasps if g.success]
    doc: dict[str, Any] = {
        "format": FORMAT,
        "grasps_file": report.grasps_file,
        "mode": "table" if report.table else "floating",
        "object": {"path": report.object_path, "scale": report.scale,
                   "mass_kg": report.object_mass_kg},
        "gripper": {"name": report.gripper_name, "path": report.gripper_path},
        "config": dataclasses.asdict(report.config),
        "decomposition": report.decomposition,
        "summary": {
            "simulated": len(report.grasps),
            "success": len(ok),
            "success_rate": len(ok) / len(report.grasps) if report.grasps else None,
            "median_force_margin_n": _median([g.lift.force_margin_n for g in ok
                                              if g.lift.force_margin_n is not None]),
            "median_slip_mm": _median([g.lift.slip_mm for g in ok]),
        },
        "notes": list(report.notes),
        "grasps": entries,
    }
    if timing:
        sim = [g.lift.sim_time_s for g in report.grasps if g.lift.sim_time_s > 0]
        doc["timing"] = {"model_s": report.model_s, "total_s": report.total_s,
                         "median_sim_time_s": _median(sim)}
    return dict(_clean(doc))


def write_sim_report(report: SimReport, path: str | os.PathLike[str]) -> Path:
    """Write the report as JSON (atomically); returns the path."""
    return atomic_write_text(path, json.dumps(report_dict(report), indent=1) + "\n")
