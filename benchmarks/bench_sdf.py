"""Cross-check: the lift-and-shake test with convex parts against MuJoCo's native mesh SDFs.

The simulator collides convex parts (:mod:`isfgrasp.sim.decomposition`: fingers cut back
to their grooves, the object kept to its triangles near the grasps). MuJoCo can also
collide each mesh whole as a signed distance field (``geometry="sdf"``), exact for any
shape but much slower. This benchmark plans every object of ``objects.json`` with
``groove-y10`` (60 samples, seed 0, as ``bench_sim.py``), simulates isfgrasp's top grasps
both ways at the operating force, with the force margin, and writes side by side, per
grasp and in total, ``benchmarks/results/sdf.md`` and ``sdf.json``: agreement on success,
force margins (ratio SDF / convex), slip, closing motion and simulation time.

Usage: ``python benchmarks/bench_sdf.py [--shared ../shared] [--objects bunny,hand]
[--top 1] [--no-margin]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import grasps_document  # noqa: E402
from isfgrasp.objects import load_object  # noqa: E402
from isfgrasp.planner import PlanConfig, Planner  # noqa: E402
from isfgrasp.sim import report_dict, simulate_grasps  # noqa: E402

HERE = Path(__file__).resolve().parent
GEOMETRIES = ("convex", "sdf")


def _fmt(value: float | None, spec: str = ".3f") -> str:
    return "-" if value is None or value != value else format(value, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--objects", default=None, help="comma-separated names (default: all)")
    ap.add_argument("--top", type=int, default=1)
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--no-margin", action="store_true", help="skip the force-margin bisection")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()

    index = json.loads((args.shared / "objects" / "objects.json").read_text())
    objects = index["objects"] if isinstance(index, dict) else index
    if args.objects:
        wanted = set(args.objects.split(","))
        objects = [o for o in objects if o["name"] in wanted]
    gripper_path = args.shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml"
    gripper = load_gripper(gripper_path)
    planner = Planner(gripper, PlanConfig(samples=args.samples, seed=0))
    t_all = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for k, o in enumerate(objects):
        path = args.shared / "objects" / o["file"]
        scale = float(o.get("scale", 1.0))
        result = planner.plan(load_object(path, scale=scale))
        doc = grasps_document(result, gripper, object_path=str(path), scale=scale, builtin=None)
        row: dict[str, Any] = {"object": o["name"], "executable": len(doc["grasps"])}
        for geometry in GEOMETRIES:
            if not doc["grasps"]:
                row[geometry] = []
                continue
            t0 = time.perf_counter()
            report = simulate_grasps(doc, gripper=gripper, top=args.top,
                                     margin=not args.no_margin, geometry=geometry)
            entries = report_dict(report)["grasps"]
            for e in entries:
                e["model_s"] = report.model_s
            row[geometry] = entries
            print(f"[{k + 1}/{len(objects)}] {o['name']:22s} {geometry:6s} " + ", ".join(
                f"rank {e['rank']}: {'holds' if e['success'] else 'fails'} margin "
                f"{_fmt(e['force_margin_n'])} N slip {_fmt(e['slip_mm'], '.2f')} mm"
                for e in entries) + f"  [{time.perf_counter() - t0:.0f} s]", flush=True)
        rows.append(row)

    pairs = [(c, s) for r in rows for c, s in zip(r["convex"], r["sdf"], strict=True)]
    agree = sum(c["success"] == s["success"] for c, s in pairs)
    both = [(c, s) for c, s in pairs if c["success"] and s["success"]]
    ratios = [s["force_margin_n"] / c["force_margin_n"] for c, s in both
              if c.get("force_margin_n") and s.get("force_margin_n")]

    def med(values: list[float]) -> float | None:
        finite = [v for v in values if v == v]
        return statistics.median(finite) if finite else None

    summary = {
        "grasps": len(pairs), "success_agrees": agree,
        "holds_convex": sum(c["success"] for c, _ in pairs),
        "holds_sdf": sum(s["success"] for _, s in pairs),
        "median_margin_ratio_sdf_over_convex": med(ratios),
        "margin_ratio_range": [min(ratios), max(ratios)] if ratios else None,
        "median_slip_mm": {g: med([p[i]["slip_mm"] for p in both])
                           for i, g in enumerate(GEOMETRIES)},
        "median_sim_time_s": {g: med([p[i]["sim_time_s"] for p in pairs])
                              for i, g in enumerate(GEOMETRIES)},
    }
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, cwd=HERE, check=False).stdout.strip()
    except OSError:
        commit = ""
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "commit": commit,
            "python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "samples": args.samples, "top": args.top,
            "margin": not args.no_margin, "total_s": time.perf_counter() - t_all}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sdf.json").write_text(json.dumps({"meta": meta, "summary": summary,
                                                   "rows": rows}, indent=1))
    lines = [
        "# Lift-and-shake test: convex parts vs MuJoCo's native mesh SDF, gripper groove-y10",
        "",
        f"{meta['date']}, commit {commit}, Python {meta['python']}, {meta['machine']}, "
        f"{meta['cpus']} CPUs; {args.samples} samples, seed 0; isfgrasp's top {args.top} "
        f"grasp(s) per object simulated with each collision geometry (floating object, 10 N, "
        f"default SimConfig){', with force margin' if not args.no_margin else ''}. "
        f"Whole run {meta['total_s'] / 60:.1f} min.",
        "",
        "| | value |",
        "|---|---|",
        f"| grasps compared | {summary['grasps']} |",
        f"| same outcome (holds / fails) | {agree}/{len(pairs)} |",
        f"| hold, convex parts | {summary['holds_convex']}/{len(pairs)} |",
        f"| hold, SDF | {summary['holds_sdf']}/{len(pairs)} |",
        f"| median force margin SDF / convex (both hold) | "
        f"{_fmt(summary['median_margin_ratio_sdf_over_convex'], '.2f')} |",
        "| range of that ratio | " + (f"{min(ratios):.2f} - {max(ratios):.2f}" if ratios
                                      else "-") + " |",
        f"| median slip, convex / SDF (mm) | {_fmt(summary['median_slip_mm']['convex'], '.2f')}"
        f" / {_fmt(summary['median_slip_mm']['sdf'], '.2f')} |",
        f"| median sim time per grasp at 10 N, convex / SDF (s) | "
        f"{_fmt(summary['median_sim_time_s']['convex'], '.2f')} / "
        f"{_fmt(summary['median_sim_time_s']['sdf'], '.2f')} |",
        "",
        "## Per grasp",
        "",
        "| object | rank | convex | SDF | margin convex (N) | margin SDF (N) | slip convex "
        "(mm / deg) | slip SDF (mm / deg) | sim s convex / SDF |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        for c, s in zip(r["convex"], r["sdf"], strict=True):
            lines.append(
                f"| {r['object']} | {c['rank']} | {'holds' if c['success'] else 'fails'} | "
                f"{'holds' if s['success'] else 'fails'} | {_fmt(c['force_margin_n'])} | "
                f"{_fmt(s['force_margin_n'])} | {_fmt(c['slip_mm'], '.2f')} / "
                f"{_fmt(c['slip_deg'], '.2f')} | {_fmt(s['slip_mm'], '.2f')} / "
                f"{_fmt(s['slip_deg'], '.2f')} | {_fmt(c['sim_time_s'], '.1f')} / "
                f"{_fmt(s['sim_time_s'], '.1f')} |")
        if not r["convex"]:
            lines.append(f"| {r['object']} | - | no executable grasp | | | | | | |")
    (args.out / "sdf.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out / 'sdf.md'}; same outcome {agree}/{len(pairs)}, median margin "
          f"ratio SDF/convex {_fmt(summary['median_margin_ratio_sdf_over_convex'], '.2f')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
