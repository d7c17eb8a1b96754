"""Benchmark: does the top-1 grasp of the contact-score planner still hold? MuJoCo
lift-and-shake of the 60-sample top-1 grasp on the shared objects with ``groove-y10``
(no force-margin bisection; the full comparison with the antipodal baseline is
``bench_sim.py``).

Writes ``benchmarks/results/fit_sim.md`` and ``fit_sim.json``: per object the top-1's
worst-finger coverage, contact score, whether it holds at 10 N, slip, the failure reason
and the simulation time, with the machine's load.

Usage: ``python benchmarks/bench_fit_sim.py [--shared ../shared] [--objects a,b]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import atomic_write_text, grasps_document  # noqa: E402
from isfgrasp.objects import load_object  # noqa: E402
from isfgrasp.planner import PlanConfig, Planner  # noqa: E402
from isfgrasp.sim import report_dict, simulate_grasps  # noqa: E402

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--objects", default="", help="comma-separated names (default: all)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args(argv)
    spec = json.loads((args.shared / "objects" / "objects.json").read_text())
    objects = [o for o in spec["objects"]
               if not args.objects or o["name"] in args.objects.split(",")]
    gripper = load_gripper(args.shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    load_before = os.getloadavg()
    rows: list[dict[str, Any]] = []

    def write() -> None:
        meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(),
                "load_before": [round(x, 2) for x in load_before],
                "load_now": [round(x, 2) for x in os.getloadavg()]}
        atomic_write_text(args.out / "fit_sim.json",
                          json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
        held = sum(bool(r["holds"]) for r in rows)
        lines = ["# Top-1 grasp in the MuJoCo lift-and-shake test, groove-y10, 60 samples",
                 "", f"{meta['date']}, {meta['cpus']} cpus, load average {meta['load_before']}"
                 f" at the start, {meta['load_now']} at the end; 10 N per finger, no "
                 "force-margin bisection.", "",
                 "| object | top-1 worst coverage | contact score (mm) | holds | slip (mm) "
                 "| reason | sim (s) |", "|---|---|---|---|---|---|---|"]
        for r in rows:
            lines.append(f"| {r['object']} | {r['worst_coverage']:.3f} "
                         f"| {r['contact_score_mm']:.3f} | {'yes' if r['holds'] else 'no'} "
                         f"| {r['slip_mm'] if r['slip_mm'] is not None else '-'} "
                         f"| {r['reason'] or '-'} | {r['sim_s']:.0f} |")
        lines += ["", f"Top-1 holds on {held} of {len(rows)} objects run.", ""]
        atomic_write_text(args.out / "fit_sim.md", "\n".join(lines))

    for o in objects:
        path = args.shared / "objects" / o["file"]
        planner = Planner(gripper, PlanConfig(samples=60, seed=0))
        result = planner.plan(load_object(path, scale=o["scale"]))
        doc = grasps_document(result, gripper, object_path=str(path), scale=o["scale"])
        if not doc["grasps"]:
            rows.append({"object": o["name"], "worst_coverage": 0.0, "contact_score_mm": 0.0,
                         "holds": False, "slip_mm": None, "reason": "no executable grasp",
                         "sim_s": 0.0})
            write()
            continue
        top = doc["grasps"][0]
        t0 = time.perf_counter()
        rep = simulate_grasps(doc, object_path=path, scale=o["scale"], gripper=gripper, top=1,
                              margin=False)
        e = report_dict(rep)["grasps"][0]
        rows.append({"object": o["name"], "worst_coverage": min(top["coverage"].values()),
                     "contact_score_mm": top["contact_score_mm"], "holds": bool(e["success"]),
                     "slip_mm": e.get("slip_mm"), "reason": e.get("reason"),
                     "sim_s": time.perf_counter() - t0})
        print(json.dumps(rows[-1]), flush=True)
        write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
