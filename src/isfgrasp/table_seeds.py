"""Antipodal start poses for a two-finger gripper over parts lying on a support plane.

A part on a table is usually wider than the jaw and only a few centimetres tall, so a
grasp from above must take a local feature (a shaft, a handle, an ear) with the
fingertips just above the table. Random starts in the approach cone rarely land there;
ISF then slides to the top of the part. These seeds put the hand where such a grasp can
exist, and ISF refines from there:

1. Surface points whose normal is within ``max_tilt_deg`` of the table plane, at heights
   the patches can reach with the fingertips above the table, are drawn (seeded).
2. From each, the closing line runs inward along the normal's horizontal part; the far
   side is the first point near that line, farther than ``min_gap``, whose normal faces
   along the line (the surface where the line leaves the part).
3. A seed is kept when that width lies inside the jaw's opening range at the patch; the
   hand is put with its approach axis down the table normal, its closing axis along the
   line, its contact centre over the line's middle at the point's height (at least the
   lowest height the fingertips allow).

Only grippers with two fingers get seeds (a closing axis is needed); the planner's own
starts serve the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pykdtree.kdtree import KDTree

from .gripper import Gripper

__all__ = ["JawReach", "jaw_reach", "antipodal_seeds"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class JawReach:
    """What the seeds need to know of a two-finger hand, in its base frame.

    ``tip_ahead``: how far the farthest link point lies ahead of the contact centre along
    the approach axis (the fingertips); ``patch_below`` / ``patch_above``: the patches'
    extent along the approach axis about the contact centre (below = towards the tips);
    ``gap_lo`` / ``gap_hi``: the distance between the two patches' inner surfaces along
    the closing axis at the closed and the open limit.
    """

    approach: Array
    closing: Array
    tip_ahead: float
    patch_below: float
    patch_above: float
    gap_lo: float
    gap_hi: float


def jaw_reach(gripper: Gripper, link_vertices: list[tuple[int, Array]]) -> JawReach | None:
    """:class:`JawReach` of ``gripper`` (``None`` unless it has two fingers).

    ``link_vertices``: per link, ``(link index in the kinematic table, hull vertices in
    the link frame)``.
    """
    if len(gripper.fingers) != 2:
        return None
    q0 = np.asarray(gripper.initial, dtype=np.float64)
    a = np.asarray(gripper.approach, dtype=np.float64)
    a = a / np.linalg.norm(a)
    c = gripper.closing_axis(q0)
    c = c - (c @ a) * a
    if np.linalg.norm(c) < 1e-9:
        return None
    c = c / np.linalg.norm(c)
    cc = gripper.contact_center(q0)
    poses = gripper.table.link_poses(q0)
    ahead = max(float(((v @ poses[i][:3, :3].T + poses[i][:3, 3] - cc) @ a).max())
                for i, v in link_vertices)

    def gap(q: Array) -> tuple[float, float, float]:
        (p0, _), (p1, _) = gripper.finger_points(q)
        along = np.concatenate([p0, p1]) - gripper.contact_center(q)
        return _gap(gripper, q, c), float(-(along @ a).min()), float((along @ a).max())

    lo = gap(np.asarray(gripper.lower, dtype=np.float64))
    hi = gap(np.asarray(gripper.upper, dtype=np.float64))
    g_lo, g_hi = sorted((lo[0], hi[0]))
    return JawReach(a, c, ahead, hi[1], hi[2], max(g_lo, 0.0), g_hi)


def _frame(a: Array, c: Array, down: Array, d: Array) -> Array:
    """Rotation taking base-frame ``a`` to ``down`` and ``c`` to ``d`` (both pairs
    orthonormal)."""
    B = np.stack([a, c, np.cross(a, c)], axis=1)
    W = np.stack([down, d, np.cross(down, d)], axis=1)
    return np.asarray(W @ B.T)


def antipodal_seeds(points: Array, normals: Array, plane: Array, gripper: Gripper,
                    reach: JawReach, rng: np.random.Generator, *, n: int = 400,
                    clearance: float = 0.001, tube: float = 0.0015,
                    max_tilt_deg: float = 35.0, min_gap: float = 0.003,
                    step: float = 0.0005) -> tuple[Array, Array]:
    """Up to ``n`` start poses ``(m, 4, 4)`` (gripper2object, the points' frame) and their
    joints ``(m, k)`` (the jaw a few millimetres wider than the part there); see the
    module docstring. ``plane`` is ``(a, b, c, d)`` with
    a unit normal pointing up, ``clearance`` the fingertips' least height."""
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    up = np.asarray(plane[:3], dtype=np.float64)
    h = pts @ up + float(plane[3])
    lowest = clearance + reach.tip_ahead  # least height of the contact centre
    top = float(h.max())
    horiz = nrm - (nrm @ up)[:, None] * up
    hn = np.linalg.norm(horiz, axis=1)
    sin_tilt = np.sin(np.radians(max_tilt_deg))
    ok = (hn > np.cos(np.radians(max_tilt_deg))) & (np.abs(nrm @ up) < sin_tilt)
    ok &= (h > lowest - reach.patch_below) & (h < max(lowest + reach.patch_above, top))
    cand = np.flatnonzero(ok)
    if not len(cand) or reach.gap_hi <= min_gap:
        return np.zeros((0, 4, 4)), np.zeros((0, len(gripper.lower)))
    pick = rng.choice(cand, size=min(len(cand), 4 * n), replace=False)
    d = -horiz[pick] / hn[pick, None]  # inward closing line, horizontal
    t = np.arange(min_gap, reach.gap_hi + step, step)
    ray = pts[pick, None, :] + t[None, :, None] * d[:, None, :]
    tree = KDTree(pts)
    dist, idx = tree.query(ray.reshape(-1, 3), k=1)
    dist = np.asarray(dist).reshape(len(pick), len(t))
    idx = np.asarray(idx).reshape(len(pick), len(t)).astype(np.int64)
    facing = np.einsum("mtk,mk->mt", nrm[idx], d) > 0.3
    exit_ = (dist < tube) & facing
    has = exit_.any(axis=1)
    first = np.argmax(exit_, axis=1)
    width = t[first]
    keep = has & (width >= reach.gap_lo) & (width <= reach.gap_hi - 2 * clearance)
    keep_i = np.flatnonzero(keep)[:n]
    if not len(keep_i):
        return np.zeros((0, 4, 4)), np.zeros((0, len(gripper.lower)))
    lo = np.asarray(gripper.lower, dtype=np.float64)
    hi = np.asarray(gripper.upper, dtype=np.float64)
    g_lo = _gap(gripper, lo, reach.closing)
    g_hi = _gap(gripper, hi, reach.closing)
    down = -up
    poses = np.empty((len(keep_i), 4, 4))
    joints = np.empty((len(keep_i), len(lo)))
    for m, i in enumerate(keep_i):
        # open the jaw to the part's width plus a few millimetres (the gap is close to
        # linear in the joints between the limits)
        s = np.clip((width[i] + 0.004 - g_lo) / max(g_hi - g_lo, 1e-9), 0.0, 1.0)
        q = lo + s * (hi - lo)
        cc = gripper.contact_center(q)
        p = pts[pick[i]]
        mid = p + 0.5 * width[i] * d[i]
        mid = mid + (max(lowest, float(h[pick[i]])) - float(mid @ up + plane[3])) * up
        R = _frame(reach.approach, reach.closing, down, d[i])
        poses[m] = np.eye(4)
        poses[m, :3, :3] = R
        poses[m, :3, 3] = mid - R @ cc
        joints[m] = q
    return poses, joints


def _gap(gripper: Gripper, q: Array, c: Array) -> float:
    """Distance between the two patches' inner surfaces along ``c`` at ``q``."""
    (p0, _), (p1, _) = gripper.finger_points(q)
    return float((p1 @ c).min() - (p0 @ c).max())
