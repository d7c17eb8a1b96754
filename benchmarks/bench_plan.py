"""Benchmark: the paper's Table I on the shared objects, plus a Fig. 4 error plot.

Plans 60 samples (paper defaults, seed 0) on every object of ``objects.json`` with the
``groove-y10`` gripper, on one core, and writes

- ``benchmarks/results/table1.md`` and ``table1.json``: collision-free / total samples,
  executable grasps, plan time (median of ``--repeats`` runs), preprocessing time,
  vertices, mean fit error of the collision-free samples that touch the part (and how
  many touch nothing), best grasp's fit error and
  coverage;
- ``benchmarks/results/fig4.png``: fit error over ISF iterations of the runs on one object.

With ``--cli`` each object is also planned once through the command line, as a user runs
it (``isfgrasp plan OBJECT --scale S --gripper G -o FILE``, a fresh process on one core),
and the plan time that the grasps file records is reported beside the in-process one: it
includes loading the compiled kernels from numba's cache on their first call.

Usage: ``python benchmarks/bench_plan.py [--shared ../shared] [--repeats 3] [--cli]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import atomic_write_text  # noqa: E402
from isfgrasp.objects import load_object  # noqa: E402
from isfgrasp.planner import PlanConfig, Planner  # noqa: E402

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--fig4-object", default="dwarf")
    ap.add_argument("--cli", action="store_true",
                    help="also plan each object once through the command line")
    args = ap.parse_args(argv)
    spec = json.loads((args.shared / "objects" / "objects.json").read_text())
    gripper = load_gripper(args.shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    cfg = PlanConfig(samples=args.samples, seed=0)
    rows = []
    histories = []
    # warm-up: compile (or load the cache of) the numba kernels before timing anything
    first = spec["objects"][0]
    Planner(gripper, PlanConfig(samples=2)).plan(
        load_object(args.shared / "objects" / first["file"], scale=first["scale"]))
    for o in spec["objects"]:
        obj = load_object(args.shared / "objects" / o["file"], scale=o["scale"])
        planner = Planner(gripper, cfg)
        t0 = time.perf_counter()
        scene = planner.prepare(obj)
        prep = time.perf_counter() - t0
        times, result = [], None
        for _ in range(args.repeats):
            result = planner.plan(scene)
            times.append(result.timing["plan_s"])
        assert result is not None
        free = [s for s in result.samples if s.collision_free]
        touching = [s.fit_error for s in free if np.isfinite(s.fit_error)]
        best = result.grasps[0] if result.grasps else None
        plan_s = statistics.median(times)
        row = {
            "object": o["name"], "stands_for": o.get("stands_for", ""),
            "vertices": len(obj.points), "samples_used": len(scene.prepared.points),
            "collision_free": len(free), "total": len(result.samples),
            "executable": len(result.grasps),
            "plan_s": plan_s, "preprocess_s": prep,
            "per_collision_free_grasp_s": plan_s / len(free) if free else None,
            # a collision-free sample that touches nothing (ISF kept no pairs) has no fit
            # error: counted apart, not averaged in as infinity
            "mean_fit_error_mm": float(np.mean(touching) * 1e3) if touching else None,
            "collision_free_touching_nothing": len(free) - len(touching),
            "best_fit_error_mm": best.fit_error * 1e3 if best else None,
            "best_coverage": [round(float(c), 3) for c in best.coverage] if best else None,
        }
        if args.cli:
            row["cli_plan_s"] = _cli_plan_s(args.shared / "objects" / o["file"], o["scale"],
                                            gripper.path, args.samples)
        rows.append(row)
        if o["name"] == args.fig4_object:
            histories = [s.fit.history for s in result.samples[:12]]
        print(f"{o['name']:22s} {row['collision_free']:2d}/{row['total']} free, "
              f"{row['executable']:2d} executable, plan {plan_s * 1e3:6.1f} ms, "
              f"prep {prep * 1e3:6.0f} ms, best {row['best_fit_error_mm'] or float('nan'):.2f} mm",
              flush=True)
    plans = [r["plan_s"] for r in rows]
    free_total = sum(r["collision_free"] for r in rows)
    summary = {
        "median_plan_s": statistics.median(plans), "mean_plan_s": statistics.mean(plans),
        "per_collision_free_grasp_s": sum(plans) / free_total if free_total else None,
        "objects_with_executable_grasp": sum(r["executable"] > 0 for r in rows),
        "objects_with_free_grasp_under_1_5mm": sum(
            r["best_fit_error_mm"] is not None and r["best_fit_error_mm"] <= 1.5 for r in rows),
        "objects": len(rows),
    }
    if args.cli:
        summary["median_cli_plan_s"] = statistics.median(r["cli_plan_s"] for r in rows)
    meta = {"python": sys.version.split()[0], "machine": platform.machine(),
            "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "samples": args.samples, "repeats": args.repeats,
            "load_after": [round(x, 2) for x in os.getloadavg()]}
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "table1.json", json.dumps(
        {"meta": meta, "summary": summary, "rows": rows}, indent=1) + "\n")
    lines = [
        "# Table I (paper) on the shared objects, gripper groove-y10",
        "",
        f"{meta['date']}, Python {meta['python']}, {meta['machine']}, one core; "
        f"{args.samples} samples, seed 0, plan time = median of {args.repeats} runs in one "
        f"process after a warm-up; load average after the run {meta['load_after']}"
        + ("; CLI: one `isfgrasp plan` per object, the plan time its grasps file records"
           if args.cli else "") + ".",
        "",
        "| object | collision-free / total | executable | plan (ms) | prep (ms) | vertices "
        "| mean fit error (mm), touching nothing | best grasp error (mm) | best coverage |"
        + (" plan via CLI (ms) |" if args.cli else ""),
        "|---|---|---|---|---|---|---|---|---|" + ("---|" if args.cli else ""),
    ]
    for r in rows:
        mfe = f"{r['mean_fit_error_mm']:.2f}" if r["mean_fit_error_mm"] is not None else "-"
        bfe = f"{r['best_fit_error_mm']:.2f}" if r["best_fit_error_mm"] is not None else "-"
        lines.append(f"| {r['object']} | {r['collision_free']}/{r['total']} | {r['executable']} "
                     f"| {r['plan_s'] * 1e3:.1f} | {r['preprocess_s'] * 1e3:.0f} "
                     f"| {r['vertices']} | {mfe}, {r['collision_free_touching_nothing']} "
                     f"| {bfe} | {r['best_coverage'] or '-'} |"
                     + (f" {r['cli_plan_s'] * 1e3:.0f} |" if args.cli else ""))
    per = summary["per_collision_free_grasp_s"]
    lines += ["", f"Median plan: {summary['median_plan_s'] * 1e3:.1f} ms; "
              f"per collision-free grasp: {per * 1e3 if per else float('nan'):.2f} ms; "
              f"objects with an executable grasp: {summary['objects_with_executable_grasp']}"
              f"/{summary['objects']}. Paper (Matlab): 2.33 s per plan, 64.4 ms per "
              "collision-free grasp."
              + (f" Median plan through the command line: {summary['median_cli_plan_s'] * 1e3:.0f}"
                 " ms." if args.cli else ""), ""]
    atomic_write_text(args.out / "table1.md", "\n".join(lines))
    if histories:
        from isfgrasp.render import plot_error_history

        plot_error_history(args.out / "fig4.png", histories,
                           title=f"ISF fit error, {args.fig4_object}, groove-y10")
    print("\n".join(lines[-2:]))
    return 0


def _cli_plan_s(path: Path, scale: float, gripper: Path | None, samples: int) -> float:
    """Plan time (s) that one ``isfgrasp plan`` run in a fresh process records."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "grasps.json"
        cmd = [sys.executable, "-c", "import sys; from isfgrasp.cli import main; "
               "sys.exit(main())", "plan", str(path), "--scale", repr(scale), "--gripper",
               str(gripper), "--samples", str(samples), "-o", str(out)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL,
                       env={**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"})
        return float(json.loads(out.read_text())["timing"]["plan_s"])


if __name__ == "__main__":
    sys.exit(main())
