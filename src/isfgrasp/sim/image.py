"""A picture of the simulated grasps: one panel per grasp at the end of the lift test.

:func:`render_sim_grasps` writes one PNG for a :class:`~isfgrasp.sim.report.SimReport`;
each panel is drawn in the **gripper (base) frame** like the grasp panels of
:func:`isfgrasp.render.render_grasps` (palm at the top, fingers pointing down, closing
axis across), with

- the gripper links at the hand's joint values at the end of the lift test (palm dark
  grey, fingers light, translucent),
- the object at its pose relative to the hand at the end of the lift test (after lift,
  shake and hold; a failed trial: where it stopped), taken from the simulation, so a
  grasp that slipped shows the object moved in the hand and one that dropped it shows
  the fingers empty ("object out of view"),
- the contact patches red, dark red where they lie within ``coverage_distance`` of the
  object at that pose.

A grasp whose start pose was rejected (in collision, unreachable, bad joints) was not
simulated; its panel shows the planned pose and says so. The title of each panel gives
the rank, holds / fails, the slip (or the reason it failed) and the force margin.

The drawing helpers are those of :mod:`isfgrasp._drawing` (matplotlib ``Figure``, Agg,
no GUI backend); the PNG is written atomically like the planner's pictures.
"""

from __future__ import annotations

import math
import os
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._drawing import (
    FINGER_RGBA,
    GHOST_ALPHA,
    OBJECT_RGB,
    PALM_RGBA,
    PATCH_RGBA,
    TOUCH_RGB,
    Drawable,
    apply_mm,
    decimate,
    draw_triangles,
    gripper_view,
    set_box,
    style_axes,
    view_box,
)
from ..errors import InputError

if TYPE_CHECKING:
    import trimesh
    from matplotlib.figure import Figure

    from ..gripper import Gripper
    from .report import GraspSimResult, SimReport

__all__ = ["render_sim_grasps", "sim_figure", "panel_state"]

Array = NDArray[np.float64]

PANEL_INCHES = (4.0, 4.3)
"""Width and height of one panel, inches."""
_TITLE_INCHES = 0.9
_HOLD_RGB = (0.0, 0.45, 0.15)
_FAIL_RGB = (0.75, 0.0, 0.0)


@dataclass(frozen=True)
class PanelState:
    """What one panel draws: the object's pose in the gripper frame (metres), the joints,
    and where they come from (``"simulated"``, ``"planned"`` or ``"none"``)."""

    object2gripper: Array | None
    joints: Array | None
    source: str
    clipped: bool = False


def panel_state(result: GraspSimResult, gripper: Gripper) -> PanelState:
    """The pose and joints a grasp's panel shows: from the simulation when it ran (the end
    of the lift test, or where the trial stopped), else the planned ones."""
    k = gripper.table.n_actuated

    def joints(values: Any) -> Array | None:
        if values is None:
            return None
        q = np.asarray(values, dtype=np.float64)
        return q if q.shape == (k,) and np.all(np.isfinite(q)) else None

    end = result.lift.object2gripper_end
    if end is not None:
        T = np.asarray(end, dtype=np.float64)
        if T.shape == (4, 4) and np.all(np.isfinite(T)):
            q = joints(result.lift.joints_end)
            if q is None:
                q = joints(result.planned_joints)
            return PanelState(T, gripper.initial.copy() if q is None else q, "simulated")
    G = result.planned_pose
    if G is not None and np.shape(G) == (4, 4) and np.all(np.isfinite(G)):
        q = joints(result.planned_joints)
        if q is None:
            q = gripper.initial.copy()
        inside = np.clip(q, gripper.lower, gripper.upper)  # a bad plan: draw a real hand
        return PanelState(np.linalg.inv(np.asarray(G, dtype=np.float64)), inside, "planned",
                          bool(np.any(inside != q)))
    return PanelState(None, None, "none")


class _Shapes:
    """The decimated object (mm, object frame), its dense surface samples (metres) and
    the decimated link and patch meshes (their own frames, mm), once per figure."""

    def __init__(self, gripper: Gripper, mesh: trimesh.Trimesh, max_faces: int,
                 coverage_distance: float) -> None:
        import trimesh as tm
        from pykdtree.kdtree import KDTree

        v, f = decimate(mesh, max_faces)
        closed = bool(mesh.is_watertight and mesh.is_winding_consistent)
        if closed and float(mesh.volume) < 0:
            f = f[:, ::-1]
        self.object = Drawable(v * 1e3, f, (*OBJECT_RGB, 1.0), cull=closed)
        self.face_size = 1e3 * math.sqrt(2.0 * float(mesh.area) / max(len(f), 1))
        # samples a third of the coverage distance apart: the distance to the nearest is
        # within a few tenths of a millimetre of the distance to the surface
        spacing = max(coverage_distance / 3.0, 2e-4)
        count = int(min(300_000, max(2000, float(mesh.area) / spacing**2)))
        points, _ = tm.sample.sample_surface(mesh, count, seed=0)
        self.surface = np.vstack([np.asarray(points, dtype=np.float64),
                                  np.asarray(mesh.vertices, dtype=np.float64)])
        self.tree = KDTree(self.surface)
        self.links = {name: decimate(m, max(max_faces // 3, 100), split_long_edges=False)
                      for name, m in gripper.link_meshes.items()}
        self.patches = [decimate(fg.patch, max(max_faces // 3, 100)) for fg in gripper.fingers]


def _draw_panel(ax: Any, result: GraspSimResult, gripper: Gripper, shapes: _Shapes,
                state: PanelState, coverage_distance: float) -> None:
    lift = result.lift
    title_rgb = _HOLD_RGB if lift.success else _FAIL_RGB
    if lift.success:
        margin = ("" if lift.force_margin_n is None
                  else f", margin {lift.force_margin_n:.2f} N")
        detail = f"slip {lift.slip_mm:.2f} mm / {lift.slip_deg:.2f} deg{margin}"
    else:
        slip = (f"slip {lift.slip_mm:.2f} mm / {lift.slip_deg:.2f} deg: "
                if math.isfinite(lift.slip_mm) else "")
        detail = textwrap.fill(slip + (lift.reason or "failed"), 58)
    ax.set_title(f"rank {result.rank}: {'holds' if lift.success else 'fails'}\n{detail}",
                 fontsize=8.5, pad=10, color=title_rgb)
    if state.object2gripper is None or state.joints is None:
        ax.set_axis_off()
        ax.text2D(0.5, 0.5, "nothing to draw:\nthe grasp's pose or joints are unreadable",
                  transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.3")
        return
    T, q = state.object2gripper, state.joints
    poses = gripper.link_poses(q)
    finger_links = {f.link for f in gripper.fingers}
    links = []
    for name, (v, f) in shapes.links.items():
        rgba = FINGER_RGBA if name in finger_links else PALM_RGBA
        links.append(Drawable(apply_mm(poses[name], v * 1e3), f, rgba, cull=False))
    inv = np.asarray(np.linalg.inv(T), dtype=np.float64)  # gripper -> object frame
    patches = []
    for finger, (v, f) in zip(gripper.fingers, shapes.patches, strict=True):
        vg = apply_mm(poses[finger.link], v * 1e3)
        centres_o = apply_mm(inv, vg[f].mean(axis=1)) / 1e3
        d, _ = shapes.tree.query(np.ascontiguousarray(centres_o))
        touch = np.asarray(d).reshape(-1) <= coverage_distance
        face_rgba = np.where(touch[:, None], (*TOUCH_RGB, 1.0), PATCH_RGBA)
        patches.append(Drawable(vg, f, PATCH_RGBA, cull=False, face_rgba=face_rgba))

    # camera and box as in render_scene
    obj_v = apply_mm(T, shapes.object.vertices)
    _, view = gripper_view(gripper, q, obj_v)
    every = np.vstack([d.vertices for d in links] or [gripper.contact_center(q)[None] * 1e3])
    lo, hi = view_box(every.min(axis=0), every.max(axis=0), obj_v)
    o = shapes.object
    keep = np.all((obj_v[o.faces].mean(axis=1) >= lo) & (obj_v[o.faces].mean(axis=1) <= hi),
                  axis=1)
    faces = o.faces[keep]
    front = float(np.max(every @ view.eye)) + 1.0  # faces wholly in front of the gripper
    obj_rgba = np.tile(np.asarray(o.rgba, dtype=np.float64), (len(faces), 1))
    obj_rgba[np.min(obj_v[faces] @ view.eye, axis=1) > front, 3] = GHOST_ALPHA
    obj = Drawable(obj_v, faces, o.rgba, o.cull, face_rgba=obj_rgba)
    bias = view.eye * 2.0 * shapes.face_size  # patches sort in front of what they touch
    patches = [Drawable(d.vertices + bias, d.faces, d.rgba, d.cull, d.face_rgba)
               for d in patches]
    set_box(ax, lo, hi, view)
    draw_triangles(ax, [obj, *links, *patches], view, None)
    style_axes(ax, ("x", "y", "z"), frame="gripper")
    ax.grid(False)
    ax.set_yticks([])
    ax.set_xlabel("")
    ax.set_ylabel("")
    if state.source == "simulated":
        note = ("object and fingers at the end of the lift test" if lift.success else
                "object and fingers where the trial stopped")
    else:
        note = "not simulated: planned pose" + (", joints clipped to their limits"
                                                if state.clipped else "")
    if not len(faces):
        note += "; object out of view"
    ax.text2D(0.0, 0.0, f"gripper frame, mm; {note}", transform=ax.transAxes,
              fontsize=6.5, color="0.35" if state.source == "simulated" else _FAIL_RGB)


def _layout(n: int) -> tuple[int, int]:
    cols = 2 if n == 4 else max(1, min(n, 3))
    return max(1, math.ceil(n / cols)), cols


def sim_figure(report: SimReport, gripper: Gripper, object_mesh: trimesh.Trimesh, *,
               coverage_distance: float = 0.0015, max_faces: int = 2500,
               title: str | None = None, dpi: int = 100) -> Figure:
    """The figure of :func:`render_sim_grasps`: one 3-D axes per grasp of ``report``, in
    report order (a report without grasps gets one empty panel saying so)."""
    from matplotlib.figure import Figure

    n = len(report.grasps)
    rows, cols = _layout(n)
    w, h = PANEL_INCHES
    height = rows * h + _TITLE_INCHES
    fig = Figure(figsize=(cols * w, height), dpi=dpi)
    grid = fig.add_gridspec(rows, cols, left=0.02, right=0.98, bottom=0.25 / height,
                            top=1.0 - _TITLE_INCHES / height, wspace=0.1, hspace=0.45)
    shapes = _Shapes(gripper, object_mesh, max_faces, coverage_distance)
    for i, result in enumerate(report.grasps):
        ax = fig.add_subplot(grid[i // cols, i % cols], projection="3d")
        _draw_panel(ax, result, gripper, shapes, panel_state(result, gripper),
                    coverage_distance)
    if not n:
        ax = fig.add_subplot(grid[0, 0])
        ax.set_axis_off()
        ax.text(0.5, 0.5, "no grasp simulated", ha="center", va="center", fontsize=10)
    if title is None:
        ok = sum(g.success for g in report.grasps)
        mode = "on a table" if report.table else "floating"
        title = (f"{report.gripper_name} on {Path(report.object_path).name}: {ok} of {n} "
                 f"grasp(s) hold at {report.config.grip_force:g} N ({mode}), after the lift "
                 "test")
    fig.suptitle(textwrap.fill(title, int(11 * cols * w)), fontsize=10,
                 y=1.0 - 0.08 / height, va="top")
    return fig


def render_sim_grasps(path: str | os.PathLike[str], report: SimReport, *,
                      gripper: Gripper | str | os.PathLike[str] | None = None,
                      object_mesh: trimesh.Trimesh | None = None,
                      coverage_distance: float = 0.0015, max_faces: int = 2500,
                      title: str | None = None, dpi: int = 100) -> Path:
    """Write a PNG with one panel per simulated grasp, at the end of the lift test.

    Parameters
    ----------
    path : str or path-like
        Output file (``.png``); missing folders are created.
    report : SimReport
        From :func:`isfgrasp.sim.simulate_grasps`.
    gripper : Gripper, path or built-in name, optional
        Default: the gripper file recorded in the report.
    object_mesh : trimesh.Trimesh, optional
        The object in metres, object frame; default: the report's object file and scale.
    coverage_distance : float, metres
        Patch faces this close to the object are drawn dark red.
    max_faces : int
        Faces drawn of the object at most (links and patches: a third).
    title : str, optional
        Figure title; default: gripper, object and how many grasps hold.
    dpi : int

    Returns
    -------
    Path

    Raises
    ------
    InputError
        For a non-positive ``dpi`` or ``max_faces``, or no gripper to draw.
    ObjectFormatError
        If the object file cannot be read or is a point cloud.
    """
    from ..render import _save_atomic
    from .simulate import resolve_gripper

    for name, value in (("dpi", dpi), ("max_faces", max_faces)):
        if not (isinstance(value, int) and not isinstance(value, bool) and value > 0):
            raise InputError(f"{name} must be a positive integer, got {value!r}.", field=name)
    spec = gripper if gripper is not None else report.gripper_path
    if spec is None:
        raise InputError("the report records no gripper file to draw.",
                         fix="pass the gripper (gripper=...).")
    g, _ = resolve_gripper(spec)
    mesh = object_mesh
    if mesh is None:
        from ..errors import ObjectFormatError
        from ..objects import load_object

        mesh = load_object(report.object_path, scale=report.scale).mesh
        if mesh is None:
            raise ObjectFormatError("the picture needs a mesh, this file is a point cloud.",
                                    path=report.object_path)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig = sim_figure(report, g, mesh, coverage_distance=coverage_distance,
                     max_faces=max_faces, title=title, dpi=dpi)
    return _save_atomic(fig, out, dpi)
