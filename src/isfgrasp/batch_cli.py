"""The family commands of the command line: ``isfgrasp batch | report | design``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

__all__ = ["add_batch_commands", "run_batch_command"]

log = logging.getLogger(__name__)


def _settings_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--samples", type=int, default=60, help="ISF samples per pair (default 60)")
    p.add_argument("--clusters", type=int, default=6, help="k-means centres (default 6)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scale", type=float, help="factor from file units to metres (all parts)")
    g.add_argument("--units", choices=["m", "cm", "mm"], help="units of the part files")
    p.add_argument("--grip-force", type=float, default=10.0,
                   help="grip force per finger, N (default 10)")
    p.add_argument("--simulate", action="store_true",
                   help="also run the MuJoCo lift-and-shake test (extra 'sim')")
    p.add_argument("--sim-top", type=int, default=1,
                   help="grasps simulated per pair with --simulate (default 1)")
    p.add_argument("--no-margin", action="store_true",
                   help="with --simulate: skip the force-margin bisection")
    p.add_argument("--scheduler", help="address of a running Dask scheduler, e.g. "
                   "tcp://host:8786 (default: a LocalCluster on this machine)")
    p.add_argument("--workers", type=int, default=2,
                   help="LocalCluster worker processes (default 2)")


def add_batch_commands(sub: Any) -> None:
    """Register ``batch``, ``report`` and ``design`` on the main parser's subparsers."""
    b = sub.add_parser("batch", help="plan many parts with one or more grippers on Dask, "
                       "into a resumable SQLite store")
    b.add_argument("parts", nargs="+", type=Path, help="part files (meshes or clouds)")
    b.add_argument("--gripper", nargs="+", required=True,
                   help="*.gripper.toml paths or built-in names")
    b.add_argument("--store", type=Path, required=True, help="SQLite results file")
    b.add_argument("--retry-failed", action="store_true",
                   help="plan the pairs stored as failed again")
    b.add_argument("--no-progress", action="store_true", help="no progress bar")
    _settings_options(b)

    r = sub.add_parser("report", help="compare grippers across the parts of a batch store")
    r.add_argument("store", type=Path, help="SQLite file written by 'isfgrasp batch'")
    r.add_argument("-o", "--output", type=Path, default=Path("report.html"))
    r.add_argument("--png", type=Path, help="also write every plot into one PNG")
    r.add_argument("--settings", help="settings digest to report (default: the most pairs)")

    d = sub.add_parser("design", help="search finger parameters for a family of parts")
    d.add_argument("parts", nargs="+", type=Path, help="part files of the family")
    d.add_argument("--family", required=True, choices=["groove", "vgroove", "flat"])
    d.add_argument("--param", action="append", default=[], metavar="NAME=LO:HI[:STEP]",
                   help="parameter range in mm / degrees (repeatable): groove radius, depth; "
                        "vgroove angle, depth; flat height; all: pad_width, jaw_min, jaw_max")
    d.add_argument("--budget", type=int,
                   help="candidates to score (default: the whole grid, else 30 trials)")
    d.add_argument("-o", "--output", type=Path, default=Path("best"))
    _settings_options(d)


def _settings(args: argparse.Namespace) -> Any:
    from .batch import BatchSettings

    return BatchSettings(samples=args.samples, seed=args.seed, clusters=args.clusters,
                         scale=args.scale, units=args.units, grip_force=args.grip_force,
                         simulate=args.simulate, sim_top=args.sim_top,
                         sim_margin=not args.no_margin)


def run_batch_command(args: argparse.Namespace) -> int:
    if args.command == "report":
        from .family_report import write_report

        out = write_report(args.store, args.output, png=args.png, settings_digest=args.settings)
        print(f"report written to {out}" + (f" (plots: {args.png})" if args.png else ""))
        return 0
    if args.command == "design":
        from .design import parse_param, run_design

        ranges = [parse_param(t, args.family) for t in args.param]
        des = run_design(args.parts, args.family, ranges, args.output, budget=args.budget,
                         settings=_settings(args), workers=args.workers,
                         scheduler=args.scheduler, seed=args.seed)
        vals = ", ".join(f"{k} {v:g}" for k, v in des.best["values"].items())
        print(f"{des.method}: {len(des.candidates)} candidates; best {vals}: score "
              f"{des.best['score']:.3f}; gripper package, print STLs, design.json and "
              f"score.png in {des.output}")
        return 0
    from .batch import progress_bar, run_batch

    if args.no_progress:
        bar, update = None, None
    else:
        bar, update = progress_bar()
    try:
        res = run_batch(args.parts, args.gripper, args.store, _settings(args),
                        scheduler=args.scheduler, workers=args.workers, progress=update,
                        retry_failed=args.retry_failed)
    finally:
        if bar is not None:
            bar.close()
    rate = 60 * (res.ok + res.failed) / res.wall_s if res.wall_s > 0 else 0.0
    print(f"{res.ok + res.failed} pairs planned ({res.failed} failed), {res.skipped} already "
          f"in {args.store}; {rate:.1f} pairs/min; store writes {res.write_s:.3f} s of "
          f"{res.wall_s:.1f} s")
    for rec in res.failures[:5]:
        print(f"failed: {rec.part_name} x {rec.gripper}: {rec.error}")
    if len(res.failures) > 5:
        print(f"... and {len(res.failures) - 5} more failed pairs (isfgrasp report lists them)")
    return 0
