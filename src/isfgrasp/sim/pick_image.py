"""A picture of a pick run, like the paper's figure of consecutive grasps.

:func:`render_pick` draws one panel per attempt of a :class:`~isfgrasp.sim.pick.PickReport`
in the table frame (mm), seen from the first camera's side: the depth cloud the plan was
made on (parts blue, table grey) and the gripper at the planned grasp (palm dark grey,
fingers light, translucent), titled with the attempt, the outcome (the part picked, or
why it missed) and the planning time. The helpers are :mod:`isfgrasp._drawing`'s; the
PNG is written atomically.
"""

from __future__ import annotations

import math
import os
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._drawing import (
    CLOUD_RGB,
    FINGER_RGBA,
    PALM_RGBA,
    Drawable,
    View,
    apply_mm,
    decimate,
    draw_triangles,
    set_box,
    style_axes,
)
from ..errors import InputError
from .pick import ABOVE_TABLE

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..gripper import Gripper
    from .pick import PickAttempt, PickReport

__all__ = ["render_pick", "pick_figure"]

Array = NDArray[np.float64]
PANEL_INCHES = (4.0, 4.0)
_OK_RGB = (0.0, 0.45, 0.15)
_MISS_RGB = (0.75, 0.0, 0.0)
_TABLE_RGB = (0.62, 0.62, 0.62)
_ABOVE = ABOVE_TABLE * 1e3  # mm, as the picture is drawn


def _panel(ax: Any, a: PickAttempt, gripper: Gripper,
           links: dict[str, tuple[Array, NDArray[np.int64]]], view: View) -> None:
    ok = a.picked is not None
    what = (f"picked part {a.picked}" if ok else
            textwrap.fill(a.reason or a.kind, 44, max_lines=3, placeholder=" ..."))
    ax.set_title(f"attempt {a.attempt}: {what}\nplanning {a.planning_s:.2f} s",
                 fontsize=8.5, pad=8, color=_OK_RGB if ok else _MISS_RGB)
    cloud = np.asarray(a.cloud, dtype=np.float64) * 1e3
    parts = cloud[cloud[:, 2] > _ABOVE] if len(cloud) else cloud
    drawn: list[Drawable] = []
    if a.grasp is not None:
        T = np.asarray(a.grasp["pose"], dtype=np.float64)
        q = np.asarray(a.grasp["joints"], dtype=np.float64)
        poses = gripper.link_poses(q)
        fingers = {f.link for f in gripper.fingers}
        for name, (v, f) in links.items():
            drawn.append(Drawable(apply_mm(T @ poses[name], v * 1e3), f,
                                  FINGER_RGBA if name in fingers else PALM_RGBA, cull=False))
    ref = parts if len(parts) else cloud
    if not len(ref) and not drawn:
        ax.set_axis_off()
        ax.text2D(0.5, 0.5, "nothing seen", transform=ax.transAxes, ha="center")
        return
    every = np.vstack([ref, *[d.vertices for d in drawn]]) if len(ref) else np.vstack(
        [d.vertices for d in drawn])
    lo, hi = every.min(axis=0), every.max(axis=0)
    lo = np.minimum(lo - 10.0, np.array([np.inf, np.inf, 0.0]))
    hi = hi + 10.0
    inside = np.all((cloud >= lo) & (cloud <= hi), axis=1) if len(cloud) else np.zeros(0, bool)
    shown = cloud[inside]
    table = shown[shown[:, 2] <= _ABOVE]
    set_box(ax, lo, hi, view)
    draw_triangles(ax, drawn, view, None)
    if len(table):
        t = table[:: max(1, len(table) // 2500)]
        ax.scatter(t[:, 0], t[:, 1], t[:, 2], s=0.8, color=_TABLE_RGB, alpha=0.5,
                   depthshade=False, linewidths=0)
    top = shown[shown[:, 2] > _ABOVE]
    if len(top):
        t = top[:: max(1, len(top) // 6000)]
        ax.scatter(t[:, 0], t[:, 1], t[:, 2], s=2.0, color=CLOUD_RGB, alpha=0.85,
                   depthshade=False, linewidths=0)
    style_axes(ax, ("x", "y", "z"), frame="table")
    if a.grasp is None:
        ax.text2D(0.0, 0.0, "no grasp planned", transform=ax.transAxes, fontsize=7,
                  color=_MISS_RGB)


def pick_figure(report: PickReport, gripper: Gripper, *, max_faces: int = 1500,
                dpi: int = 100) -> Figure:
    """The figure of :func:`render_pick`."""
    from matplotlib.figure import Figure

    n = max(1, len(report.attempts))
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    w, h = PANEL_INCHES
    top = 1.1  # inches above the panels: the figure's title, then four lines of a panel's
    height = rows * h + top
    fig = Figure(figsize=(cols * w, height), dpi=dpi)
    grid = fig.add_gridspec(rows, cols, left=0.02, right=0.98, bottom=0.2 / height,
                            top=1.0 - top / height, wspace=0.1, hspace=0.35)
    links = {name: decimate(m, max(max_faces // 3, 100), split_long_edges=False)
             for name, m in gripper.link_meshes.items()}
    view = View.from_angles(report.config.elevation_deg, report.config.azimuth_deg)
    for i, a in enumerate(report.attempts):
        ax = fig.add_subplot(grid[i // cols, i % cols], projection="3d")
        _panel(ax, a, gripper, links, view)
    if not report.attempts:
        ax = fig.add_subplot(grid[0, 0])
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no attempt", ha="center", va="center")
    views = "one view" if report.config.views == 1 else "two views"
    title = (f"{report.gripper_name}: cleared {report.cleared} of {report.n_parts} parts in "
             f"{len(report.attempts)} attempts ({views}, planner {report.planner}, seed "
             f"{report.seed})")
    fig.suptitle(title, fontsize=10, y=1.0 - 0.08 / height, va="top")
    return fig


def render_pick(path: str | os.PathLike[str], report: PickReport, *,
                gripper: Gripper | str | os.PathLike[str], max_faces: int = 1500,
                dpi: int = 100) -> Path:
    """Write the PNG of a pick run, one panel per attempt; returns its path.

    Raises
    ------
    InputError
        For a non-positive ``dpi`` or ``max_faces`` or an unknown gripper.
    """
    from ..render import _save_atomic
    from .simulate import resolve_gripper

    for name, value in (("dpi", dpi), ("max_faces", max_faces)):
        if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
            raise InputError(f"{name} must be a positive integer, got {value!r}.", field=name)
    g, _ = resolve_gripper(gripper)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    return _save_atomic(pick_figure(report, g, max_faces=max_faces, dpi=dpi), out, dpi)
