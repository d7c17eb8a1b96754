"""Benchmark: how far the completed hidden side lies from the true surface.

Each part lies on the table in its most probable stable pose (as in ``bench_cell.py``) and
is seen by one camera at azimuth 0 and at 90 degrees and by two cameras (640 x 480, 60
degree field of view, 0.4 m, 45 degrees elevation, 0.5 mm noise). The views are observed
(:func:`isfgrasp.cell.observe`, the table given) without completion; each part's seen
points are then completed by every variant below, and each completed point's signed
distance to the true mesh is measured (positive inside the part):

- ``ridge``: :func:`isfgrasp.completion.ridge_completion` as the cell runs it;
- ``ridge, crest middle``: the ridge at the middle of the crest (``vertex_band=0``) and
  every reflection kept where no camera saw free space (``drop_facing=False``), the
  completion before the parabola top and the facing test;
- ``mirror``: :func:`isfgrasp.completion.mirror_completion`.

Two sets, reported apart: the shared objects and the generalisation set
(:func:`isfgrasp.genset.parts`, seed 0; never tuned to).

Writes ``benchmarks/results/completion_error.md`` and ``.json`` with the machine's load.
Usage: ``python benchmarks/bench_completion_error.py [--shared ../shared]
[--set shared,genset]``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench_cell import _load, resting_pose  # noqa: E402  (this folder: the same stable pose)
from bench_completion import benchmark_parts  # noqa: E402  (this folder: the same parts)
from isfgrasp.cell import CellConfig, observe  # noqa: E402
from isfgrasp.completion import mirror_completion, ridge_completion  # noqa: E402
from isfgrasp.io import atomic_write_text  # noqa: E402
from isfgrasp.sim.pick import PickConfig, render_views  # noqa: E402

HERE = Path(__file__).resolve().parent
VIEWS = (("1 view az 0", 1, 0.0), ("1 view az 90", 1, 90.0), ("2 views az 0", 2, 0.0),
         ("2 views az 90", 2, 90.0))
VARIANTS = ("ridge", "ridge, crest middle", "mirror")
OFF = 0.0015  # a completed point farther than this from the true surface counts as off


def complete(variant: str, sp: Any, sn: Any, table: Any, seen: Any, cfg: CellConfig) -> Any:
    kw = {"spacing": cfg.plan.spacing, "tolerance": cfg.unseen_tolerance}
    if variant == "ridge":
        return ridge_completion(sp, sn, table, seen, **kw)[0]
    if variant == "ridge, crest middle":
        return ridge_completion(sp, sn, table, seen, vertex_band=0.0, drop_facing=False,
                                **kw)[0]
    return mirror_completion(sp, sn, table, seen, seed=cfg.plan.seed, **kw)[0]


def one(name: str, mesh: Any) -> dict[str, Any]:
    import trimesh

    posed = mesh.copy()
    posed.apply_transform(resting_pose(mesh))
    cfg = CellConfig(table=(0.0, 0.0, 1.0, 0.0), complete=False)
    row: dict[str, Any] = {"part": name}
    for label, n, az in VIEWS:
        views = render_views([posed], PickConfig(views=n, azimuth_deg=az), seed=0)
        try:
            obs = observe(views, cfg)
        except Exception as exc:  # a view that sees no part is a result here
            row[label] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        assert obs.table is not None
        for v in VARIANTS:
            done = [complete(v, obs.points[obs.labels == s], obs.normals[obs.labels == s],
                             obs.table, obs.seen, cfg) for s in range(len(obs.segments))]
            pts = np.concatenate(done) if done else np.zeros((0, 3))
            sd = (1e3 * trimesh.proximity.signed_distance(posed, pts)).tolist() if len(pts) \
                else []
            row[f"{label} / {v}"] = sd
    return row


def _stats(sd: list[float]) -> str:
    if not sd:
        return "0"
    a = np.asarray(sd)
    return (f"{len(a)}: {np.median(a):+.2f} / {np.median(np.abs(a)):.2f} / "
            f"{np.mean(np.abs(a) > OFF * 1e3):.0%}")


def markdown(sets: dict[str, list[dict[str, Any]]], meta: dict[str, Any]) -> str:
    out = ["# The completed hidden side against the true surface", "",
           "Each part in its most probable stable pose on the table; cameras 640 x 480, "
           "60 deg, 0.4 m, 45 deg elevation, 0.5 mm noise (two views: the second at the "
           "opposite azimuth); the table given. Cells: completed points: median signed "
           "distance (mm, + inside the part) / median distance (mm) / share farther than "
           f"{OFF * 1e3:g} mm.", "",
           f"Run: {meta['machine']}; load at start {meta['load_start']}, at end "
           f"{meta['load_end']}; wall {meta['total_s']:.0f} s. Command: `{meta['command']}`.",
           ""]
    for set_name, rows in sets.items():
        out += [f"## {set_name}", "", "| view set | " + " | ".join(VARIANTS) + " |",
                "|---|" + "---|" * len(VARIANTS)]
        for label, _, _ in VIEWS:
            cells = [_stats([x for r in rows for x in r.get(f"{label} / {v}", [])])
                     for v in VARIANTS]
            out.append(f"| {label} | " + " | ".join(cells) + " |")
        for n in (1, 2):
            labels = [lab for lab, k, _ in VIEWS if k == n]
            cells = [_stats([x for r in rows for lab in labels
                             for x in r.get(f"{lab} / {v}", [])]) for v in VARIANTS]
            out.append(f"| **{n} view{'s' if n > 1 else ''}, both azimuths** | "
                       + " | ".join(f"**{c}**" for c in cells) + " |")
        out += ["", "| part | " + " | ".join(f"{lab}: {v}" for lab, _, _ in VIEWS[:2]
                                              for v in VARIANTS[:2]) + " |",
                "|---|" + "---|" * 4]
        for r in rows:
            out.append(f"| {r['part']} | " + " | ".join(
                _stats(r.get(f"{lab} / {v}", [])) for lab, _, _ in VIEWS[:2]
                for v in VARIANTS[:2]) + " |")
        out.append("")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--set", default="shared,genset")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    logging.getLogger("isfgrasp").setLevel(logging.ERROR)  # the mass estimate's warning
    shared = args.shared if args.shared.is_dir() else Path("/work/shared")
    meta: dict[str, Any] = {"machine": f"{platform.machine()}, {platform.python_version()}",
                            "load_start": _load(), "command": "python benchmarks/"
                            "bench_completion_error.py " + " ".join(sys.argv[1:])}
    t0 = time.perf_counter()
    todo = benchmark_parts(shared, args.set.split(","))
    sets: dict[str, list[dict[str, Any]]] = {}
    for set_name, name, mesh in todo:
        sets.setdefault(set_name, []).append(one(name, mesh))
        print(set_name, name, flush=True)
        meta["total_s"] = time.perf_counter() - t0
        meta["load_end"] = _load()
        args.out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out / "completion_error.json",
                          json.dumps({"meta": meta, "sets": sets}) + "\n")
        atomic_write_text(args.out / "completion_error.md", markdown(sets, meta))


if __name__ == "__main__":
    main()
