"""Benchmark: how the hidden side is completed, compared side by side on the same views.

Each part lies on the table in its most probable stable pose (``trimesh``'s
``compute_stable_poses``) and is seen by one camera at azimuth 0 and at 90 degrees and by
two cameras (640 x 480, 60 degree field of view, 0.4 m, 45 degrees elevation, 0.5 mm
noise). Every view set is planned with :func:`isfgrasp.cell.plan_cell` (``groove-y10``, 60
samples, seed 0, the table given) once per completion (``CellConfig.completion``: ridge,
mirror, both, and none); the figure is the number of view sets that give an executable
grasp, beside the whole mesh planned on the table (what the geometry allows). No
simulation: ``bench_cell.py`` executes the top grasps in MuJoCo.

Two sets, reported apart: the shared objects (``objects.json``) and the generalisation set
(:func:`isfgrasp.genset.parts`, seed 0, the meshes; never tuned to).

Writes ``benchmarks/results/completion.md`` and ``completion.json`` with the machine's
load. Usage: ``python benchmarks/bench_completion.py [--shared ../shared]
[--set shared,genset] [--samples 60]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench_cell import _load, resting_pose  # noqa: E402  (this folder: the same stable pose)
from isfgrasp.cell import CellConfig, plan_cell, plan_on_table  # noqa: E402
from isfgrasp.genset import parts as genset_parts  # noqa: E402
from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import atomic_write_text  # noqa: E402
from isfgrasp.objects import load_object, object_from_mesh  # noqa: E402
from isfgrasp.planner import PlanConfig  # noqa: E402
from isfgrasp.sim.pick import PickConfig, render_views  # noqa: E402

HERE = Path(__file__).resolve().parent
METHODS = ("ridge", "mirror", "both", "none")
VIEWS = (("1 view az 0", 1, 0.0), ("1 view az 90", 1, 90.0), ("2 views az 0", 2, 0.0),
         ("2 views az 90", 2, 90.0))


def one(gripper: Any, name: str, mesh: Any, samples: int) -> dict[str, Any]:
    posed = mesh.copy()
    posed.apply_transform(resting_pose(mesh))
    table = (0.0, 0.0, 1.0, 0.0)
    row: dict[str, Any] = {"part": name, "height_mm": float(posed.extents[2] * 1e3),
                           "footprint_mm": [float(x * 1e3) for x in posed.extents[:2]]}
    for label, n, az in VIEWS:
        views = render_views([posed], PickConfig(views=n, azimuth_deg=az), seed=0)
        for m in METHODS:
            cfg = CellConfig(plan=PlanConfig(samples=samples, seed=0), table=table,
                             completion="ridge" if m == "none" else m, complete=m != "none")
            t0 = time.process_time()
            try:
                plan = plan_cell(gripper, views, cfg)
                got = {"grasps": len(plan.executable),
                       "completed": sum(s["completed_points"] for s in plan.segments)}
            except Exception as exc:  # a planner error is a result here
                got = {"grasps": 0, "error": f"{type(exc).__name__}: {exc}"}
            got["cpu_s"] = time.process_time() - t0
            row[f"{label} / {m}"] = got
    cfg = CellConfig(plan=PlanConfig(samples=samples, seed=0), table=table)
    row["mesh"] = {"grasps": len(plan_on_table(gripper, object_from_mesh(posed), table,
                                               cfg).executable)}
    return row


def markdown(sets: dict[str, list[dict[str, Any]]], meta: dict[str, Any]) -> str:
    out = ["# Completing the hidden side: view sets with an executable grasp", "",
           "Gripper groove-y10, 60 samples, seed 0, the table given; each part in its most "
           "probable stable pose; cameras 640 x 480, 60 deg, 0.4 m, 45 deg elevation, "
           "0.5 mm noise (two views: the second at the opposite azimuth). Planning only: "
           "`bench_cell.py` executes grasps in MuJoCo.", "",
           f"Run: {meta['machine']}; load at start {meta['load_start']}, at end "
           f"{meta['load_end']}; wall {meta['total_s']:.0f} s. Command: `{meta['command']}`.",
           ""]
    for set_name, rows in sets.items():
        out += [f"## {set_name}", "", "| view set | " + " | ".join(METHODS) + " |",
                "|---|" + "---|" * len(METHODS)]
        for label, _, _ in VIEWS:
            cells = []
            for m in METHODS:
                k = sum(r[f"{label} / {m}"]["grasps"] > 0 for r in rows)
                cells.append(f"{k} / {len(rows)}")
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        tot = {m: sum(r[f"{lab} / {m}"]["grasps"] > 0 for r in rows for lab, _, _ in VIEWS)
               for m in METHODS}
        n_all = len(rows) * len(VIEWS)
        out.append("| all | " + " | ".join(f"**{tot[m]} / {n_all}**" for m in METHODS) + " |")
        mesh_k = sum(r["mesh"]["grasps"] > 0 for r in rows)
        out += ["", f"The whole mesh on the table: {mesh_k} / {len(rows)} parts with an "
                "executable grasp.", "",
                "| part | height, footprint mm | " + " | ".join(
                    f"{lab} ({'/'.join(m[0] for m in METHODS)})" for lab, _, _ in VIEWS)
                + " | mesh |", "|---|---|" + "---|" * (len(VIEWS) + 1)]
        for r in rows:
            fp = r["footprint_mm"]
            cells = [" / ".join(str(r[f"{lab} / {m}"]["grasps"]) for m in METHODS)
                     for lab, _, _ in VIEWS]
            out.append(f"| {r['part']} | {r['height_mm']:.0f}, {fp[0]:.0f} x {fp[1]:.0f} | "
                       + " | ".join(cells) + f" | {r['mesh']['grasps']} |")
        out.append("")
    out.append("Cells of the part table: executable grasps per completion (r ridge, "
               "m mirror, b both, n none).")
    return "\n".join(out) + "\n"


def benchmark_parts(shared: Path, wanted: list[str]) -> list[tuple[str, str, Any]]:
    """``(set name, part name, mesh)`` of the shared objects (their ``objects.json`` scale)
    and of the generalisation set (seed 0), those of ``wanted`` ("shared", "genset")."""
    todo: list[tuple[str, str, Any]] = []
    if "shared" in wanted:
        spec = json.loads((shared / "objects" / "objects.json").read_text())["objects"]
        for o in spec:
            mesh = load_object(shared / "objects" / o["file"], scale=o["scale"]).mesh
            todo.append(("shared objects", o["name"], mesh))
    if "genset" in wanted:
        for p in genset_parts(0):
            if p.mesh is not None:
                todo.append(("generalisation set (seed 0)", p.name, p.mesh))
    return todo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--set", default="shared,genset")
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    shared = args.shared if args.shared.is_dir() else Path("/work/shared")
    gripper = load_gripper(shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    meta: dict[str, Any] = {"machine": f"{platform.machine()}, {platform.python_version()}",
                            "load_start": _load(), "command": "python benchmarks/"
                            "bench_completion.py " + " ".join(sys.argv[1:])}
    t0 = time.perf_counter()
    todo = benchmark_parts(shared, args.set.split(","))
    sets: dict[str, list[dict[str, Any]]] = {}
    for set_name, name, mesh in todo:
        row = one(gripper, name, mesh, args.samples)
        sets.setdefault(set_name, []).append(row)
        print(set_name, name, {k: v["grasps"] for k, v in row.items()
                               if isinstance(v, dict)}, flush=True)
        meta["total_s"] = time.perf_counter() - t0
        meta["load_end"] = _load()
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "completion.json",
                          json.dumps({"meta": meta, "sets": sets}, indent=1) + "\n")
        atomic_write_text(args.out / "completion.md", markdown(sets, meta))


if __name__ == "__main__":
    main()
