"""``isfgrasp simulate``: the command over :func:`isfgrasp.sim.simulate_grasps`.

The parser lives in :mod:`isfgrasp.cli`; this module runs the parsed arguments, prints
one line per grasp (progress) and a summary, and writes the JSON report and, with
``--image PATH``, a PNG of every simulated grasp at the end of the lift test
(:func:`isfgrasp.sim.image.render_sim_grasps`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError
from .report import GraspSimResult, write_sim_report
from .simulate import simulate_grasps

__all__ = ["simulate_command", "pick_command", "add_pick_parser"]


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)  # noqa: T201 - this is the command line


def _line(i: int, n: int, r: GraspSimResult) -> None:
    lift = r.lift
    if lift.success:
        margin = "-" if lift.force_margin_n is None else f"{lift.force_margin_n:.3f} N"
        _say(f"[{i + 1}/{n}] rank {r.rank}: holds, force margin {margin}, slip "
             f"{lift.slip_mm:.2f} mm / {lift.slip_deg:.2f} deg, {lift.sim_time_s:.2f} s")
    else:
        _say(f"[{i + 1}/{n}] rank {r.rank}: fails ({lift.reason})")


def simulate_command(args: argparse.Namespace) -> int:
    """Run ``isfgrasp simulate`` with parsed ``args``; returns the exit code (0).

    Raises
    ------
    IsfgraspError
        For bad input or a missing ``sim`` extra (the caller prints it).
    """
    from ..validate import check_outputs

    image = getattr(args, "image", None)
    check_outputs(**{"-o": args.output, "--image": image})  # before any work
    report = simulate_grasps(
        args.grasps, object_path=args.object, scale=args.scale, gripper=args.gripper,
        top=args.top, table=args.table, progress=_line,
        grip_force=getattr(args, "grip_force", None), friction=getattr(args, "friction", None),
        margin=not getattr(args, "no_margin", False),
        geometry="sdf" if getattr(args, "sdf", False) else "convex",
        object_pose=getattr(args, "object_pose", None),
    )
    # the picture goes to a temporary name first and the report is written last, so a
    # failure in either leaves the files from an earlier run as they were
    staged = None
    if image is not None:
        from .image import render_sim_grasps

        image = Path(image)
        staged = render_sim_grasps(image.with_name(f".{image.name}.staged.png"), report,
                                   gripper=args.gripper)
    try:
        path = write_sim_report(report, args.output)
    except BaseException:
        if staged is not None:
            staged.unlink(missing_ok=True)
        raise
    if staged is not None and image is not None:
        os.replace(staged, image)
    ok = sum(g.success for g in report.grasps)
    _say(f"{ok} of {len(report.grasps)} grasps hold at {report.config.grip_force:g} N "
         f"({'table' if report.table else 'floating'}); report: {path}"
         + (f", picture: {image}" if image is not None else ""))
    for note in report.notes:
        _say(f"note: {note}")
    return 0


def add_pick_parser(sub: Any) -> None:
    """Register ``isfgrasp pick`` on the command line's subparsers."""
    p = sub.add_parser("pick", help="drop parts on a table and pick them one by one (MuJoCo)")
    p.add_argument("parts", type=Path, nargs="+", metavar="PART", help="part meshes")
    p.add_argument("--gripper", required=True, help="*.gripper.toml path or built-in name")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scale", type=float, nargs="+", default=None, metavar="S",
                   help="factor from the parts' file units to metres: one for every part, "
                   "or one per part in their order (default 1)")
    g.add_argument("--units", choices=["m", "cm", "mm"],
                   help="units of every part's file (instead of --scale)")
    p.add_argument("--views", type=int, choices=[1, 2], default=1, help="cameras (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of drop, noise, planner")
    p.add_argument("--samples", type=int, default=60, help="ISF samples per pick (default 60)")
    p.add_argument("--max-attempts", type=int, help="default: twice the number of parts")
    p.add_argument("--retry-distance", type=float, default=0.005, metavar="M",
                   help="a grasp whose finger contacts all lie within M metres of a missed "
                        "one's is passed over for the next ranked grasp (default 0.005; "
                        "0 tries the top grasp again)")
    p.add_argument("--planner", choices=["cell", "mesh"], default="cell",
                   help="plan on the camera views (default) or on the true meshes")
    p.add_argument("--unheld", choices=["fallback", "drop"],
                   help="when no grasp passes the hold check: try the best of those that "
                        "pass every other test (fallback, default) or plan none (drop)")
    p.add_argument("-o", "--output", type=Path, default=Path("pick.json"))
    p.add_argument("--image", type=Path, help="also write a PNG, one panel per attempt")


def part_scales(args: argparse.Namespace) -> list[float]:
    """The scale of every part of ``isfgrasp pick``: ``--units``, or ``--scale`` (one for
    every part, or one per part), default 1."""
    from ..objects import UNITS

    scales = ([UNITS[args.units]] if args.units is not None else
              list(args.scale) if args.scale is not None else [1.0])
    if len(scales) == 1:
        scales *= len(args.parts)
    if len(scales) != len(args.parts):
        raise InputError(f"{len(scales)} scales for {len(args.parts)} parts.",
                         field="--scale", fix="give one scale for every part, or one per part")
    return scales


def pick_command(args: argparse.Namespace) -> int:
    """Run ``isfgrasp pick`` with parsed ``args``; returns the exit code (0)."""
    from ..cell import CellConfig
    from ..io import atomic_write_text
    from ..planner import PlanConfig
    from .pick import PickAttempt, PickConfig, pick, pick_dict

    def line(a: PickAttempt) -> None:
        what = f"picked part {a.picked}" if a.picked is not None else f"missed ({a.reason})"
        _say(f"attempt {a.attempt}: {what}; planning {a.planning_s:.2f} s")

    from ..validate import check_outputs

    check_outputs(**{"-o": args.output, "--image": args.image})  # before any work
    scales = part_scales(args)
    cfg = PickConfig(views=args.views, max_attempts=args.max_attempts,
                     retry_distance=args.retry_distance)
    cell = CellConfig(plan=PlanConfig(samples=args.samples, seed=args.seed),
                      table=(0.0, 0.0, 1.0, 0.0), blind_views="skip")
    if args.unheld is not None:
        cell = dataclasses.replace(cell, unheld=args.unheld)
    report = pick(list(zip(args.parts, scales, strict=True)), args.gripper, views=args.views,
                  seed=args.seed, planner=args.planner, config=cfg, cell_config=cell,
                  progress=line)
    doc = pick_dict(report)
    image = None
    if args.image is not None:
        from .pick_image import render_pick

        image = render_pick(args.image, report, gripper=args.gripper)
    atomic_write_text(args.output, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    s = doc["summary"]
    _say(f"cleared {s['cleared']} of {s['parts']} parts in {s['attempts']} attempts; report: "
         f"{args.output}" + (f", picture: {image}" if image is not None else ""))
    return 0
