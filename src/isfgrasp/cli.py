"""Command line: ``isfgrasp plan | demo | grippers | simulate | pick | view | batch | report |
design``.

Thin commands over the library; ``main(argv)`` returns the exit code: 0 success, 2 bad
input (one line naming the file, the field and the fix), 1 an unexpected failure (one line,
and the path of a log file with the full traceback under the cache folder). Output paths
are checked before any work, and a failed run leaves existing outputs as they were.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import tempfile
import time
import traceback
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import __version__
from .cell_cli import accept_negative_numbers, cell_options, run_cell_plan, wants_cell
from .errors import GraspFileError, InputError, IsfgraspError, one_line
from .validate import check_outputs, is_file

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
    if p.suffix == ".toml" or is_file(p):
        return p
    if spec in builtin_names():
        return builtin_gripper_path(spec)
    raise InputError(f"no gripper file '{spec}' and no built-in gripper of that name",
                     field="--gripper",
                     fix=f"give a *.gripper.toml path or one of: {', '.join(builtin_names())}")


def demo_object_path() -> Path:
    return Path(str(resources.files("isfgrasp") / "data" / "objects" / DEMO_OBJECT))


def _run_plan(object_path: Path, gripper_spec: str, *, scale: float | None,
              units: str | None, config: Any, output: Path, image: Path | None,
              include_colliding: bool, top: int) -> int:
    from .io import grasps_document, write_grasps
    from .objects import load_object
    from .planner import Planner

    t0 = time.perf_counter()
    check_outputs(**{"-o": output, "--image": image})
    gripper, builtin = resolve_gripper(gripper_spec)
    obj = load_object(object_path, scale=scale, units=units)  # type: ignore[arg-type]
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
    from ._progress import compiled_in_this_process

    print(f"time: preprocess {t['preprocess_s'] * 1e3:.0f} ms, plan {t['plan_s'] * 1e3:.0f} ms"
          + (f", {per * 1e3:.1f} ms per collision-free grasp" if per else "")
          + (" (this run compiled the kernels, once per machine: later runs are faster)"
             if compiled_in_this_process() else ""))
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


def _out(text: str) -> Path:
    """An output path option: empty is a usage error (``Path("")`` would be ``.``)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("the output path is empty")
    return Path(text)


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (exit code 2)."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see '{self.prog} --help')\n")


def _verbosity(p: argparse.ArgumentParser, top: bool) -> None:
    """``-v``/``-q`` before or after the subcommand (after: no default, so the value given
    before the subcommand is kept)."""
    if top:
        p.add_argument("-v", "--verbose", action="count", default=0,
                       help="more log output (-vv: debug)")
        p.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
        return
    p.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                   help="more log output (-vv: debug)")
    p.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                   help="only warnings and errors")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="isfgrasp", description="Grasp planning for customized grippers by "
                 "iterative surface fitting: plan grasps of a part (mesh or camera clouds), "
                 "draw them, test them in simulation, and plan part families in batch.",
                 epilog="'isfgrasp COMMAND --help' shows each command's options; the README "
                        "gives examples.")
    ap.add_argument("--version", action="version", version=f"isfgrasp {__version__}")
    _verbosity(ap, True)
    sub = ap.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def plan_options(p: argparse.ArgumentParser) -> None:
        from .planner import PlanConfig

        d = PlanConfig()
        # defaults are None: only options given on the command line override --config
        p.add_argument("--config", type=Path, metavar="FILE",
                       help="settings file: TOML of PlanConfig fields ([fit] table for "
                            "FitConfig), or a grasps .json whose recorded settings are used; "
                            "options given here override it")
        p.add_argument("--samples", type=int, help=f"ISF samples Ks (default {d.samples})")
        p.add_argument("--clusters", type=int, help=f"k-means centres K (default {d.clusters})")
        p.add_argument("--seed", type=int, help=f"random seed (default {d.seed})")
        p.add_argument("--top", type=int, default=3, help="grasps drawn in the picture")
        p.add_argument("--min-coverage", type=float,
                       help="fraction of each finger's patch that must lie within 1.5 mm of "
                            f"the surface (default {d.min_coverage})")
        p.add_argument("--grip-force", type=float,
                       help="grip force per finger, N; executable grasps need at most half "
                            f"of it to hold the part (default {d.grip_force})")
        p.add_argument("--friction", type=float,
                       help=f"finger-part friction coefficient (default {d.friction})")
        p.add_argument("--mass", type=float, help="part mass, kg (default: its volume times "
                       "--density)")
        p.add_argument("--density", type=float,
                       help=f"part density, kg/m^3 (default {d.density:g})")
        p.add_argument("--hidden-side", choices=["mirror", "none"],
                       help="a cloud seen from one viewpoint (--config viewpoint, or "
                            "--viewpoint with --table none): its hidden side mirrored about "
                            "the plane through the part's axis that faces the camera "
                            f"(mirror), or planned on as seen (none) (default {d.hidden_side})")
        p.add_argument("--rank-by", choices=["hold", "fit"],
                       help="order: least holding force first, or least contact score "
                            f"first (default {d.rank_by})")
        p.add_argument("--include-colliding", action="store_true", default=None,
                       help="also list colliding / non-executable samples, after the others")
        _verbosity(p, False)

    p = sub.add_parser("plan", help="plan grasps of an object (mesh or point cloud), or of "
                                    "parts on a table seen by cameras")
    p.add_argument("object", type=Path, nargs="*",
                   help="STL/OBJ/PLY/OFF/GLB mesh or PLY/PCD/XYZ/NPY cloud; several clouds "
                        "are views of one scene (with --replan: default the recorded object)")
    p.add_argument("--gripper", help="*.gripper.toml path or built-in name (required unless "
                   "--replan)")
    p.add_argument("--replan", type=Path, metavar="GRASPS",
                   help="repeat the run that wrote this grasps file: its object, scale, "
                        "gripper and every setting (options given here override them)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scale", type=float, help="factor from file units to metres")
    g.add_argument("--units", choices=["m", "cm", "mm"], help="units of the file")
    p.add_argument("-o", "--output", type=_out, default=Path("grasps.json"))
    p.add_argument("--image", type=_out, help="also write a PNG of the best grasps")
    plan_options(p)
    cell_options(p)

    d = sub.add_parser("demo", help="plan on the built-in object with a built-in gripper")
    d.add_argument("--gripper", default=DEMO_GRIPPER, help=f"default {DEMO_GRIPPER}")
    d.add_argument("-o", "--output", type=_out, default=Path("grasps.json"))
    d.add_argument("--image", type=_out, default=Path("grasps.png"))
    plan_options(d)

    gp = sub.add_parser("grippers", help="list the built-in grippers")
    _verbosity(gp, False)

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
    s.add_argument("--image", type=_out, help="also write a PNG of the grasps after the lift")
    s.add_argument("--sdf", action="store_true",
                   help="collide the meshes as MuJoCo's native SDFs instead of convex parts "
                        "(exact cross-check, much slower)")
    s.add_argument("-o", "--output", type=_out, default=Path("simreport.json"))
    _verbosity(s, False)
    from .sim.cli import add_pick_parser

    add_pick_parser(sub)

    w = sub.add_parser("view", help="write a self-contained HTML page showing the grasps in 3-D")
    w.add_argument("grasps", type=Path, help="grasps file written by 'isfgrasp plan'")
    w.add_argument("-o", "--output", type=_out, default=Path("grasps.html"))
    w.add_argument("--object", type=Path, help="default: the path in the grasps file")
    w.add_argument("--scale", type=float, help="default: the scale in the grasps file")
    w.add_argument("--gripper", help="default: the gripper in the grasps file")
    w.add_argument("--top", type=int, help="show only the first N grasps (default: all)")
    _verbosity(w, False)
    for name, parser in sub.choices.items():
        if name == "pick":
            _verbosity(parser, False)

    from .batch_cli import add_batch_commands

    add_batch_commands(sub)
    for parser in (ap, *sub.choices.values()):
        accept_negative_numbers(parser)
    return ap


_OPTION_FIELDS = {"samples": "samples", "clusters": "clusters", "seed": "seed",
                  "min_coverage": "min_coverage", "grip_force": "grip_force",
                  "friction": "friction", "mass": "object_mass", "density": "density",
                  "rank_by": "rank_by", "hidden_side": "hidden_side"}


def _plan_config(args: argparse.Namespace, recorded: dict[str, Any] | None) -> Any:
    """PlanConfig: defaults <- recorded settings (--replan) <- --config <- options given."""
    from .settings import config_from_dict, load_config

    replan = getattr(args, "replan", None)
    config = config_from_dict(recorded["plan"], path=replan) if recorded else None
    if args.config is not None:
        config = load_config(args.config, base=config)
    given = {field: getattr(args, opt) for opt, field in _OPTION_FIELDS.items()
             if getattr(args, opt) is not None}
    return config_from_dict(given, base=config, path="command line")


def _replan_inputs(args: argparse.Namespace) -> tuple[dict[str, Any], Path, str, float | None]:
    """(recorded settings, object path, gripper spec, scale) of ``--replan GRASPS``."""
    from .io import read_grasps

    doc = read_grasps(args.replan)
    if doc.get("scene") is not None or wants_cell(args):
        # the cell's settings, views and table are not repeated: planned as one part, the
        # run would drop the table (its grasps could go through it)
        raise GraspFileError(
            ("this file is a robot-cell plan (it records a scene: table, views), which "
             "--replan does not repeat." if doc.get("scene") is not None else
             "--replan repeats plans of one part, without cell options or several clouds."),
            path=args.replan, field="scene" if doc.get("scene") is not None else "--replan",
            fix="run 'isfgrasp plan' again with the clouds (or mesh) and the cell options "
                "(--table, --viewpoint, --camera-pose, ...); '--config GRASPS.json' takes the "
                "file's planner settings.")
    settings = doc.get("settings")
    if not isinstance(settings, dict) or not isinstance(settings.get("plan"), dict):
        raise GraspFileError("the grasps file records no settings (written by an older "
                             "isfgrasp).", path=args.replan, field="settings.plan",
                             fix="plan again with the options it was made with.")
    obj = args.object[0] if args.object else doc["object"].get("path")
    if not obj:
        raise GraspFileError("no object path is recorded.", path=args.replan,
                             field="object.path", fix="give the object as the first argument.")
    gripper = args.gripper or doc["gripper"].get("builtin") or doc["gripper"].get("path")
    if not gripper:
        raise GraspFileError("no gripper is recorded.", path=args.replan, field="gripper",
                             fix="pass --gripper.")
    scale = args.scale
    if scale is None and args.units is None:
        scale = doc["object"].get("scale")
    return settings, Path(obj), str(gripper), scale


def _log_path() -> Path:
    """A new log file under ``$ISFGRASP_CACHE/logs`` (default ``~/.cache/isfgrasp/logs``),
    or in the temporary folder if that cannot be written."""
    root = os.environ.get("ISFGRASP_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "isfgrasp"
    name = f"isfgrasp-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.log"
    for folder in (base / "logs", Path(tempfile.gettempdir())):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            path = folder / name
            path.touch()
            return path
        except OSError:
            continue
    return Path(tempfile.gettempdir()) / name


def _internal_error(exc: BaseException, argv: list[str] | None) -> int:
    """Exit code 1: one line on stderr, the full traceback in a log file."""
    path = _log_path()
    text = (f"isfgrasp {__version__}, python {sys.version.split()[0]}\n"
            f"argv: {sys.argv[1:] if argv is None else argv}\n\n"
            + "".join(traceback.format_exception(exc)))
    try:
        path.write_text(text, encoding="utf-8")
        where = f"full log: {path}"
    except OSError:
        where = "the log could not be written"
    print(f"isfgrasp: internal error: {type(exc).__name__}: {one_line(exc)[:300]} ({where}; "
          "please report it)", file=sys.stderr)
    return 1


def _dispatch(args: argparse.Namespace) -> int:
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
    if args.command in ("batch", "report", "design"):
        from .batch_cli import run_batch_command

        return run_batch_command(args)
    if args.command == "view":
        from .viewer import write_viewer

        check_outputs(**{"-o": args.output})
        out = write_viewer(args.grasps, args.output, object_path=args.object,
                           scale=args.scale, gripper=args.gripper, top=args.top)
        print(f"viewer written to {out} (open it in a browser)")
        return 0
    if args.command == "demo":
        return _run_plan(demo_object_path(), args.gripper, scale=DEMO_SCALE, units=None,
                         config=_plan_config(args, None), output=args.output,
                         image=args.image, include_colliding=bool(args.include_colliding),
                         top=args.top)
    recorded: dict[str, Any] = {}
    obj = args.object[0] if args.object else None
    gripper, scale = args.gripper, args.scale
    if args.replan is not None:
        recorded, obj, gripper, scale = _replan_inputs(args)
    if obj is None:
        raise InputError("no object given.", field="object",
                         fix="give the object file: isfgrasp plan part.stl --gripper NAME.")
    if gripper is None:
        raise InputError("no gripper given.", field="--gripper",
                         fix="pass --gripper with a *.gripper.toml or a built-in name "
                             "(isfgrasp grippers).")
    include = args.include_colliding
    if include is None:
        include = bool((recorded.get("output") or {}).get("include_colliding", False))
    config = _plan_config(args, recorded or None)
    if args.replan is None and wants_cell(args):
        args.include_colliding = include
        return run_cell_plan(args, config)
    return _run_plan(obj, gripper, scale=scale, units=args.units, config=config,
                     output=args.output, image=args.image, include_colliding=include,
                     top=args.top)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    quiet = bool(getattr(args, "quiet", False))
    level = logging.WARNING - 10 * min(getattr(args, "verbose", 0) or 0, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    # progress lines (logger isfgrasp.progress, INFO) show on stderr unless -q
    progress = logging.getLogger("isfgrasp.progress")
    progress.setLevel(logging.WARNING if quiet else min(level, logging.INFO))
    if not any(getattr(h, "_isfgrasp", False) for h in progress.handlers):
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("isfgrasp: %(message)s"))
        handler._isfgrasp = True  # type: ignore[attr-defined]
        progress.addHandler(handler)
        progress.propagate = False
    try:
        return _dispatch(args)
    except IsfgraspError as e:
        print(f"isfgrasp: error: {one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("isfgrasp: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the one place that turns a bug into exit 1
        return _internal_error(e, argv)


if __name__ == "__main__":
    sys.exit(main())
