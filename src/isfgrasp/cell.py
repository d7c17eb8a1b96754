"""The robot cell: parts lying on a table, seen by depth cameras, picked from above.

:func:`plan_cell` plans on the unsegmented cloud of one or more views (or on a mesh lying
on a table, :func:`plan_on_table`). Data flow::

    views (isfgrasp.views) -> preprocess_views: fused and thinned points
      -> table plane on them (given, or RANSAC: tabletop.fit_plane); its points are not the
         part, and only the rest is cleaned, smoothed, and given normals facing its camera
      -> segments above the table (tabletop.segment), their hidden sides completed by
         reflection (CellConfig.completion: tabletop.ridge_completion, mirror_completion
         or both), mass and centre of mass per segment
      -> Planner (ISF etc.) on seen + completed points, with CellConstraints:
           starts whose approach axis lies in the cone, each ISF result turned back into
           the cone, and each grasp checked: links above the table, the pre-grasp and the
           straight path from it collision-free (open hand), the closing fingers clear of
           the neighbours, the fingers on one segment, its hold with that segment's mass,
           and where the hand enters space no camera saw free (visibility.SeenSpace)
      -> ranked: grasps wholly in seen free space first, then those entering unseen space
         (flagged in the file; dropped with ``unseen="reject"``).

Frames: everything is in the clouds' common (world) frame; a grasp's ``gripper2object``
is the gripper base in that frame. The approach is the gripper file's ``approach`` axis
mapped into the world: the hand moves along it from the pre-grasp to the grasp.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree

from .errors import InputError, ObjectFormatError
from .frames import axis_angle_rotations, rotations_between
from .hold import GRAVITY, finger_contacts, required_grip_force
from .objects import ObjectData, PreparedObject, prepare_object, voxel_downsample
from .planner import Grasp, PlanConfig, Planner, PlanResult, Scene, object_mass, rank_grasps
from .seeds import SeedPool
from .tabletop import (
    fit_plane,
    height,
    mirror_completion,
    plane_from_coefficients,
    ridge_completion,
    segment,
    segment_mass,
)
from .visibility import SeenSpace, ViewDepth

if TYPE_CHECKING:
    from .gripper import Gripper
    from .views import View

__all__ = ["CellConfig", "Placement", "CellPlan", "CellConstraints", "Observation", "observe",
           "plan_cell",
           "plan_on_table", "open_joints", "cell_document"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]


@dataclass(frozen=True)
class CellConfig:
    """Settings of the robot cell (the planner's own are in ``plan``).

    Attributes
    ----------
    plan : PlanConfig
    table : "auto", (4,) float or None
        The support plane ``a x + b y + c z + d = 0``: found in the cloud, given, or none.
    table_band : float, metres
        Points lower than this above the table are the table's.
    table_clearance : float, metres
        Every link sample must stay this far above the table.
    approach : (3,) float or None
        World direction the hand moves in towards the grasp; default: down onto the table
        (minus its normal); with no table, any.
    approach_cone_deg : float
        Largest angle between a grasp's approach and ``approach``.
    pregrasp_distance : float, metres
        How far the pre-grasp backs off along the approach.
    open_margin : float, metres
        The pre-grasp opens the jaw this much wider than the grasp (or to its limit).
    path_step : float, metres
        Spacing of the poses tested along the path from the pre-grasp.
    path_clearance : float, metres
        On that path, before the grasp pose, every link of the open hand stays this far from
        every point (at most 2 mm); 0: no point inside a link there (the collision
        tolerance applies at the grasp pose only).
    rank_gap : float, metres
        Ranking: an approach whose open hand passes closer than this to a seen or completed
        point (the grasp pose included) counts as one more risk (see
        :attr:`Placement.risk`); it is not rejected.
    unseen : {"allow", "reject"}
        Grasps whose hand enters space no camera saw free: ranked after the others and
        flagged in the file, or dropped.
    unseen_tolerance : float, metres
        Depth behind a seen surface still counted as seen (noise, the finger's clearance).
    crop : ((3,), (3,)) or None
        Workspace box (world frame); points outside are dropped.
    segment_distance : float, metres
        Points closer than this belong to one part.
    min_segment_points : int
    complete : bool
        Complete each part's hidden side by reflection (clouds).
    completion : str
        How: ``"mirror"`` (one vertical plane for the whole part,
        :func:`isfgrasp.tabletop.mirror_completion`), ``"ridge"`` (each cross-section about
        its own ridge, :func:`isfgrasp.tabletop.ridge_completion`; the default) or
        ``"both"`` (their union, thinned to the spacing).
    seed_share : float
        With a table and two fingers, the share of samples that start from an antipodal
        seed of the sampled cluster (:mod:`isfgrasp.seeds`: the jaw across a local
        feature, fingertips just above the table) instead of a random start in the cone.
    start_height : float or None, metres
        ISF starts with the hand's lowest point this far above ``table_clearance`` (None:
        at the sampled surface point, as without a table), moved down by at most
        ``start_drop`` (metres).
    """

    plan: PlanConfig = field(default_factory=PlanConfig)
    table: Any = "auto"
    table_band: float = 0.0025
    table_clearance: float = 0.001
    approach: tuple[float, float, float] | None = None
    approach_cone_deg: float = 45.0
    pregrasp_distance: float = 0.05
    open_margin: float = 0.01
    path_step: float = 0.0025
    path_clearance: float = 0.0
    rank_gap: float = 0.001
    unseen: str = "allow"
    unseen_tolerance: float = 0.002
    crop: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    segment_distance: float = 0.004
    min_segment_points: int = 40
    start_height: float | None = None
    start_drop: float = 0.005
    complete: bool = True
    completion: str = "ridge"
    seed_share: float = 0.75

    def validate(self) -> None:
        self.plan.validate()
        checks = [
            ("table_band", self.table_band >= 0), ("table_clearance", self.table_clearance >= 0),
            ("approach_cone_deg", 0 <= self.approach_cone_deg <= 180),
            ("pregrasp_distance", self.pregrasp_distance >= 0),
            ("open_margin", self.open_margin >= 0), ("path_step", self.path_step > 0),
            ("path_clearance", 0 <= self.path_clearance <= 0.002),
            ("rank_gap", 0 <= self.rank_gap <= 0.01),
            ("unseen", self.unseen in ("allow", "reject")),
            ("unseen_tolerance", self.unseen_tolerance >= 0),
            ("segment_distance", self.segment_distance > 0),
            ("min_segment_points", self.min_segment_points >= 1),
            ("seed_share", 0 <= self.seed_share <= 1),
            ("completion", self.completion in ("mirror", "ridge", "both")),
        ]
        for name, ok in checks:
            if not ok:
                raise InputError(f"{name} = {getattr(self, name)!r} is out of range",
                                 field=f"CellConfig.{name}", fix="see the CellConfig docstring")
        if self.approach is not None:
            a = np.asarray(self.approach, dtype=np.float64)
            if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
                raise InputError(f"approach {self.approach!r} is not a non-zero 3-vector",
                                 field="--approach", fix="give X Y Z of the approach direction")


@dataclass(frozen=True, eq=False)
class Placement:
    """What the cell found for one grasp (``Grasp.placement``)."""

    ok: bool
    reason: str | None
    approach: Array
    pregrasp: Array
    open_joints: Array
    segment: int
    contact_seen: NDArray[np.bool_]
    unseen_depth: float
    unseen_links: tuple[str, ...]
    path_unseen_depth: float
    table_clearance: float
    path_gap: float = float("inf")
    rank_gap: float = 0.0

    @property
    def in_unseen(self) -> bool:
        return bool(self.unseen_links) or self.path_unseen_depth > 0.0

    @property
    def unseen_risk(self) -> int:
        """How many of three things rest on what no camera saw (0-3): a finger's
        contact, the open hand's approach from the pre-grasp to the grasp, the closed hand
        at the grasp."""
        return (int(not bool(np.all(self.contact_seen))) + int(self.path_unseen_depth > 0.0)
                + int(bool(self.unseen_links)))

    @property
    def risk(self) -> int:
        """The cell's ranking tier (0-4, fewest first): :attr:`unseen_risk`, plus one when
        the open hand's approach passes within ``rank_gap`` of a seen or completed point
        (``path_gap``: noise and a completion's error are about that size)."""
        return self.unseen_risk + int(self.path_gap < self.rank_gap)

    def to_json(self, gripper: Gripper) -> dict[str, Any]:
        """The grasp file's cell fields of this grasp (see docs/grasp-output.md)."""
        from .frames import quaternion_xyzw_from_matrix

        P = self.pregrasp
        return {
            "pregrasp_pose": [[float(x) for x in row] for row in P],
            "pregrasp_position": [float(x) for x in P[:3, 3]],
            "pregrasp_quaternion_xyzw": [float(x) for x in quaternion_xyzw_from_matrix(P)],
            "open_joints": {n: float(v) for n, v in zip(gripper.joint_names, self.open_joints,
                                                         strict=True)},
            "approach": [float(x) for x in self.approach],
            "segment": int(self.segment),
            "contact_seen": {f.link: bool(s) for f, s in zip(gripper.fingers, self.contact_seen,
                                                             strict=True)},
            "in_unseen": self.in_unseen,
            "unseen_links": list(self.unseen_links),
            "unseen_depth_mm": float(self.unseen_depth * 1e3),
            "path_unseen_depth_mm": float(self.path_unseen_depth * 1e3),
            "table_clearance_mm": (None if not np.isfinite(self.table_clearance)
                                   else float(self.table_clearance * 1e3)),
            "approach_gap_mm": (None if not np.isfinite(self.path_gap)
                                else float(self.path_gap * 1e3)),
            "risk": self.risk,
            "cell_check": "ok" if self.ok else self.reason,
        }


@dataclass(frozen=True, eq=False)
class CellPlan:
    """Ranked grasps in the cell and what was found in the scene.

    ``result`` is the planner's (``result.grasps`` ranked as the cell ranks them);
    ``table`` the support plane or ``None``; ``segments`` per part: seen points, completed
    points, mass (kg), centre of mass; ``viewpoints`` the cameras; ``timing`` seconds.
    """

    result: PlanResult
    table: Array | None
    segments: list[dict[str, Any]]
    viewpoints: list[Array]
    approach: Array | None
    config: CellConfig
    timing: dict[str, float]
    camera_poses: list[Array | None] = field(default_factory=list)

    @property
    def grasps(self) -> list[Grasp]:
        return self.result.grasps


def cell_document(plan: CellPlan, gripper: Gripper, *, sources: Sequence[str | None],
                  builtin: str | None = None, include_colliding: bool = False,
                  total_s: float | None = None, object_path: str | None = None,
                  scale: float = 1.0) -> dict[str, Any]:
    """The grasps file of a cell plan: the ordinary document (:func:`isfgrasp.io.
    grasps_document`) with the scene (support plane, viewpoints, segments, approach) and,
    per grasp, the pre-grasp, approach, segment held and what of the hand was unseen."""
    from .io import grasps_document

    cfg = plan.config
    doc = grasps_document(plan.result, gripper, object_path=object_path, scale=scale,
                          builtin=builtin, include_colliding=include_colliding, total_s=total_s)
    doc["object"]["frame"] = "world: the clouds' common frame"
    doc["object"]["views"] = list(sources)
    doc["scene"] = {
        "table": None if plan.table is None else [float(x) for x in plan.table],
        "table_found": isinstance(cfg.table, str) and cfg.table == "auto",
        "viewpoints": [[float(x) for x in e] for e in plan.viewpoints],
        "camera_poses": [None if P is None else [[float(x) for x in row] for row in P]
                         for P in plan.camera_poses],
        "approach": None if plan.approach is None else [float(x) for x in plan.approach],
        "approach_cone_deg": cfg.approach_cone_deg,
        "pregrasp_distance_m": cfg.pregrasp_distance,
        "open_margin_m": cfg.open_margin,
        "unseen": cfg.unseen,
        "unseen_tolerance_m": cfg.unseen_tolerance,
        "table_clearance_m": cfg.table_clearance,
        "rank_gap_m": cfg.rank_gap,
        "completion": (cfg.completion if cfg.complete and plan.table is not None
                       else "none"),
        "segments": [{"points": s["points"], "completed_points": s["completed_points"],
                      "mass_kg": float(s["mass_kg"]),
                      "centre_of_mass": [float(x) for x in s["com"]],
                      "centroid": [float(x) for x in s["centroid"]]} for s in plan.segments],
    }
    return doc


def open_joints(gripper: Gripper, q: Array, margin: float) -> Array:
    """Joints opened from ``q`` towards the limit that widens the hand, until the patches'
    mean distance from their centre (half the width with two fingers) has grown by
    ``margin / 2`` or the limit is reached (bisection on the straight joint path)."""
    lo, hi = gripper.lower, gripper.upper

    def spread(x: Array) -> float:
        c = gripper.contact_centroids(x)
        return float(np.linalg.norm(c - c.mean(axis=0), axis=1).mean())

    up = np.clip(np.where(np.isfinite(hi), hi, q + 0.5), lo, hi)
    down = np.clip(np.where(np.isfinite(lo), lo, q - 0.5), lo, hi)
    target = up if spread(up) >= spread(down) else down
    base = spread(q)
    if spread(target) - base <= margin / 2.0:
        return target
    a, b = 0.0, 1.0
    for _ in range(6):
        m = 0.5 * (a + b)
        if spread(q + m * (target - q)) - base >= margin / 2.0:
            b = m
        else:
            a = m
    return q + b * (target - q)


class CellConstraints:
    """The cell's :class:`isfgrasp.planner.GraspConstraints` (see the module docstring)."""

    def __init__(self, gripper: Gripper, config: CellConfig, *, table: Array | None,
                 approach: Array | None, seen: SeenSpace | None, points: Array,
                 labels: NDArray[np.int64], observed: NDArray[np.bool_],
                 masses: Sequence[tuple[float, Array]]) -> None:
        self.gripper = gripper
        self.config = config
        self.table = table
        self.approach = approach
        self.seen = seen
        self.points = points
        self.labels = labels
        self.observed = observed
        self.masses = list(masses)
        self.cos_cone = float(np.cos(np.radians(config.approach_cone_deg)))
        self.axis = np.asarray(gripper.approach, dtype=np.float64)
        self.axis = self.axis / np.linalg.norm(self.axis)
        from .collision import link_geometry

        self.geometry = link_geometry(gripper)
        self._open_cache: dict[bytes, Array] = {}
        # a link's lowest point is a vertex of its convex hull: the table test is exact
        geo = self.geometry
        hulls = [np.asarray(gripper.link_meshes[n].convex_hull.vertices) for n in geo.names]
        self._verts = np.concatenate(hulls)
        self._vert_link = np.concatenate([np.full(len(h), i) for i, h in enumerate(hulls)])
        self._seeds = (None if table is None else
                       SeedPool(gripper, plane=table, seed=config.plan.seed,
                                clearance=config.table_clearance, observed=observed))

    # -- planner hooks
    def start_rotations(self, rng: np.random.Generator, n: int) -> Array:
        from .frames import random_rotations

        if self.approach is None:
            return random_rotations(rng, n)
        # approach directions uniform on the cone's cap, then a uniform roll about them
        cmin = self.cos_cone
        z = 1.0 - rng.random(n) * (1.0 - cmin)
        phi = rng.random(n) * 2 * np.pi
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        local = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        A = rotations_between([0.0, 0.0, 1.0], self.approach)[0]
        dirs = local @ A.T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        roll = rng.random(n) * 2 * np.pi
        return np.asarray(axis_angle_rotations(dirs, np.sin(roll), np.cos(roll))
                          @ rotations_between(self.axis, dirs))

    def start(self, scene: Scene, cluster: int, rng: np.random.Generator
              ) -> tuple[Array, Array] | None:
        """An antipodal seed (pose, joints) near the sampled cluster's centre, drawn with
        probability ``seed_share`` (``None``: the planner's own start)."""
        if (self._seeds is None or self._seeds.reach is None
                or rng.random() >= self.config.seed_share):
            return None
        return self._seeds.draw(scene, cluster, rng)

    def place_start(self, gripper2object: Array, q: Array) -> Array:
        """With a table, move a start pose along the table normal so that the hand's
        lowest point is just above it (``start_height``): parts lying on a table are
        taken low, by a feature within the fingers' reach, not by their top."""
        if self.table is None or self.config.start_height is None:
            return gripper2object
        T = np.array(gripper2object, dtype=np.float64)
        low = self._table_gap(T, self._open(q))
        drop = low - self.config.table_clearance - self.config.start_height
        # at most ``start_drop`` down: ISF needs the patches near the surface to start
        T[:3, 3] -= float(np.clip(drop, -np.inf, self.config.start_drop)) * self.table[:3]
        return T

    def adjust(self, gripper2object: Array, q: Array) -> Array:
        """Turn the pose about its contact centre back into the approach cone, then lift it
        along the table normal until every link clears the table."""
        T = np.array(gripper2object, dtype=np.float64)
        if self.approach is not None:
            a = T[:3, :3] @ self.axis
            if a @ self.approach < self.cos_cone - 1e-9:
                perp = a - (a @ self.approach) * self.approach
                n = float(np.linalg.norm(perp))
                if n < 1e-9:
                    perp = np.cross(self.approach, [1.0, 0.0, 0.0])
                    if np.linalg.norm(perp) < 1e-6:
                        perp = np.cross(self.approach, [0.0, 1.0, 0.0])
                    n = float(np.linalg.norm(perp))
                perp = perp / n
                ang = np.arccos(np.clip(self.cos_cone, -1.0, 1.0))
                R = rotations_between(a, np.cos(ang) * self.approach + np.sin(ang) * perp)[0]
                c = T[:3, :3] @ self.gripper.contact_center(q) + T[:3, 3]
                T[:3, :3] = R @ T[:3, :3]
                T[:3, 3] = R @ (T[:3, 3] - c) + c
        if self.table is not None:
            low = min(self._table_gap(T, q),
                      self._table_gap(T, self._open(q)))
            need = self.config.table_clearance + 0.0005 - low
            if need > 0:
                T[:3, 3] += need * self.table[:3]
        return T

    def _link_points(self, scene: Scene, T: Array, q: Array, rows: NDArray[np.int64] | None
                     ) -> tuple[Array, NDArray[np.int64]]:
        geo = self.geometry
        owner = geo.sample_link if rows is None else geo.sample_link[rows]
        return self._posed(T, q, rows), owner

    def _open(self, q: Array) -> Array:
        """:func:`open_joints` of ``q``, remembered (the planner asks for the same joints
        several times per sample)."""
        key = np.asarray(q, dtype=np.float64).tobytes()
        hit = self._open_cache.get(key)
        if hit is None:
            hit = open_joints(self.gripper, np.asarray(q, dtype=np.float64),
                              self.config.open_margin)
            if len(self._open_cache) > 4096:
                self._open_cache.clear()
            self._open_cache[key] = hit
        return hit

    def _table_gap(self, T: Array, q: Array) -> float:
        """Height of the lowest link vertex above the table at ``T``, ``q``."""
        assert self.table is not None
        poses = self.gripper.table.link_poses(q)
        M = (T @ poses[self.geometry.links])[self._vert_link]
        world = np.einsum("nij,nj->ni", M[:, :3, :3], self._verts) + M[:, :3, 3]
        return float(height(self.table, world).min())

    def _posed(self, T: Array, q: Array, rows: NDArray[np.int64] | None) -> Array:
        """Link samples (all, or ``rows``) at ``T``, ``q`` in the world frame."""
        geo = self.geometry
        samples = geo.samples if rows is None else geo.samples[rows]
        owner = geo.sample_link if rows is None else geo.sample_link[rows]
        poses = self.gripper.table.link_poses(q)
        M = (T @ poses[geo.links])[owner]
        return np.einsum("nij,nj->ni", M[:, :3, :3], samples) + M[:, :3, 3]

    def check(self, scene: Scene, grasp: Grasp) -> Grasp:
        """Check one evaluated grasp (see the module docstring); a grasp that fails the
        table, approach-cone, pre-grasp or path test is marked colliding. The path and
        unseen-space tests run only for grasps that would otherwise be executable."""
        cfg = self.config
        pc = cfg.plan
        T, q = grasp.gripper2object, grasp.joints
        a = T[:3, :3] @ self.axis
        qo = self._open(q)
        pre = T.copy()
        pre[:3, 3] -= cfg.pregrasp_distance * a
        reason: str | None = None
        if self.approach is not None and a @ self.approach < self.cos_cone - 1e-6:
            reason = "approach outside the cone"
        clearance = np.inf
        if self.table is not None:
            clearance = min(self._table_gap(T, q), self._table_gap(T, qo))
            if reason is None and clearance < cfg.table_clearance:
                reason = "a link is below the table"
        seg, seen_f, two = self._held(scene, T, q)
        if reason is None and two:
            reason = "the fingers touch two parts"
        hold = grasp.hold_force
        if reason is None and grasp.collision_free and np.isfinite(hold) and seg >= 0:
            mass, com = self.masses[seg]
            contacts = (grasp.contacts if grasp.contacts is not None else
                        finger_contacts(scene.collider, T, q, distance=pc.contact_distance))
            hold = required_grip_force(contacts, com, mass * GRAVITY, friction=pc.friction)
        unseen_depth = 0.0
        unseen_links: tuple[str, ...] = ()
        path_unseen = 0.0
        candidate = replace(grasp, hold_force=hold)
        if reason is None and candidate.executable(pc.min_coverage,
                                                   max_hold_force=pc.grip_force / pc.hold_safety):
            unseen_depth, unseen_links = self._unseen(scene, T, q)
            reason, path_unseen, gap = self._path(scene, T, q, qo, a, seg)
        else:
            gap = float("inf")
        placement = Placement(reason is None, reason, a, pre, qo, seg, seen_f, unseen_depth,
                              unseen_links, path_unseen, clearance, gap, cfg.rank_gap)
        return replace(candidate, collision_free=grasp.collision_free and reason is None,
                       placement=placement)

    def _held(self, scene: Scene, T: Array, q: Array) -> tuple[int, NDArray[np.bool_], bool]:
        """The segment the fingers' patches touch (majority of the points within 2 mm),
        per finger whether those points were seen, and whether the fingers touch two."""
        fingers = self.gripper.finger_points(q)
        seen_f = np.zeros(len(fingers), dtype=np.bool_)
        segs = []
        index = scene.index  # built on ``self.points``, in their order
        for i, (fp, _) in enumerate(fingers):
            j, d = index.grid.query(fp @ T[:3, :3].T + T[:3, 3], index.points)
            near = j[d < 0.002]
            if len(near):
                lab = self.labels[near]
                if (lab >= 0).any():
                    segs.append(int(np.bincount(lab[lab >= 0]).argmax()))
                seen_f[i] = bool(self.observed[near].mean() >= 0.5)
        if not segs:
            return -1, seen_f, False
        return max(set(segs), key=segs.count), seen_f, len(set(segs)) > 1

    def _hidden_depth(self, pts: Array) -> Array:
        """Per point above the table: how far behind every seen surface it lies (0 where
        some camera saw it free, within the tolerance)."""
        assert self.seen is not None
        ex = np.minimum(self.seen.excess(pts), 1.0)
        hid = ex > self.config.unseen_tolerance
        if self.table is not None:
            hid &= height(self.table, pts) > 0
        return np.where(hid, ex, 0.0)

    def _unseen(self, scene: Scene, T: Array, q: Array) -> tuple[float, tuple[str, ...]]:
        if self.seen is None:
            return 0.0, ()
        rows = scene.collider.guard_rows
        pts, owner = self._link_points(scene, T, q, rows)
        depth = self._hidden_depth(pts)
        hid = depth > 0
        if not hid.any():
            return 0.0, ()
        names = self.geometry.names
        return float(depth.max()), tuple(sorted({names[int(o)] for o in owner[hid]}))

    def _path(self, scene: Scene, T: Array, q: Array, qo: Array, a: Array, seg: int
              ) -> tuple[str | None, float, float]:
        """The open hand from the grasp back to the pre-grasp (every ``path_step``), then
        the closing fingers at the grasp: ``(failure or None, deepest unseen point, least
        distance of the open hand from a point on the way, the grasp pose included)``."""
        cfg = self.config
        tol = scene.collider.tolerance
        steps = max(1, int(np.ceil(cfg.pregrasp_distance / cfg.path_step)))
        rows = scene.collider.guard_rows
        back = cfg.pregrasp_distance * a
        if self.table is not None:
            # the hand only translates: every vertex rises or falls alike, so the lowest
            # point of the path is at one of its ends
            P = T.copy()
            P[:3, 3] -= back
            if min(self._table_gap(T, qo), self._table_gap(P, qo)) < cfg.table_clearance:
                return "the approach path goes through the table", 0.0, 0.0
        # the points the moving hand can reach: within its bounding radius of the segment
        # its contact centre travels
        pts_link = self._link_points(scene, T, qo, rows)[0]
        c0 = T[:3, :3] @ self.gripper.contact_center(qo) + T[:3, 3]
        reach = float(np.linalg.norm(pts_link - c0, axis=1).max()) + 0.005
        cloud = scene.collider.cloud
        rel = cloud - c0
        s_par = np.clip(rel @ (-back) / max(float(back @ back), 1e-12), 0.0, 1.0)
        near = np.linalg.norm(rel + s_par[:, None] * back, axis=1) < reach
        sub = np.ascontiguousarray(cloud[near])
        along = []
        gap = float("inf")
        for s in np.linspace(0.0, 1.0, steps + 1):
            P = T.copy()
            P[:3, 3] -= s * back
            if len(sub):
                per_link, _ = scene.collider.object_in_links(P, qo, points=sub)
                least = float(per_link.min())
                if least < (-tol if s == 0.0 else cfg.path_clearance):
                    return ("the pre-grasp collides" if s == 1.0 else
                            "the approach path collides"), 0.0, least
                gap = min(gap, least)
            if self.seen is not None:
                along.append(pts_link - s * back)
        unseen = float(self._hidden_depth(np.concatenate(along)).max()) if along else 0.0
        others = self.points[self.labels != seg]
        if len(others):
            for s in (0.25, 0.5, 0.75):
                per_link, _ = scene.collider.object_in_links(T, q + s * (qo - q), points=others)
                if per_link.min() < -tol:
                    return "the closing fingers hit a neighbour", unseen, gap
        return None, unseen, gap


def _rank(result: PlanResult, cfg: CellConfig) -> list[Grasp]:
    pc = cfg.plan
    ranked = rank_grasps(result.samples, min_coverage=pc.min_coverage,
                         merge_distance=pc.merge_distance, merge_angle_deg=pc.merge_angle_deg,
                         max_hold_force=pc.grip_force / pc.hold_safety, rank_by=pc.rank_by,
                         preferred_coverage=pc.preferred_coverage)

    def tier(gr: Grasp) -> int:
        return 0 if gr.placement is None else gr.placement.risk

    ranked = sorted(ranked, key=tier)  # stable: keeps the planner's order within a tier
    if cfg.unseen == "reject":
        ranked = [r for r in ranked if r.placement is None or not r.placement.in_unseen]
    return ranked


@dataclass(frozen=True, eq=False)
class Observation:
    """What the views show: the support plane, the parts above it and what was seen.

    ``points``/``normals`` are the parts' seen points followed by their completed hidden
    sides; ``labels`` gives each its segment, ``observed`` whether it was seen;
    ``segments`` per part its counts, mass (kg), centre of mass and centroid.
    """

    table: Array | None
    points: Array
    normals: Array
    labels: NDArray[np.int64]
    observed: NDArray[np.bool_]
    segments: list[dict[str, Any]]
    seen: SeenSpace
    viewpoints: list[Array]
    views_cpu_s: float = 0.0  # CPU seconds of fusing, thinning, finding the table, cleaning

    @property
    def masses(self) -> list[tuple[float, Array]]:
        return [(float(s["mass_kg"]), np.asarray(s["com"])) for s in self.segments]


def observe(views: Sequence[View], config: CellConfig | None = None) -> Observation:
    """Fuse and clean the views, find the table and the parts above it, complete their
    hidden sides and weigh them (see the module docstring).

    Raises
    ------
    ObjectFormatError
        No views; no plane found (``table="auto"``); nothing above the table; a viewpoint
        inside the scene; a view that sees no part.
    """
    from .views import preprocess_views

    cfg = config or CellConfig()
    cfg.validate()
    if not views:
        raise ObjectFormatError("no view given.", field="views", fix="give one or more clouds.")
    pc = cfg.plan
    eyes = [np.asarray(v.viewpoint, dtype=np.float64) for v in views]
    found: list[Array | None] = []

    def above_table(thinned: Array) -> NDArray[np.bool_]:
        # the plane from the thinned points, then only what lies above it is cleaned and
        # smoothed (the table is most of a view); 1 mm below the band keeps the
        # neighbours of a part's lowest points
        plane = _table(cfg, thinned, np.mean(eyes, axis=0), views)
        found.append(plane)
        if plane is None:
            return np.ones(len(thinned), dtype=np.bool_)
        return np.asarray(height(plane, thinned) > cfg.table_band - 0.001)

    c_views = time.process_time()
    prep = preprocess_views(list(views), spacing=pc.spacing, crop=cfg.crop, select=above_table)
    c_views = time.process_time() - c_views
    pts, nrm = prep.points, prep.normals
    table = found[0]
    keep = np.ones(len(pts), dtype=np.bool_)
    if table is not None:
        keep = height(table, pts) > cfg.table_band
    if keep.sum() < cfg.min_segment_points:
        raise ObjectFormatError(f"only {int(keep.sum())} points lie above the table: the "
                                "cloud shows no part.", path=_paths(views), field="points",
                                fix="check the crop and the camera pose, or give --table.")
    obj_pts, obj_nrm, obj_view = pts[keep], nrm[keep], prep.view_index[keep]
    segs = segment(obj_pts, distance=cfg.segment_distance,
                   min_points=cfg.min_segment_points)
    if segs.count == 0:
        raise ObjectFormatError("no part found above the table (every group of points is "
                                f"smaller than {cfg.min_segment_points}).", path=_paths(views),
                                field="points", fix="check the crop, or lower min_segment_points")
    tree = KDTree(obj_pts)
    for i, e in enumerate(eyes):
        d, _ = tree.query(e[None, :], k=1)
        if float(np.asarray(d).ravel()[0]) < 0.02:
            raise ObjectFormatError(f"viewpoint {e.tolist()} lies inside the scene (2 cm from "
                                    "a part's points).", path=_path(views[i]),
                                    field="viewpoint", fix="give the camera's position in the "
                                    "clouds' frame.")
    for i in range(len(views)):
        if not np.any((obj_view == i) & (segs.labels >= 0)):
            raise ObjectFormatError("this view sees no part above the table.",
                                    path=_path(views[i]), field="points",
                                    fix="check its camera pose, or leave the view out.")
    seen = SeenSpace([ViewDepth(v.points, e) for v, e in zip(views, eyes, strict=True)])
    lab = segs.labels
    good = lab >= 0
    obj_pts, obj_nrm, lab = obj_pts[good], obj_nrm[good], lab[good]
    comp_p, comp_n, comp_l = [obj_pts], [obj_nrm], [lab]
    observed = [np.ones(len(obj_pts), dtype=np.bool_)]
    seg_info: list[dict[str, Any]] = []
    for s in range(segs.count):
        sp, sn = obj_pts[lab == s], obj_nrm[lab == s]
        cp, cn, contra = (np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
        if cfg.complete and table is not None:
            cp, cn, contra = _complete(sp, sn, table, seen, cfg)
        comp_p.append(cp)
        comp_n.append(cn)
        comp_l.append(np.full(len(cp), s, dtype=np.int64))
        observed.append(np.zeros(len(cp), dtype=np.bool_))
        m, com = _segment_mass(np.concatenate([sp, cp]), table, pc)
        seg_info.append({"points": int(len(sp)), "completed_points": int(len(cp)),
                         "mirror_contradiction": float(contra), "mass_kg": m,
                         "com": com, "centroid": sp.mean(axis=0)})
    if pc.object_mass is None:
        log.warning("part masses estimated from the seen points at %g kg/m^3 (the hull of "
                    "each part down to the table: %s g); pass --mass if it is known",
                    pc.density, ", ".join(f"{s['mass_kg'] * 1e3:.1f}" for s in seg_info))
    return Observation(table, np.ascontiguousarray(np.concatenate(comp_p)),
                       np.ascontiguousarray(np.concatenate(comp_n)), np.concatenate(comp_l),
                       np.concatenate(observed), seg_info, seen, eyes, c_views)


def plan_cell(gripper: Gripper, views: Sequence[View], config: CellConfig | None = None
              ) -> CellPlan:
    """Plan grasps on the unsegmented cloud of ``views`` (see the module docstring and
    :func:`observe`, whose errors it raises)."""
    cfg = config or CellConfig()
    t0, c0 = time.perf_counter(), time.process_time()
    obs = observe(views, cfg)
    c_obs = time.process_time()
    pc = cfg.plan
    data = ObjectData(None, 1.0, obs.points, obs.normals, None)
    prepared = PreparedObject(data, obs.points, obs.normals, pc.spacing)
    approach = _approach(cfg, obs.table)
    masses = obs.masses
    big = int(np.argmax([m for m, _ in masses]))
    cons = CellConstraints(gripper, cfg, table=obs.table, approach=approach, seen=obs.seen,
                           points=obs.points, labels=obs.labels, observed=obs.observed,
                           masses=masses)
    planner = Planner(gripper, pc, constraints=cons)
    scene = planner.scene(prepared, mass=masses[big][0], com=masses[big][1],
                          clusters=max(pc.clusters, 2 * len(obs.segments)), t0=t0)
    t_prep, c_prep = time.perf_counter() - t0, time.process_time()
    result = planner.plan(scene)
    # CPU seconds of this process beside the wall times: on a loaded machine they say
    # what one core needs
    timing = {"preprocess_s": t_prep, "plan_s": result.timing["plan_s"],
              "views_cpu_s": obs.views_cpu_s, "observe_cpu_s": c_obs - c0,
              "preprocess_cpu_s": c_prep - c0,
              "plan_cpu_s": time.process_time() - c_prep}
    result = replace(result, grasps=_rank(result, cfg), timing=timing)
    poses = [None if v.camera2world is None else np.asarray(v.camera2world) for v in views]
    return CellPlan(result, obs.table, obs.segments, obs.viewpoints, approach, cfg, timing,
                    poses)


def plan_on_table(gripper: Gripper, obj: ObjectData, table: ArrayLike,
                  config: CellConfig | None = None) -> CellPlan:
    """Plan on a whole mesh (or a complete cloud) lying on a table: the cell's checks
    (table, approach cone, pre-grasp and path) with nothing unseen; ``obj`` in the world
    frame, ``table`` its plane."""
    cfg = config or CellConfig()
    cfg.validate()
    t0 = time.perf_counter()
    pc = cfg.plan
    prepared = prepare_object(obj, spacing=pc.spacing)
    plane = plane_from_coefficients(table)
    up_pts = prepared.points
    if np.median(height(plane, up_pts)) < 0:
        plane = -plane
    keep = height(plane, prepared.points) > 0.0
    prepared = PreparedObject(obj, np.ascontiguousarray(prepared.points[keep]),
                              np.ascontiguousarray(prepared.normals[keep]), pc.spacing)
    mass, com = object_mass(obj, density=pc.density, mass=pc.object_mass)
    approach = _approach(cfg, plane)
    cons = CellConstraints(gripper, cfg, table=plane, approach=approach, seen=None,
                           points=prepared.points, labels=np.zeros(len(prepared.points),
                                                                   dtype=np.int64),
                           observed=np.ones(len(prepared.points), dtype=np.bool_),
                           masses=[(mass, com)])
    planner = Planner(gripper, pc, constraints=cons)
    scene = planner.scene(prepared, mass=mass, com=com, t0=t0)
    result = planner.plan(scene)
    ranked = _rank(result, cfg)
    result = replace(result, grasps=ranked)
    info = [{"points": int(len(prepared.points)), "completed_points": 0,
             "mirror_contradiction": 0.0, "mass_kg": mass, "com": com,
             "centroid": prepared.points.mean(axis=0)}]
    return CellPlan(result, plane, info, [], approach, cfg, dict(result.timing))


def _complete(sp: Array, sn: Array, table: Array, seen: SeenSpace, cfg: CellConfig
              ) -> tuple[Array, Array, float]:
    """One segment's hidden side (``CellConfig.completion``): points, normals and the
    mirror plane's contradiction (1 without a mirror)."""
    pc = cfg.plan
    parts_p, parts_n, contra = [], [], 1.0
    if cfg.completion in ("mirror", "both"):
        mp, mn, contra = mirror_completion(sp, sn, table, seen, spacing=pc.spacing,
                                           tolerance=cfg.unseen_tolerance, seed=pc.seed)
        parts_p.append(mp)
        parts_n.append(mn)
    if cfg.completion in ("ridge", "both"):
        rp, rn = ridge_completion(sp, sn, table, seen, spacing=pc.spacing,
                                  tolerance=cfg.unseen_tolerance)
        parts_p.append(rp)
        parts_n.append(rn)
    cp, cn = np.concatenate(parts_p), np.concatenate(parts_n)
    if len(parts_p) > 1 and len(cp):
        idx = voxel_downsample(cp, pc.spacing, cn)
        cp, cn = cp[idx], cn[idx]
    return np.ascontiguousarray(cp), np.ascontiguousarray(cn), contra


def _segment_mass(points: Array, table: Array | None, pc: PlanConfig) -> tuple[float, Array]:
    if pc.object_mass is not None:
        return float(pc.object_mass), points.mean(axis=0)
    if table is None:
        from scipy.spatial import ConvexHull, QhullError

        try:
            vol = float(ConvexHull(points).volume)
        except (QhullError, ValueError):
            vol = 0.0
        if vol <= 0:
            raise ObjectFormatError("a part has no volume to weigh.", field="mass",
                                    fix="pass the part's mass with --mass.")
        return pc.density * vol, points.mean(axis=0)
    m, com, _ = segment_mass(points, table, density=pc.density)
    return m, com


def _approach(cfg: CellConfig, table: Array | None) -> Array | None:
    if cfg.approach is not None:
        a = np.asarray(cfg.approach, dtype=np.float64)
        return a / np.linalg.norm(a)
    if table is not None:
        return -table[:3]
    return None


def _table(cfg: CellConfig, pts: Array, up: Array, views: Sequence[View]) -> Array | None:
    if cfg.table is None or (isinstance(cfg.table, str) and cfg.table == "none"):
        return None
    if isinstance(cfg.table, str):
        if cfg.table != "auto":
            raise InputError(f"table = {cfg.table!r}", field="--table",
                             fix="give 'auto', 'none' or four numbers A B C D")
        plane, _ = fit_plane(pts, band=max(0.0015, cfg.table_band * 0.6), seed=cfg.plan.seed,
                             up_towards=up, path=_paths(views))
        return plane
    return plane_from_coefficients(cfg.table, up_towards=up)


def _path(view: View) -> str | None:
    return None if view.path is None else str(view.path)


def _paths(views: Sequence[View]) -> str | None:
    ps = [str(v.path) for v in views if v.path is not None]
    return ", ".join(ps) if ps else None
