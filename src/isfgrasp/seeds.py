"""Antipodal start poses for a two-finger gripper: on parts lying on a support plane, and
on a part in free space.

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

Without a plane (a whole part in free space) the closing line runs inward along the full
normal, and the hand is turned about it so that the patch's own axis (a groove's axis,
:func:`isfgrasp.search.patch_axis`) lies along the part's local axis at the point: the
direction along which the nearby normals vary least (a shaft's axis); both ways round.

Only grippers with two fingers get seeds (a closing axis is needed); the planner's own
starts serve the others. :class:`SeedPool` groups the seeds by the planner's nearest
cluster centre and hands out those that do not collide at the start.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from pykdtree.kdtree import KDTree

from .gripper import Gripper
from .tabletop import plane_basis

if TYPE_CHECKING:
    from .planner import Scene

__all__ = ["JawReach", "jaw_reach", "antipodal_seeds", "column_seeds", "SeedPool"]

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
    patch: Array
    tip_ahead: float
    patch_below: float
    patch_above: float
    gap_lo: float
    gap_hi: float


def jaw_reach(gripper: Gripper) -> JawReach | None:
    """:class:`JawReach` of ``gripper`` (``None`` unless it has two fingers)."""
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
    from .collision import link_geometry

    cc = gripper.contact_center(q0)
    poses = gripper.table.link_poses(q0)
    geo = link_geometry(gripper)
    ahead = -np.inf
    for i, name in zip(geo.links.tolist(), geo.names, strict=True):
        v = np.asarray(gripper.link_meshes[name].convex_hull.vertices)
        ahead = max(ahead, float(((v @ poses[i][:3, :3].T + poses[i][:3, 3] - cc) @ a).max()))

    def gap(q: Array) -> tuple[float, float, float]:
        (p0, _), (p1, _) = gripper.finger_points(q)
        along = np.concatenate([p0, p1]) - gripper.contact_center(q)
        return _gap(gripper, q, c), float(-(along @ a).min()), float((along @ a).max())

    from .search import patch_axis

    lo, hi = (gap(q) for q in gripper.joint_path_ends())
    g_lo, g_hi = sorted((lo[0], hi[0]))
    p = patch_axis(gripper, q0)
    p = np.cross(a, c) if p is None else p - (p @ c) * c
    p = p / np.linalg.norm(p)
    return JawReach(a, c, p, ahead, hi[1], hi[2], max(g_lo, 0.0), g_hi)


def _frame(a: Array, c: Array, a_w: Array, c_w: Array) -> Array:
    """Rotation taking base-frame ``a`` to ``a_w`` and ``c`` to ``c_w`` (both pairs
    orthonormal)."""
    B = np.stack([a, c, np.cross(a, c)], axis=1)
    W = np.stack([a_w, c_w, np.cross(a_w, c_w)], axis=1)
    return np.asarray(W @ B.T)


def _jaw_opening(gripper: Gripper, reach: JawReach) -> Callable[[float], Array]:
    """Joints that open the jaw so the patches' inner surfaces stand ``gap`` apart (the
    gap is close to linear in the joints between the limits; clamped to them)."""
    lo, hi = gripper.joint_path_ends()
    g_lo = _gap(gripper, lo, reach.closing)
    g_hi = _gap(gripper, hi, reach.closing)

    def joints(gap: float) -> Array:
        s = np.clip((gap - g_lo) / max(g_hi - g_lo, 1e-9), 0.0, 1.0)
        return np.asarray(lo + s * (hi - lo))

    return joints


def _seed_pose(gripper: Gripper, R: Array, q: Array, mid: Array) -> Array:
    """The base pose with rotation ``R`` that puts the contact centre at joints ``q`` on
    ``mid``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mid - R @ gripper.contact_center(q)
    return T


def antipodal_seeds(points: Array, normals: Array, plane: Array | None, gripper: Gripper,
                    reach: JawReach, rng: np.random.Generator, *, n: int = 400,
                    clearance: float = 0.001, tube: float = 0.0015,
                    max_tilt_deg: float = 35.0, min_gap: float = 0.003,
                    step: float = 0.0005, axis_radius: float = 0.004) -> tuple[Array, Array]:
    """Up to ``n`` start poses ``(m, 4, 4)`` (gripper2object, the points' frame) and their
    joints ``(m, k)`` (the jaw a few millimetres wider than the part there); see the
    module docstring. ``plane`` is ``(a, b, c, d)`` with a unit normal pointing up (None:
    free space), ``clearance`` the fingertips' least height above it."""
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    empty = np.zeros((0, 4, 4)), np.zeros((0, len(gripper.lower)))
    if reach.gap_hi <= min_gap or not len(pts):
        return empty
    if plane is not None:
        up = np.asarray(plane[:3], dtype=np.float64)
        h = pts @ up + float(plane[3])
        lowest = clearance + reach.tip_ahead  # least height of the contact centre
        horiz = nrm - (nrm @ up)[:, None] * up
        hn = np.linalg.norm(horiz, axis=1)
        ok = (hn > np.cos(np.radians(max_tilt_deg)))
        ok &= (h > lowest - reach.patch_below) & (h < max(lowest + reach.patch_above,
                                                          float(h.max())))
        cand = np.flatnonzero(ok)
    else:
        cand = np.arange(len(pts))
    if not len(cand):
        return empty
    pick = rng.choice(cand, size=min(len(cand), 4 * n), replace=False)
    if plane is not None:
        d = -horiz[pick] / hn[pick, None]  # inward closing line, horizontal
    else:
        d = -nrm[pick] / np.linalg.norm(nrm[pick], axis=1)[:, None]
    t = np.arange(min_gap, reach.gap_hi + step, step)
    ray = pts[pick, None, :] + t[None, :, None] * d[:, None, :]
    tree = KDTree(pts)
    dist, idx = tree.query(ray.reshape(-1, 3), k=1)
    dist = np.asarray(dist).reshape(len(pick), len(t))
    idx = np.asarray(idx).reshape(len(pick), len(t)).astype(np.int64)
    facing = np.einsum("mtk,mk->mt", nrm[idx], d) > 0.3
    exit_ = (dist < tube) & facing
    has = exit_.any(axis=1)
    width = t[np.argmax(exit_, axis=1)]
    keep = has & (width >= reach.gap_lo) & (width <= reach.gap_hi - 2 * clearance)
    keep_i = np.flatnonzero(keep)[:n]
    if not len(keep_i):
        return empty
    opening = _jaw_opening(gripper, reach)
    poses, joints = [], []
    for i in keep_i:
        q = opening(float(width[i]) + 0.004)  # the part's width plus a few millimetres
        p = pts[pick[i]]
        mid = p + 0.5 * width[i] * d[i]
        if plane is not None:
            mid = mid + (max(lowest, float(h[pick[i]])) - float(mid @ up + plane[3])) * up
            rotations = [_frame(reach.approach, reach.closing, -up, d[i])]
        else:
            e = _local_axis(tree, pts, nrm, p, d[i], axis_radius)
            rotations = [_frame(reach.patch, reach.closing, e, d[i]),
                         _frame(reach.patch, reach.closing, -e, d[i])]
        for R in rotations:
            poses.append(_seed_pose(gripper, R, q, mid))
            joints.append(q)
    return np.stack(poses), np.stack(joints)


def column_seeds(points: Array, plane: Array, gripper: Gripper, reach: JawReach,
                 rng: np.random.Generator, *, observed: NDArray[np.bool_] | None = None,
                 n: int = 400, clearance: float = 0.001, margin: float = 0.002,
                 angles: int = 12, cell: float = 0.001, row_step: float = 0.002
                 ) -> tuple[Array, Array, NDArray[np.bool_]]:
    """Up to ``n`` top-down start poses whose open fingers come down beside the part:
    ``(m, 4, 4)`` gripper2object (the points' frame), joints ``(m, k)`` and, per seed,
    whether most points at both ends of the feature were seen (``observed``, one flag per
    point; all seen when ``None``): the jaw's width there was measured, not completed.

    The hand goes straight down the table normal. For each of ``angles`` closing
    directions in the table plane the points are rasterised (``cell``) onto the plane;
    along each row of finger positions (every
    ``row_step`` across the closing direction) the cells a finger would sweep (its width
    along the patch axis) are reduced to one line of occupancy along the closing
    direction. A run of occupied cells is a feature the jaw can take when it is at most
    the open gap less ``margin`` per side wide, the cells beside it are free for a
    finger's thickness plus ``margin`` (gaps narrower than that belong to the run), and
    the middle 60 % of the patch width meets it over more than the closed gap (so the
    patches close on the feature, not on a neighbour their edges graze). The jaw opens to
    the run's width plus ``margin`` per side; the contact centre goes to the mean height
    of the points in the run's two end cells (where the closing patches meet the part: a
    body's widest section, a lying shaft's axis), but no lower than puts the fingertips
    ``clearance`` above the table. The palm is not tested here: the start collision test
    of :class:`SeedPool` is."""
    pts = np.asarray(points, dtype=np.float64)
    empty = (np.zeros((0, 4, 4)), np.zeros((0, len(gripper.lower))),
             np.zeros(0, dtype=np.bool_))
    if not len(pts) or reach.gap_hi <= 2 * margin:
        return empty
    obs = (np.ones(len(pts)) if observed is None
           else np.asarray(observed, dtype=np.float64).reshape(len(pts)))
    up = np.asarray(plane[:3], dtype=np.float64)
    lo, hi = gripper.joint_path_ends()
    g_lo = _gap(gripper, lo, reach.closing)
    g_hi = _gap(gripper, hi, reach.closing)
    q_open = hi if g_hi >= g_lo else lo
    thick, half = _finger_box(gripper, q_open, reach)
    need = int(np.ceil((thick + margin + 0.0005) / cell))
    band = int(np.ceil((half + 0.0005) / cell))
    core = max(1, int(round(0.6 * half / cell)))
    b1, b2 = plane_basis(plane)
    lowest = clearance + reach.tip_ahead  # height of the contact centre
    hgt = pts @ up + float(plane[3])
    base = pts - np.outer(hgt, up)  # dropped onto the plane
    step = max(1, int(round(row_step / cell)))
    found: list[tuple[Array, Array, float, bool]] = []
    for th in np.arange(angles) * (np.pi / angles):
        d = np.cos(th) * b1 + np.sin(th) * b2
        e = np.cross(up, d)
        u, v = base @ d, base @ e
        u0, v0 = float(u.min()) - (need + 1) * cell, float(v.min()) - (band + 1) * cell
        iu = ((u - u0) / cell).astype(np.int64)
        iv = ((v - v0) / cell).astype(np.int64)
        nu, nv = int(iu.max()) + need + 2, int(iv.max()) + band + 2
        flat = iv * nu + iu
        count = np.bincount(flat, minlength=nv * nu).reshape(nv, nu)
        hsum = np.bincount(flat, weights=hgt, minlength=nv * nu).reshape(nv, nu)
        cum = np.vstack([np.zeros((1, nu), dtype=np.int64), np.cumsum(count, axis=0)])
        hcum = np.vstack([np.zeros((1, nu)), np.cumsum(hsum, axis=0)])
        ocum = np.vstack([np.zeros((1, nu)), np.cumsum(
            np.bincount(flat, weights=obs, minlength=nv * nu).reshape(nv, nu), axis=0)])
        for r in range(0, nv, step):
            a0, a1 = max(r - band, 0), min(r + band + 1, nv)
            line = (cum[a1] - cum[a0]) > 0
            if not line.any():
                continue
            c0, c1 = max(r - core, 0), min(r + core + 1, nv)
            mid_line = (cum[c1] - cum[c0]) > 0
            for s0, s1 in _runs(line, need):
                width = (s1 - s0) * cell
                hit = np.flatnonzero(mid_line[s0:s1])
                # the middle of the patches must close on the feature, not their edges
                if (width + 2 * margin > g_hi or not len(hit)
                        or (hit[-1] + 1 - hit[0]) * cell <= g_lo + cell):
                    continue
                uc = u0 + 0.5 * (s0 + s1) * cell
                vc = v0 + (r + 0.5) * cell
                # the mean height of the points at either end of the run: where the
                # closing fingers meet the part (a body's widest section)
                ends = [s0 + int(hit[0]), s0 + int(hit[-1])]
                n_end = cum[c1, ends] - cum[c0, ends]
                meet = float(np.mean((hcum[c1, ends] - hcum[c0, ends]) / n_end))
                seen = bool(np.all((ocum[c1, ends] - ocum[c0, ends]) >= 0.5 * n_end))
                sign = 1.0 if rng.random() < 0.5 else -1.0
                mid = uc * d + vc * e + (max(lowest, meet) - float(plane[3])) * up
                found.append((mid, sign * d, width, seen))
    if not found:
        return empty
    pick = rng.permutation(len(found))[:n]
    opening = _jaw_opening(gripper, reach)
    poses, joints, seen_ends = [], [], []
    for i in pick.tolist():
        mid, d, width, seen = found[i]
        seen_ends.append(seen)
        q = opening(width + 2 * margin)
        poses.append(_seed_pose(gripper, _frame(reach.approach, reach.closing, -up, d), q, mid))
        joints.append(q)
    return np.stack(poses), np.stack(joints), np.asarray(seen_ends, dtype=np.bool_)


def _runs(line: NDArray[np.bool_], need: int) -> list[tuple[int, int]]:
    """Occupied runs ``[start, end)`` of ``line``, free gaps shorter than ``need`` cells
    merged into them; a run touching either end of the line has no free side and is
    left out."""
    x = np.concatenate([[False], line, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(x) == 1)
    ends = np.flatnonzero(np.diff(x) == -1)
    merged: list[list[int]] = []
    for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
        if merged and a - merged[-1][1] < need:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    n = len(line)
    return [(a, b) for a, b in merged if a >= need and n - b >= need]


def _finger_box(gripper: Gripper, q: Array, reach: JawReach) -> tuple[float, float]:
    """The thicker finger link's extent along the closing axis and the larger half-extent
    of either along the patch axis about the contact centre, at joints ``q``."""
    poses = gripper.table.link_poses(q)
    cc = gripper.contact_center(q)
    thick, half = 0.0, 0.0
    for f in gripper.fingers:
        v = np.asarray(gripper.link_meshes[f.link].convex_hull.vertices)
        w = v @ poses[f.link_index][:3, :3].T + poses[f.link_index][:3, 3] - cc
        thick = max(thick, float(np.ptp(w @ reach.closing)))
        half = max(half, float(np.abs(w @ reach.patch).max()))
    return thick, half


def _local_axis(tree: KDTree, pts: Array, nrm: Array, p: Array, d: Array, radius: float
                ) -> Array:
    """Unit direction across ``d`` along which the normals near ``p`` vary least."""
    dist, idx = tree.query(p[None, :], k=32, distance_upper_bound=radius)
    idx = np.asarray(idx).ravel()
    idx = idx[idx < len(pts)]
    P = np.eye(3) - np.outer(d, d)
    n = nrm[idx] @ P
    w, v = np.linalg.eigh(n.T @ n + 1e-9 * np.outer(d, d))
    across = [v[:, j] for j in range(3) if abs(v[:, j] @ d) < 0.5]
    e = P @ across[0]
    return np.asarray(e / np.linalg.norm(e))


class SeedPool:
    """The seeds of ``gripper`` on the planner's current scene, by nearest cluster centre,
    computed when a scene is first drawn from (``plane``, ``seed``, ``clearance``: see
    :func:`antipodal_seeds`; with a plane, :func:`column_seeds` too). With ``observed``
    (per point of the scene, whether a camera saw it), the column seeds whose feature was
    seen at both ends are drawn first. A seed whose open hand collides with the part at
    the start is skipped when drawn (checked then, not for every seed). ``reach`` is None
    (and nothing is drawn) for a gripper without two fingers."""

    def __init__(self, gripper: Gripper, *, plane: Array | None, seed: int,
                 clearance: float = 0.001, observed: NDArray[np.bool_] | None = None) -> None:
        self.gripper = gripper
        self.plane = plane
        self.observed = observed
        self.seed = seed
        self.clearance = clearance
        self.reach = jaw_reach(gripper)
        self.scene: Scene | None = None
        self.poses = np.zeros((0, 4, 4))
        self.joints = np.zeros((0, len(gripper.lower)))
        self.by_cluster: dict[int, list[int]] = {}
        self.first: dict[int, list[int]] = {}

    def _build(self, scene: Scene) -> None:
        assert self.reach is not None
        g = self.gripper
        self.scene = scene
        self.poses, self.joints = antipodal_seeds(
            scene.prepared.points, scene.prepared.normals, self.plane, g, self.reach,
            np.random.default_rng([self.seed, 2]), clearance=self.clearance)
        preferred = np.zeros(len(self.poses), dtype=np.bool_)
        if self.plane is not None:
            obs = self.observed
            if obs is not None and len(obs) != len(scene.prepared.points):
                raise ValueError(f"observed has {len(obs)} flags for "
                                 f"{len(scene.prepared.points)} scene points")
            cp, cq, seen = column_seeds(scene.prepared.points, self.plane, g, self.reach,
                                        np.random.default_rng([self.seed, 4]), observed=obs,
                                        clearance=self.clearance)
            self.poses = np.concatenate([self.poses, cp])
            self.joints = np.concatenate([self.joints, cq])
            preferred = np.concatenate([preferred, seen & (obs is not None)])
        self.by_cluster, self.first = {}, {}
        if len(self.poses):
            mids = np.stack([T[:3, :3] @ g.contact_center(q) + T[:3, 3]
                             for T, q in zip(self.poses, self.joints, strict=True)])
            _, near = KDTree(np.ascontiguousarray(scene.centres)).query(mids, k=1)
            for i, c in enumerate(np.asarray(near).ravel().tolist()):
                (self.first if preferred[i] else self.by_cluster).setdefault(
                    int(c), []).append(i)

    def draw(self, scene: Scene, cluster: int, rng: np.random.Generator
             ) -> tuple[Array, Array] | None:
        """A seed of ``cluster`` on ``scene`` not drawn before whose start is
        collision-free (None when it has none left)."""
        if self.reach is None:
            return None
        if self.scene is not scene:
            self._build(scene)
        for pool in (self.first, self.by_cluster):
            left = pool.get(cluster)
            while left:
                i = left.pop(int(rng.integers(len(left))))
                if not scene.collider.check(self.poses[i], self.joints[i]).collision:
                    return self.poses[i].copy(), self.joints[i].copy()
        return None


def _gap(gripper: Gripper, q: Array, c: Array) -> float:
    """Distance between the two patches' inner surfaces along ``c`` at ``q``."""
    (p0, _), (p1, _) = gripper.finger_points(q)
    return float((p1 @ c).min() - (p0 @ c).max())
