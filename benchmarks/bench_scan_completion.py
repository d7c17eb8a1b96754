"""Benchmark: the hidden side of single-view scans with no table, against the true meshes.

Scans: the generalisation set's three scans (:func:`isfgrasp.genset.parts`, seeds 0-4: a
revolved, an extruded and a blended part each, ray-cast depth with 0.3 mm noise, no table)
and, made the same way, four cylinders and four boxes at random poses (seed 123). Each is
prepared as ``Planner.prepare`` prepares a cloud with its viewpoint and completed by
:func:`isfgrasp.completion.axis_mirror_completion`. Per scan: the points added, the median
signed distance of the completed points to the true mesh (positive outside the part), the
share within 1.5 mm of it, and the share of the true surface the camera did not see that
lies within 2 mm of a completed point.

Then the grasps (seed 0's scans, every gripper of the set, 60 samples): each executable
grasp planned on the scan, with ``PlanConfig.hidden_side`` "none" and "mirror", is settled on
the true mesh (``Planner.evaluate``: the fingers close onto the real part from the planned
palm pose) and counted as executable there or not.

Writes ``benchmarks/results/scan_completion.md`` and ``.json`` with the machine's load.
Usage: ``python benchmarks/bench_scan_completion.py``.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from pykdtree.kdtree import KDTree

from isfgrasp import genset
from isfgrasp.completion import axis_mirror_completion
from isfgrasp.frames import random_rotations
from isfgrasp.gripper import load_gripper
from isfgrasp.io import atomic_write_text
from isfgrasp.objects import object_from_mesh, object_from_points, prepare_object
from isfgrasp.planner import MAX_OPPOSITION, PlanConfig, Planner
from isfgrasp.visibility import SeenSpace, ViewDepth

RESULTS = Path(__file__).resolve().parent / "results"
SPACING = 0.0015


def scans() -> list[tuple[str, np.ndarray, np.ndarray, trimesh.Trimesh]]:
    out = []
    for seed in range(5):
        parts = genset.parts(seed)
        for p in parts[10:]:
            src = next(q for q in parts if q.kind == p.name.split("-")[-1])
            assert p.points is not None and p.viewpoint is not None and src.mesh is not None
            out.append((f"seed {seed} {p.name}", p.points, p.viewpoint, src.mesh))
    rng = np.random.default_rng(123)
    for k in range(4):
        for kind in ("cylinder", "box"):
            t = rng.uniform(0.013, 0.024)
            m = (trimesh.creation.cylinder(radius=t / 2, height=rng.uniform(2, 4) * t,
                                           sections=64) if kind == "cylinder" else
                 trimesh.creation.box(extents=[t, rng.uniform(1, 1.6) * t,
                                               rng.uniform(1.5, 3) * t]))
            T = np.eye(4)
            T[:3, :3] = random_rotations(rng, 1)[0]
            m.apply_transform(T)
            pts, eye = genset._scan(m, rng, 0.0003)
            out.append((f"{kind} {k}", pts, eye, m))
    return out


def completion_row(name: str, raw: np.ndarray, eye: np.ndarray,
                   mesh: trimesh.Trimesh) -> dict[str, Any]:
    prep = prepare_object(object_from_points(raw), spacing=SPACING, viewpoint=eye)
    seen = SeenSpace([ViewDepth(raw, eye)])
    cp, _, contra = axis_mirror_completion(prep.points, prep.normals, seen, spacing=SPACING)
    truth = prepare_object(object_from_mesh(mesh), spacing=SPACING).points
    near, _ = KDTree(prep.points).query(truth, k=1)
    hidden = truth[(seen.excess(truth) > 0.002) & (np.asarray(near) > 2.5 * SPACING)]
    row: dict[str, Any] = {"scan": name, "completed": int(len(cp)), "contradiction": contra}
    if len(cp):
        _, d, _ = trimesh.proximity.closest_point(mesh, cp)
        signed = np.where(mesh.contains(cp), -d, d)
        reach, _ = KDTree(cp).query(np.ascontiguousarray(hidden), k=1)
        row.update(signed_median_mm=float(np.median(signed) * 1e3),
                   within_1_5mm=float(np.mean(d < 0.0015)),
                   hidden_covered=float(np.mean(np.asarray(reach) < 0.002)))
    return row


def grasp_rows() -> list[dict[str, Any]]:
    parts = genset.parts(0)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, (params, conv) in genset.GRIPPERS.items():
            g = load_gripper(genset.write_variant(params, conv, Path(tmp)))
            for p in parts[10:]:
                src = next(q for q in parts if q.kind == p.name.split("-")[-1])
                assert p.points is not None and p.viewpoint is not None
                truth = Planner(g, PlanConfig())
                mesh_scene = truth.prepare(object_from_mesh(src.mesh))
                row: dict[str, Any] = {"gripper": name, "part": p.name}
                for side in ("none", "mirror"):
                    cfg = PlanConfig(samples=60, seed=0, viewpoint=tuple(p.viewpoint),
                                     hidden_side=side)
                    planner = Planner(g, cfg)
                    result = planner.plan(planner.prepare(object_from_points(p.points)))
                    held = [truth.evaluate(mesh_scene, x.gripper2object, x.joints, fit=x.fit)
                            .executable(1e-9, MAX_OPPOSITION, cfg.max_hold_force)
                            for x in result.grasps]
                    row[side] = {"executable": len(held), "held_on_mesh": int(sum(held)),
                                 "top1_held_on_mesh": bool(held[0]) if held else False}
                rows.append(row)
    return rows


def main() -> None:
    logging.disable(logging.WARNING)  # every scan would warn that it is completed
    t0 = time.time()
    comp = [completion_row(*s) for s in scans()]
    grasps = grasp_rows()
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    lines = ["# Single-view scans with no table: the completed hidden side", "",
             f"Load (1/5/15 min) at the end: {load} ({time.time() - t0:.0f} s wall).", "",
             "## Completed points against the true mesh", "",
             "| scan | added | contradiction | signed median mm | within 1.5 mm | "
             "unseen surface within 2 mm |", "|---|---|---|---|---|---|"]
    for r in comp:
        if r["completed"]:
            lines.append(f"| {r['scan']} | {r['completed']} | {r['contradiction']:.3f} | "
                         f"{r['signed_median_mm']:+.1f} | {r['within_1_5mm']:.2f} | "
                         f"{r['hidden_covered']:.2f} |")
        else:
            lines.append(f"| {r['scan']} | 0 | {r['contradiction']:.3f} | | | |")
    lines += ["", "Signed: positive outside the part.", "",
              "## Grasps planned on the scan, settled on the true mesh (seed 0, 60 samples)",
              "", "| gripper | part | none: executable / held on mesh / top-1 held | "
              "mirror: executable / held on mesh / top-1 held |", "|---|---|---|---|"]
    for r in grasps:
        a, b = r["none"], r["mirror"]
        lines.append(f"| {r['gripper']} | {r['part']} | {a['executable']} / "
                     f"{a['held_on_mesh']} / {'yes' if a['top1_held_on_mesh'] else 'no'} | "
                     f"{b['executable']} / {b['held_on_mesh']} / "
                     f"{'yes' if b['top1_held_on_mesh'] else 'no'} |")
    for side in ("none", "mirror"):
        n = sum(r[side]["executable"] for r in grasps)
        h = sum(r[side]["held_on_mesh"] for r in grasps)
        t = sum(r[side]["top1_held_on_mesh"] for r in grasps)
        lines.append(f"\n`hidden_side = \"{side}\"`: {n} executable grasps, {h} of them "
                     f"executable on the true mesh; the top-1 is on {t} of {len(grasps)} "
                     "pairs.")
    RESULTS.mkdir(parents=True, exist_ok=True)
    atomic_write_text(RESULTS / "scan_completion.md", "\n".join(lines) + "\n")
    atomic_write_text(RESULTS / "scan_completion.json", json.dumps(
        {"load": load, "completion": comp, "grasps": grasps}, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
