"""Benchmark: the robot cell in MuJoCo -- grasps planned from depth views of parts on a table,
executed against the true mesh; sequential picking in clutter.

Single parts: every object of ``objects.json`` (its ``scale``) is put on the table in its
most probable stable pose (``trimesh``'s ``compute_stable_poses``) and settled by MuJoCo
(decomposed whole, at most 3 s); the settled pose is rendered and planned on. Before each
execution the part lies still for 0.3 s; one that moves more than 1 mm / 2 degrees is
reported. For
each camera azimuth (``--azimuths``, default 0 and 90 degrees) it is rendered by ray
casting (640 x 480, 60 degree field of view, 0.4 m, 45 degrees elevation, 0.5 mm noise),
once with one camera and once with a second camera at the opposite azimuth, and planned
with :func:`isfgrasp.cell.plan_cell` (``groove-y10``, 60 samples, seed 0, the table given).
Beside them, what the geometry allows: the whole mesh in the same pose planned with
:func:`isfgrasp.cell.plan_on_table`. The top-1 grasp of each is executed in MuJoCo
(:mod:`isfgrasp.sim.cell`: pre-grasp, straight approach, close at 10 N, lift 10 cm) on the
true mesh (decimated to 5,000 triangles when it has more; the deviation is reported), its
decomposition kept exact near all the top grasps of that part. A part that is not at rest
in that model (it moves more than 1 mm / 2 degrees in 0.3 s) is settled in it, rendered
and planned again there, and the model rebuilt exact near the grasps of both rounds.

Clutter: ``--scenes`` scenes of 3-5 parts drawn (seeded) from the objects, dropped and
picked with :func:`isfgrasp.sim.pick.pick` with one and with two cameras: parts cleared,
attempts per cleared part, the failure kinds.

Writes ``benchmarks/results/cell.md`` and ``cell.json`` with the machine's load.

Usage: ``python benchmarks/bench_cell.py [--shared ../shared] [--objects bunny,dragon]
[--azimuths 0,90] [--samples 60] [--scenes 3] [--first-scene 0] [--skip-single]
[--skip-clutter] [--clutter-views 1,2] [--completion ridge|mirror|both]
[--normal-fit quadric|plane] [--seed 0] [--retry-distance 0.005] [--out DIR]``;
``--seed`` seeds the single parts' views and planner (clutter scene ``k`` seeds its drop,
views and planner with ``k``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from isfgrasp.cell import CellConfig, plan_cell, plan_on_table  # noqa: E402
from isfgrasp.frames import make_pose  # noqa: E402
from isfgrasp.gripper import load_gripper  # noqa: E402
from isfgrasp.io import atomic_write_text  # noqa: E402
from isfgrasp.objects import load_object, object_from_mesh  # noqa: E402
from isfgrasp.planner import PlanConfig  # noqa: E402
from isfgrasp.sim.cell import CellSim, ExecGrasp, build_cell_model, pose_change  # noqa: E402
from isfgrasp.sim.pick import PickConfig, pick, pick_dict, render_views  # noqa: E402
from isfgrasp.sim.simulate import grasp_space  # noqa: E402

HERE = Path(__file__).resolve().parent


def _clean(x: Any) -> Any:
    """NaN and infinity as null, numpy values as Python ones (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"{a:.1f} / {b:.1f} / {c:.1f} (1 / 5 / 15 min), {os.cpu_count()} cores"


def resting_pose(mesh: Any) -> np.ndarray:
    """The most probable stable pose, its bounding box centred over the table origin."""
    transforms, probs = mesh.compute_stable_poses()
    T = np.asarray(transforms[int(np.argmax(probs))], dtype=np.float64)
    v = np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3]
    c = 0.5 * (v.min(axis=0) + v.max(axis=0))
    return make_pose(np.eye(3), [-c[0], -c[1], -v[:, 2].min()]) @ T


SIM_FACES = 5000


def sim_geometry(mesh: Any) -> tuple[Any, float]:
    """The mesh the simulation collides with: the true mesh, decimated (quadric, in the
    part's own frame) to ``SIM_FACES`` triangles when it has more (the exact decomposition
    near the grasps costs minutes per thousand triangles), and the largest distance of
    the true surface from it (mm, 20,000 samples each way)."""
    if len(mesh.faces) <= SIM_FACES:
        return mesh, 0.0
    import trimesh

    dec = mesh.simplify_quadric_decimation(face_count=SIM_FACES)
    a, _ = trimesh.sample.sample_surface(mesh, 5000, seed=0)
    b, _ = trimesh.sample.sample_surface(dec, 5000, seed=0)
    _, d1, _ = trimesh.proximity.closest_point(dec, a)
    _, d2, _ = trimesh.proximity.closest_point(mesh, b)
    return dec, 1e3 * float(max(np.max(d1), np.max(d2)))


def _top(plan: Any) -> tuple[ExecGrasp | None, dict[str, Any]]:
    t = plan.timing
    info = {"preprocess_s": t.get("preprocess_s"), "plan_s": t.get("plan_s"),
            "grasps": len(plan.grasps)}
    if not plan.grasps:
        return None, info
    g = plan.grasps[0]
    pl = g.placement
    info.update(in_unseen=bool(pl.in_unseen), risk=int(pl.risk), fragile_hold=bool(pl.fragile),
                push_sideways=bool(pl.sideways), pad_end=bool(pl.pad_end),
                shift_fragile=bool(pl.shift_fragile),
                hold_force_n=float(g.hold_force) if np.isfinite(g.hold_force) else None,
                held=bool(g.hold_force <= plan.config.plan.max_hold_force))
    return ExecGrasp(g.gripper2object, np.asarray(g.joints, dtype=np.float64), pl.pregrasp,
                     pl.open_joints), info


def plan_all(gripper: Any, mesh: Any, P: np.ndarray, azimuths: list[float], cfg: Any
             ) -> tuple[list[dict[str, Any]], list[ExecGrasp | None], Any]:
    """The part at ``P``: one and two views per azimuth planned with plan_cell, and the
    whole mesh with plan_on_table; ``(run infos, top grasps or None, posed mesh)``."""
    seed = cfg.plan.seed
    posed = mesh.copy()
    posed.apply_transform(P)
    runs: list[dict[str, Any]] = []
    grasps: list[ExecGrasp | None] = []
    for az in azimuths:
        for n in (1, 2):
            t0 = time.perf_counter()
            views = render_views([posed], PickConfig(views=n, azimuth_deg=az), seed=seed)
            try:
                g, info = _top(plan_cell(gripper, views, cfg))
            except Exception as exc:  # a planner error is a result here
                g, info = None, {"error": f"{type(exc).__name__}: {exc}"}
            info.update(mode=f"{n} view{'s' if n > 1 else ''}", azimuth=az,
                        wall_s=time.perf_counter() - t0, points=sum(len(v.points)
                                                                   for v in views))
            runs.append(info)
            grasps.append(g)
    t0 = time.perf_counter()
    g, info = _top(plan_on_table(gripper, object_from_mesh(posed), (0.0, 0.0, 1.0, 0.0), cfg))
    info.update(mode="mesh", azimuth=None, wall_s=time.perf_counter() - t0)
    runs.append(info)
    grasps.append(g)
    return runs, grasps, posed


def execution_model(gripper: Any, sim_mesh: Any,
                    sets: list[tuple[np.ndarray, list[ExecGrasp | None]]]) -> Any:
    """The cell model of the part, its decomposition exact near every grasp (``sets``:
    each part pose with the grasps planned at it)."""
    poses, qs = [], []
    for Pk, gk in sets:
        Pinv = np.linalg.inv(Pk)
        poses += [Pinv @ g.gripper2table for g in gk if g is not None]
        qs += [g.joints for g in gk if g is not None]
    region, free = grasp_space(gripper, sim_mesh, poses, qs) if poses else (None, None)
    return build_cell_model(gripper, [sim_mesh], regions=[region], frees=[free])


def single(gripper: Any, obj: dict[str, Any], shared: Path, azimuths: list[float],
           cfg: CellConfig) -> dict[str, Any]:
    """One part (a shared object, or ``obj["mesh"]``) settled on the table, seen and
    planned with ``cfg`` (its planner seed seeds the views too), each top grasp executed."""
    mesh = (obj["mesh"] if "mesh" in obj else
            load_object(shared / "objects" / obj["file"], scale=obj["scale"]).mesh)
    assert mesh is not None, obj["name"]
    sim_mesh, dev_mm = sim_geometry(mesh)
    P0 = resting_pose(mesh)
    # settled by physics (the part decomposed whole, as the pick run does): a stable pose
    # of the triangle mesh need not be one of the simulated part (a toy car rocks on its
    # wheels); the settled pose is the truth the cameras see and the hand meets
    t0 = time.perf_counter()
    whole = CellSim(build_cell_model(gripper, [sim_mesh]))
    whole.set_part_pose(0, P0)
    settle_s = whole.settle(max_time=3.0)
    P = whole.part_pose(0)
    settle_mm, settle_deg = pose_change(P0, P)
    settle_wall = time.perf_counter() - t0
    runs, grasps, posed = plan_all(gripper, mesh, P, azimuths, cfg)
    # one model per part: exact near every top grasp (object frame). A part at rest in the
    # coarse whole-part model need not be at rest in this one (a toy car rolls 1.7 mm on
    # wheels decomposed otherwise): then it is settled in this model, seen and planned
    # again there, and the model rebuilt exact near the grasps of both rounds
    t0 = time.perf_counter()
    cm = execution_model(gripper, sim_mesh, [(P, grasps)])
    rest = CellSim(cm)
    rest.set_part_pose(0, P)
    _, mm, deg = rest.rest_check()
    replanned = None
    # up to three rounds: a model rebuilt exact near the new grasps can again not hold the
    # part still (the seeded decomposition of a power drill rocked 2.9 degrees)
    sets = [(P, grasps)]
    rounds = 0
    while (mm > 1.0 or deg > 2.0) and rounds < 3:
        rounds += 1
        again = CellSim(cm)
        again.set_part_pose(0, P)
        again.settle(max_time=3.0)
        P2 = again.part_pose(0)
        if replanned is None:
            replanned = {"moved_mm": mm, "moved_deg": deg,
                         "settled_again": [float(x) for x in pose_change(P, P2)]}
        runs2, grasps2, posed = plan_all(gripper, mesh, P2, azimuths, cfg)
        sets.append((P2, grasps2))
        cm = execution_model(gripper, sim_mesh, sets)
        P, runs, grasps = P2, runs2, grasps2
        rest = CellSim(cm)
        rest.set_part_pose(0, P)
        _, mm, deg = rest.rest_check()
    if replanned is not None:
        replanned.update(rounds=rounds, final_rest=[float(mm), float(deg)])
    model_s = time.perf_counter() - t0
    for info, g in zip(runs, grasps, strict=True):
        if g is None:
            info.update(success=False, kind="no_grasp", reason=info.get("error",
                                                                        "no grasp planned"))
            continue
        sim = CellSim(cm)
        sim.set_part_pose(0, P)
        _, m2, d2 = sim.rest_check()
        if m2 > 1.0 or d2 > 2.0:
            info.update(success=False, kind="moved_before_contact",
                        reason=f"the part moved {m2:.1f} mm / {d2:.1f} deg at rest")
            continue
        r = sim.execute(g)
        info.update(success=r.success, kind=r.kind, reason=r.reason, slip_mm=r.slip_mm,
                    sim_s=r.sim_time_s, notes=list(r.notes))
    d = cm.decompositions["part0"]
    return {"object": obj["name"], "rest_mm": mm, "rest_deg": deg, "model_s": model_s,
            "height_mm": float(posed.bounds[1, 2] * 1e3),
            "footprint_mm": [float(x * 1e3) for x in posed.extents[:2]],
            "fill_mm": d.fill_m * 1e3, "decomposition": d.method, "runs": runs,
            "sim_faces": len(sim_mesh.faces), "faces": len(mesh.faces),
            "sim_mesh_deviation_mm": dev_mm,
            "settle": {"simulated_s": settle_s, "moved_mm": settle_mm, "moved_deg": settle_deg,
                       "wall_s": settle_wall}, "replanned": replanned}


def _rate(rows: list[dict[str, Any]], mode: str) -> tuple[int, int]:
    runs = [r for row in rows for r in row["runs"] if r["mode"] == mode]
    return sum(bool(r.get("success")) for r in runs), len(runs)


def clutter(gripper: Any, objects: list[dict[str, Any]], shared: Path, scenes: int,
            views: list[int], cfg: CellConfig, save: Any, first: int = 0,
            retry_distance: float = PickConfig.retry_distance) -> list[dict[str, Any]]:
    """Scenes ``first`` .. ``scenes - 1`` picked with ``cfg`` (and ``retry_distance``),
    scene ``k`` planning with seed ``k``."""
    rng = np.random.default_rng(0)
    out = []
    for s in range(scenes):
        n = int(rng.integers(3, 6))
        chosen = [objects[int(i)] for i in rng.choice(len(objects), n, replace=False)]
        parts = [(shared / "objects" / o["file"], o["scale"]) for o in chosen]
        if s < first:  # drawn, so that scene k is the same whichever scenes run
            continue
        for v in views:
            t0 = time.perf_counter()
            report = pick(parts, gripper, views=v, seed=s,
                          config=PickConfig(retry_distance=retry_distance),
                          cell_config=replace(cfg, plan=replace(cfg.plan, seed=s)))
            doc = pick_dict(report)
            doc["scene"] = s
            doc["views"] = v
            doc["wall_s"] = time.perf_counter() - t0
            out.append(doc)
            save(out)
            print(f"scene {s} ({n} parts), {v} view(s): cleared {report.cleared} in "
                  f"{len(report.attempts)} attempts", flush=True)
    return out


def markdown(rows: list[dict[str, Any]], scenes: list[dict[str, Any]],
             metas: dict[str, dict[str, Any]]) -> str:
    lines = ["# The robot cell in MuJoCo", "",
             "Gripper groove-y10, grip force 10 N, friction 0.5; plan_cell with the table "
             "given; cameras 640 x 480, 60 deg, 0.4 m, 45 deg elevation, 0.5 mm "
             "noise (two views: the second at the opposite azimuth). The top grasp is "
             "executed in MuJoCo against the true mesh: pre-grasp, straight approach, close, "
             "lift 10 cm.", ""]
    for section, meta in metas.items():
        lines += [f"Run ({section}): {meta['machine']}; load at start {meta['load_start']}, "
                  f"at end {meta['load_end']}. Command: `{meta['command']}`; wall time "
                  f"{meta['total_s']:.0f} s; {meta['samples']} samples; azimuths "
                  f"{', '.join(f'{a:g}' for a in meta['azimuths'])}; normals "
                  f"{meta.get('normal_fit', 'plane')}; unheld {meta.get('unheld', 'drop')}; "
                  f"seed {meta.get('seed', 0)} (clutter: "
                  "scene k seeds drop, noise and planner with k).", ""]
    for r in rows:
        if r.get("error"):
            lines += [f"- {r['object']}: not measured ({r['error']})"]
    rows = [r for r in rows if r.get("runs")]
    if rows:
        lines += ["Single parts: each put in its most probable stable pose (trimesh "
                  "compute_stable_poses), settled by MuJoCo (the rest column: how far it "
                  "moved then), lying still 0.3 s before each execution.", ""]
        lines += ["## Single parts: top-1 holds", "", "| | holds | target |", "|---|---|---|"]
        for mode, target in (("1 view", "80 %"), ("2 views", "90 %"), ("mesh", "-")):
            ok, n = _rate(rows, mode)
            lines.append(f"| {mode} | {ok} / {n} ({100 * ok / max(n, 1):.0f} %) | {target} |")
        lines += ["", "\"moved on approach\": a part moved more than 1 mm / 2 deg but less than "
                  "5 mm / 10 deg before the fingers closed (a finger brushed it); the grasp went "
                  "on (see docs/cell-simulation.md).", ""]
        lines += ["", "| object | height, footprint mm | rest | " + " | ".join(
            f"{r['mode']} az {r['azimuth']:g}" if r["azimuth"] is not None else "mesh"
            for r in rows[0]["runs"]) + " |",
            "|---" * (3 + len(rows[0]["runs"])) + "|"]
        for row in rows:
            cells = []
            for r in row["runs"]:
                cell = "holds" if r.get("success") else (r.get("kind") or "fails")
                cells.append(cell + (" (moved on approach)" if r.get("notes") else ""))
            fp = " x ".join(f"{x:.0f}" for x in row["footprint_mm"])
            st = row.get("settle", {})
            again = row.get("replanned")
            extra = ("" if not again else
                     f"; not at rest in the execution model ({again['moved_mm']:.1f} mm / "
                     f"{again['moved_deg']:.1f} deg): settled there "
                     f"({again['settled_again'][0]:.1f} mm / "
                     f"{again['settled_again'][1]:.1f} deg), seen and planned again"
                     + (f" ({again['rounds']} rounds; at the end it moved "
                        f"{again['final_rest'][0]:.1f} mm / {again['final_rest'][1]:.1f} deg "
                        "at rest)" if again.get("rounds", 1) > 1 else ""))
            lines.append(f"| {row['object']} | {row['height_mm']:.0f}, {fp} | "
                         f"{st.get('moved_mm', float('nan')):.1f} mm / "
                         f"{st.get('moved_deg', float('nan')):.1f} deg{extra} | "
                         + " | ".join(cells) + " |")
        kinds = Counter(r.get("kind") for row in rows for r in row["runs"]
                        if not r.get("success"))
        lines += ["", "Misses by kind: " + ", ".join(f"{k} {v}" for k, v in kinds.most_common())
                  if kinds else "", ""]
        plan = [r["preprocess_s"] + r["plan_s"] for row in rows for r in row["runs"]
                if r.get("plan_s") is not None and r["mode"] != "mesh"]
        if plan:
            lines += [f"Planning time per view set (preprocess + plan), median "
                      f"{float(np.median(plan)):.1f} s (loaded machine, see above).", ""]
    if scenes:
        lines += ["## Clutter: sequential picking", "",
                  "| views | scenes | parts | cleared | attempts | attempts per cleared part "
                  "| target |", "|---|---|---|---|---|---|---|"]
        for v in sorted({d["views"] for d in scenes}):
            ds = [d for d in scenes if d["views"] == v]
            parts = sum(d["summary"]["parts"] for d in ds)
            cleared = sum(d["summary"]["cleared"] for d in ds)
            attempts = sum(d["summary"]["attempts"] for d in ds)
            lines.append(f"| {v} | {len(ds)} | {parts} | {cleared} "
                         f"({100 * cleared / max(parts, 1):.0f} %) | {attempts} | "
                         f"{attempts / cleared if cleared else float('nan'):.2f} | "
                         ">= 80 %, <= 1.5 |")
        kinds = Counter(a["kind"] for d in scenes for a in d["attempts"] if not a["success"])
        lines += ["", "Misses by kind: " + ", ".join(f"{k} {v}" for k, v in kinds.most_common()),
                  ""]
        for d in scenes:
            names = ", ".join(p["name"] for p in d["parts"])
            lines.append(f"- scene {d['scene']}, {d['views']} view(s) ({names}): cleared "
                         f"{d['summary']['cleared']} of {d['summary']['parts']} in "
                         f"{d['summary']['attempts']} attempts")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", type=Path, default=HERE.parent.parent / "shared")
    ap.add_argument("--objects", help="comma-separated names (default: all)")
    ap.add_argument("--azimuths", default="0,90")
    ap.add_argument("--samples", type=int, default=60)
    ap.add_argument("--scenes", type=int, default=3, help="clutter scenes 0 .. N-1")
    ap.add_argument("--first-scene", type=int, default=0, help="skip the scenes before it")
    ap.add_argument("--clutter-views", default="1,2")
    ap.add_argument("--completion", default="ridge", choices=["ridge", "mirror", "both"])
    ap.add_argument("--normal-fit", default="quadric", choices=["quadric", "plane"])
    ap.add_argument("--unheld", default="fallback", choices=["fallback", "drop"],
                    help="CellConfig.unheld: with no grasp that passes the hold check, "
                         "return those that fail only it (fallback) or none (drop)")
    ap.add_argument("--seed", type=int, default=0,
                    help="single parts: the views' noise and the planner's seed")
    ap.add_argument("--retry-distance", type=float, default=PickConfig.retry_distance,
                    help="clutter: PickConfig.retry_distance (0: a miss may be repeated)")
    ap.add_argument("--rank-friction", default=str(CellConfig.rank_friction).lower(),
                    help="CellConfig.rank_friction: a grasp that would not hold with this "
                         "friction ranks one tier lower ('none': not checked)")
    ap.add_argument("--rank-push", action="store_true",
                    help="CellConfig.rank_push: a finger whose first touch pushes the part "
                         "sideways ranks the grasp one tier lower")
    ap.add_argument("--rank-pad-end", action="store_true",
                    help="CellConfig.rank_pad_end: a part held at a pad's end ranks the "
                         "grasp one tier lower")
    ap.add_argument("--rank-shift", type=float, default=CellConfig.rank_shift, metavar="M",
                    help="CellConfig.rank_shift: a grasp that stops holding with the hand "
                         "shifted M metres along the pad ranks one tier lower (0: off)")
    ap.add_argument("--genset", type=int, metavar="SEED",
                    help="single parts only: the generalisation set's meshes "
                         "(isfgrasp.genset, regenerated from SEED) instead of the shared "
                         "objects")
    ap.add_argument("--skip-single", action="store_true")
    ap.add_argument("--skip-clutter", action="store_true")
    ap.add_argument("--out", type=Path, default=HERE / "results")
    args = ap.parse_args()
    shared = args.shared if args.shared.is_dir() else Path("/work/shared")
    objects = json.loads((shared / "objects" / "objects.json").read_text())["objects"]
    if args.genset is not None:
        from isfgrasp import genset

        objects = [{"name": p.name, "mesh": p.mesh} for p in genset.parts(args.genset)
                   if p.mesh is not None]
        args.skip_clutter = True
    if args.objects:
        wanted = set(args.objects.split(","))
        objects = [o for o in objects if o["name"] in wanted]
    gripper = load_gripper(shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml")
    cell = CellConfig(plan=PlanConfig(samples=args.samples, seed=args.seed),
                      table=(0.0, 0.0, 1.0, 0.0), completion=args.completion,
                      normal_fit=args.normal_fit, unheld=args.unheld, blind_views="skip",
                      rank_friction=(None if args.rank_friction.lower() == "none"
                                     else float(args.rank_friction)),
                      rank_push=args.rank_push, rank_pad_end=args.rank_pad_end,
                      rank_shift=args.rank_shift)
    azimuths = [float(a) for a in args.azimuths.split(",")]
    meta: dict[str, Any] = {"machine": f"{platform.machine()}, {platform.python_version()}",
                            "load_start": _load(), "samples": args.samples,
                            "azimuths": azimuths, "completion": args.completion,
                            "normal_fit": args.normal_fit, "seed": args.seed,
                            "unheld": args.unheld, "retry_distance_m": args.retry_distance,
                            "rank_friction": cell.rank_friction, "rank_push": cell.rank_push,
                            "rank_pad_end": cell.rank_pad_end, "rank_shift_m": cell.rank_shift,
                            "genset_seed": args.genset,
                            "command": "python benchmarks/bench_cell.py " + " ".join(
                                a for a in sys.argv[1:])}
    t0 = time.perf_counter()
    out = args.out / "cell.json"

    def save(section: str, value: list[dict[str, Any]]) -> None:
        """Update this run's section of cell.json (a run of the other section may be
        going on beside it: its section is kept) and rewrite cell.md from both."""
        meta["total_s"] = time.perf_counter() - t0
        meta["load_end"] = _load()
        doc = json.loads(out.read_text()) if out.is_file() else {}
        doc[section] = value
        doc.setdefault("meta", {})[section] = dict(meta)
        atomic_write_text(out, json.dumps(_clean(doc), indent=1, allow_nan=False) + "\n")
        metas = doc["meta"]
        atomic_write_text(args.out / "cell.md", markdown(doc.get("single", []),
                                                         doc.get("clutter", []), metas))

    rows: list[dict[str, Any]] = []
    if not args.skip_single:
        for obj in objects:
            try:
                row = single(gripper, obj, shared, azimuths, cell)
            except Exception as exc:  # one object must not stop the benchmark
                row = {"object": obj["name"], "error": f"{type(exc).__name__}: {exc}",
                       "runs": []}
            rows.append(row)
            print(obj["name"], [(r["mode"], r.get("kind")) for r in row["runs"]], flush=True)
            save("single", rows)
    if not args.skip_clutter:
        clutter(gripper, objects, shared, args.scenes,
                [int(v) for v in args.clutter_views.split(",")], cell,
                lambda scenes: save("clutter", scenes), args.first_scene, args.retry_distance)


if __name__ == "__main__":
    main()
