"""Benchmark: time of the robot cell's planning from one 640 x 480 depth view, on one core.

Each shared object rests on the table in its most probable stable pose and is rendered by
ray casting (640 x 480, 60 degree field of view, 0.4 m away, 45 degrees elevation, azimuth
0, 0.5 mm noise); :func:`isfgrasp.cell.plan_cell` plans on the view (``groove-y10``, 60
samples, seed 0, table found in the cloud) ``--repeat`` times after one warm-up. Reported
per object, medians: CPU seconds of this process (``time.process_time``, one thread: what
one core needs, whatever else the machine does) and wall seconds, split into
preprocessing of the view (:func:`isfgrasp.cell.observe`: fuse, thin, table, clean,
smooth and orient what is above it, parts, hidden sides, masses, unseen space), the scene
(lookup and collision structures) and planning (the 60 samples and the cell's checks).

Writes ``benchmarks/results/cell_time.md`` and ``cell_time.json`` with the machine's load.

Usage: ``python benchmarks/bench_cell_time.py [--objects a,b] [--repeat 3] [--out DIR]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from isfgrasp.camera import orbit_camera, render_depth  # noqa: E402
from isfgrasp.cell import CellConfig, plan_cell  # noqa: E402
from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import atomic_write_text  # noqa: E402
from isfgrasp.objects import load_object  # noqa: E402
from isfgrasp.planner import PlanConfig  # noqa: E402
from isfgrasp.views import preprocess_views, view_from_depth  # noqa: E402

HERE = Path(__file__).resolve().parent


def resting(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    transforms, probs = mesh.compute_stable_poses()
    m = mesh.copy()
    m.apply_transform(transforms[int(np.argmax(probs))])
    lo, hi = m.bounds
    m.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--objects", help="comma-separated names (default: all)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    objs = json.loads((args.shared / "objects" / "objects.json").read_text())["objects"]
    if args.objects:
        names = set(args.objects.split(","))
        objs = [o for o in objs if o["name"] in names]
    gripper = load_gripper(args.shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    table = trimesh.creation.box([0.6, 0.6, 0.02])
    table.apply_translation([0, 0, -0.01])
    cfg = CellConfig(plan=PlanConfig(samples=60, seed=0))
    load0 = os.getloadavg()
    rows = []
    for o in objs:
        mesh = resting(load_object(args.shared / "objects" / o["file"], scale=o["scale"]).mesh)
        cam = orbit_camera([0, 0, 0.01], 0.4, 45, 0.0)
        view = view_from_depth(render_depth([mesh, table], cam, noise_std=0.0005, seed=0))
        plan_cell(gripper, [view], cfg)  # warm-up: compiled kernels, link grids
        runs = []
        for _ in range(args.repeat):
            c0 = time.process_time()
            preprocess_views([view])  # the whole cloud, table and all, for comparison
            whole_cpu = time.process_time() - c0
            plan = plan_cell(gripper, [view], cfg)
            t = plan.timing
            runs.append({"whole_cloud_cpu_s": whole_cpu,
                         "views_cpu_s": t["views_cpu_s"],
                         "preprocess_views_cpu_s": t["observe_cpu_s"],
                         "scene_cpu_s": t["preprocess_cpu_s"] - t["observe_cpu_s"],
                         "plan_cpu_s": t["plan_cpu_s"], "plan_wall_s": t["plan_s"],
                         "total_cpu_s": t["preprocess_cpu_s"] + t["plan_cpu_s"],
                         "executable": len(plan.executable)})
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        med.update(object=o["name"], points=len(view.points))
        rows.append(med)
        print(json.dumps(med), flush=True)
    load1 = os.getloadavg()
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "python": platform.python_version(),
            "machine": platform.machine(), "cores": os.cpu_count(),
            "load_before": load0, "load_after": load1, "repeat": args.repeat}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "cell_time.json", json.dumps({"meta": meta, "rows": rows},
                                                              indent=1) + "\n")
    lines = ["# Robot cell: planning time from one 640 x 480 view, one core", "",
             f"{meta['date']}, Python {meta['python']}, {meta['machine']}, {meta['cores']} "
             f"cores, load average {load0[0]:.1f} before / {load1[0]:.1f} after; groove-y10, "
             f"60 samples; medians of {args.repeat} runs. CPU = this process's CPU seconds "
             "(one thread); wall times on a loaded machine are longer.", "",
             "Preprocess = `cell.observe`: fuse and thin the view, find the table, clean, "
             "smooth and orient what lies above it (views), then segment the parts, complete "
             "their hidden sides, weigh them and build the unseen-space images. Scene = the "
             "planner's lookup and collision structures. For comparison, "
             "`preprocess_views` on the whole cloud (table and all).", "",
             "| object | points | preprocess CPU (s) | of which views (s) | scene CPU (s) | "
             "plan CPU (s) | plan wall (s) | executable | whole cloud CPU (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['object']} | {r['points']} | {r['preprocess_views_cpu_s']:.3f} | "
                     f"{r['views_cpu_s']:.3f} | {r['scene_cpu_s']:.3f} | {r['plan_cpu_s']:.3f} | "
                     f"{r['plan_wall_s']:.2f} | {r['executable']:.0f} | "
                     f"{r['whole_cloud_cpu_s']:.3f} |")
    col = {k: statistics.median(r[k] for r in rows) for k in
           ("preprocess_views_cpu_s", "scene_cpu_s", "plan_cpu_s")}
    lines += ["", f"Median over objects: preprocess {col['preprocess_views_cpu_s']:.3f} s CPU "
              f"(target 0.5 s), scene {col['scene_cpu_s']:.3f} s, plan "
              f"{col['plan_cpu_s']:.3f} s CPU (target 1 s)."]
    atomic_write_text(args.out / "cell_time.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
