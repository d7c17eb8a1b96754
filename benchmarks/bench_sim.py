"""Benchmark: MuJoCo lift-and-shake test of isfgrasp's grasps against the antipodal baseline.

Plans 60 samples (seed 0) on every object of ``objects.json`` with the ``groove-y10``
gripper, once with :class:`~isfgrasp.planner.Planner` and once with
:func:`~isfgrasp.baseline.plan_antipodal` on the same :class:`~isfgrasp.planner.Scene`
(same budget, same settle/collision/coverage/ranking), simulates the top grasps of each
with :func:`isfgrasp.sim.simulate_grasps` (floating object, default :class:`SimConfig`,
10 N per finger) and writes, side by side,

- ``benchmarks/results/sim.md`` and ``sim.json``: success at the operating force of the
  top-1 grasp (fraction of objects; an object without any executable grasp counts as a
  failure) and of the top-N grasps (fraction of simulated grasps), median force margin
  (N), median slip (mm, deg) of the grasps that hold, simulation time per grasp, objects
  without an executable grasp; per-object rows; every simulated grasp in the JSON.

Usage: ``python benchmarks/bench_sim.py [--shared ../shared] [--objects bunny,dragon]
[--top 5] [--samples 60] [--no-margin] [--out DIR] [--merge DIR DIR]``.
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
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from isfgrasp.baseline import plan_antipodal  # noqa: E402
from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import grasps_document  # noqa: E402
from isfgrasp.objects import load_object  # noqa: E402
from isfgrasp.planner import PlanConfig, Planner  # noqa: E402
from isfgrasp.sim import SimConfig, report_dict, simulate_grasps  # noqa: E402

HERE = Path(__file__).resolve().parent
PLANNERS = ("isfgrasp", "antipodal")


def _median(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None and v == v]
    return statistics.median(finite) if finite else None


def _fmt(value: float | None, spec: str = ".2f") -> str:
    return "-" if value is None else format(value, spec)


def _reason_kind(reason: str | None) -> str:
    """A failure reason without its parenthesised details, for a tally."""
    return "held" if reason is None else reason.split(" (")[0].strip()[:80]


def _progress(name: str, planner: str) -> Any:
    def progress(i: int, n: int, r: Any) -> None:
        lift = r.lift
        what = (f"holds, margin {_fmt(lift.force_margin_n, '.3f')} N, slip "
                f"{lift.slip_mm:.2f} mm / {lift.slip_deg:.2f} deg" if lift.success
                else f"fails ({lift.reason})")
        print(f"  {name:22s} {planner:9s} [{i + 1}/{n}] rank {r.rank}: {what}, "
              f"{lift.sim_time_s:.2f} s + margin {lift.margin_time_s:.2f} s", flush=True)
    return progress


def _simulate(planner: str, result: Any, gripper: Any, path: Path, scale: float,
              args: argparse.Namespace, name: str) -> dict[str, Any]:
    """Simulate the top grasps of one plan; one model for all of them, or (when that
    model runs out of memory) one model per grasp."""
    doc = grasps_document(result, gripper, object_path=str(path), scale=scale, builtin=None)
    row: dict[str, Any] = {"executable": len(doc["grasps"]), "grasps": [], "notes": [],
                           "decomposition": [], "model_s": 0.0, "total_s": 0.0,
                           "models": 0, "fallback": None, "errors": []}
    if not doc["grasps"]:
        print(f"  {name:22s} {planner:9s} no executable grasp", flush=True)
        return row
    fit = {e["rank"]: e["fit_error_mm"] for e in doc["grasps"]}
    hold = {e["rank"]: e.get("hold_force_n") for e in doc["grasps"]}
    kw = {"object_path": path, "scale": scale, "gripper": gripper,
          "grip_force": args.grip_force, "margin": not args.no_margin,
          "progress": _progress(name, planner)}

    def add(report: Any) -> None:
        rd = report_dict(report)
        for e in rd["grasps"]:
            e["fit_error_mm"] = fit.get(e["rank"])
            e["predicted_hold_n"] = hold.get(e["rank"])
        row["grasps"] += rd["grasps"]
        row["notes"] += [n for n in rd["notes"] if n not in row["notes"]]
        row["decomposition"].append(rd["decomposition"])
        row["model_s"] += report.model_s
        row["total_s"] += report.total_s
        row["models"] += 1
        row["object_mass_kg"] = report.object_mass_kg

    try:
        add(simulate_grasps(doc, top=args.top, **kw))
        return row
    except MemoryError as exc:
        row["fallback"] = (f"one model per grasp: the model of all top-{args.top} grasps "
                           f"ran out of memory ({type(exc).__name__}: {exc})")
        print(f"  {name:22s} {planner:9s} {row['fallback']}", flush=True)
    except Exception as exc:  # a simulator failure is reported, not counted as a grasp's
        row["errors"].append(f"{type(exc).__name__}: {exc}")
        print(f"  {name:22s} {planner:9s} simulation failed: {row['errors'][-1]}", flush=True)
        return row
    for entry in doc["grasps"][:args.top]:
        try:
            add(simulate_grasps({**doc, "grasps": [entry]}, **kw))
        except Exception as exc:
            row["errors"].append(f"rank {entry['rank']}: {type(exc).__name__}: {exc}")
            print(f"  {name:22s} {planner:9s} rank {entry['rank']} simulation failed: "
                  f"{row['errors'][-1]}", flush=True)
    return row


def _top1(p: dict[str, Any]) -> dict[str, Any] | None:
    return next((g for g in p["grasps"] if g["rank"] == 1), None)


def _summary(rows: list[dict[str, Any]], planner: str) -> dict[str, Any]:
    per = [r[planner] for r in rows]
    grasps = [g for p in per for g in p["grasps"]]
    held = [g for g in grasps if g["success"]]
    top1 = [g for g in (_top1(p) for p in per) if g is not None]
    top1_held = [g for g in top1 if g["success"]]
    no_grasp = sum(p["executable"] == 0 for p in per)
    # an object with executable grasps whose rank 1 the simulator could not run is left
    # out of the top-1 fraction (a simulator failure says nothing about the grasp)
    not_simulated = sum(p["executable"] > 0 and _top1(p) is None for p in per)
    counted = len(per) - not_simulated
    total_s = sum(p["total_s"] for p in per)
    models = [p["model_s"] / p["models"] for p in per if p["models"]]
    return {
        "objects": len(per),
        "objects_without_executable_grasp": no_grasp,
        "objects_top1_not_simulated": not_simulated,
        "top1_held": len(top1_held),
        "top1_counted": counted,
        "top1_success": len(top1_held) / counted if counted else None,
        "topn_simulated": len(grasps),
        "topn_held": len(held),
        "topn_success": len(held) / len(grasps) if grasps else None,
        "median_force_margin_n_top1": _median([g["force_margin_n"] for g in top1_held]),
        "median_force_margin_n_topn": _median([g["force_margin_n"] for g in held]),
        "median_slip_mm": _median([g["slip_mm"] for g in held]),
        "median_slip_deg": _median([g["slip_deg"] for g in held]),
        "median_closing_motion_mm": _median([g["closing_motion_mm"] for g in held]),
        "median_sim_time_s": _median([g["sim_time_s"] for g in grasps if g["sim_time_s"]]),
        "median_margin_time_s": _median([g["margin_time_s"] for g in held]),
        "median_model_s": _median(models),
        "wall_s_per_grasp": total_s / len(grasps) if grasps else None,
        "failure_reasons": dict(Counter(_reason_kind(g["reason"]) for g in grasps
                                        if not g["success"])),
        "per_grasp_fallbacks": sum(p["fallback"] is not None for p in per),
        **_prediction(held),
        "simulator_errors": sum(len(p["errors"]) for p in per),
    }


def _object_cell(p: dict[str, Any], margin: bool) -> list[str]:
    if not p["executable"]:
        return ["0", "no grasp", "-", "-", "-"]
    g1 = _top1(p)
    held = [g for g in p["grasps"] if g["success"]]
    top1 = "sim error" if g1 is None else "holds" if g1["success"] else "fails"
    m1 = _fmt(g1["force_margin_n"], ".3f") if margin and g1 is not None else "-"
    mh = _fmt(_median([g["force_margin_n"] for g in held]), ".3f") if margin else "-"
    star = "*" if p["fallback"] else ""
    return [str(p["executable"]), top1 + star, m1, f"{len(held)}/{len(p['grasps'])}", mh]


def _git_commit() -> str | None:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, text=True,
                              capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "src"], cwd=HERE,
                               text=True, capture_output=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty src" if dirty else "")


def _limit_memory(gb: float) -> None:
    """Cap the address space, so that an oversized allocation raises MemoryError (and is
    reported) instead of waking the kernel's out-of-memory killer."""
    if gb <= 0:
        return
    try:
        import resource
    except ImportError:  # not on this platform
        return
    limit = int(gb * 2**30)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))


def _prediction(held: list[dict[str, Any]]) -> dict[str, Any]:
    """How the planner's predicted holding force compares with the simulated margin, over
    the grasps that hold and have both."""
    pairs = [(g["predicted_hold_n"], g["force_margin_n"]) for g in held
             if g.get("predicted_hold_n") is not None and g.get("force_margin_n") is not None]
    if len(pairs) < 3:
        return {"prediction_pairs": len(pairs), "prediction_spearman": None,
                "median_predicted_over_simulated": None}
    from scipy.stats import spearmanr

    pred, sim = np.array(pairs).T
    pos = (pred > 0) & (sim > 0)
    return {"prediction_pairs": len(pairs),
            "prediction_spearman": float(spearmanr(pred, sim).statistic),
            "median_predicted_over_simulated":
                float(np.median(pred[pos] / sim[pos])) if pos.any() else None}


def _table(summary: dict[str, Any], n: int, top: int, force: float) -> list[str]:
    s_i, s_a = summary["isfgrasp"], summary["antipodal"]

    def line(label: str, key: str, spec: str = ".3f") -> str:
        return f"| {label} | {_fmt(s_i[key], spec)} | {_fmt(s_a[key], spec)} |"

    def frac(s: dict[str, Any], held: str, of: str, rate: str) -> str:
        return f"{s[held]}/{s[of]} = {_fmt(s[rate])}"

    return [
        "| | isfgrasp | antipodal |",
        "|---|---|---|",
        f"| top-1 holds at {force:g} N (objects) | "
        f"{frac(s_i, 'top1_held', 'top1_counted', 'top1_success')} | "
        f"{frac(s_a, 'top1_held', 'top1_counted', 'top1_success')} |",
        f"| top-{top} hold at {force:g} N (simulated grasps) | "
        f"{frac(s_i, 'topn_held', 'topn_simulated', 'topn_success')} | "
        f"{frac(s_a, 'topn_held', 'topn_simulated', 'topn_success')} |",
        line(f"objects without an executable grasp (of {n}; top-1 failures)",
             "objects_without_executable_grasp", "d"),
        line("median force margin, top-1 that hold (N)", "median_force_margin_n_top1"),
        line(f"median force margin, top-{top} that hold (N)", "median_force_margin_n_topn"),
        line("median slip of grasps that hold (mm)", "median_slip_mm", ".2f"),
        line("median slip of grasps that hold (deg)", "median_slip_deg", ".2f"),
        line("median closing motion of grasps that hold (mm)", "median_closing_motion_mm",
             ".2f"),
        line(f"median sim time per grasp at {force:g} N (s)", "median_sim_time_s", ".2f"),
        line("median force-margin bisection per held grasp (s)", "median_margin_time_s",
             ".2f"),
        line("median model build, incl. convex decomposition (s)", "median_model_s", ".1f"),
        line("wall time per grasp, all included (s)", "wall_s_per_grasp", ".2f"),
        line("top-1 not simulated (simulator error)", "objects_top1_not_simulated", "d"),
        line("predicted holding force vs simulated margin: grasps compared",
             "prediction_pairs", "d"),
        line("  rank correlation (Spearman)", "prediction_spearman", ".2f"),
        line("  median predicted / simulated", "median_predicted_over_simulated", ".2f"),
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--objects", default=None,
                    help="comma-separated object names (default: all of objects.json)")
    ap.add_argument("--top", type=int, default=5)
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--grip-force", type=float, default=SimConfig().grip_force,
                    help="operating grip force per finger, N (default 10)")
    ap.add_argument("--no-margin", action="store_true",
                    help="skip the force-margin bisection (quick run)")
    ap.add_argument("--memory-limit-gb", type=float, default=14.0,
                    help="address-space cap of this process (0: none); an object whose "
                    "model needs more is simulated one grasp per model (default 14)")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    ap.add_argument("--merge", type=Path, nargs="+", default=None, metavar="DIR",
                    help="write the results of runs on disjoint object subsets (their "
                    "--out folders, e.g. run in parallel) as one, instead of simulating")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    commit = _git_commit()
    _limit_memory(args.memory_limit_gb)
    spec = json.loads((args.shared / "objects" / "objects.json").read_text())
    objects = spec["objects"]
    if args.objects:
        wanted = [w.strip() for w in args.objects.split(",") if w.strip()]
        known = {o["name"] for o in objects}
        unknown = sorted(set(wanted) - known)
        if unknown:
            ap.error(f"unknown objects {unknown}; known: {', '.join(sorted(known))}")
        objects = [o for o in objects if o["name"] in wanted]
    gripper = load_gripper(args.shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    cfg = PlanConfig(samples=args.samples, seed=0)
    margin = not args.no_margin
    rows = []
    parallel: list[float] = []
    if args.merge:
        order = {o["name"]: i for i, o in enumerate(objects)}
        for folder in args.merge:
            part = json.loads((folder / "sim.json").read_text())
            rows += part["rows"]
            parallel.append(float(part["meta"]["run_s"]))
        rows.sort(key=lambda r: order.get(r["object"], len(order)))
        objects = [o for o in objects if o["name"] in {r["object"] for r in rows}]
    for k, o in enumerate([] if args.merge else objects):
        print(f"[{k + 1}/{len(objects)}] {o['name']}: planning", flush=True)
        path = args.shared / "objects" / o["file"]
        obj = load_object(path, scale=o["scale"])
        planner = Planner(gripper, cfg)
        scene = planner.prepare(obj)
        results = {"isfgrasp": planner.plan(scene),
                   "antipodal": plan_antipodal(gripper, scene, plan_config=cfg)}
        row: dict[str, Any] = {"object": o["name"], "stands_for": o.get("stands_for", "")}
        for name in PLANNERS:
            row[name] = _simulate(name, results[name], gripper, path, o["scale"], args,
                                  o["name"])
        rows.append(row)
        cells = []
        for name in PLANNERS:
            c = _object_cell(row[name], margin)
            cells.append(f"{name} top-1 {c[1]} (margin {c[2]} N), top-{args.top} {c[3]}")
        print(f"{o['name']:22s} " + "; ".join(cells) +
              f"  [{(time.perf_counter() - t_start) / 60:.1f} min]", flush=True)

    summary = {name: _summary(rows, name) for name in PLANNERS}
    run_s = max(parallel) if parallel else time.perf_counter() - t_start
    sim_cfg = SimConfig(grip_force=args.grip_force)
    meta = {"python": sys.version.split()[0], "machine": platform.machine(),
            "cpus": os.cpu_count(), "date": time.strftime("%Y-%m-%d %H:%M"),
            "commit": commit, "gripper": "groove-y10", "samples": args.samples,
            "seed": 0, "top": args.top, "grip_force_n": args.grip_force,
            "friction": sim_cfg.friction, "mode": "floating", "margin": margin,
            "memory_limit_gb": args.memory_limit_gb, "run_s": run_s,
            "parallel_runs_s": parallel,
            "objects": [o["name"] for o in objects],
            "subset": len(objects) < len(spec["objects"])}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sim.json").write_text(json.dumps({"meta": meta, "summary": summary,
                                                   "rows": rows}, indent=1) + "\n")

    n = len(rows)
    subset = ("" if not meta["subset"] else
              f" **Subset of objects: {', '.join(meta['objects'])}.**")
    table = _table(summary, n, args.top, args.grip_force)
    lines = [
        "# Lift-and-shake simulation, isfgrasp vs antipodal baseline, gripper groove-y10",
        "",
        f"{meta['date']}, commit {meta['commit']}, Python {meta['python']}, "
        f"{meta['machine']}, {meta['cpus']} CPUs; {args.samples} samples, seed 0, one shared "
        f"Scene per object; top {args.top} grasps of each planner simulated in MuJoCo "
        f"(floating object, friction {sim_cfg.friction:g}, operating grip force "
        f"{args.grip_force:g} N per finger, lift 10 cm, shake ±30° about x and y); "
        f"{n} objects.{subset} Whole run {run_s / 60:.1f} min"
        + (f" (the longest of {len(parallel)} runs on disjoint objects, one core each; "
           f"{sum(parallel) / 60:.1f} min of runs)." if parallel else ".")
        + ("" if margin else " Force margins not computed (--no-margin)."),
        "",
        *table,
        "",
        "Top-1 success is over the objects and counts an object without any executable "
        "grasp as a failure (an object whose rank-1 grasp the simulator could not run at all "
        f"is left out and counted in the last row). Top-{args.top} success is over the grasps "
        f"simulated (an object with fewer than {args.top} executable grasps contributes "
        "fewer). Force margin: the smallest grip force per finger at which the grasp still "
        "holds (bisection); lower means the grasp needs less squeeze. Medians of margin, "
        "slip and closing motion are over the grasps that hold. Model build times include "
        "CoACD and the groove-fill check, cached per machine: a second run is faster.",
        "",
        "Failures by reason: isfgrasp "
        + (", ".join(f"{k}: {v}" for k, v in sorted(summary["isfgrasp"]["failure_reasons"]
                                                    .items())) or "none")
        + "; antipodal "
        + (", ".join(f"{k}: {v}" for k, v in sorted(summary["antipodal"]["failure_reasons"]
                                                    .items())) or "none")
        + ".",
        "",
        "## Per object",
        "",
        "Columns per planner: executable grasps, top-1 at the operating force, top-1 force "
        f"margin (N), top-{args.top} that hold, median force margin of those (N). `*`: "
        "simulated one grasp per model (see below).",
        "",
        "| object | isf exec | isf top-1 | isf top-1 margin | isf top-N | isf median margin "
        "| ap exec | ap top-1 | ap top-1 margin | ap top-N | ap median margin |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cells = _object_cell(r["isfgrasp"], margin) + _object_cell(r["antipodal"], margin)
        lines.append(f"| {r['object']} | " + " | ".join(cells) + " |")
    problems = [f"{r['object']} ({name}): {text}" for r in rows for name in PLANNERS
                for text in ([r[name]["fallback"]] if r[name]["fallback"] else [])
                + [f"simulator error: {e}" for e in r[name]["errors"]]]
    if problems:
        lines += ["", "Simulator problems:", ""] + [f"- {x}" for x in problems]
    notes = [f"{r['object']} ({name}): {note}" for r in rows for name in PLANNERS
             for note in r[name]["notes"]]
    if notes:
        lines += ["", "Simulation notes:", ""] + [f"- {x}" for x in notes]
    lines.append("")
    (args.out / "sim.md").write_text("\n".join(lines))
    print("\n".join(table))
    print(f"whole run {run_s:.0f} s; {args.out / 'sim.md'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
