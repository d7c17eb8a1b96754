"""Benchmark: the mass of a part weighed from camera views, against its mesh's.

Each shared part lies on the table in its most probable stable pose (as in
``bench_cell.py``) and is seen by one camera at azimuth 0 and 90 degrees and by two cameras
(640 x 480, 60 degree field of view, 0.4 m, 45 degrees elevation, 0.5 mm noise).
:func:`isfgrasp.cell.observe` segments, completes and weighs it
(``tabletop.segment_mass``: heights over the table); beside it, on the same points, the
convex hull of the points and of their lowest quarter dropped onto the table (how parts
were weighed before). The figure is estimated / true mass (density 1000 kg/m^3 both).

Touching pairs: two parts side by side, the second moved along x until the meshes are
within 0.5 mm; they are mostly one segment, and the sum over the segments is compared with
the sum of the two. Single parts: the largest segment.

Writes ``benchmarks/results/mass.md`` and ``mass.json`` with the machine's load. Usage:
``python benchmarks/bench_mass.py [--shared ../shared]``.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from bench_cell import _load, resting_pose
from isfgrasp.cell import CellConfig, observe
from isfgrasp.io import atomic_write_text
from isfgrasp.objects import load_object
from isfgrasp.planner import PlanConfig
from isfgrasp.sim.pick import PickConfig, render_views
from isfgrasp.tabletop import height

HERE = Path(__file__).resolve().parent
TABLE = np.array([0.0, 0.0, 1.0, 0.0])
VIEWS = (("1 view az 0", 1, 0.0), ("1 view az 90", 1, 90.0), ("2 views az 0", 2, 0.0))
PAIRS = (("phillips_screwdriver", "banana"), ("power_drill", "toy_car"), ("bunny", "clown"),
         ("hand", "stuffed_toy"), ("dwarf", "bar_clamp"))


def hull_volume(points: np.ndarray) -> float:
    """The earlier estimate: the hull of the points and of their lowest quarter dropped
    onto the table."""
    h = height(TABLE, points)
    low = h <= h.min() + 0.25 * (h.max() - h.min())
    foot = points[low] - h[low, None] * TABLE[:3]
    return float(ConvexHull(np.concatenate([points, foot])).volume)


def weigh(meshes: list[trimesh.Trimesh], whole: bool) -> list[dict[str, Any]]:
    """Per view set: the height-map and hull estimates (kg) of the largest segment, or
    with ``whole`` the sum over the segments."""
    out = []
    for label, n, az in VIEWS:
        views = render_views(meshes, PickConfig(views=n, azimuth_deg=az), seed=0)
        obs = observe(views, CellConfig(plan=PlanConfig(samples=60, seed=0),
                                        table=tuple(TABLE)))
        big = int(np.argmax([s["points"] for s in obs.segments]))
        segs = range(len(obs.segments)) if whole else [big]
        out.append({"views": label, "segments": len(obs.segments),
                    "height_map_kg": sum(float(obs.segments[s]["mass_kg"]) for s in segs),
                    "hull_kg": sum(1000.0 * hull_volume(obs.points[obs.labels == s])
                                   for s in segs)})
    return out


def touching(a: trimesh.Trimesh, b: trimesh.Trimesh) -> trimesh.Trimesh:
    """``b`` moved along +x beside ``a`` until the two are within 0.5 mm."""
    # both are centred over the origin: at 0 they overlap, at ``hi`` they are apart
    lo, hi = 0.0, float(a.bounds[1, 0] - b.bounds[0, 0]) + 0.001
    mgr = trimesh.collision.CollisionManager()
    mgr.add_object("a", a)

    def gap(dx: float) -> float:
        m = b.copy()
        m.apply_translation([dx, 0.0, 0.0])
        return float(mgr.min_distance_single(m))

    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if gap(mid) > 0.0005:
            hi = mid
        else:
            lo = mid
    m = b.copy()
    m.apply_translation([hi, 0.0, 0.0])
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    shared = args.shared if args.shared.is_dir() else Path("/work/shared")
    objects = {o["name"]: o for o in
               json.loads((shared / "objects" / "objects.json").read_text())["objects"]}
    posed: dict[str, trimesh.Trimesh] = {}
    for name, o in objects.items():
        mesh = load_object(shared / "objects" / o["file"], scale=o["scale"]).mesh.copy()
        mesh.apply_transform(resting_pose(mesh))
        posed[name] = mesh
    single = []
    for name, mesh in posed.items():
        true = 1000.0 * abs(float(mesh.volume))
        single.append({"part": name, "true_kg": true, "runs": weigh([mesh], False)})
        print(name, flush=True)
    pairs = []
    for a, b in PAIRS:
        mb = touching(posed[a], posed[b])
        true = 1000.0 * (abs(float(posed[a].volume)) + abs(float(mb.volume)))
        pairs.append({"parts": [a, b], "true_kg": true, "runs": weigh([posed[a], mb], True)})
        print(a, b, flush=True)
    doc = {"machine": f"{platform.machine()}, {platform.python_version()}", "load": _load(),
           "command": "python benchmarks/bench_mass.py " + " ".join(sys.argv[1:]),
           "single": single, "pairs": pairs}
    atomic_write_text(args.out / "mass.json", json.dumps(doc, indent=1) + "\n")
    atomic_write_text(args.out / "mass.md", markdown(doc))


def markdown(doc: dict[str, Any]) -> str:
    def ratios(rows: list[dict[str, Any]], key: str) -> list[float]:
        return [r[key] / row["true_kg"] for row in rows for r in row["runs"]]

    lines = ["# Mass from camera views (isfgrasp.cell.observe)", "",
             f"{doc['machine']}; load {doc['load']}. Estimated / true mass, density 1000 "
             "kg/m^3; height map = `tabletop.segment_mass` (what the planner uses), hull = "
             "the convex hull of the same points and of their lowest quarter dropped onto "
             "the table (the earlier estimate).", "",
             "| part | true (g) | " + " | ".join(f"{v[0]}: height map / hull" for v in VIEWS)
             + " |", "|---|---|" + "---|" * len(VIEWS)]
    for row in doc["single"]:
        lines.append(f"| {row['part']} | {row['true_kg'] * 1e3:.1f} | " + " | ".join(
            f"{r['height_map_kg'] / row['true_kg']:.2f} / {r['hull_kg'] / row['true_kg']:.2f}"
            for r in row["runs"]) + " |")
    hm, hu = ratios(doc["single"], "height_map_kg"), ratios(doc["single"], "hull_kg")
    lines += ["", f"Single parts, all view sets: median ratio height map {np.median(hm):.2f} "
              f"(range {min(hm):.2f}-{max(hm):.2f}), hull {np.median(hu):.2f} "
              f"(range {min(hu):.2f}-{max(hu):.2f}).", "",
              "## Touching pairs (the sum over the segments; true = the sum of both)", "",
              "| parts | true (g) | segments | " + " | ".join(
                  f"{v[0]}: height map / hull" for v in VIEWS) + " |",
              "|---|---|---|" + "---|" * len(VIEWS)]
    for row in doc["pairs"]:
        lines.append(f"| {' + '.join(row['parts'])} | {row['true_kg'] * 1e3:.1f} | "
                     + ", ".join(str(r["segments"]) for r in row["runs"]) + " | "
                     + " | ".join(f"{r['height_map_kg'] / row['true_kg']:.2f} / "
                                  f"{r['hull_kg'] / row['true_kg']:.2f}" for r in row["runs"])
                     + " |")
    hm, hu = ratios(doc["pairs"], "height_map_kg"), ratios(doc["pairs"], "hull_kg")
    lines += ["", f"Pairs: median ratio height map {np.median(hm):.2f} (range {min(hm):.2f}-"
              f"{max(hm):.2f}), hull {np.median(hu):.2f} (range {min(hu):.2f}-{max(hu):.2f}).",
              ""]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
