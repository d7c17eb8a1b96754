"""``isfgrasp plan`` in the robot cell: camera clouds or a mesh on a table.

``plan`` runs here when it is given several files, or any of ``--table``, ``--approach``,
``--approach-cone``, ``--camera-pose``, ``--viewpoint``, ``--crop``, ``--unseen``,
``--pregrasp-distance``, ``--completion``, ``--normal-fit``, ``--unheld``; otherwise
:mod:`isfgrasp.cli` plans on one object as before.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import InputError

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from .planner import PlanConfig

NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.I)

CELL_OPTIONS = ("table", "approach", "approach_cone", "camera_pose", "viewpoint", "crop",
                "unseen", "pregrasp_distance", "completion", "normal_fit", "unheld")


def accept_negative_numbers(parser: argparse.ArgumentParser) -> None:
    """Let ``parser`` read ``-1.6e-05`` (any float notation) as a value, not an option."""
    parser._negative_number_matcher = NUMBER  # type: ignore[attr-defined]


def cell_options(p: argparse.ArgumentParser) -> None:
    """The cell's options of ``plan``."""
    p.add_argument("--viewpoint", type=float, nargs=3, action="append", metavar=("X", "Y", "Z"),
                   help="camera position of a cloud (world frame, metres); once per cloud, "
                        "in order (default: the PCD VIEWPOINT / the camera pose)")
    p.add_argument("--camera-pose", type=Path, action="append", metavar="POSE.json",
                   help="a cloud in its camera's frame: JSON 4x4 camera-to-world pose (list "
                        "of 4 rows); once per cloud, in order")
    p.add_argument("--table", nargs="+", metavar="auto|none|A B C D",
                   help="support plane: 'auto' (found in the cloud), 'none', or A B C D with "
                        "A x + B y + C z + D = 0. Any cell option or a second cloud plans the "
                        "clouds as camera views, on 'auto' unless given; one cloud with none "
                        "is planned as a whole part")
    p.add_argument("--approach", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="world direction the hand moves in to the grasp (default: down onto "
                        "the table)")
    p.add_argument("--approach-cone", type=float, metavar="DEG",
                   help="largest angle between a grasp's approach and --approach (default 45)")
    p.add_argument("--pregrasp-distance", type=float, metavar="M",
                   help="pre-grasp back-off along the approach, metres (default 0.05)")
    p.add_argument("--unseen", choices=["allow", "reject"],
                   help="grasps entering space no camera saw free: ranked last and flagged "
                        "(allow, default) or dropped (reject)")
    p.add_argument("--completion", choices=["ridge", "mirror", "both", "none"],
                   help="how each part's hidden side is completed: each cross-section "
                        "reflected about its ridge (ridge, default), one vertical mirror "
                        "plane (mirror), their union (both), or not at all (none); with "
                        "--table none and one cloud, the plane through the part's axis "
                        "(see --hidden-side) unless none")
    p.add_argument("--normal-fit", choices=["quadric", "plane"],
                   help="the clouds' normals: of each point's local quadric (quadric, "
                        "default) or of its neighbours' plane (plane)")
    p.add_argument("--unheld", choices=["fallback", "drop"],
                   help="when no grasp passes the hold check: return those that pass every "
                        "other test, marked executable false (fallback, default), or none "
                        "(drop)")
    p.add_argument("--crop", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                   help="workspace box, world frame, metres")


def wants_cell(args: argparse.Namespace) -> bool:
    return len(args.object) > 1 or any(getattr(args, k, None) is not None for k in CELL_OPTIONS)


def _table(values: list[str] | None, default: str) -> Any:
    if values is None:
        return default
    if len(values) == 1 and values[0].lower() in ("auto", "none"):
        return values[0].lower()
    try:
        nums = [float(v) for v in values]
    except ValueError:
        nums = []
    if len(nums) != 4:
        raise InputError(f"--table {' '.join(values)!r} is not 'auto', 'none' or four numbers",
                         field="--table", fix="give --table auto, --table none or --table A B C D")
    return tuple(nums)


def _pose(path: Path) -> np.ndarray:
    from .camera import check_pose

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("file not found", path=path, field="--camera-pose",
                         fix="give a JSON file with the 4x4 camera-to-world pose") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"cannot read JSON ({e})", path=path, field="--camera-pose",
                         fix="give a JSON list of 4 rows of 4 numbers") from None
    if isinstance(data, dict):
        data = data.get("pose", data.get("camera2world"))
    try:
        arr = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (4, 4):
        raise InputError(f"pose has shape {arr.shape}, expected (4, 4)", path=path,
                         field="--camera-pose", fix="give a JSON list of 4 rows of 4 numbers")
    return check_pose(arr, "camera pose", path)


def run_cell_plan(args: argparse.Namespace, overrides: dict[str, Any] | PlanConfig) -> int:
    """``isfgrasp plan`` for the cell (see the module docstring)."""
    from .cell import CellConfig, cell_document, plan_cell, plan_on_table
    from .cli import resolve_gripper
    from .io import write_grasps
    from .objects import MESH_SUFFIXES, _resolve_scale, load_object
    from .planner import PlanConfig
    from .validate import check_outputs
    from .views import load_view

    t0 = time.perf_counter()
    files: list[Path] = list(args.object)
    check_outputs(**{"-o": args.output, "--image": args.image})  # before any work
    gripper, builtin = resolve_gripper(args.gripper)
    plan_cfg = overrides if isinstance(overrides, PlanConfig) else PlanConfig(
        samples=args.samples, clusters=args.clusters, seed=args.seed, **overrides)
    kw: dict[str, Any] = {"plan": plan_cfg}
    if args.approach is not None:
        kw["approach"] = tuple(args.approach)
    if args.approach_cone is not None:
        kw["approach_cone_deg"] = args.approach_cone
    if args.pregrasp_distance is not None:
        kw["pregrasp_distance"] = args.pregrasp_distance
    if args.unseen is not None:
        kw["unseen"] = args.unseen
    if args.completion == "none":
        kw["complete"] = False
    elif args.completion is not None:
        kw["completion"] = args.completion
    if args.normal_fit is not None:
        kw["normal_fit"] = args.normal_fit
    if args.unheld is not None:
        kw["unheld"] = args.unheld
    if args.crop is not None:
        kw["crop"] = (tuple(args.crop[:3]), tuple(args.crop[3:]))
    mesh_input = len(files) == 1 and files[0].suffix.lower() in MESH_SUFFIXES and \
        not _is_cloud_ply(files[0])
    if mesh_input:
        table = _table(args.table, "none")
        if isinstance(table, str):
            raise InputError("a mesh on a table needs its plane", field="--table",
                             fix="give --table A B C D (the mesh's frame), or plan it "
                                 "without cell options")
        obj = load_object(files[0], scale=args.scale, units=args.units)
        plan = plan_on_table(gripper, obj, table, CellConfig(**kw, table=table))
        lowest = plan.segments[0]["lowest_m"]
        if abs(lowest) > plan.config.table_band:  # a part lying on the table touches it
            log.warning("%s: its lowest point is %.1f mm %s the table %s; a part lying on "
                        "it touches it: check --table and the units", files[0],
                        abs(lowest) * 1e3, "above" if lowest > 0 else "below",
                        np.round(np.asarray(plan.table), 4).tolist())
        sources: list[str | None] = [str(files[0].resolve())]
        scale = obj.scale
    else:
        kw["table"] = _table(args.table, "auto")
        vps = args.viewpoint or []
        poses = args.camera_pose or []
        for name, given in (("--viewpoint", vps), ("--camera-pose", poses)):
            if given and len(given) != len(files):
                raise InputError(f"{len(given)} {name} for {len(files)} clouds", field=name,
                                 fix=f"give one {name} per cloud, in the clouds' order")
        views = []
        for i, f in enumerate(files):
            pose = _pose(poses[i]) if poses else None
            views.append(load_view(f, viewpoint=vps[i] if vps else None, camera_pose=pose,
                                   frame="camera" if pose is not None else "world",
                                   scale=args.scale, units=args.units))
        plan = plan_cell(gripper, views, CellConfig(**kw))
        sources = [str(f.resolve()) for f in files]
        scale = _resolve_scale(args.scale, args.units, None)
    if args.image is not None:
        from .render import render_grasps

        names = files[0].name + (f" + {len(files) - 1} more" if len(files) > 1 else "")
        render_grasps(args.image, plan.result, gripper, top=args.top,
                      title=f"{names} - {gripper.name}", table=plan.table)
    doc = cell_document(plan, gripper, sources=sources, builtin=builtin,
                        include_colliding=args.include_colliding,
                        total_s=time.perf_counter() - t0,
                        object_path=sources[0] if len(sources) == 1 else None, scale=scale)
    write_grasps(args.output, doc)
    s = doc["summary"]
    t = doc["timing"]
    segs = doc["scene"]["segments"]
    where = "above the table" if doc["scene"]["table"] is not None else "found"
    print(f"{len(files)} input(s): {len(segs)} part(s) {where}, {s['samples']} samples, "
          f"{s['collision_free']} collision-free, {s['executable']} executable grasps "
          f"written to {args.output}" + (f" (picture: {args.image})" if args.image else ""))
    print(f"time: preprocess {t['preprocess_s'] * 1e3:.0f} ms, plan {t['plan_s'] * 1e3:.0f} ms")
    if doc["grasps"]:
        b = doc["grasps"][0]
        print(f"best: part {b['segment']}, fit error {b['fit_error_mm']:.2f} mm, "
              + (f"width {b['width'] * 1e3:.1f} mm" if b.get("width") is not None else
                 f"aperture {b['aperture'] * 1e3:.1f} mm")
              + (", enters unseen space (" + ", ".join(b["unseen_links"]) + ")"
                 if b["in_unseen"] else ", all in seen free space")
              + ("" if b["executable"] else
                 "; it FAILS the hold check (none passed it; --unheld drop returns none)"))
    else:
        print("no executable grasp: try more --samples, a wider --approach-cone, or a second "
              "view")
    return 0


def _is_cloud_ply(path: Path) -> bool:
    """A PLY without faces is a cloud."""
    if path.suffix.lower() != ".ply":
        return False
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    text = head.split(b"end_header")[0].decode("latin-1")
    m = re.search(r"element\s+face\s+(\d+)", text)
    return m is None or int(m.group(1)) == 0
