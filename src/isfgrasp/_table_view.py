"""How the pictures draw a support plane (the robot cell's table).

A plane is ``(a, b, c, d)`` with ``a x + b y + c z + d = 0`` in metres, its normal
``(a, b, c)`` pointing out of the table (the side the parts lie on), as the cell writes it.
The overview shows it as a translucent grey patch under the parts; a grasp's section shows
its trace, the table side shaded, so the fingertips' height above it can be read off.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._drawing import Drawable

__all__ = ["TABLE_RGBA", "unit_plane", "table_patch", "trace_coefficients", "draw_table_trace"]

Array = NDArray[np.float64]
TABLE_RGBA = (0.55, 0.55, 0.55, 0.30)


def unit_plane(plane: ArrayLike) -> tuple[Array, float]:
    """``(n, d)`` of ``plane`` scaled so that ``|n| = 1``."""
    p = np.asarray(plane, dtype=np.float64).reshape(4)
    s = float(np.linalg.norm(p[:3]))
    return p[:3] / s, float(p[3]) / s


def table_patch(plane: ArrayLike, lo_mm: Array, hi_mm: Array, *, cells: int = 12) -> Drawable:
    """A square grid of ``cells`` x ``cells`` quads on ``plane`` (metres), drawn in mm,
    centred under the middle of the box ``lo_mm .. hi_mm`` and as wide as its largest side
    (small quads so that the painter's sort orders them among the parts' faces)."""
    n, d = unit_plane(plane)
    mid = 0.5 * (np.asarray(lo_mm, float) + np.asarray(hi_mm, float))
    centre = mid - (mid @ n + 1e3 * d) * n  # the middle's foot on the plane, mm
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    half = 0.5 * float(np.max(np.asarray(hi_mm, float) - np.asarray(lo_mm, float)))
    t = np.linspace(-half, half, cells + 1)
    gu, gv = np.meshgrid(t, t, indexing="ij")
    verts = centre + gu.reshape(-1, 1) * u + gv.reshape(-1, 1) * v
    k = cells + 1
    i, j = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
    a = (i * k + j).ravel()
    faces = np.concatenate([np.stack([a, a + k, a + k + 1], axis=1),
                            np.stack([a, a + k + 1, a + 1], axis=1)])
    return Drawable(verts, faces.astype(np.int64), TABLE_RGBA, cull=False)


def trace_coefficients(plane: ArrayLike, object2gripper: Array, origin_mm: Array,
                       right: Array, up: Array) -> tuple[float, float, float]:
    """``(a, b, k)``: the trace of ``plane`` (object frame, metres) on the section through
    ``origin_mm`` spanned by ``right`` and ``up`` (gripper frame, mm) is ``a s + b u = k``
    in section coordinates ``(s, u)`` (mm), the table on the side ``a s + b u < k``."""
    n_o, d_o = unit_plane(plane)
    R, t = object2gripper[:3, :3], object2gripper[:3, 3]
    # object -> gripper: x_g = R x_o + 1e3 t (mm); the plane n_o . x_o + 1e3 d_o = 0 (mm)
    n_g = R @ n_o
    c_g = float(n_g @ (1e3 * t)) - 1e3 * d_o  # n_g . x_g = c_g on the plane
    return float(n_g @ right), float(n_g @ up), c_g - float(n_g @ origin_mm)


def draw_table_trace(ax: Any, a: float, b: float, k: float) -> bool:
    """Draw, into a section's 2-D axes (after its limits are set), the table's trace
    ``a s + b u = k`` (:func:`trace_coefficients`) and shade the table's side. Returns
    whether the table shows in the axes."""
    if abs(a) + abs(b) < 1e-9:
        return False  # the section is parallel to the table
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    side = corners @ np.array([a, b]) - k  # < 0: inside the table
    if np.all(side > 0):
        return False
    poly, line = [], []  # the table's part of the axes; where its edge crosses them
    for p, q, sp, sq in zip(corners, np.roll(corners, -1, axis=0), side, np.roll(side, -1),
                            strict=True):
        if sp <= 0:
            poly.append(p)
            if sp == 0:
                line.append(p)
        if (sp < 0 < sq) or (sq < 0 < sp):
            poly.append(p + (q - p) * sp / (sp - sq))
            line.append(poly[-1])
    ax.fill(*np.array(poly).T, color=TABLE_RGBA[:3], alpha=0.25, zorder=1, linewidth=0)
    if len(line) >= 2:
        ends = np.array(line[:2])
        ax.plot(*ends.T, color="0.35", linewidth=1.2, linestyle="--", zorder=1)
        at = ends[int(np.argmax(ends[:, 0]))]  # its right end, just above the line
        ax.text(at[0] - 0.02 * (x1 - x0), at[1], "table", fontsize=6.5, color="0.3",
                ha="right", va="bottom", zorder=4)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    return True
