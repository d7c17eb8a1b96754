"""Iterative surface fitting (ISF) and iterative palm-finger optimisation (IPFO).

The maths of the paper's Section IV, for any gripper whose fingers are chains of
prismatic/revolute joints (the paper's 1-DoF jaw is the special case):

- Correspondences: each finger sample ``p`` gets its nearest object sample ``q``; pairs
  farther than the outlier distance, pairs whose normals cannot face each other
  (``n_p . n_q > normal_cos``), and all but the closest pair claiming one object sample
  are dropped.
- Error: ``E = sum_i w_i^2 ((p_i - q_i) . n_q_i)^2 + alpha^2 sum_i (n_p_i . n_q_i + 1)^2``
  (point-to-plane plus normal alignment; ``n_p`` points out of the finger, ``n_q`` out of
  the object, so aligned normals are opposite). ``w_i = 1`` is the paper; with
  ``penetration_weight > 1`` pairs whose finger point lies inside the object weigh more,
  so the fit settles on the surface instead of half inside it.
- IPFO: the palm step solves the linearised least squares for a rotation vector ``r`` and
  translation ``t`` (motion ``p -> c + exp(r)(p - c) + t`` about the centroid ``c`` of the
  pairs; the exponential map keeps ``R`` a rotation); the finger step solves a bounded
  least squares over the actuated joints with the contact-point Jacobians (for one joint
  it is the paper's clamped closed form). They alternate until the stopping error
  ``e = sqrt(E / s)`` (``s`` kept pairs: the root mean of the *weighted* objective above,
  penetration weights and normal term included, ``alpha`` read as a length in metres)
  drops by less than ``delta_e``. The paper gives ``delta_e = 1e-5`` without units;
  isfgrasp applies it to ``e`` in metres (10 micrometres). ``e`` is not the fit error:
  that is the unweighted mean point-to-plane distance of the kept pairs.
- ISF: a pyramid of ``levels`` finger-sample resolutions, coarsest first; level ``l`` has
  about ``n / 2**l`` samples, at most ``I0 / 2**l`` iterations, tolerance
  ``eps0 * 2**l`` on ``eta`` (the ratio of successive displacement norms of the level's
  samples from where the level started), and outlier distance ``outlier0 * 2**l``.

Sign convention for joints: whatever the URDF says; the Jacobians come from the URDF's
own axes and mimic multipliers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import _fitting_kernels as _kernels
from ._nn import CandidateGrid, build_candidate_grid
from .errors import InputError

if TYPE_CHECKING:
    from .gripper import Gripper

__all__ = [
    "FitConfig",
    "FitResult",
    "IPFOResult",
    "Correspondences",
    "ObjectIndex",
    "FingerSet",
    "index_object",
    "finger_set",
    "correspond",
    "palm_step",
    "finger_step",
    "ipfo",
    "isf",
]

Array = NDArray[np.float64]
K: Any = _kernels  # numba dispatchers: untyped for mypy


@dataclass(frozen=True)
class FitConfig:
    """ISF/IPFO settings; defaults are the paper's parameters.

    Attributes
    ----------
    alpha : float
        Weight of the normal-alignment term (paper: 0.01).
    delta_e : float, metres
        IPFO stops when its stopping error, the root mean of the weighted objective
        ``sqrt(mean(w^2 r^2 + alpha^2 (n_p . n_q + 1)^2))`` (``alpha`` as metres), drops
        by less than this (paper: 1e-5).
    levels : int
        Pyramid levels L (paper: 4).
    max_iterations : int
        I0, iterations at the finest level; level l gets I0 / 2**l (paper: 200).
    tolerance : float
        eps0, tolerance on eta at the finest level (paper: 0.008).
    outlier_distance : float, metres
        Correspondences farther than this are outliers at the finest level; level l uses
        ``outlier_distance * 2**l``.
    normal_cos : float
        Pairs with ``n_p . n_q`` above this cannot face each other and are dropped
        (0: normals must be more than 90 degrees apart).
    penetration_weight : float
        Weight of pairs whose finger point is inside the object (1: the paper's
        symmetric least squares).
    ipfo_max_iterations : int
        Cap on IPFO's palm/finger alternations per ISF iteration.
    min_pairs : int
        Fewer kept pairs than this ends the run as failed.
    """

    alpha: float = 0.01
    delta_e: float = 1e-5
    levels: int = 4
    max_iterations: int = 200
    tolerance: float = 0.008
    outlier_distance: float = 0.002
    normal_cos: float = 0.0
    penetration_weight: float = 1.0
    ipfo_max_iterations: int = 30
    min_pairs: int = 6

    def validate(self) -> None:
        """Raise :class:`InputError` for out-of-range settings."""
        from .settings import FIT_FIELDS, check_fields

        check_fields(self, FIT_FIELDS, "FitConfig")


@dataclass(frozen=True, eq=False)
class ObjectIndex:
    """Object surface samples with their nearest-neighbour grid."""

    points: Array  # (m, 3) metres
    normals: Array  # (m, 3) unit, outward
    grid: CandidateGrid
    surfel_radius: float  # metres: each sample stands for a disc this wide


def index_object(points: Array, normals: Array, *, margin: float = 0.03,
                 band: float = 0.003, cell: float | None = None) -> ObjectIndex:
    """Build the nearest-neighbour structure once per object.

    Parameters
    ----------
    points, normals : (m, 3) float
        Object surface samples (metres) and outward unit normals.
    margin : float, metres
        Reach of the grid beyond the object's bounding box (queries farther out are
        clamped to the grid and become approximate).
    band : float, metres
        Queries within this distance of the surface are exact.
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    n = np.ascontiguousarray(normals, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape != n.shape or len(p) < 3:
        raise InputError(f"points/normals must be matching (m>=3, 3) arrays, got {p.shape} "
                         f"and {n.shape}", field="index_object")
    from scipy.spatial import cKDTree

    d, _ = cKDTree(p).query(p, k=2)
    rho = 0.75 * float(np.median(d[:, 1]))
    return ObjectIndex(p, n, build_candidate_grid(p, margin=margin, band=band, cell=cell), rho)


@dataclass(frozen=True, eq=False)
class FingerSet:
    """Finger samples packed for the kernels, with the pyramid's sample subsets."""

    points: Array  # (n, 3) link frames
    normals: Array  # (n, 3)
    finger_of_row: NDArray[np.int64]  # (n,)
    finger_links: NDArray[np.int64]  # (F,) link index of each finger
    level_rows: NDArray[np.int64]
    level_start: NDArray[np.int64]  # (L + 1,)

    def rows(self, level: int) -> NDArray[np.int64]:
        return self.level_rows[self.level_start[level]:self.level_start[level + 1]]


def _voxel_subset(points: Array, voxel: float) -> NDArray[np.int64]:
    """One point per occupied voxel: the one nearest the voxel's centre."""
    keys = np.floor(points / voxel).astype(np.int64)
    centre = (keys + 0.5) * voxel
    d2 = np.einsum("ij,ij->i", points - centre, points - centre)
    order = np.lexsort((d2, keys[:, 2], keys[:, 1], keys[:, 0]))
    k = keys[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = np.any(k[1:] != k[:-1], axis=1)
    return np.sort(order[first])


def _subset_of_size(points: Array, target: int) -> NDArray[np.int64]:
    """Voxel subset with about ``target`` points (bisection on the voxel edge)."""
    if target >= len(points):
        return np.arange(len(points))
    lo, hi = 1e-6, float(np.ptp(points, axis=0).max()) + 1e-6
    best = _voxel_subset(points, hi)
    for _ in range(30):
        mid = np.sqrt(lo * hi)
        sub = _voxel_subset(points, mid)
        if len(sub) > target:
            lo = mid
        else:
            hi = mid
            best = sub
        if abs(len(sub) - target) <= max(1, target // 20):
            return sub
    return best


def finger_set(gripper: Gripper, levels: int = 4, *, spacing: float | None = None) -> FingerSet:
    """Pack the gripper's contact samples for the kernels.

    Level 0 keeps the patch samples, thinned to one per ``spacing`` voxel when given
    (finger samples much denser than the object's are claimed by the same object sample
    and dropped as duplicates anyway); level ``l`` keeps about ``n0 / 2**l`` of them per
    finger, spread evenly (voxel subsampling).
    """
    pts: list[Array] = []
    nrm: list[Array] = []
    owner: list[NDArray[np.int64]] = []
    lv_rows: list[list[NDArray[np.int64]]] = [[] for _ in range(levels)]
    offset = 0
    for f, finger in enumerate(gripper.fingers):
        p = np.asarray(finger.points, dtype=np.float64)
        n = np.asarray(finger.normals, dtype=np.float64)
        if spacing is not None and len(p) > 8:
            keep = _voxel_subset(p, spacing)
            p, n = p[keep], n[keep]
        pts.append(p)
        nrm.append(n)
        owner.append(np.full(len(p), f, dtype=np.int64))
        for level in range(levels):
            sub = _subset_of_size(p, max(4, int(round(len(p) / 2**level))))
            lv_rows[level].append(sub + offset)
        offset += len(p)
    rows = [np.concatenate(r) for r in lv_rows]
    start = np.zeros(levels + 1, dtype=np.int64)
    np.cumsum([len(r) for r in rows], out=start[1:])
    return FingerSet(
        np.ascontiguousarray(np.concatenate(pts)), np.ascontiguousarray(np.concatenate(nrm)),
        np.concatenate(owner), np.array([f.link_index for f in gripper.fingers], dtype=np.int64),
        np.concatenate(rows), start,
    )


@dataclass(frozen=True, eq=False)
class Correspondences:
    """Kept finger/object pairs: finger rows ``rows`` (s,) of finger ``fingers`` (s,),
    matched to object samples ``targets`` (s,) with points/normals ``q``/``nq`` (s, 3)."""

    rows: NDArray[np.int64]
    fingers: NDArray[np.int64]
    targets: NDArray[np.int64]
    q: Array
    nq: Array

    @property
    def sel(self) -> NDArray[np.int64]:
        return np.ascontiguousarray(np.stack([self.rows, self.fingers], axis=1))


@dataclass(frozen=True, eq=False)
class IPFOResult:
    """Outcome of IPFO on fixed correspondences."""

    gripper2object: Array
    joints: Array
    rms_error: float  # metres: root mean weighted objective (the stopping error)
    iterations: int


@dataclass(frozen=True, eq=False)
class FitResult:
    """Outcome of one ISF run.

    Attributes
    ----------
    gripper2object : (4, 4) float
        Final pose of the gripper base in the object frame.
    joints : (k,) float
        Final actuated joint values.
    error : float, metres
        Mean point-to-plane distance of the kept pairs at the last iteration (the final
        ISF iterate, before the planner settles the fingers).
    converged : bool
        True when every iteration kept enough pairs and the finest level stopped because
        ``eta`` came within its tolerance of 1, not on its iteration cap.
    iterations : int
        ISF iterations over all levels.
    history : (iterations, 4) float
        Per iteration: level, mean distance (m), kept pairs, IPFO iterations.
    enough_pairs : bool
        False when some iteration kept fewer than ``min_pairs`` pairs (the run was
        abandoned there).
    """

    gripper2object: Array
    joints: Array
    error: float
    converged: bool
    iterations: int
    history: Array = field(repr=False)
    enough_pairs: bool = True


def _kin(gripper: Gripper) -> tuple[NDArray[Any], ...]:
    t = gripper.table
    return (t.origins, t.axes, t.types, t.actuated, t.multiplier, t.offset, t.chain_start)


def correspond(index: ObjectIndex, gripper: Gripper, fingers: FingerSet, gripper2object: Array,
               q: Array, *, rows: NDArray[np.int64] | None = None, max_distance: float,
               normal_cos: float = 0.0) -> Correspondences:
    """Nearest neighbours of the finger samples ``rows`` with outlier/duplicate rejection."""
    rows = np.arange(len(fingers.points)) if rows is None else np.asarray(rows, np.int64)
    sel = np.ascontiguousarray(np.stack([rows, fingers.finger_of_row[rows]], axis=1))
    pw = np.empty((len(rows), 3))
    npw = np.empty((len(rows), 3))
    T = np.ascontiguousarray(gripper2object, dtype=np.float64)
    qv = np.ascontiguousarray(q, dtype=np.float64)
    K.pose_fingers(T, qv, *_kin(gripper), fingers.finger_links, fingers.points, fingers.normals,
                   sel, pw, npw)
    owner = -np.ones(len(index.points), dtype=np.int64)
    keep = np.zeros(len(rows), dtype=np.bool_)
    target = np.zeros(len(rows), dtype=np.int64)
    g = index.grid
    K.correspond(pw, npw, g.origin, g.cell, g.shape, g.start, g.index, g.centre_dist, index.points,
                 index.normals, float(max_distance), float(normal_cos), owner, keep, target)
    t = target[keep]
    return Correspondences(rows[keep], sel[keep, 1], t, index.points[t], index.normals[t])


def palm_step(points: Array, normals: Array, targets: Array, target_normals: Array, *,
              alpha: float = 0.01, weights: Array | None = None) -> Array:
    """One palm step: the rigid motion (4, 4) minimising the linearised error.

    Parameters
    ----------
    points, normals : (s, 3) float
        Finger points and outward finger normals, object frame.
    targets, target_normals : (s, 3) float
        Corresponding object points and outward object normals.

    Returns
    -------
    (4, 4) float
        Motion to left-multiply onto the gripper pose (rotation about the pairs' centroid).
    """
    p = np.ascontiguousarray(points, dtype=np.float64)
    w = np.ones(len(p)) if weights is None else np.ascontiguousarray(weights, dtype=np.float64)
    c = p.mean(axis=0)
    x = K.palm_solve(p, np.ascontiguousarray(normals, np.float64),
                     np.ascontiguousarray(targets, np.float64),
                     np.ascontiguousarray(target_normals, np.float64), w, float(alpha), c)
    return np.asarray(K.apply_palm(np.eye(4), x, c))


def finger_step(gripper: Gripper, fingers: FingerSet, gripper2object: Array, q: Array,
                pairs: Correspondences, *, alpha: float = 0.01,
                weights: Array | None = None) -> Array:
    """One finger step: new joint values (k,) within the limits, palm pose fixed."""
    T = np.ascontiguousarray(gripper2object, dtype=np.float64)
    qv = np.ascontiguousarray(q, dtype=np.float64)
    sel = pairs.sel
    pw = np.empty((len(sel), 3))
    npw = np.empty((len(sel), 3))
    kin = _kin(gripper)
    K.pose_fingers(T, qv, *kin, fingers.finger_links, fingers.points, fingers.normals, sel, pw,
                   npw)
    w = np.ones(len(sel)) if weights is None else np.ascontiguousarray(weights, np.float64)
    return np.asarray(K.finger_solve(
        T, qv, gripper.table.lower, gripper.table.upper, *kin, fingers.finger_links,
        fingers.points, fingers.normals, sel, pw, npw, np.ascontiguousarray(pairs.q),
        np.ascontiguousarray(pairs.nq), w, float(alpha)))


def ipfo(gripper: Gripper, fingers: FingerSet, gripper2object: Array, q: Array,
         pairs: Correspondences, config: FitConfig | None = None) -> IPFOResult:
    """IPFO (paper Alg. 1) on fixed correspondences."""
    cfg = config or FitConfig()
    T, qn, e, it = K.ipfo(
        np.ascontiguousarray(gripper2object, np.float64), np.ascontiguousarray(q, np.float64),
        gripper.table.lower, gripper.table.upper, *_kin(gripper), fingers.finger_links,
        fingers.points, fingers.normals, pairs.sel, np.ascontiguousarray(pairs.q),
        np.ascontiguousarray(pairs.nq), cfg.alpha, cfg.penetration_weight, cfg.delta_e,
        cfg.ipfo_max_iterations)
    return IPFOResult(np.asarray(T), np.asarray(qn), float(e), int(it))


def isf(index: ObjectIndex, gripper: Gripper, fingers: FingerSet, gripper2object: Array,
        q: Array, config: FitConfig | None = None) -> FitResult:
    """One ISF run (paper Alg. 2) from the start pose ``gripper2object`` and joints ``q``."""
    cfg = config or FitConfig()
    if fingers.level_start.shape[0] != cfg.levels + 1:
        raise InputError(f"finger set has {fingers.level_start.shape[0] - 1} levels, config "
                         f"asks for {cfg.levels}", field="FitConfig.levels",
                         fix="build the FingerSet with finger_set(gripper, config.levels)")
    hist = np.zeros((sum(max(1, int(cfg.max_iterations / 2**lv)) for lv in range(cfg.levels)),
                     4))
    g = index.grid
    T, qn, nh, ok, conv = K.isf(
        np.ascontiguousarray(gripper2object, np.float64), np.ascontiguousarray(q, np.float64),
        gripper.table.lower, gripper.table.upper, *_kin(gripper), fingers.finger_links,
        fingers.points, fingers.normals, fingers.finger_of_row, fingers.level_rows,
        fingers.level_start, index.points, index.normals, g.origin, g.cell, g.shape, g.start,
        g.index, g.centre_dist, cfg.levels, cfg.max_iterations, cfg.tolerance, cfg.alpha,
        cfg.penetration_weight, cfg.delta_e, cfg.outlier_distance, cfg.normal_cos,
        cfg.ipfo_max_iterations, cfg.min_pairs, hist)
    h = hist[:nh].copy()
    err = float(h[-1, 1]) if nh else float("inf")
    return FitResult(np.asarray(T), np.asarray(qn), err, bool(conv), int(nh), h, bool(ok))
