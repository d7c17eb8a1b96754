"""Benchmark: how well the best grasp's fingers mate with the part, 60 samples against a
1,500-sample oracle, on the shared objects with ``groove-y10``.

Per object it writes the worst-finger coverage of the 60-sample top-1 grasp, the best
worst-finger coverage among the 60-sample executable grasps, the same for the oracle (the
same planner with ``--oracle`` samples), the top-1's contact score and plan times, to
``benchmarks/results/fit.md`` and ``fit.json`` with the machine's load.

Usage: ``python benchmarks/bench_fit.py [--shared ../shared] [--oracle 1500] [--repeats 3]
[--objects bunny,dragon] [--tag NAME]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.objects import load_object  # noqa: E402
from isfgrasp.planner import Grasp, PlanConfig, Planner  # noqa: E402

HERE = Path(__file__).resolve().parent


def _worst(g: Grasp | None) -> float:
    return float(np.min(g.coverage)) if g is not None else 0.0


def _summary(grasps: list[Grasp]) -> dict[str, object]:
    top = grasps[0] if grasps else None
    return {
        "top1_worst_coverage": _worst(top),
        "best_worst_coverage": max((_worst(g) for g in grasps), default=0.0),
        "top1_contact_score_mm": (float(getattr(top, "contact_score", np.nan)) * 1e3
                                  if top is not None else None),
        "top1_fit_error_mm": float(top.fit_error) * 1e3 if top is not None else None,
        "top1_kept_fraction": float(top.kept_fraction) if top is not None else None,
        "executable": len(grasps),
        "executable_worst_ge_0_15": sum(_worst(g) >= 0.15 for g in grasps),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--oracle", type=int, default=1500, help="0: skip the oracle")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--objects", default="", help="comma-separated names (default: all)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--tag", default="fit", help="output file stem")
    ap.add_argument("--merge", type=Path, nargs="+", default=None, metavar="JSON",
                    help="combine the rows of earlier runs on disjoint objects")
    args = ap.parse_args(argv)
    spec = json.loads((args.shared / "objects" / "objects.json").read_text())
    if args.merge:
        parts = [json.loads(p.read_text()) for p in args.merge]
        meta = dict(parts[0]["meta"])
        meta["parts"] = [p["meta"] for p in parts]
        meta["load_before"] = parts[0]["meta"]["load_before"]
        meta["load_after"] = parts[-1]["meta"]["load_after"]
        meta["oracle"] = max(int(p["meta"]["oracle"]) for p in parts)
        meta["date"] = parts[-1]["meta"]["date"]
        by_object: dict[str, dict[str, object]] = {}
        for part in parts:  # later parts add to (and for the same seed repeat) earlier rows
            for r in part["rows"]:
                by_object.setdefault(str(r["object"]), {}).update(r)
        order = [o["name"] for o in spec["objects"]]
        rows = sorted(by_object.values(), key=lambda r: order.index(str(r["object"])))
        _write(args.out, args.tag, rows, meta)
        return 0
    objects = [o for o in spec["objects"]
               if not args.objects or o["name"] in args.objects.split(",")]
    gripper = load_gripper(args.shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    first = objects[0]
    Planner(gripper, PlanConfig(samples=2)).plan(  # warm-up: numba kernels
        load_object(args.shared / "objects" / first["file"], scale=first["scale"]))
    load_before = os.getloadavg()
    rows = []
    for o in objects:
        obj = load_object(args.shared / "objects" / o["file"], scale=o["scale"])
        planner = Planner(gripper, PlanConfig(samples=args.samples, seed=0))
        scene = planner.prepare(obj)
        times, cpu, result = [], [], None
        for _ in range(args.repeats):
            c0 = time.process_time()
            result = planner.plan(scene)
            cpu.append(time.process_time() - c0)
            times.append(result.timing["plan_s"])
        assert result is not None
        row: dict[str, object] = {"object": o["name"], "plan_s": statistics.median(times),
                                  "plan_cpu_s": statistics.median(cpu),
                                  **_summary(result.grasps)}
        if args.oracle:
            orc = Planner(gripper, PlanConfig(samples=args.oracle, seed=0)).plan(scene)
            s = _summary(orc.grasps)
            row.update({f"oracle_{k}": v for k, v in s.items()})
            row["oracle_plan_s"] = orc.timing["plan_s"]
        rows.append(row)
        print(json.dumps(row), flush=True)
        _write(args.out, args.tag, rows, _meta(args, load_before))  # so far
    return 0


def _meta(args: argparse.Namespace, load_before: tuple[float, ...]) -> dict[str, object]:
    load_after = os.getloadavg()
    return {"python": sys.version.split()[0], "machine": platform.machine(),
            "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "samples": args.samples, "oracle": args.oracle, "repeats": args.repeats,
            "load_before": [round(x, 2) for x in load_before],
            "load_after": [round(x, 2) for x in load_after]}


def _write(out: Path, tag: str, rows: list[dict[str, object]], meta: dict[str, object]) -> None:
    """Summarise ``rows`` and write ``<tag>.json`` and ``<tag>.md`` into ``out``."""
    top = [float(r["top1_worst_coverage"]) for r in rows]  # type: ignore[arg-type]
    summary: dict[str, object] = {
        "median_top1_worst_coverage": statistics.median(top),
        "median_best_worst_coverage": statistics.median(
            float(r["best_worst_coverage"]) for r in rows),  # type: ignore[arg-type]
        "median_plan_s": statistics.median(float(r["plan_s"]) for r in rows),  # type: ignore
        "median_plan_cpu_s": statistics.median(
            float(r["plan_cpu_s"]) for r in rows),  # type: ignore[arg-type]
        "objects": len(rows),
    }
    if meta["oracle"]:
        ran = [r for r in rows if r.get("oracle_best_worst_coverage") is not None]
        need = [r for r in ran if float(r["oracle_best_worst_coverage"]) >= 0.2]  # type: ignore
        summary["objects_with_oracle"] = len(ran)
        summary["objects_oracle_ge_0_2"] = len(need)
        summary["of_those_top1_ge_0_15"] = sum(
            float(r["top1_worst_coverage"]) >= 0.15 for r in need)  # type: ignore[arg-type]
    from isfgrasp.io import atomic_write_text

    atomic_write_text(out / f"{tag}.json",
                      json.dumps({"meta": meta, "summary": summary, "rows": rows}, indent=1)
                      + "\n")
    par = " (combined runs, see below)" if "parts" in meta else ""
    lines = [
        "# Contact fit of the best grasp, shared objects, gripper groove-y10",
        "",
        f"{meta['date']}, Python {meta['python']}, {meta['machine']}, {meta['cpus']} cpus "
        f"(one used); load average (1/5/15 min) {meta['load_before']} before, "
        f"{meta['load_after']} after{par}. "
        f"{meta['samples']} samples, seed 0, plan time = median of "
        f"{meta['repeats']} runs (wall; CPU time in the JSON); oracle: the same planner with "
        f"{meta['oracle']} samples.",
        "",
        *([("Combined from these runs (a later run's values replace an earlier one's for "
            "the same object): " + "; ".join(
                f"{m['date']}, {m['samples']} samples, oracle {m['oracle'] or 'not run'}, load "
                f"{m['load_before']} -> {m['load_after']}" for m in meta["parts"])  # type: ignore
            + "."), ""] if "parts" in meta else []),
        "Worst-finger coverage: the least, over the fingers, fraction of the patch within "
        "1.5 mm of the surface at the reported grasp. top-1: the first grasp of the file; "
        "best: the most among the executable grasps.",
        "",
        "| object | top-1 worst cov | best worst cov | top-1 score (mm) | top-1 fit err (mm) "
        "| plan (ms) | oracle top-1 | oracle best | oracle plan (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def f(v: object, fmt: str) -> str:
        return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt % v

    for r in rows:
        lines.append(
            f"| {r['object']} | {f(r['top1_worst_coverage'], '%.3f')} "
            f"| {f(r['best_worst_coverage'], '%.3f')} | {f(r['top1_contact_score_mm'], '%.3f')} "
            f"| {f(r['top1_fit_error_mm'], '%.3f')} | {float(r['plan_s']) * 1e3:.0f} "  # type: ignore
            f"| {f(r.get('oracle_top1_worst_coverage'), '%.3f')} "
            f"| {f(r.get('oracle_best_worst_coverage'), '%.3f')} "
            f"| {f(r.get('oracle_plan_s'), '%.1f')} |")
    lines += ["", "Summary: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                                        for k, v in summary.items()), ""]
    atomic_write_text(out / f"{tag}.md", "\n".join(lines))
    print("\n".join(lines[-2:]))


if __name__ == "__main__":
    sys.exit(main())
