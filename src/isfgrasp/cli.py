"""Command line: ``isfgrasp plan | demo | grippers | simulate | pick | view | batch | report |
design``.

Thin commands over the library; ``main(argv)`` returns the exit code (0 success, 2 bad
input, 1 unexpected failure) and prints one clear line per error.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .cell_cli import accept_negative_numbers, cell_options, run_cell_plan, wants_cell
from .errors import InputError, IsfgraspError

if TYPE_CHECKING:
    from .gripper import Gripper

DEMO_OBJECT = "phillips_screwdriver.ply"
DEMO_SCALE = 0.596316
DEMO_GRIPPER = "groove-r10"


def resolve_gripper(spec: str) -> tuple[Gripper, str | None]:
    """A ``*.gripper.toml`` path or a built-in name -> (gripper, built-in name or None)."""
    from .gripper import load_gripper

    path = resolve_gripper_path(spec)
    return load_gripper(path), None if path == Path(spec) else spec


def resolve_gripper_path(spec: str) -> Path:
    """A ``*.gripper.toml`` path or a built-in name -> the ``*.gripper.toml`` path (a
    built-in's package is generated into the cache once)."""
    from .builtin import builtin_gripper_path, builtin_names

    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return p
    if spec in builtin_names():
        return builtin_gripper_path(spec)
    raise InputError(f"no gripper file '{spec}' and no built-in gripper of that name",
                     field="--gripper",
                     fix=f"give a *.gripper.toml path or one of: {', '.join(builtin_names())}")


def demo_object_path() -> Path:
    return Path(str(resources.files("isfgrasp") / "data" / "objects" / DEMO_OBJECT))


def _run_plan(object_path: Path, gripper_spec: str, *, scale: float | None,
              units: str | None, samples: int, clusters: int, seed: int, output: Path,
              image: Path | None, include_colliding: bool, viewpoint: list[float] | None,
              top: int, overrides: dict[str, Any] | None = None) -> int:
    from .io import grasps_document, write_grasps
    from .objects import load_object
    from .planner import PlanConfig, Planner

    t0 = time.perf_counter()
    gripper, builtin = resolve_gripper(gripper_spec)
    obj = load_object(object_path, scale=scale, units=units)  # type: ignore[arg-type]
    config = PlanConfig(samples=samples, clusters=clusters, seed=seed,
                        viewpoint=None if viewpoint is None else
                        (viewpoint[0], viewpoint[1], viewpoint[2]), **(overrides or {}))
    planner = Planner(gripper, config)
    scene = planner.prepare(obj)
    result = planner.plan(scene)
    if image is not None:
        from .render import render_grasps

        render_grasps(image, result, gripper, top=top,
                      title=f"{object_path.name} - {gripper.name}")
    doc = grasps_document(result, gripper, object_path=str(object_path.resolve()),
                          scale=obj.scale, builtin=builtin, include_colliding=include_colliding,
                          total_s=time.perf_counter() - t0)
    write_grasps(output, doc)
    s = doc["summary"]
    t = doc["timing"]
    extra = len(doc["grasps"]) - s["executable"]
    print(f"{object_path.name}: {s['samples']} samples, {s['collision_free']} collision-free, "
          f"{s['executable']} executable grasps"
          + (f" (+{extra} others, as asked)" if extra else "") + f" written to {output}"
          + (f" (picture: {image})" if image is not None else ""))
    per = t["per_collision_free_grasp_s"]
    print(f"time: preprocess {t['preprocess_s'] * 1e3:.0f} ms, plan {t['plan_s'] * 1e3:.0f} ms"
          + (f", {per * 1e3:.1f} ms per collision-free grasp" if per else ""))
    if doc["grasps"]:
        b = doc["grasps"][0]
        cov = ", ".join(f"{k} {v:.0%}" for k, v in b["coverage"].items())
        hold = b.get("hold_force_n")
        opening = (f"width {b['width'] * 1e3:.1f} mm" if b.get("width") is not None else
                   f"aperture {b['aperture'] * 1e3:.1f} mm")
        print(f"best: fit error {b['fit_error_mm']:.2f} mm, {opening}, "
              f"coverage {cov}"
              + (f", needs {hold:.3g} N per finger to hold {s['object_mass_kg'] * 1e3:.0f} g"
                 if hold is not None else ""))
    elif s["collision_free"]:
        print(f"no executable grasp: {s['collision_free']} samples are collision-free but in "
              "none does every finger touch with opposing contacts that hold the part at "
              f"half the grip force (see --min-coverage, --grip-force, --mass, "
              "--include-colliding); try more --samples or another --seed")
    else:
        print("no collision-free grasp found: try more --samples, another --seed, or check "
              "the object's units")
    return 0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="isfgrasp", description=__doc__.splitlines()[0])
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = ap.add_subparsers(dest="command", required=True)

    def plan_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--samples", type=int, default=60, help="ISF samples Ks (default 60)")
        p.add_argument("--clusters", type=int, default=6, help="k-means centres K (default 6)")
        p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
        p.add_argument("--top", type=int, default=3, help="grasps drawn in the picture")
        from .planner import PlanConfig

        d = PlanConfig()
        p.add_argument("--min-coverage", type=float, default=d.min_coverage,
                       help="fraction of each finger's patch that must lie within 1.5 mm of "
                            f"the surface (default {d.min_coverage})")
        p.add_argument("--grip-force", type=float, default=d.grip_force,
                       help="grip force per finger, N; executable grasps need at most half "
                            f"of it to hold the part (default {d.grip_force})")
        p.add_argument("--friction", type=float, default=d.friction,
                       help=f"finger-part friction coefficient (default {d.friction})")
        p.add_argument("--mass", type=float, help="part mass, kg (default: its volume times "
                       "--density)")
        p.add_argument("--density", type=float, default=d.density,
                       help=f"part density, kg/m^3 (default {d.density:g})")
        p.add_argument("--rank-by", choices=["hold", "fit"], default=d.rank_by,
                       help="order: least holding force first, or least contact score "
                            f"first (default {d.rank_by})")
        p.add_argument("--include-colliding", action="store_true",
                       help="also list colliding / non-executable samples, after the others")

    p = sub.add_parser("plan", help="plan grasps of an object (mesh or point cloud), or of "
                                    "parts on a table seen by cameras")
    p.add_argument("object", type=Path, nargs="+",
                   help="STL/OBJ/PLY/OFF/GLB mesh or PLY/PCD/XYZ/NPY cloud; several clouds "
                        "are views of one scene")
    p.add_argument("--gripper", required=True, help="*.gripper.toml path or built-in name")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scale", type=float, help="factor from file units to metres")
    g.add_argument("--units", choices=["m", "cm", "mm"], help="units of the file")
    p.add_argument("-o", "--output", type=Path, default=Path("grasps.json"))
    p.add_argument("--image", type=Path, help="also write a PNG of the best grasps")
    plan_options(p)
    cell_options(p)

    d = sub.add_parser("demo", help="plan on the built-in object with a built-in gripper")
    d.add_argument("--gripper", default=DEMO_GRIPPER, help=f"default {DEMO_GRIPPER}")
    d.add_argument("-o", "--output", type=Path, default=Path("grasps.json"))
    d.add_argument("--image", type=Path, default=Path("grasps.png"))
    plan_options(d)

    sub.add_parser("grippers", help="list the built-in grippers")

    s = sub.add_parser("simulate", help="lift-and-shake test of planned grasps (MuJoCo)")
    s.add_argument("grasps", type=Path, help="grasps file written by 'isfgrasp plan'")
    s.add_argument("--object", type=Path, help="default: the path in the grasps file")
    s.add_argument("--scale", type=float, help="default: the scale in the grasps file")
    s.add_argument("--gripper", help="default: the gripper in the grasps file")
    s.add_argument("--top", type=int, default=5, help="grasps to simulate (default 5)")
    s.add_argument("--table", action="store_true", help="object resting on a table")
    s.add_argument("--object-pose", type=Path, metavar="POSE.json",
                   help="4x4 object-to-cloud pose (JSON list of 4 rows) placing the true mesh "
                        "in the grasps' frame; with the file's scene.table the part rests on "
                        "that table and each grasp runs from its pre-grasp")
    s.add_argument("--grip-force", type=float, help="operating grip force per finger, N (10)")
    s.add_argument("--friction", type=float, help="friction coefficient (0.5)")
    s.add_argument("--no-margin", action="store_true", help="skip the force-margin bisection")
    s.add_argument("--image", type=Path, help="also write a PNG of the grasps after the lift")
    s.add_argument("--sdf", action="store_true",
                   help="collide the meshes as MuJoCo's native SDFs instead of convex parts "
                        "(exact cross-check, much slower)")
    s.add_argument("-o", "--output", type=Path, default=Path("simreport.json"))
    from .sim.cli import add_pick_parser

    add_pick_parser(sub)

    w = sub.add_parser("view", help="write a self-contained HTML page showing the grasps in 3-D")
    w.add_argument("grasps", type=Path, help="grasps file written by 'isfgrasp plan'")
    w.add_argument("-o", "--output", type=Path, default=Path("grasps.html"))
    w.add_argument("--object", type=Path, help="default: the path in the grasps file")
    w.add_argument("--scale", type=float, help="default: the scale in the grasps file")
    w.add_argument("--gripper", help="default: the gripper in the grasps file")
    w.add_argument("--top", type=int, help="show only the first N grasps (default: all)")

    from .batch_cli import add_batch_commands

    add_batch_commands(sub)
    for parser in (ap, *sub.choices.values()):
        accept_negative_numbers(parser)
    return ap


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"min_coverage": args.min_coverage, "grip_force": args.grip_force,
            "friction": args.friction, "object_mass": args.mass, "density": args.density,
            "rank_by": args.rank_by}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.command == "grippers":
            from .builtin import builtin_names

            for name in builtin_names():
                print(name)
            return 0
        if args.command == "simulate":
            from .sim.cli import simulate_command

            return simulate_command(args)
        if args.command == "pick":
            from .sim.cli import pick_command

            return pick_command(args)
        if args.command == "view":
            from .viewer import write_viewer

            out = write_viewer(args.grasps, args.output, object_path=args.object,
                               scale=args.scale, gripper=args.gripper, top=args.top)
            print(f"viewer written to {out} (open it in a browser)")
            return 0
        if args.command in ("batch", "report", "design"):
            from .batch_cli import run_batch_command

            return run_batch_command(args)
        if args.command == "demo":
            return _run_plan(demo_object_path(), args.gripper, scale=DEMO_SCALE, units=None,
                             samples=args.samples, clusters=args.clusters, seed=args.seed,
                             output=args.output, image=args.image,
                             include_colliding=args.include_colliding, viewpoint=None,
                             top=args.top, overrides=_overrides(args))
        if wants_cell(args):
            return run_cell_plan(args, _overrides(args))
        return _run_plan(args.object[0], args.gripper, scale=args.scale, units=args.units,
                         samples=args.samples, clusters=args.clusters, seed=args.seed,
                         output=args.output, image=args.image,
                         include_colliding=args.include_colliding, viewpoint=None,
                         top=args.top, overrides=_overrides(args))
    except IsfgraspError as e:
        print(f"isfgrasp: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
