"""Mesh construction for the built-in grippers (:mod:`isfgrasp.builtin`).

A finger is a *slab*: a 2-D profile extruded along one axis. The profile lives in the
plane spanned by the link's ``x`` axis (across the finger, the closing direction) and a
profile axis ``s`` (the link ``z`` or ``y`` axis); it is bounded by an inner polyline
``x = x_inner(s)`` (the face towards the workpiece, on the ``-x`` side, with the pad's
groove cut into it) and a straight outer face ``x = x_outer``. The slab is extruded over
``v`` in ``[v_lo, v_hi]``, ``v`` being the remaining link axis.

Every inner-face quad spans the whole extrusion and is planar, so a contact patch built
as a finer grid over the same ``s`` samples lies exactly on the finger's surface.
Meshes are built face by face with outward (counter-clockwise) winding; the patch faces
point to ``-x``, out of the finger towards the workpiece.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import trimesh
from numpy.typing import NDArray

Array = NDArray[np.float64]
ProfileAxis = Literal["y", "z"]


def groove_profile(radius: float, half_chord: float, max_segment: float) -> tuple[Array, Array]:
    """Concave circular arc of a cylindrical groove.

    Returns ``s`` from ``-half_chord`` to ``half_chord`` and the depth into the finger
    measured from the chord (0 at the rims, the sagitta at ``s = 0``). The arc is split
    into an even number of equal angles (so the deepest point is a sample) with chords
    no longer than ``max_segment`` (metres).
    """
    beta = math.asin(half_chord / radius)
    n = 2 * max(1, math.ceil(beta * radius / max_segment))
    phi = np.linspace(-beta, beta, n + 1)
    return radius * np.sin(phi), radius * np.cos(phi) - radius * math.cos(beta)


def vgroove_profile(included_angle: float, depth: float) -> tuple[Array, Array]:
    """V groove: ``s`` and depth at the two rims and the apex."""
    half = depth * math.tan(0.5 * included_angle)
    return np.array([-half, 0.0, half]), np.array([0.0, depth, 0.0])


def subdivide(s: Array, x: Array, max_segment: float) -> tuple[Array, Array]:
    """Insert points on every segment of the polyline so none is longer than ``max_segment``."""
    out_s, out_x = [s[:1]], [x[:1]]
    for i in range(len(s) - 1):
        length = math.hypot(s[i + 1] - s[i], x[i + 1] - x[i])
        t = np.linspace(0.0, 1.0, max(1, math.ceil(length / max_segment)) + 1)[1:]
        out_s.append(s[i] + t * (s[i + 1] - s[i]))
        out_x.append(x[i] + t * (x[i + 1] - x[i]))
    return np.concatenate(out_s), np.concatenate(out_x)


def _to_link(xsv: Array, faces: NDArray[np.int64], axis: ProfileAxis) -> trimesh.Trimesh:
    """Map ``(x, s, v)`` to link coordinates; keep the winding outward.

    ``axis="z"``: ``s`` is link ``z`` and ``v`` link ``y`` (a left-handed relabelling,
    so faces are reversed); ``axis="y"``: ``s`` is ``y`` and ``v`` is ``z``.
    """
    if axis == "z":
        return trimesh.Trimesh(xsv[:, [0, 2, 1]], faces[:, ::-1], process=False)
    return trimesh.Trimesh(xsv.copy(), faces, process=False)


def _quads(quads: list[tuple[int, int, int, int]]) -> NDArray[np.int64]:
    q = np.array(quads, dtype=np.int64).reshape(-1, 4)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def slab(s: Array, x_inner: Array, x_outer: float, v_lo: float, v_hi: float,
         axis: ProfileAxis) -> trimesh.Trimesh:
    """Watertight finger solid bounded by ``x_inner(s) <= x <= x_outer``.

    Parameters
    ----------
    s : (n,) float, metres
        Strictly increasing profile samples.
    x_inner : (n,) float, metres
        Inner face at each sample; must be below ``x_outer``.
    x_outer : float, metres
    v_lo, v_hi : float, metres
        Extent of the extrusion.
    axis : {"y", "z"}
        The link axis that ``s`` runs along.
    """
    n = len(s)
    xsv = np.empty((4 * n, 3))
    # index blocks: inner@v_lo, inner@v_hi, outer@v_lo, outer@v_hi
    outer = np.full(n, float(x_outer))
    for b, (x, v) in enumerate(((x_inner, v_lo), (x_inner, v_hi), (outer, v_lo), (outer, v_hi))):
        xsv[b * n:(b + 1) * n] = np.column_stack([x, s, np.full(n, v)])
    il, ih, ol, oh = (np.arange(n) + b * n for b in range(4))
    quads = []
    for i in range(n - 1):
        j = i + 1
        quads.append((il[i], ih[i], ih[j], il[j]))  # inner face, normal -x
        quads.append((ol[i], ol[j], oh[j], oh[i]))  # outer face, normal +x
        quads.append((il[i], il[j], ol[j], ol[i]))  # v_lo cap, normal -v
        quads.append((ih[i], oh[i], oh[j], ih[j]))  # v_hi cap, normal +v
    quads.append((il[0], ol[0], oh[0], ih[0]))  # s_min end, normal -s
    quads.append((il[-1], ih[-1], oh[-1], ol[-1]))  # s_max end, normal +s
    return _to_link(xsv, _quads(quads), axis)


def patch(s: Array, x_inner: Array, v_lo: float, v_hi: float, max_segment: float,
          axis: ProfileAxis) -> trimesh.Trimesh:
    """Open grid on the inner face ``x = x_inner(s)``, faces pointing to ``-x``."""
    m = max(1, math.ceil((v_hi - v_lo) / max_segment))
    v = np.linspace(v_lo, v_hi, m + 1)
    n = len(s)
    xsv = np.column_stack([np.repeat(x_inner, m + 1), np.repeat(s, m + 1), np.tile(v, n)])
    idx = np.arange(n * (m + 1)).reshape(n, m + 1)
    quads = [(idx[i, k], idx[i, k + 1], idx[i + 1, k + 1], idx[i + 1, k])
             for i in range(n - 1) for k in range(m)]
    return _to_link(xsv, _quads(quads), axis)


def mirror_x(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Mirror image in the plane ``x = 0``, winding reversed so it stays outward."""
    vertices = mesh.vertices * np.array([-1.0, 1.0, 1.0])
    return trimesh.Trimesh(vertices, mesh.faces[:, ::-1], process=False)


def box(lower: Array, upper: Array) -> trimesh.Trimesh:
    """Axis-aligned box between two corners."""
    return trimesh.creation.box(bounds=np.array([lower, upper], dtype=np.float64))


def area_centroid(mesh: trimesh.Trimesh) -> Array:
    """Area-weighted centroid of a surface, ``(3,)`` metres."""
    tri = mesh.triangles
    weights = mesh.area_faces
    return np.asarray((tri.mean(axis=1) * weights[:, None]).sum(axis=0) / weights.sum())


def mass_properties(mesh: trimesh.Trimesh, density: float) -> tuple[float, Array, Array]:
    """Mass (kg), centre of mass ``(3,)`` and inertia about it ``(3, 3)`` of a solid."""
    props = trimesh.triangles.mass_properties(mesh.triangles, density=density)
    return float(props.mass), np.asarray(props.center_mass), np.asarray(props.inertia)
