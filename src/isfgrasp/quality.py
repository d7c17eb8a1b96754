"""What makes a fitted pose an executable grasp: settling the fingers onto the surface,
coverage, fit error.

The least-squares fit of ISF balances finger points in front of and behind the object's
surface, so a literal fit leaves part of each patch inside the object. :func:`settle`
turns a fit into a grasp a robot can execute: it moves the actuated joints and translates
the palm (smallest motion, by least squares on the linearised signed distances) until the
closest point of every finger link is ``clearance`` away from the surface, i.e. every
finger just touches and none penetrates. The robot closes from there.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._settle_kernel import settle_rounds
from .collision import Collider
from .frames import transform_points

if TYPE_CHECKING:
    from ._nn import Buckets
    from .fitting import FingerSet, ObjectIndex
    from .gripper import Gripper

__all__ = ["SettleResult", "settle", "coverage", "contact_summary", "SurfaceDistance",
           "FingerContact", "finger_contacts_report",
           "fit_statistics",
           "FitStatistics"]

Array = NDArray[np.float64]
REVOLUTE_LEVER = 0.02  # metres per radian of a revolute finger joint, for step sizes


@dataclass(frozen=True, eq=False)
class SettleResult:
    """Pose and joints after settling; ``gaps`` (F,) the final closest signed distance of
    each finger link (metres, negative = penetration); ``moved`` the palm shift (m)."""

    gripper2object: Array
    joints: Array
    gaps: Array
    moved: float


def settle(collider: Collider, gripper2object: Array, q: Array, *, clearance: float = 0.00025,
           iterations: int = 10, tolerance: float = 2e-5, max_step: float = 0.002) -> SettleResult:
    """Open/close the fingers and shift the palm so every finger link sits ``clearance``
    off the object (see module docstring).

    The gap of a finger is the least signed distance of the object points (dense surface
    samples or the cloud) to its link, from the link's distance grid; its gradient is the
    link's outward normal there. Each round solves, for the joint update ``dq`` and palm
    shift ``dt`` (along the closing axis for two fingers, free otherwise), the smallest
    motion with ``gap_f - a_f . (R J_f dq + dt) = clearance`` for every finger ``f``
    (``a_f`` the link normal at the witness, ``J_f`` the witness' Jacobian), joints
    clamped to their limits, each component of the step at most ``max_step`` (metres, or
    radians times the 2 cm lever). A finger with no object point within 2 mm of its link
    moves along its patch normal as if 2 mm away.
    """
    g = collider.gripper
    geo = collider.geometry
    T = np.array(gripper2object, dtype=np.float64)
    q = np.array(q, dtype=np.float64)
    d = _settle_data(collider)
    if len(g.fingers) == 2:
        basis = np.ascontiguousarray((T[:3, :3] @ g.closing_axis(q))[:, None])
    else:
        basis = np.eye(3)
    start_t = T[:3, 3].copy()
    gaps = np.zeros(len(g.fingers))
    settle_rounds(T, q, *collider.kinematics, geo.links, geo.sdf, geo.sdf_start,
                  geo.sdf_origin, geo.sdf_pitch, geo.sdf_shape, geo.sdf_low, geo.low_start,
                  d.centres, d.radii,
                  collider.cloud, d.slots, d.finger_links, d.centroids, d.patch_normals,
                  d.scale, g.table.lower, g.table.upper, basis, float(clearance),
                  int(iterations), float(tolerance), float(max_step), gaps)
    return SettleResult(T, q, gaps, float(np.linalg.norm(T[:3, 3] - start_t)))


@dataclass(frozen=True, eq=False)
class _SettleData:
    """What :func:`settle` needs of a gripper and its link geometry, as arrays: per
    geometry slot the link's bounding-box centre and half diagonal (link frame), per
    finger its slot, link, patch centroid and unit mean patch normal, and the unknowns'
    scale per joint (1 / ``REVOLUTE_LEVER`` for a revolute joint)."""

    centres: Array
    radii: Array
    slots: NDArray[np.int64]
    finger_links: NDArray[np.int64]
    centroids: Array
    patch_normals: Array
    scale: Array


_SETTLE_DATA: weakref.WeakKeyDictionary[Collider, _SettleData] = weakref.WeakKeyDictionary()


def _settle_data(collider: Collider) -> _SettleData:
    hit = _SETTLE_DATA.get(collider)
    if hit is not None:
        return hit
    g = collider.gripper
    geo = collider.geometry
    bounds = [g.link_meshes[name].bounds for name in geo.names]
    scale = np.ones(g.table.n_actuated)
    for j in range(len(scale)):
        entries = np.flatnonzero(g.table.actuated == j)
        if len(entries) and np.any(g.table.types[entries] == 2):
            scale[j] = 1.0 / REVOLUTE_LEVER
    normals = np.array([f.normals.mean(axis=0) for f in g.fingers], dtype=np.float64)
    data = _SettleData(
        np.ascontiguousarray([b.mean(axis=0) for b in bounds], dtype=np.float64),
        np.array([0.5 * float(np.linalg.norm(b[1] - b[0])) for b in bounds]),
        np.array([int(np.flatnonzero(geo.links == f.link_index)[0]) for f in g.fingers],
                 dtype=np.int64),
        np.array([f.link_index for f in g.fingers], dtype=np.int64),
        np.ascontiguousarray([f.centroid for f in g.fingers], dtype=np.float64),
        np.ascontiguousarray(normals / np.linalg.norm(normals, axis=1, keepdims=True)),
        scale)
    _SETTLE_DATA[collider] = data
    return data


def coverage(surface: SurfaceDistance, gripper: Gripper, gripper2object: Array, q: Array, *,
             distance: float = 0.0015) -> Array:
    """Per finger, the fraction of its contact samples within ``distance`` of the surface."""
    return contact_summary(surface, gripper, gripper2object, q, distance=distance)[0]


class SurfaceDistance:
    """Unsigned distance to an object's surface, from dense surface points (mesh samples or
    the cloud). Never below the true distance to the sampled surface, so coverage measured
    with it errs on the safe side."""

    def __init__(self, points: Array) -> None:
        from scipy.spatial import cKDTree

        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self._tree = cKDTree(self.points)
        self._buckets: dict[float, Buckets] = {}

    def __call__(self, points: Array, upper: float = np.inf) -> Array:
        """Distances of ``points`` (n, 3); those beyond ``upper`` come back as inf."""
        d, _ = self._tree.query(np.ascontiguousarray(points, dtype=np.float64), workers=1,
                                distance_upper_bound=upper)
        return np.asarray(d, dtype=np.float64)

    def near(self, points: Array, distance: float) -> NDArray[np.bool_]:
        """Whether each of ``points`` (n, 3) lies within ``distance`` of the surface points:
        ``self(points) <= distance``, from buckets of the points (:mod:`isfgrasp._nn`)
        with cells a hair wider than ``distance``, built on the first call with it."""
        buckets = self._buckets.get(distance)
        if buckets is None:
            from ._nn import build_buckets

            buckets = build_buckets(self.points, distance * (1.0 + 1e-9))
            self._buckets[distance] = buckets
        return buckets.within(points, self.points, distance)

    def within(self, centre: Array, radius: float) -> NDArray[np.int64]:
        """Indices of the points within ``radius`` of ``centre``."""
        return np.asarray(self._tree.query_ball_point(centre, radius), dtype=np.int64)


def contact_summary(surface: SurfaceDistance, gripper: Gripper, gripper2object: Array,
                    q: Array, *, distance: float = 0.0015) -> tuple[Array, float]:
    """Coverage per finger and the opposition of the contacts.

    Coverage is the fraction of a finger's contact samples within ``distance`` of the
    surface. Opposition is ``|sum_f n_f| / F`` for the mean unit normals ``n_f`` of each
    finger's samples within ``distance``: 0 for perfectly opposed contacts, 1 when all push
    the same way (two fingers: ``cos`` of half the angle between their normals).
    """
    cov, normals = [], []
    posed = gripper.finger_points(q)
    world = [transform_points(gripper2object, pts) for pts, _ in posed]
    near = surface.near(np.concatenate(world), distance)  # one query
    ends = np.cumsum([len(w) for w in world])
    for (_, nrm), on in zip(posed, np.split(near, ends[:-1]), strict=True):
        cov.append(float(np.mean(on)))
        if on.any():
            n = (nrm[on] @ gripper2object[:3, :3].T).mean(axis=0)
            normals.append(n / (np.linalg.norm(n) + 1e-300))
        else:
            normals.append(np.zeros(3))
    opposition = float(np.linalg.norm(np.sum(normals, axis=0)) / max(1, len(normals)))
    return np.array(cov), opposition


@dataclass(frozen=True)
class FingerContact:
    """What one finger touches at a grasp (object frame).

    ``coverage``: fraction of its patch samples within the distance of the surface;
    ``centroid`` (3,) mean of those samples, metres, and ``normal`` (3,) the unit mean of
    their patch normals (out of the finger, into the part), both None when none is
    within; ``gap`` the least distance of a patch sample to the surface, metres."""

    link: str
    coverage: float
    centroid: Array | None
    normal: Array | None
    gap: float


def finger_contacts_report(surface: SurfaceDistance, gripper: Gripper, gripper2object: Array,
                           q: Array, *, distance: float = 0.0015) -> list[FingerContact]:
    """Per finger, its :class:`FingerContact` at the pose and joints."""
    out = []
    for f, (pts, nrm) in zip(gripper.fingers, gripper.finger_points(q), strict=True):
        world = transform_points(gripper2object, pts)
        d = surface(world)
        on = d <= distance
        centroid = normal = None
        if on.any():
            centroid = world[on].mean(axis=0)
            n = (nrm[on] @ gripper2object[:3, :3].T).mean(axis=0)
            normal = n / (np.linalg.norm(n) + 1e-300)
        out.append(FingerContact(f.link, float(np.mean(on)), centroid, normal, float(d.min())))
    return out


@dataclass(frozen=True)
class FitStatistics:
    """Fit error at a pose: mean point-to-plane distance (m) of the pairs kept by the
    finest-level filter, the kept fraction of contact samples, per finger."""

    error: float
    kept_fraction: float
    per_finger_error: tuple[float, ...]


def fit_statistics(index: ObjectIndex, gripper: Gripper, fingers: FingerSet,
                   gripper2object: Array, q: Array, *, outlier_distance: float,
                   normal_cos: float = 0.0) -> FitStatistics:
    """Fit error of the pose with the finest-level correspondences (paper's metric)."""
    from .fitting import correspond

    pairs = correspond(index, gripper, fingers, gripper2object, q, max_distance=outlier_distance,
                       normal_cos=normal_cos)
    if len(pairs.rows) == 0:
        return FitStatistics(float("inf"), 0.0, tuple(float("inf") for _ in gripper.fingers))
    world = np.empty((len(pairs.rows), 3))
    poses = gripper.table.link_poses(q)
    for f in range(len(gripper.fingers)):
        m = pairs.fingers == f
        M = gripper2object @ poses[fingers.finger_links[f]]
        world[m] = transform_points(M, fingers.points[pairs.rows[m]])
    r = np.abs(np.einsum("ij,ij->i", world - pairs.q, pairs.nq))
    per = tuple(float(r[pairs.fingers == f].mean()) if np.any(pairs.fingers == f) else
                float("inf") for f in range(len(gripper.fingers)))
    return FitStatistics(float(r.mean()), len(pairs.rows) / len(fingers.points), per)
