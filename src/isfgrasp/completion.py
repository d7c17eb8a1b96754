"""The hidden side of a part, completed from what the cameras saw.

A part lying on a table:

- :func:`mirror_completion`: the seen points reflected about one vertical plane (a plane
  that contains the table normal). Among vertical planes the one is chosen whose reflected
  points contradict the cameras least: a reflected point the cameras saw free space at is
  evidence against the plane (after Bohg et al., "Mind the gap", 2011). No plane that
  contradicts them on more than 15 % of its reflections completes anything.
- :func:`ridge_completion`: by local symmetry, each side point reflected about the ridge of
  its own cross-section (follows curved and tapering parts).

A part seen from one viewpoint with no table under it (a single-view scan):

- :func:`axis_mirror_completion`: the seen points reflected about the plane through the
  part's axis (:func:`symmetry_axis`: from the seen normals) that faces the camera.
- :func:`complete_single_view`: that completion added to a prepared cloud, the added
  points marked as not seen (what :class:`isfgrasp.planner.Planner` does with a cloud and
  ``PlanConfig.viewpoint``).

All keep the same reflections (:func:`_hidden_reflections`): where no camera saw free
space, above the table (when there is one), away from the seen points, not facing a camera
that saw a surface in front of them, and not stray.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree

from .tabletop import height
from .visibility import SeenSpace, ViewDepth

if TYPE_CHECKING:
    from .objects import PreparedObject

__all__ = ["mirror_completion", "ridge_completion", "axis_mirror_completion",
           "symmetry_axis", "complete_single_view", "MIN_COMPLETED"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]


MIN_COMPLETED = 3
"""A completed point needs this many other completed points within three spacings."""


def mirror_completion(points: Array, normals: Array, plane: Array, seen: SeenSpace, *,
                      spacing: float, tolerance: float = 0.002, angles: int = 36,
                      max_points: int = 600, min_hidden: float = 0.1, seed: int = 0,
                      max_contradiction: float = 0.15, drop_facing: bool = True
                      ) -> tuple[Array, Array, float]:
    """The hidden side of one part: ``(points, normals, contradiction)`` of its seen points
    reflected about the best vertical plane, keeping only reflections that land where the
    cameras did not see (and not within ``2.5 spacing`` of a seen point); ``contradiction``
    is the share of reflected points the best plane puts in seen free space.

    The search: for ``angles`` directions ``u`` in the table plane and offsets ``c`` every
    ``spacing`` across the part (and half its width beyond), the share of the reflections
    ``p - 2 (u . p - c) u`` of a subsample that the cameras saw as free (more than
    ``tolerance`` in front of a seen surface), among the planes that put at least
    ``min_hidden`` of them behind a seen surface (a plane the part is symmetric about in its
    seen side adds nothing). The least wins; ties go to the plane through the part's middle.
    When even the best plane puts more than ``max_contradiction`` of its reflections in
    seen free space, the part is not symmetric about any vertical plane and nothing is
    completed (with two views such a plane puts phantom points in the little that is
    left unseen). ``drop_facing``: as in :func:`ridge_completion`.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 10:
        return np.zeros((0, 3)), np.zeros((0, 3)), 1.0
    rng = np.random.default_rng(seed)
    sub = pts[rng.choice(len(pts), size=min(len(pts), max_points), replace=False)]
    up = plane[:3]
    a = np.cross(up, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 0.1:
        a = np.cross(up, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    best = (np.inf, np.inf, None, 0.0)
    tree = KDTree(pts)
    for t in np.linspace(0.0, np.pi, angles, endpoint=False):
        u = np.cos(t) * a + np.sin(t) * b
        s = sub @ u
        lo, hi = float(s.min()), float(s.max())
        mid = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo)
        offsets = np.arange(lo, hi + half + spacing, spacing)
        refl = sub[None, :, :] - 2.0 * (s[None, :, None] - offsets[:, None, None]) * u
        flat = refl.reshape(-1, 3)
        ex = seen.excess(flat).reshape(len(offsets), -1)
        free = (ex < -tolerance).mean(axis=1)
        # hidden and new: behind the seen surface and not onto a seen point
        behind = (ex > tolerance).ravel()
        hidden_new = np.zeros(behind.shape, dtype=np.bool_)
        if behind.any():
            near, _ = tree.query(np.ascontiguousarray(flat[behind]), k=1,
                                 distance_upper_bound=2.5 * spacing)
            hidden_new[behind] = ~np.isfinite(np.asarray(near, dtype=np.float64))
        hidden = hidden_new.reshape(len(offsets), -1).mean(axis=1)
        # a plane that maps the seen side onto itself (a part symmetric about it) completes
        # nothing: it must put at least ``min_hidden`` of the reflections where no camera saw
        score = free + (hidden < min_hidden)
        j = int(np.argmin(score + 1e-3 * np.abs(offsets - mid) / max(half, 1e-9)))
        key = (round(float(score[j]), 3), abs(float(offsets[j]) - mid))
        if key < best[:2]:
            best = (key[0], key[1], u, float(offsets[j]))
    _, _, u, c = best
    assert u is not None
    if best[0] > max_contradiction:
        return np.zeros((0, 3)), np.zeros((0, 3)), float(best[0])
    refl, rn = _reflect(pts, normals, u, c)
    kp, kn = _hidden_reflections(refl, rn, tree, plane, seen, spacing, tolerance, drop_facing)
    return kp, kn, float(best[0])


def _reflect(points: Array, normals: Array, u: Array, c: float) -> tuple[Array, Array]:
    """``points`` and ``normals`` reflected about the plane ``u . x = c`` (``u`` unit)."""
    s = points @ u
    refl = points - 2.0 * (s - c)[:, None] * u
    rn = normals - 2.0 * (normals @ u)[:, None] * u
    return refl, rn


def _hidden_reflections(refl: Array, rn: Array, seen_tree: KDTree, plane: Array | None,
                        seen: SeenSpace, spacing: float, tolerance: float,
                        drop_facing: bool) -> tuple[Array, Array]:
    """The reflected points (and normals) a completion keeps: where no camera saw free
    space (``tolerance``), above the table (``plane``; ``None``: no table), and not within
    ``2.5 spacing`` of a seen point
    (``seen_tree``: the part's seen points), with at least ``MIN_COMPLETED`` others kept
    within ``3 spacing``. With ``drop_facing``, not a reflection whose
    normal faces a camera that saw a surface more than ``tolerance`` in front of it
    either: a surface facing a camera is seen unless something stands before it, and
    for a part's own reflection that is the part, so the reflection lies inside it (two
    cameras on either side see the far side; the reflections left unseen are those)."""
    keep = ~seen.free(refl, tolerance=tolerance)
    if plane is not None:
        keep &= height(plane, refl) > 0
    if drop_facing:
        for v in seen.views:
            faces = np.einsum("ij,ij->i", rn, v.viewpoint - refl) > 0.0
            keep &= ~(faces & (v.excess(refl) > tolerance))
    if keep.any():
        d, _ = seen_tree.query(np.ascontiguousarray(refl[keep]), k=1)
        idx = np.flatnonzero(keep)
        keep[idx[np.asarray(d).ravel() < 2.5 * spacing]] = False
    if keep.any():
        # a surface is not a stray point: fewer than ``MIN_COMPLETED`` others kept within
        # ``3 spacing`` and it goes too
        kept = np.ascontiguousarray(refl[keep])
        alone = np.ones(len(kept), dtype=np.bool_)
        if len(kept) > MIN_COMPLETED:
            d, _ = KDTree(kept).query(kept, k=MIN_COMPLETED + 1,
                                      distance_upper_bound=3.0 * spacing)
            alone = ~np.isfinite(np.asarray(d, dtype=np.float64)[:, -1])
        keep[np.flatnonzero(keep)[alone]] = False
    return np.ascontiguousarray(refl[keep]), np.ascontiguousarray(rn[keep])


def ridge_completion(points: Array, normals: Array, plane: Array, seen: SeenSpace, *,
                     spacing: float, tolerance: float = 0.002, max_width: float = 0.04,
                     slab: float = 0.0015, min_tilt: float = 0.3, top_band: float = 0.001,
                     vertex_band: float = 0.003, drop_facing: bool = True
                     ) -> tuple[Array, Array]:
    """The hidden side of one part by local symmetry: ``(points, normals)``.

    A camera above a part lying on a table sees its top and its near side; the far side,
    where a jaw closing across the part puts its other finger, is hidden. Each seen point
    whose normal has a horizontal part (more than ``min_tilt``) is reflected about the
    vertical plane through its cross-section's ridge. The cross-section is the seen points
    within ``slab`` of the vertical plane along that horizontal part, at most
    ``max_width`` inward; its crest those within ``top_band`` of the highest (a crest that
    reaches the window's end has no middle and is skipped). The ridge is the top of the
    least-squares parabola through the cross-section's upper ``vertex_band`` where that
    top lies within the crest and is known to 0.5 mm, else the crest's middle: the crest's
    far end is seen at a grazing angle and thinned, so its middle lies nearer the camera
    (``vertex_band`` 0: always the middle). The part is taken to be symmetric about its
    ridge there, as a shaft, a handle or a body is. Unlike one plane for the whole part
    (:func:`mirror_completion`) this follows a curved or tapering part. A reflection is
    kept where the cameras did not see free space (``tolerance``), above the table, not
    within ``2.5 spacing`` of a seen point and, with ``drop_facing``, not where it faces
    a camera that saw a surface in front of it (see :func:`_hidden_reflections`).
    """
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    empty = np.zeros((0, 3)), np.zeros((0, 3))
    if len(pts) < 10:
        return empty
    up = np.asarray(plane[:3], dtype=np.float64)
    h = height(plane, pts)
    horiz = nrm - (nrm @ up)[:, None] * up
    hn = np.linalg.norm(horiz, axis=1)
    src = np.flatnonzero(hn > min_tilt)
    if not len(src):
        return empty
    d = horiz[src] / hn[src, None]  # outward, horizontal
    side = np.cross(up, d)  # horizontal, across the cross-section's plane
    out_p, out_n = [], []
    for a in range(0, len(src), 256):
        b = min(len(src), a + 256)
        rel = pts[None, :, :] - pts[src[a:b], None, :]
        inward = -np.einsum("mnk,mk->mn", rel, d[a:b])
        across = np.abs(np.einsum("mnk,mk->mn", rel, side[a:b]))
        inside = (inward >= 0.0) & (inward <= max_width) & (across <= slab)
        hh = np.where(inside, h[None, :], -np.inf)
        # the ridge: the middle of the cross-section's top (within ``top_band`` of its
        # highest point: a flat top's middle, not its noisiest point)
        top = hh.max(axis=1, keepdims=True)
        crest = inside & (hh >= top - top_band)
        c_far = np.where(crest, inward, -np.inf).max(axis=1)
        c_near = np.where(crest, inward, np.inf).min(axis=1)
        ridge = 0.5 * (c_near + c_far)
        if vertex_band > 0:
            # the crest's far end is seen at a grazing angle and thinned: the top of the
            # parabola through the cross-section's upper ``vertex_band`` is the ridge
            # where it lies within the crest
            v = _parabola_vertex(inward, h, inside & (hh >= top - vertex_band))
            ridge = np.where(np.isfinite(v) & (v >= c_near) & (v <= c_far), v, ridge)
        # a point on the ridge maps onto itself; a top that runs to the window's end (a
        # cross-section along a long part) has no middle
        ok = (ridge > 0.5 * spacing) & (c_far < max_width - 2.0 * spacing)
        m = np.flatnonzero(ok)
        if not len(m):
            continue
        i = src[a:b][m]
        dd = d[a:b][m]
        out_p.append(pts[i] - 2.0 * ridge[m, None] * dd)
        out_n.append(nrm[i] - 2.0 * np.einsum("ij,ij->i", nrm[i], dd)[:, None] * dd)
    if not out_p:
        return empty
    return _hidden_reflections(np.concatenate(out_p), np.concatenate(out_n), KDTree(pts),
                               plane, seen, spacing, tolerance, drop_facing)


def _parabola_vertex(t: Array, h: Array, mask: NDArray[np.bool_], *,
                     max_std: float = 0.0005) -> Array:
    """Per row of ``mask`` (rows: cross-sections; columns: points at ``t`` across it, height
    ``h``), the ``t`` of the top of the least-squares parabola ``h = a t^2 + b t + c``
    through the masked points; NaN where it is not a cap (``a >= 0``, fewer than 6 points),
    its top lies outside the points' span or is not known to ``max_std`` (metres, one
    standard error)."""
    rows, cols = np.nonzero(mask)  # the masked points only: a cross-section is a sliver
    m_rows = mask.shape[0]
    out = np.full(m_rows, np.nan)
    if not len(rows):
        return out
    tv, hv = 1e3 * t[rows, cols], 1e3 * h[cols]  # millimetres: a well-scaled system

    def per_row(values: Array) -> Array:
        return np.asarray(np.bincount(rows, weights=values, minlength=m_rows),
                          dtype=np.float64)

    n = np.bincount(rows, minlength=m_rows).astype(np.float64)
    mu = per_row(tv) / np.maximum(n, 1.0)
    x = tv - mu[rows]
    m = [n] + [per_row(x ** k) for k in range(1, 5)]
    r = [per_row(x ** k * hv) for k in range(3)]
    A = np.stack([np.stack([m[4], m[3], m[2]], -1), np.stack([m[3], m[2], m[1]], -1),
                  np.stack([m[2], m[1], m[0]], -1)], -2)
    rhs = np.stack([r[2], r[1], r[0]], -1)
    good = n >= 6
    good[good] = np.abs(np.linalg.det(A[good])) > 1e-9
    if not good.any():
        return out
    coef = np.full((m_rows, 3), np.nan)
    coef[good] = np.linalg.solve(A[good], rhs[good][:, :, None])[:, :, 0]
    # the top's standard error (delta method, the residuals' variance): a flat, noisy
    # cross-section has a top anywhere
    fit = coef[rows, 0] * x ** 2 + coef[rows, 1] * x + coef[rows, 2]
    res = np.where(good[rows], hv - fit, 0.0)
    s2 = per_row(res ** 2)[good] / np.maximum(n[good] - 3.0, 1.0)
    cov = s2[:, None, None] * np.linalg.inv(A[good])
    a, b = coef[good, 0], coef[good, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(a < 0, -b / (2.0 * a), np.nan)
        grad = np.stack([b / (2.0 * a ** 2), -1.0 / (2.0 * a), np.zeros_like(a)], -1)
        std = np.sqrt(np.einsum("mi,mij,mj->m", grad, cov, grad))
    v = np.where(std <= max_std * 1e3, v, np.nan)
    lo, hi = np.full(m_rows, np.inf), np.full(m_rows, -np.inf)
    np.minimum.at(lo, rows, x)
    np.maximum.at(hi, rows, x)
    v = np.where((v >= lo[good]) & (v <= hi[good]), v + mu[good], np.nan)
    out[good] = 1e-3 * v
    return out


# ------------------------------------------------------------------ one view, no table


def symmetry_axis(points: Array, normals: Array, *, lateral: float = 0.5,
                  iterations: int = 3, reweight: int = 5) -> tuple[Array, Array, float]:
    """The axis of a part from its seen points and outward normals: ``(direction, point,
    spread)``.

    A part of revolution's normal lines (``p + t n``) all meet its axis, and its normals
    lie across it. Each principal direction of the normals (an eigenvector of
    ``sum n n^T``) is a candidate: refitted ``iterations`` times as the direction the
    normals within ``lateral`` (cosine) of perpendicular to it have least of (so that end
    faces, normals along it, drop out), with the point nearest, in least squares, to those
    normals' lines projected on the plane across it (:func:`_axis_point`). The candidate
    whose lines pass nearest their point (median distance) is the axis: on a part seen
    mostly from one end the least direction of all the normals lies across the part, and
    the end face's parallel lines miss any point. ``spread`` (0 to 0.5) is the least
    eigenvalue of the least-squares system over its trace: near 0 when the normal lines
    are nearly parallel (one flat face) and the point is not pinned down.
    """
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    best: tuple[float, Array, Array, float] | None = None
    for start in np.linalg.eigh(nrm.T @ nrm)[1].T:
        a = start
        for _ in range(max(1, int(iterations))):
            w = np.abs(nrm @ a) < lateral
            if w.sum() < 3:
                break
            a = np.linalg.eigh(nrm[w].T @ nrm[w])[1][:, 0]
        point, spread, miss = _axis_point(pts, nrm, a, reweight)
        if best is None or miss < best[0]:
            best = (miss, a, point, spread)
    assert best is not None
    return best[1], best[2], best[3]


def _axis_point(pts: Array, nrm: Array, a: Array, reweight: int) -> tuple[Array, float, float]:
    """For the direction ``a``: ``(point, spread, miss)``, the point nearest the normal
    lines projected on the plane across ``a`` (see :func:`symmetry_axis`), the spread of
    its least-squares system, and the median distance of the lines from it (inf when there
    is no point). Normals within 0.3 (sine) of ``a`` take no part; the others weigh with
    their part across it, and ``reweight`` times more with ``1 / (1 + (r / s)^2)`` of their
    line's distance ``r`` from the point (``s``: 1.48 times the median distance), so that
    the normals at the rim (seen at a grazing angle) and at edges (averaged over both
    faces) pull it less."""
    e1 = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    B = np.stack([e1, e2], axis=1)
    P, N = pts @ B, nrm @ B
    n2 = np.linalg.norm(N, axis=1)
    ok = n2 > 0.3
    centre = pts.mean(axis=0)
    if ok.sum() < 3:
        return centre, 0.0, np.inf
    m = N[ok] / n2[ok, None]
    P = P[ok]
    base = n2[ok]
    proj = np.eye(2)[None, :, :] - m[:, :, None] * m[:, None, :]
    weight = base
    spread, miss = 0.0, np.inf
    x2 = np.zeros(2)
    for k in range(max(0, int(reweight)) + 1):
        A = np.einsum("i,ijk->jk", weight, proj)
        if k == 0:
            ev = np.linalg.eigvalsh(A)
            spread = float(ev[0] / ev.sum()) if ev.sum() > 0 else 0.0
            if spread < 1e-9:
                return centre, 0.0, np.inf
        x2 = np.linalg.solve(A, np.einsum("i,ijk,ik->j", weight, proj, P))
        r = np.abs(m[:, 0] * (x2[1] - P[:, 1]) - m[:, 1] * (x2[0] - P[:, 0]))
        miss = float(np.median(r))
        weight = base / (1.0 + (r / max(1.4826 * miss, 1e-6)) ** 2)
    return B @ x2 + float(centre @ a) * a, spread, miss


def axis_mirror_completion(points: Array, normals: Array, seen: SeenSpace, *, spacing: float,
                           tolerance: float = 0.002, min_spread: float = 0.1,
                           end_on_deg: float = 20.0, max_points: int = 600,
                           max_contradiction: float = 0.15, seed: int = 0,
                           drop_facing: bool = True) -> tuple[Array, Array, float]:
    """The hidden side of one part seen with no table under it: ``(points, normals,
    contradiction)`` of its seen points reflected about the plane through its axis that
    faces the cameras.

    A camera sees a part's near side; the far side, where a finger closing across the
    part lands, is hidden. The part is taken to be symmetric about the plane that contains
    its axis (:func:`symmetry_axis`) and lies across the view: its normal is the cameras'
    mean viewing direction (to the points' centroid) made perpendicular to the axis. On a
    part of revolution that plane passes through the rim where the seen side ends, so the
    reflection meets the seen side there. Nothing is completed when the seen normals do not
    pin the axis down (``spread`` under ``min_spread``: one flat face), when the part is
    seen within ``end_on_deg`` of along its axis (its far end could be anywhere), or when
    more than ``max_contradiction`` of the reflections of a subsample (``max_points``)
    land where a camera saw free space (``tolerance`` in front of a seen surface);
    ``contradiction`` is that share (1 when nothing was tried). Every point of the part
    projects inside its outline in each view, so the views are taken to show the whole
    part (a segmented cloud: a pixel that saw nothing saw no part there) and a reflection
    outside an outline is not kept. The others kept are those of
    :func:`_hidden_reflections` with no table.

    Unlike :func:`mirror_completion` the plane is not searched for: a single view shows
    free space only in front of the seen side, and a plane anywhere behind the part
    contradicts nothing.
    """
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    empty = np.zeros((0, 3)), np.zeros((0, 3)), 1.0
    if len(pts) < 10 or not seen.views:
        return empty
    a, x0, spread = symmetry_axis(pts, nrm)
    if spread < min_spread:
        log.debug("no axis: the seen normals' lines meet nowhere (spread %.3f)", spread)
        return empty
    centre = pts.mean(axis=0)
    v = np.zeros(3)
    for view in seen.views:
        d = centre - view.viewpoint
        v += d / np.linalg.norm(d)
    u = v - (v @ a) * a
    if np.linalg.norm(u) < np.sin(np.radians(end_on_deg)) * max(np.linalg.norm(v), 1e-12):
        log.debug("the part is seen along its axis: its far end is unknown")
        return empty
    u /= np.linalg.norm(u)
    c = float(u @ x0)
    rng = np.random.default_rng(seed)
    sub = pts[rng.choice(len(pts), size=min(len(pts), max_points), replace=False)]
    sub_refl, _ = _reflect(sub, np.zeros_like(sub), u, c)
    contradiction = float(np.mean(seen.free(sub_refl, tolerance=tolerance)))
    if contradiction > max_contradiction:
        return np.zeros((0, 3)), np.zeros((0, 3)), contradiction
    refl, rn = _reflect(pts, nrm, u, c)
    inside = _in_outline(seen, refl)
    kp, kn = _hidden_reflections(refl[inside], rn[inside], KDTree(pts), None, seen, spacing,
                                 tolerance, drop_facing)
    return kp, kn, contradiction


def _in_outline(seen: SeenSpace, points: Array) -> NDArray[np.bool_]:
    """Points inside every view's outline (:meth:`ViewDepth.shows`)."""
    inside = np.ones(len(points), dtype=np.bool_)
    for view in seen.views:
        inside &= view.shows(points)
    return inside


def complete_single_view(prepared: PreparedObject, viewpoint: ArrayLike, *,
                         tolerance: float = 0.002, seed: int = 0) -> PreparedObject:
    """A prepared cloud seen from ``viewpoint`` with its hidden side added
    (:func:`axis_mirror_completion`; what the camera saw: ``prepared.data.points``).

    The result's ``points``/``normals`` are the seen samples followed by the completed
    ones, ``observed`` says which were seen, and its ``data.points`` (the cloud the
    collision test and the coverage use) carry the completed points as well. A warning
    says that the part was assumed symmetric, or that nothing could be completed.
    """
    from .objects import ObjectData, PreparedObject

    obj = prepared.data
    name = obj.path or "the cloud"
    seen = SeenSpace([ViewDepth(obj.points, viewpoint)])
    cp, cn, contra = axis_mirror_completion(prepared.points, prepared.normals, seen,
                                            spacing=prepared.spacing, tolerance=tolerance,
                                            seed=seed)
    if not len(cp):
        why = ("no axis in its normals, or seen along it" if contra >= 1.0 else
               f"{100 * contra:.0f} % of its mirror image lands where the camera saw free "
               "space")
        log.warning("%s: seen from one viewpoint, and its hidden side could not be completed "
                    "(%s); planning on the seen side only", name, why)
        return prepared
    log.warning("%s: seen from one viewpoint: its hidden side is assumed to mirror the seen "
                "side about the plane through the part's axis (%d points added); "
                "PlanConfig.hidden_side = 'none' plans on the seen side only", name, len(cp))
    normals = None if obj.normals is None else np.concatenate([obj.normals, cn])
    data = ObjectData(obj.path, obj.scale, np.ascontiguousarray(np.concatenate([obj.points, cp])),
                      normals, None)
    observed = np.concatenate([np.ones(len(prepared.points), dtype=np.bool_),
                               np.zeros(len(cp), dtype=np.bool_)])
    return PreparedObject(data, np.ascontiguousarray(np.concatenate([prepared.points, cp])),
                          np.ascontiguousarray(np.concatenate([prepared.normals, cn])),
                          prepared.spacing, observed)
