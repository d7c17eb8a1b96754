"""Benchmark on the generalisation set (isfgrasp.genset), apart from the shared objects.

    python benchmarks/bench_genset.py run --samples 60      # -> results/genset_s60.json
    python benchmarks/bench_genset.py run --samples 1500 --two-finger-only   # the oracle
    python benchmarks/bench_genset.py report                # -> results/genset.md / .json

Two-finger grippers: the 60-sample top-1 grasp's worst-finger coverage against the best
worst-finger coverage among the executable grasps of the same planner with 1,500 samples
(the oracle); target: >= 80 % of the oracle's on >= 90 % of the parts. Three-finger
hands: among the parts that fit the hand (thinnest side within its aperture range, 2 mm
inside each end), the share that get an executable grasp with every finger covering
>= 15 % of its patch; target >= 80 %. Each run records the machine's load (uptime).
Parts and grippers are regenerated from the seed; nothing is tuned on them.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from isfgrasp import genset
from isfgrasp.gripper import Gripper, load_gripper
from isfgrasp.io import atomic_write_text
from isfgrasp.objects import ObjectData, object_from_mesh, object_from_points
from isfgrasp.planner import PlanConfig, Planner

RESULTS = Path(__file__).resolve().parent / "results"
PREFERRED = 0.15


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def aperture_range(g: Gripper) -> tuple[float, float]:
    corners = [np.array(c) for c in itertools.product(*zip(g.lower, g.upper, strict=True))]
    values = [g.aperture(c) for c in corners]
    return min(values), max(values)


def part_object(p: genset.GenPart) -> ObjectData:
    if p.mesh is not None:
        return object_from_mesh(p.mesh)
    assert p.points is not None
    return object_from_points(p.points)


def run_pair(g: Gripper, p: genset.GenPart, samples: int, seed: int) -> dict[str, Any]:
    cfg = PlanConfig(samples=samples, seed=seed,
                     viewpoint=None if p.viewpoint is None else tuple(p.viewpoint))
    planner = Planner(g, cfg)
    scene = planner.prepare(part_object(p))
    t0 = time.perf_counter()
    result = planner.plan(scene)
    plan_s = time.perf_counter() - t0
    worst = [float(np.min(gr.coverage)) for gr in result.grasps]
    return {"gripper": g.name, "part": p.name, "kind": p.kind, "samples": samples,
            "seed": seed, "thinnest_mm": p.thinnest * 1e3,
            "collision_free": result.n_collision_free, "executable": len(result.grasps),
            "top1_worst_coverage": worst[0] if worst else 0.0,
            "best_worst_coverage": max(worst) if worst else 0.0,
            "executable_preferred": int(sum(w >= PREFERRED for w in worst)),
            "top1_hold_force_n": (float(result.grasps[0].hold_force) if result.grasps
                                  else None),
            "preprocess_s": scene.preprocess_s, "plan_s": plan_s}


def cmd_run(args: argparse.Namespace) -> None:
    parts = genset.parts(args.seed)
    out = RESULTS / f"genset_s{args.samples}.json"
    rows: list[dict[str, Any]] = []
    if out.exists() and args.resume:
        rows = json.loads(out.read_text())["rows"]
    done = {(r["gripper"], r["part"]) for r in rows}
    start = time.time()
    two_names = [n for n, (p, _) in genset.GRIPPERS.items()
                 if not isinstance(p, genset.ThreeFingerParams)]
    with tempfile.TemporaryDirectory() as tmp:
        for name, (params, conv) in genset.GRIPPERS.items():
            g = load_gripper(genset.write_variant(params, conv, Path(tmp)))
            three = len(g.fingers) == 3
            if (args.two_finger_only and three) or (args.three_finger_only and not three):
                continue
            lo, hi = aperture_range(g)
            for i, p in enumerate(parts):
                if (name, p.name) in done:
                    continue
                if args.diagonal and not three and two_names[i % len(two_names)] != name:
                    continue
                fits = lo + 0.002 <= p.thinnest <= hi - 0.002
                if three and not fits:
                    rows.append({"gripper": name, "part": p.name, "kind": p.kind,
                                 "samples": args.samples, "fits": False,
                                 "thinnest_mm": p.thinnest * 1e3})
                    continue
                row = run_pair(g, p, args.samples, args.seed)
                row["fits"] = fits
                row["fingers"] = len(g.fingers)
                row["aperture_mm"] = [lo * 1e3, hi * 1e3]
                rows.append(row)
                print(f"{name:16s} {p.name:22s} top1 {row['top1_worst_coverage']:.3f} best "
                      f"{row['best_worst_coverage']:.3f} exec {row['executable']:3d} "
                      f"{row['plan_s']:.2f} s", file=sys.stderr, flush=True)
                atomic_write_text(out, json.dumps(
                    {"samples": args.samples, "seed": args.seed, "load_at_end": load(),
                     "wall_s": time.time() - start, "rows": rows}, indent=1) + "\n")
    atomic_write_text(out, json.dumps({"samples": args.samples, "seed": args.seed,
                                       "load_at_end": load(), "wall_s": time.time() - start,
                                       "rows": rows}, indent=1) + "\n")


def cmd_report(args: argparse.Namespace) -> None:
    base = json.loads((RESULTS / f"genset_s{args.samples}.json").read_text())
    oracle_file = RESULTS / f"genset_s{args.oracle_samples}.json"
    oracle = json.loads(oracle_file.read_text()) if oracle_file.exists() else {"rows": []}
    best = {(r["gripper"], r["part"]): r["best_worst_coverage"] for r in oracle["rows"]
            if "best_worst_coverage" in r}
    two = [r for r in base["rows"] if r.get("fingers") == 2]
    three = [r for r in base["rows"] if r.get("fingers", 3) == 3]
    lines = ["# Generalisation set (isfgrasp.genset)", "",
             f"Parts and grippers regenerated from seed {base['seed']}; planner defaults, "
             f"{args.samples} samples; oracle: the same planner with {args.oracle_samples} "
             "samples.", "",
             f"Load (1/5/15 min) at the end of the {args.samples}-sample run: "
             f"{base['load_at_end']} ({base['wall_s']:.0f} s wall); of the oracle run: "
             f"{oracle.get('load_at_end', 'n/a')} ({oracle.get('wall_s', float('nan')):.0f} s "
             "wall). 2-core machine shared with other jobs.", "",
             "## Two fingers: top-1 worst-finger coverage vs the oracle", "",
             "| gripper | part | top-1 (60) | oracle best | ratio | pass | executable | "
             "plan s |", "|---|---|---|---|---|---|---|---|"]
    passed, judged = 0, 0
    for r in two:
        o = best.get((r["gripper"], r["part"]))
        if o is None:
            ratio, ok = "n/a", "n/a"
        else:
            judged += 1
            good = r["top1_worst_coverage"] >= 0.8 * o - 1e-12
            passed += good
            ratio = f"{r['top1_worst_coverage'] / o:.2f}" if o > 0 else "-"
            ok = "yes" if good else "no"
        lines.append(f"| {r['gripper']} | {r['part']} | {r['top1_worst_coverage']:.3f} | "
                     f"{'n/a' if o is None else f'{o:.3f}'} | {ratio} | {ok} | "
                     f"{r['executable']} | {r['plan_s']:.2f} |")
    share2 = passed / judged if judged else float("nan")
    lines += ["", f"Pairs with top-1 >= 80 % of the oracle: {passed} / {judged} "
              f"({share2:.0%}); target >= 90 %: {'reached' if share2 >= 0.9 else 'NOT reached'}.",
              "", "## Three fingers: executable grasp with every finger >= 15 %", "",
              "| hand | part | thinnest mm | fits | executable | with every finger >= 15 % | "
              "top-1 worst | plan s |", "|---|---|---|---|---|---|---|---|"]
    fit_rows = [r for r in three if r.get("fits")]
    good3 = sum(r["executable_preferred"] > 0 for r in fit_rows)
    for r in three:
        if not r.get("fits"):
            lines.append(f"| {r['gripper']} | {r['part']} | {r['thinnest_mm']:.1f} | no | | | "
                         "| |")
            continue
        lines.append(f"| {r['gripper']} | {r['part']} | {r['thinnest_mm']:.1f} | yes | "
                     f"{r['executable']} | {r['executable_preferred']} | "
                     f"{r['top1_worst_coverage']:.3f} | {r['plan_s']:.2f} |")
    share3 = good3 / len(fit_rows) if fit_rows else float("nan")
    mesh_rows = [r for r in fit_rows if r["kind"] != "scan"]
    good3m = sum(r["executable_preferred"] > 0 for r in mesh_rows)
    share3m = good3m / len(mesh_rows) if mesh_rows else float("nan")
    lines += ["", f"Parts that fit and get such a grasp: {good3} / {len(fit_rows)} "
              f"({share3:.0%}); target >= 80 %: {'reached' if share3 >= 0.8 else 'NOT reached'}.",
              f"Meshes only (a single-view scan's far side, where a finger lands, is "
              f"completed, not seen): {good3m} / {len(mesh_rows)} ({share3m:.0%}).", ""]
    plan = [r["plan_s"] for r in base["rows"] if "plan_s" in r]
    if plan:
        lines += [f"Median {args.samples}-sample plan time over all pairs: "
                  f"{np.median(plan) * 1e3:.0f} ms (loaded machine, see above).", ""]
    atomic_write_text(RESULTS / "genset.md", "\n".join(lines))
    atomic_write_text(RESULTS / "genset.json", json.dumps({
        "samples": args.samples, "oracle_samples": args.oracle_samples,
        "two_finger_share_within_80pct_of_oracle": share2, "two_finger_pairs_judged": judged,
        "three_finger_share_preferred": share3, "three_finger_parts_fitting": len(fit_rows),
        "three_finger_share_preferred_meshes": share3m,
        "load": {"run": base["load_at_end"], "oracle": oracle.get("load_at_end")},
        "rows": base["rows"], "oracle_rows": oracle["rows"]}, indent=1) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run")
    run.add_argument("--samples", type=int, default=60)
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--two-finger-only", action="store_true")
    run.add_argument("--three-finger-only", action="store_true")
    run.add_argument("--resume", action="store_true", help="keep the pairs already in the file")
    run.add_argument("--diagonal", action="store_true",
                     help="two fingers: part i with two-finger gripper i mod n only")
    rep = sub.add_parser("report")
    rep.add_argument("--samples", type=int, default=60)
    rep.add_argument("--oracle-samples", type=int, default=1500)
    args = ap.parse_args()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (cmd_run if args.cmd == "run" else cmd_report)(args)


if __name__ == "__main__":
    main()
