"""``isfgrasp simulate``: the command over :func:`isfgrasp.sim.simulate_grasps`.

The parser lives in :mod:`isfgrasp.cli`; this module runs the parsed arguments, prints
one line per grasp (progress) and a summary, and writes the JSON report and, with
``--image PATH``, a PNG of every simulated grasp at the end of the lift test
(:func:`isfgrasp.sim.image.render_sim_grasps`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .report import GraspSimResult, write_sim_report
from .simulate import simulate_grasps

__all__ = ["simulate_command"]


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
