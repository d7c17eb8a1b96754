"""Pictures of planned grasps and of ISF convergence (matplotlib, no display needed).

:func:`render_grasps` writes one PNG for a :class:`~isfgrasp.planner.PlanResult`:

- an **overview** in the object frame: the object (shaded mesh, or dots for a point
  cloud), the k-means start centres (bold dots), the colliding samples (faint crosses at
  their contact centres), and in red where the patches of the best grasps touch the
  object, each grasp's rank at the end of a line pointing back along its approach;
- per top grasp, a **3-D view in the gripper frame** (palm at the top, fingers pointing
  down, closing axis across; looking along the axis perpendicular to closing and
  approach, from the side with less object in front, a little from below and round),
  palm dark grey and fingers light, both translucent, contact patches red, dark where
  they lie within ``coverage_distance`` of the object (what the coverage percentages
  count); object parts wholly in front of the gripper are drawn faint;
- under it a **section** through the contact centre across the jaw (a hand with three or
  more fingers: across its approach, seen from the palm): object outline blue,
  gripper outlines grey, patch profiles red (dark where touching). The gap between red
  and blue is the gap between finger and object, so this is where a reader checks that
  the fingers sit on the surface.

All coordinates are millimetres with equal scaling on every axis. With no grasp the
overview alone is written with a message saying why (:func:`empty_message`).
:func:`plot_error_history` draws the fit error over ISF iterations like the paper's
Fig. 4(a).

Both functions write atomically: the PNG goes to a temporary file in the target folder,
then ``os.replace`` moves it into place, so an error never leaves a half-written file
and never damages an existing one.

matplotlib is imported only when a function here runs, and only through
``matplotlib.figure.Figure`` (never ``pyplot``), so no GUI backend is touched. The 3-D
panels use matplotlib's painter's algorithm; see :mod:`isfgrasp._drawing` for how the
meshes are decimated and sorted.
"""

from __future__ import annotations

import dataclasses
import math
import os
import secrets
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._drawing import (
    CENTRE_RGB,
    CLOUD_RGB,
    COLLIDE_RGBA,
    COMPLETED_RGB,
    OBJECT_RGB,
    PATCH_RGBA,
    TOUCH_RGB,
    Drawable,
    GraspGeometry,
    ObjectCache,
    View,
    apply_mm,
    contact_centre,
    decimate,
    draw_triangles,
    equal_limits,
    section_segments,
    set_box,
    short_name,
    style_axes,
)
from ._table_view import TABLE_RGBA, draw_table_trace, table_patch, trace_coefficients
from .errors import InputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from .gripper import Gripper
    from .planner import Grasp, PlanResult, Scene

__all__ = [
    "render_grasps",
    "render_scene",
    "render_overview",
    "plot_error_history",
    "decimate",
    "render_section",
    "empty_message",
    "figure_layout",
    "figure_size",
    "PANEL_INCHES",
]

Array = NDArray[np.float64]

PANEL_INCHES = (4.2, 5.4)
"""Width and height of one panel of :func:`render_grasps`, inches."""
_TITLE_INCHES = 0.8

def render_grasps(path: str | os.PathLike[str], result: PlanResult, gripper: Gripper, *,
                  top: int = 3, title: str | None = None, dpi: int = 110,
                  max_faces: int = 3000, table: ArrayLike | None = None) -> Path:
    """Write a PNG of the object and the best grasps.

    Panels: an overview in the object frame (object, k-means centres as bold dots,
    colliding samples as faint crosses at their contact centres, the top grasps' contact
    patches with their ranks), then per grasp ``1 .. min(top, len(result.grasps))`` a 3-D
    view in the gripper frame (:func:`render_scene`) above a section through the contact
    centre (:func:`render_section`), titled with rank, fit error, width and per-finger
    coverage. With no grasp the overview alone says "no collision-free grasp found".

    Parameters
    ----------
    path : str or path-like
        Output file (``.png``); its folder must exist.
    result : PlanResult
        From :meth:`isfgrasp.planner.Planner.plan`.
    gripper : Gripper
        The gripper the result was planned for.
    top : int
        Number of grasp panels at most (>= 0).
    title : str, optional
        Figure title; default names the gripper, the object and the sample counts.
    dpi : int
        Pixels per inch; the image is :func:`figure_size` inches times ``dpi``.
    max_faces : int
        Faces drawn per mesh at most.
    table : (4,) float, optional
        Support plane ``a x + b y + c z + d = 0`` (the object's frame, metres; normal out
        of the table): drawn under the parts in the overview, and as its trace in each
        grasp's section (:mod:`isfgrasp._table_view`).

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        For a negative ``top``, a non-positive ``dpi`` or ``max_faces``, or a missing
        output folder.
    """
    out = _check_out(path)
    if not (isinstance(top, int) and not isinstance(top, bool) and top >= 0):
        raise InputError(f"top must be an integer >= 0, got {top!r}.", field="top",
                         fix="e.g. top=3.")
    _check_positive(dpi=dpi, max_faces=max_faces)
    from matplotlib.figure import Figure

    grasps = result.grasps[:top]
    rows, cols = figure_layout(len(grasps))
    width, height = figure_size(len(grasps))
    fig = Figure(figsize=(width, height), dpi=dpi)
    grid = fig.add_gridspec(rows, cols, left=0.01, right=0.99, bottom=0.5 / height,
                            top=1.0 - _TITLE_INCHES / height, wspace=0.12,
                            hspace=1.1 / PANEL_INCHES[1])
    cache = ObjectCache(result.scene, max_faces)
    geos = [GraspGeometry(cache, gripper, g, result.config.coverage_distance) for g in grasps]
    ax = fig.add_subplot(grid[0, 0], projection="3d", computed_zorder=False)
    render_overview(ax, result, gripper, top=top, _cache=cache, _geometries=geos,
                    table=table)
    for i, (grasp, geo) in enumerate(zip(grasps, geos, strict=True)):
        cell = grid[(i + 1) // cols, (i + 1) % cols].subgridspec(
            2, 1, height_ratios=[3.0, 2.0], hspace=0.12)
        ax = fig.add_subplot(cell[0], projection="3d")
        render_scene(ax, result.scene, gripper, grasp, rank=i + 1, _geometry=geo)
        ax2 = fig.add_subplot(cell[1])
        box = ax2.get_position()
        dx = 0.42 / width  # room for the tick labels and the y label
        ax2.set_position((box.x0 + dx, box.y0, box.width - dx, box.height))
        render_section(ax2, result.scene, gripper, grasp, _geometry=geo, table=table)
    if title is None:
        name = result.scene.data.path.name if result.scene.data.path is not None else "object"
        shown = (f"best {len(grasps)} of {len(result.grasps)} grasps" if len(grasps) <
                 len(result.grasps) else f"{len(result.grasps)} grasp(s)")
        title = (f"{gripper.name} on {name}: {shown}, "
                 f"{result.n_collision_free} of {len(result.samples)} samples collision-free")
    fig.suptitle(textwrap.fill(title, int(11 * width)), fontsize=11, y=1.0 - 0.08 / height,
                 va="top")
    return _save_atomic(fig, out, dpi)


def render_overview(ax: Any, result: PlanResult, gripper: Gripper, *, top: int = 3,
                    max_faces: int = 3000, _cache: ObjectCache | None = None,
                    _geometries: list[GraspGeometry] | None = None,
                    table: ArrayLike | None = None) -> None:
    """Draw the overview into a 3-D axes, object frame: the object, the k-means start
    centres (bold dots), the colliding samples (faint crosses at their contact centres)
    and the contact patches of the ``top`` best grasps with their ranks at the end of a
    line that points back along the approach; a ``table`` plane (metres) as a grey patch
    under the parts (camera clouds: the frame named the clouds'). Create ``ax`` with
    ``computed_zorder=False`` so the markers stay on top of the mesh."""
    from matplotlib.lines import Line2D

    scene = result.scene
    cache = _cache or ObjectCache(scene, max_faces)
    view = View.from_angles(elev=22.0, azim=-58.0)
    parts: list[Drawable] = []
    grasps = result.grasps[:top]
    lo, hi = cache.bounds()
    geos = _geometries or [GraspGeometry(cache, gripper, g, result.config.coverage_distance)
                           for g in grasps]
    # The contacts lie a fraction of a millimetre off the surface, less than a triangle's
    # size, so the painter's sort would interleave them with the object's faces; moved
    # towards the camera (which an orthographic picture does not show) they sort in front.
    bias = view.eye * 2.0 * cache.face_size
    for grasp, geo in zip(grasps, geos, strict=True):
        for d, touching in zip(geo.patches, geo.touch, strict=True):
            if touching.any():  # only where the patch touches: the paper's red contacts
                v = apply_mm(grasp.gripper2object, d.vertices) + bias
                parts.append(Drawable(v, d.faces[touching], (*TOUCH_RGB, 1.0), cull=False))
    if table is not None:
        floor = table_patch(table, lo, hi)
        parts.insert(0, floor)
        lo = np.minimum(lo, floor.vertices.min(axis=0))
        hi = np.maximum(hi, floor.vertices.max(axis=0))
    set_box(ax, lo, hi, view)
    cloud = draw_triangles(ax, [cache.drawable(), *parts], view, cache.cloud(),
                           cache.observed)
    bad = [g for g in result.samples if not g.collision_free]
    if bad:
        c = np.array([contact_centre(gripper, g) for g in bad]) * 1e3
        c = c[np.all(np.isfinite(c), axis=1)]
        ax.scatter(c[:, 0], c[:, 1], c[:, 2], marker="x", s=16, color=COLLIDE_RGBA,
                   linewidths=0.9, depthshade=False, zorder=3)
    k = scene.centres * 1e3
    ax.scatter(k[:, 0], k[:, 1], k[:, 2], s=48, color=CENTRE_RGB, edgecolors="white",
               linewidths=0.9, depthshade=False, zorder=4)
    for i, grasp in enumerate(grasps):
        c = contact_centre(gripper, grasp) * 1e3
        a = grasp.gripper2object[:3, :3] @ gripper.approach
        # towards the palm, where the gripper comes from; staggered so labels of nearby
        # grasps do not cover each other
        tip = c - (0.18 + 0.06 * i) * float(np.max(hi - lo)) * a
        # the better ranked on top where the labels of nearby grasps overlap
        front = 6.0 + (len(grasps) - i) * 0.01
        ax.plot(*np.stack([c, tip]).T, color="black", linewidth=1.2, zorder=5)
        ax.text(*tip, f"{i + 1}", fontsize=9, fontweight="bold", color="black", zorder=front,
                ha="center", va="center",
                bbox={"boxstyle": "circle,pad=0.2", "fc": "white", "ec": "black", "lw": 0.8})
    completed = bool(cloud and cache.observed is not None and not cache.observed.all())
    handles = [
        Line2D([], [], color=CLOUD_RGB if cloud else OBJECT_RGB, marker="." if cloud else "s",
               linestyle="", label="object" if not completed else "object, seen"),
        *([Line2D([], [], color=COMPLETED_RGB, marker=".", linestyle="",
                  label="hidden side, completed (not seen)")] if completed else []),
        Line2D([], [], color=CENTRE_RGB, marker="o", linestyle="", markersize=6,
               label=f"k-means start centres ({len(k)})"),
        Line2D([], [], color=COLLIDE_RGBA, marker="x", linestyle="",
               label=f"colliding samples ({len(bad)} of {len(result.samples)})"),
    ]
    if table is not None:
        handles.append(Line2D([], [], color=TABLE_RGBA[:3], marker="s", linestyle="",
                              label="table (support plane)"))
    if grasps:
        handles.append(Line2D([], [], color=TOUCH_RGB, marker="s", linestyle="",
                              label="contact of the top grasps"))
        handles.append(Line2D([], [], color="black", marker="$1$", linestyle="-",
                              label="grasp rank, line = approach"))
    # on a table the rank labels stand above the parts (the approach comes down), where
    # the legend would be: it goes under the plot
    ax.legend(handles=handles, loc="lower left" if table is not None else "upper left",
              fontsize=7, frameon=False, borderaxespad=0.0, handlelength=1.4)
    if not result.grasps:
        ax.text2D(0.5, 0.02, empty_message(result), transform=ax.transAxes, ha="center",
                  va="bottom", fontsize=9, color=(0.75, 0.0, 0.0), fontweight="bold",
                  bbox={"fc": "white", "ec": (0.75, 0, 0), "alpha": 0.9}, zorder=7)
    cell_clouds = table is not None and scene.data.mesh is None
    ax.set_title("overview (the clouds' frame)" if cell_clouds else "overview (object frame)",
                 fontsize=9, pad=0)
    style_axes(ax, ("x", "y", "z"))


def render_scene(ax: Any, scene: Scene, gripper: Gripper, grasp: Grasp | None = None, *,
                 rank: int | None = None, coverage_distance: float = 0.0015,
                 view: tuple[float, float, float] | None = None, max_faces: int = 3000,
                 _geometry: GraspGeometry | None = None) -> None:
    """Draw the object and, if given, one grasp into a 3-D matplotlib axes.

    With a grasp the scene is drawn in the **gripper frame** (so every grasp looks the
    same way round: palm at the top, fingers pointing down, closing axis across),
    looking along the base axis perpendicular to the closing axis and the approach,
    from the side with less object in front, 20 degrees from below and 15 degrees
    round the approach axis. Without one the object is drawn in its own frame.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.Axes3D
    scene : Scene
        ``result.scene``: the object mesh (or cloud) and its surface index.
    gripper : Gripper
    grasp : Grasp, optional
        Drawn at its joints; the title gives ``rank``, the fit error, the width and each
        finger's coverage.
    rank : int, optional
    coverage_distance : float, metres
        Patch faces whose centre lies this close to the surface are drawn dark red.
    view : (elev, azim, roll) degrees, optional
        Overrides the default camera (angles in the frame drawn).
    max_faces : int
        Faces drawn per mesh at most.
    """
    if grasp is None:
        cache = ObjectCache(scene, max_faces)
        v = View.from_angles(*(view or (22.0, -58.0, 0.0)))
        lo, hi = cache.bounds()
        set_box(ax, lo, hi, v)
        draw_triangles(ax, [cache.drawable()], v, cache.cloud(), cache.observed)
        style_axes(ax, ("x", "y", "z"))
        return
    geo = _geometry or GraspGeometry(ObjectCache(scene, max_faces), gripper, grasp,
                                      coverage_distance)
    v = View.from_angles(*view) if view is not None else geo.view3d
    lo, hi = geo.box
    set_box(ax, lo, hi, v)
    bias = v.eye * 2.0 * geo.cache.face_size  # see render_overview
    patches = [dataclasses.replace(d, vertices=d.vertices + bias) for d in geo.patches]
    draw_triangles(ax, [geo.object_drawable(lo, hi, v.eye), *geo.links, *patches], v,
                   *geo.cloud(lo, hi))
    names = [short_name(f.link) for f in gripper.fingers]
    cov = "  ".join(f"{n} {c:.0%}" for n, c in zip(names, grasp.coverage, strict=True))
    head = f"#{rank}   " if rank is not None else ""
    opening = (f"width {grasp.width * 1e3:.1f} mm" if gripper.has_width else
               f"aperture {gripper.aperture(grasp.joints) * 1e3:.1f} mm")
    ax.set_title(f"{head}fit {grasp.fit_error * 1e3:.2f} mm   {opening}"
                 f"\ncoverage: {cov}", fontsize=9, pad=14)
    style_axes(ax, ("x", "y", "z"), frame="gripper")
    ax.grid(False)
    ax.set_yticks([])  # seen end-on: its ticks would pile up
    ax.set_xlabel("")  # the x ticks end up at the top, under the title
    ax.set_ylabel("")
    axes = f"approach {_axis_name(np.asarray(gripper.approach, dtype=np.float64))} (palm up)"
    if len(gripper.fingers) == 2:
        axes += f", jaw along {_axis_name(gripper.closing_axis(grasp.joints)).lstrip('+-')}"
    ax.text2D(0.0, 0.0, f"gripper frame, mm: {axes};\n"
              "object parts in front of the gripper faint",
              transform=ax.transAxes, fontsize=6.5, color="0.35")


def _axis_name(v: Array) -> str:
    """A direction of the gripper frame in words: ``+z`` when it lies within 2 degrees of
    a frame axis, else its rounded components."""
    v = v / max(float(np.linalg.norm(v)), 1e-12)
    i = int(np.argmax(np.abs(v)))
    if abs(v[i]) >= math.cos(math.radians(2.0)):
        return f"{'+' if v[i] > 0 else '-'}{'xyz'[i]}"
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


def render_section(ax: Any, scene: Scene, gripper: Gripper, grasp: Grasp, *,
                   coverage_distance: float = 0.0015, max_faces: int = 3000,
                   _geometry: GraspGeometry | None = None,
                   table: ArrayLike | None = None) -> None:
    """Draw a 2-D section through the contact centre, across the jaw, into ``ax``.

    The plane holds the closing axis and the approach; it is seen from the same side as
    the 3-D view of :func:`render_scene`, palm up. A hand with three or more fingers is cut
    across its approach instead, seen from the palm, so that every finger shows. Object
    outline blue (a cloud: the samples within one spacing of the plane), finger and palm
    outlines grey, contact patch profiles red: the gap between red and blue is the gap
    between finger and object. Axes are millimetres in the section plane (equal scaling).
    A ``table`` plane (object frame, metres) shows as its trace, the table's side shaded.
    """
    from matplotlib.collections import LineCollection

    geo = _geometry or GraspGeometry(ObjectCache(scene, max_faces), gripper, grasp,
                                      coverage_distance)
    right, up = geo.section_axes
    origin = geo.centre_g

    def flat(seg: Array) -> Array:  # (n, 2, 3) gripper frame -> (n, 2, 2) section coords
        d = seg - origin
        return np.stack([d @ right, d @ up], axis=-1)

    labels: list[tuple[float, str]] = []
    label_at: list[Array] = []
    plane_o = apply_mm(grasp.gripper2object, origin[None])[0] / 1e3
    normal_o = grasp.gripper2object[:3, :3] @ geo.section_normal
    obj = scene.data.mesh
    lims: list[Array] = []
    for name, mesh in geo.link_meshes_g.items():
        seg = section_segments(mesh, geo.section_normal, origin)
        if len(seg):
            colour = "0.55" if name in geo.finger_links else "0.25"
            ax.add_collection(LineCollection(list(flat(seg)), colors=colour, linewidths=1.2))
            lims.append(flat(seg).reshape(-1, 2))
    patch_up = []
    for finger, patch in zip(gripper.fingers, geo.patch_meshes_g, strict=True):
        seg = section_segments(patch, geo.section_normal, origin)
        if len(seg):
            touch = geo.touching(seg.mean(axis=1))
            colours = np.where(touch[:, None], TOUCH_RGB, PATCH_RGBA[:3])
            ax.add_collection(LineCollection(list(flat(seg)), colors=colours, linewidths=2.6,
                                             zorder=3))
            patch_up.append(flat(seg).reshape(-1, 2)[:, 1])
            x = float(flat(seg)[..., 0].mean())
            labels.append((x, short_name(finger.link)))
            # beside the patch, outwards from the contact centre (across the approach)
            c = flat(seg).reshape(-1, 2).mean(axis=0)
            label_at.append(c + 5.0 * c / max(float(np.linalg.norm(c)), 1e-6))
    if obj is not None:
        seg_o = section_segments(obj, normal_o, plane_o)  # object frame, metres
        if len(seg_o):
            seg = apply_mm(geo.object2gripper, seg_o.reshape(-1, 3) * 1e3).reshape(-1, 2, 3)
            ax.add_collection(LineCollection(list(flat(seg)), colors=[OBJECT_RGB], linewidths=1.6,
                                             zorder=2))
    else:
        p = geo.object_g
        near = np.abs((p - origin) @ geo.section_normal) <= 1e3 * scene.prepared.spacing
        q = flat(np.repeat(p[near][:, None, :], 2, axis=1))[:, 0]
        seen = (np.ones(len(q), dtype=np.bool_) if geo.cache.observed is None
                else geo.cache.observed[near])
        for mask, rgb in ((~seen, COMPLETED_RGB), (seen, OBJECT_RGB)):
            if mask.any():
                ax.scatter(q[mask, 0], q[mask, 1], s=2, color=rgb, zorder=2)
    # the fingers from their tips to a little above the patches, equal scaling
    fz = [flat(section_segments(m, geo.section_normal, origin)).reshape(-1, 2)
          for n, m in geo.link_meshes_g.items() if n in geo.finger_links]
    pts = np.concatenate([p for p in fz if len(p)] or lims or [np.zeros((1, 2))])
    if geo.across_approach:  # every finger's section and its name, all round
        pts = np.concatenate([pts] + [p[None] for p in label_at])
        lo, hi = pts.min(axis=0) - 3.0, pts.max(axis=0) + 3.0
    else:  # from the fingertips to a little above the patches
        top = max(float(np.concatenate(patch_up).max()) if patch_up else 0.0, 0.0)
        lo = np.array([pts[:, 0].min() - 3.0, pts[:, 1].min() - 4.0])
        hi = np.array([pts[:, 0].max() + 3.0, min(float(pts[:, 1].max()), top + 8.0) + 2.0])
    trace = (None if table is None else
             trace_coefficients(table, geo.object2gripper, origin, right, up))
    if trace is not None and not geo.across_approach:  # down to 3 mm below the table
        a, b, k = trace
        if abs(b) > 1e-6:
            below = min((k - a * x) / b for x in (lo[0], hi[0])) - 3.0
            if below > lo[1] - 15.0:  # a table far below the fingers stays out of view
                lo = np.array([lo[0], min(lo[1], below)])
    equal_limits(ax, lo, hi)
    if trace is not None:
        draw_table_trace(ax, *trace)
    if geo.across_approach:  # finger names beside their patches
        for (_, name), (x, y) in zip(labels, label_at, strict=True):
            ax.text(x, y, name, ha="center", va="center", fontsize=7, color="0.3",
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.7, "pad": 0.5})
    else:
        for x, name in labels:  # finger names under the fingertips
            ax.text(x, ax.get_ylim()[0], name, ha="center", va="bottom", fontsize=7,
                    color="0.3")
    ax.tick_params(labelsize=6, pad=1)
    if geo.across_approach:
        ax.set_xlabel("across the hand [mm]", fontsize=7, labelpad=0)
        ax.set_ylabel("seen from the palm [mm]", fontsize=7, labelpad=0)
        what = "section across the approach"
    else:
        ax.set_xlabel("across the jaw [mm]", fontsize=7, labelpad=0)
        ax.set_ylabel("towards palm [mm]", fontsize=7, labelpad=0)
        what = "section through the contact centre"
    ax.grid(True, color="0.92", linewidth=0.6)
    ax.set_title(f"{what}; dark red: patch within {geo.coverage_distance * 1e3:.1f} mm",
                 fontsize=7, pad=2)


def plot_error_history(path: str | os.PathLike[str], histories: Sequence[ArrayLike], *,
                       title: str | None = None, yscale: Literal["log", "linear"] = "log",
                       labels: Sequence[str] | None = None, dpi: int = 110) -> Path:
    """Write a PNG of the fit error over ISF iterations (the paper's Fig. 4(a) style).

    Parameters
    ----------
    path : str or path-like
        Output file (``.png``); its folder must exist.
    histories : sequence of (n, 4) float
        ``FitResult.history`` rows: pyramid level, mean distance (metres), kept pairs,
        IPFO iterations. Non-finite distances are skipped.
    title : str, optional
    yscale : {"log", "linear"}
    labels : sequence of str, optional
        One legend entry per history; default "run 0", "run 1", ... (no legend for one).
    dpi : int

    Returns
    -------
    Path

    Raises
    ------
    InputError
        For a history that is not ``(n, 4)``, mismatched ``labels`` or a bad ``yscale``.
    """
    out = _check_out(path)
    _check_positive(dpi=dpi)
    if yscale not in ("log", "linear"):
        raise InputError(f"yscale must be 'log' or 'linear', got {yscale!r}.", field="yscale")
    hs = []
    for i, h in enumerate(histories):
        a = np.asarray(h, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 4:
            raise InputError(f"history {i} has shape {a.shape}, expected (n, 4) rows of "
                             "(level, mean distance m, kept pairs, IPFO iterations).",
                             field=f"histories[{i}]", fix="pass FitResult.history arrays.")
        hs.append(a)
    if labels is not None and len(labels) != len(hs):
        raise InputError(f"{len(labels)} labels for {len(hs)} histories.", field="labels")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.8), dpi=dpi)
    ax = fig.add_subplot(1, 1, 1)
    colors = [f"C{i % 10}" for i in range(len(hs))]
    for i, h in enumerate(hs):
        it = np.arange(1, len(h) + 1)
        err = h[:, 1] * 1e3
        ok = np.isfinite(err) & ((err > 0) if yscale == "log" else True)
        label = labels[i] if labels is not None else f"run {i}"
        ax.plot(it[ok], err[ok], color=colors[i], linewidth=1.3, label=label)
        change = np.flatnonzero(np.diff(h[:, 0]) != 0) + 1  # first row of each new level
        change = change[ok[change]]
        ax.plot(it[change], err[change], "o", color=colors[i], markerfacecolor="white",
                markersize=5)
        if len(hs) == 1 and len(h):
            starts = np.r_[0, np.flatnonzero(np.diff(h[:, 0]) != 0) + 1]
            for j, s in enumerate(starts):
                if s > 0:
                    ax.axvline(s + 0.5, color="0.6", linestyle=":", linewidth=1.0)
                end = starts[j + 1] if j + 1 < len(starts) else len(h)
                ax.text((s + end + 1) / 2, 1.01, f"level {int(h[s, 0])}", ha="center",
                        va="bottom", fontsize=7, color="0.35",
                        transform=ax.get_xaxis_transform())
    ax.set_yscale(yscale)
    if yscale == "log":  # plain millimetres: 0.2, 0.5, 1, 2, 5 (every tick within a decade)
        from matplotlib.ticker import FuncFormatter

        y0, y1 = ax.get_ylim()
        keep = (1, 2, 5) if y0 > 0 and y1 / y0 > 10.0 else tuple(range(1, 10))

        def mm(y: float, _: object) -> str:
            if y <= 0:
                return ""
            m = y / 10.0 ** math.floor(math.log10(y) + 1e-9)
            return f"{y:g}" if round(m) in keep and abs(m - round(m)) < 1e-6 else ""

        ax.yaxis.set_major_formatter(FuncFormatter(mm))
        ax.yaxis.set_minor_formatter(FuncFormatter(mm))
    ax.set_xlabel("ISF iteration")
    ax.set_ylabel("mean fit distance [mm]")
    ax.grid(True, which="both", color="0.9", linewidth=0.6)
    ax.set_title(title or "ISF fit error (circles: pyramid level changes, coarse to fine)",
                 fontsize=10, pad=14 if len(hs) == 1 else 6)
    if not hs or not any(len(h) for h in hs):
        ax.text(0.5, 0.5, "no iterations", transform=ax.transAxes, ha="center")
    elif len(hs) > 1 or labels is not None:
        ax.legend(fontsize=8, frameon=False)
    fig.tight_layout()
    return _save_atomic(fig, out, dpi)


def empty_message(result: PlanResult) -> str:
    """What :func:`render_grasps` writes when ``result`` has no grasp: "no collision-free
    grasp found" when every sample collides or failed, else says why none was kept."""
    n, free = len(result.samples), result.n_collision_free
    if not free:
        return f"no collision-free grasp found\n(all {n} samples collide or failed)"
    return ("no usable grasp found\n"
            + textwrap.fill(f"{free} of {n} samples are collision-free, but none has every "
                            f"finger covering >= {result.config.min_coverage:.0%} of its patch",
                            44))


def figure_layout(n_grasps: int) -> tuple[int, int]:
    """``(rows, cols)`` of :func:`render_grasps` for ``n_grasps`` grasp panels plus the
    overview: one row up to three panels, 2 x 2 for four, then three columns."""
    n = n_grasps + 1
    cols = 2 if n == 4 else min(n, 3)
    return math.ceil(n / cols), cols


def figure_size(n_grasps: int) -> tuple[float, float]:
    """``(width, height)`` inches of :func:`render_grasps` with ``n_grasps`` grasp panels:
    ``PANEL_INCHES`` per panel plus a title strip."""
    rows, cols = figure_layout(n_grasps)
    w, h = PANEL_INCHES
    return cols * w, rows * h + _TITLE_INCHES


def _check_out(path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    if not out.parent.is_dir():
        raise InputError(f"the folder of {str(out)!r} does not exist.", field="path",
                         fix="create the folder first or write elsewhere.")
    return out


def _check_positive(**values: int) -> None:
    for name, value in values.items():
        if not (isinstance(value, int) and value > 0):
            raise InputError(f"{name} must be a positive integer, got {value!r}.", field=name)


def _save_atomic(fig: Figure, out: Path, dpi: int) -> Path:
    """``fig`` as PNG to a temporary file beside ``out``, then ``os.replace``; the temporary
    file is removed if anything fails, and an existing ``out`` is left as it was."""
    tmp = out.with_name(f".{out.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as fh:  # "x": never clobber; default permissions (umask)
            fig.savefig(fh, format="png", dpi=dpi)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out
