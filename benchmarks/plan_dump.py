"""Dump the plans of the current code, and compare two dumps, to check that a change keeps
results identical.

``python benchmarks/plan_dump.py dump OUT.npz [--objects bunny dwarf ...] [--seeds 0 1]``
plans 60 samples with groove-y10 on the shared objects (in process, one core) and stores
every sample's pose, joints, scores and flags and the ranked grasps' sample order;
``python benchmarks/plan_dump.py compare A.npz B.npz [--atol 1e-9]`` reports the largest
difference of each field and exits 1 when any exceeds ``atol`` or an order differs.
Run the dump once per code version (e.g. with ``PYTHONPATH`` pointing at a git worktree).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
FIELDS = ("gripper2object", "joints", "width", "fit_error", "kept_fraction", "coverage",
          "collision_free", "depth", "cluster", "opposition", "hold_force", "contact_score",
          "contact_errors", "isf_fit_error", "isf_iterations")


def dump(out: Path, shared: Path, objects: list[str], seeds: list[int], samples: int) -> None:
    from isfgrasp.gripper import load_gripper
    from isfgrasp.objects import load_object
    from isfgrasp.planner import PlanConfig, Planner

    spec = {o["name"]: o for o in json.loads((shared / "objects" / "objects.json").read_text())
            ["objects"]}
    gripper = load_gripper(shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    arrays: dict[str, np.ndarray] = {}
    for name in objects:
        o = spec[name]
        obj = load_object(shared / "objects" / o["file"], scale=o["scale"])
        for seed in seeds:
            res = Planner(gripper, PlanConfig(samples=samples, seed=seed)).plan(obj)
            key = f"{name}/{seed}"
            for f in FIELDS:
                vals = [len(s.fit.history) if f == "isf_iterations" else getattr(s, f)
                        for s in res.samples]
                arrays[f"{key}/{f}"] = np.asarray(vals, dtype=np.float64)
            arrays[f"{key}/ranked"] = np.asarray([g.sample for g in res.grasps], np.int64)
            print(f"{key}: {len(res.grasps)} ranked, {res.n_collision_free} collision-free",
                  flush=True)
    np.savez(out, **arrays)  # type: ignore[arg-type]


def compare(a_path: Path, b_path: Path, atol: float) -> int:
    a, b = np.load(a_path), np.load(b_path)
    bad = sorted(set(a.files) ^ set(b.files))
    worst = 0.0
    for k in sorted(set(a.files) & set(b.files)):
        x, y = a[k], b[k]
        if x.shape != y.shape:
            bad.append(k)
            continue
        if k.endswith("/ranked"):
            if not np.array_equal(x, y):
                bad.append(k)
            continue
        with np.errstate(invalid="ignore"):  # inf - inf where both are inf
            diff = np.where((x == y) | (np.isnan(x) & np.isnan(y)), 0.0, np.abs(x - y))
        d = float(np.max(diff, initial=0.0))
        worst = max(worst, d)
        if d > atol:
            bad.append(f"{k} (max diff {d:.3g})")
    print(f"{len(a.files)} arrays compared; largest difference {worst:.3g}")
    for k in bad:
        print("DIFFERS:", k)
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("dump")
    d.add_argument("out", type=Path)
    d.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    d.add_argument("--objects", nargs="+", default=["bunny", "dragon", "dwarf", "clown",
                                                     "banana"])
    d.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    d.add_argument("--samples", type=int, default=60)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    c.add_argument("--atol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    if args.cmd == "dump":
        dump(args.out, args.shared, args.objects, args.seeds, args.samples)
        return 0
    return compare(args.a, args.b, args.atol)


if __name__ == "__main__":
    sys.exit(main())
