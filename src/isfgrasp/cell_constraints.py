"""What the cell asks of every grasp (:class:`CellConstraints`): starts in the approach cone,
links above the table, a collision-free pre-grasp and path, fingers on one segment that hold
it, and where the hand enters space no camera saw free; the per-grasp report
(:class:`Placement`) and the ranking by risk (:func:`rank_cell`)."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .cell_config import CellConfig
from .closing import at_pad_end, pushes_sideways
from .frames import axis_angle_rotations, rotations_between
from .hold import GRAVITY, finger_contacts, required_grip_force
from .planner import Grasp, PlanResult, Scene, rank_grasps
from .quality import settle
from .search import patch_axis
from .seeds import SeedPool
from .tabletop import height
from .visibility import SeenSpace

if TYPE_CHECKING:
    from .gripper import Gripper

logger = logging.getLogger(__name__)
Array = NDArray[np.float64]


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
    fragile: bool = False
    sideways: bool = False
    pad_end: bool = False
    shift_fragile: bool = False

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
        """The cell's ranking tier (0-8, fewest first): :attr:`unseen_risk`, plus one when
        the open hand's approach passes within ``rank_gap`` of a seen or completed point
        (``path_gap``: a completion's error is about that size), plus one when the grasp
        would not hold with the lower friction ``CellConfig.rank_friction``
        (:attr:`fragile`: a cloud's normals are some degrees off at an edge), plus one when
        a finger touching first would push the part off its closing line across the table
        (:attr:`sideways`, :mod:`isfgrasp.closing`; with ``CellConfig.rank_push``), plus
        one when a finger holds the part at its pad's end (:attr:`pad_end`; with
        ``CellConfig.rank_pad_end``), plus one when the grasp stops holding with the hand
        shifted ``CellConfig.rank_shift`` either way along the pad (:attr:`shift_fragile`:
        a part pushed along the pad while the jaw closes slips)."""
        return (self.unseen_risk + int(self.path_gap < self.rank_gap) + int(self.fragile)
                + int(self.sideways) + int(self.pad_end) + int(self.shift_fragile))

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
            "fragile_hold": bool(self.fragile),
            "push_sideways": bool(self.sideways),
            "pad_end": bool(self.pad_end),
            "shift_fragile": bool(self.shift_fragile),
            "risk": self.risk,
            "cell_check": "ok" if self.ok else self.reason,
        }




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
        unseen-space tests run only for grasps that would otherwise be executable (a grasp
        that fails only the hold check gets them from :meth:`recheck` when the fallback
        needs it)."""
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
        contacts = None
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
                                                   max_hold_force=pc.max_hold_force):
            unseen_depth, unseen_links, reason, path_unseen, gap = self._entry(
                scene, T, q, qo, a, seg)
            fragile = self._fragile(contacts, seg, hold)
            sideways = (cfg.rank_push and self.table is not None and contacts is not None
                        and pushes_sideways(contacts, self.table[:3], pc.friction))
            pad_end = (cfg.rank_pad_end and contacts is not None
                       and at_pad_end(self.gripper, T, q, contacts))
            shifted = cfg.rank_shift > 0 and self._shift_fragile(scene, T, q, seg)
        else:
            gap = float("inf")
            fragile = cfg.rank_friction is not None
            sideways = pad_end = shifted = False
        placement = Placement(reason is None, reason, a, pre, qo, seg, seen_f, unseen_depth,
                              unseen_links, path_unseen, clearance, gap, cfg.rank_gap, fragile,
                              sideways, pad_end, shifted)
        return replace(candidate, collision_free=grasp.collision_free and reason is None,
                       placement=placement)

    def recheck(self, scene: Scene, grasp: Grasp) -> Grasp:
        """A grasp :meth:`check` passed over because it failed only the hold check, given
        the path and unseen-space tests it skipped (for ``unheld="fallback"``); any other
        grasp is returned as it is."""
        pl, pc = grasp.placement, self.config.plan
        if (pl is None or not pl.ok or grasp.hold_force <= pc.max_hold_force
                or not grasp.executable(pc.min_coverage)):
            return grasp
        unseen_depth, unseen_links, reason, path_unseen, gap = self._entry(
            scene, grasp.gripper2object, grasp.joints, pl.open_joints, pl.approach,
            pl.segment)
        placement = replace(pl, ok=reason is None, reason=reason, unseen_depth=unseen_depth,
                            unseen_links=unseen_links, path_unseen_depth=path_unseen,
                            path_gap=gap, fragile=self._fragile(None, pl.segment,
                                                                grasp.hold_force))
        return replace(grasp, collision_free=reason is None, placement=placement)

    def _entry(self, scene: Scene, T: Array, q: Array, qo: Array, a: Array, seg: int
               ) -> tuple[float, tuple[str, ...], str | None, float, float]:
        """The unseen-space and path tests of a grasp that passed the others:
        ``(unseen depth, unseen links, path failure or None, path unseen depth, gap)``."""
        unseen_depth, unseen_links = self._unseen(scene, T, q)
        reason, path_unseen, gap = self._path(scene, T, q, qo, a, seg)
        return unseen_depth, unseen_links, reason, path_unseen, gap

    def _shift_fragile(self, scene: Scene, T: Array, q: Array, seg: int) -> bool:
        """Whether the grasp fails the hold check (on the cloud, the segment's mass) with
        the hand shifted ``CellConfig.rank_shift`` either way along finger 0's patch axis
        and settled again (False for hands without two fingers)."""
        pc = self.config.plan
        axis = patch_axis(self.gripper, q)
        if axis is None or seg < 0:
            return False
        a = T[:3, :3] @ axis
        mass, com = self.masses[seg]
        for s in (self.config.rank_shift, -self.config.rank_shift):
            P = T.copy()
            P[:3, 3] += s * a
            st = settle(scene.collider, P, q, clearance=pc.clearance)
            c = finger_contacts(scene.collider, st.gripper2object, st.joints,
                                distance=pc.contact_distance)
            if not required_grip_force(c, com, mass * GRAVITY,
                                       friction=pc.friction) <= pc.max_hold_force:
                return True
        return False

    def _fragile(self, contacts: Any, seg: int, hold: float = 0.0) -> bool:
        """Whether the grasp (needing ``hold`` newtons with the planner's friction) fails
        the hold check with ``CellConfig.rank_friction`` in its place (False when that is
        None: not checked)."""
        rf = self.config.rank_friction
        if rf is None:
            return False
        if not hold <= self.config.plan.max_hold_force:
            return True  # less friction holds no better
        if contacts is None:
            return False
        mass, com = self.masses[seg]
        need = required_grip_force(contacts, com, mass * GRAVITY, friction=rf)
        return not need <= self.config.plan.max_hold_force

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


def rank_cell(result: PlanResult, cfg: CellConfig,
              recheck: Callable[[Grasp], Grasp] | None = None) -> list[Grasp]:
    """The cell's ranking (see docs/cell.md); ``recheck`` (:meth:`CellConstraints.recheck`)
    gives the fallback's grasps the tests they skipped."""
    pc = cfg.plan
    samples = result.samples

    def ranked_under(max_hold_force: float) -> list[Grasp]:
        return rank_grasps(samples, min_coverage=pc.min_coverage,
                           merge_distance=pc.merge_distance,
                           merge_angle_deg=pc.merge_angle_deg, max_hold_force=max_hold_force,
                           rank_by=pc.rank_by, preferred_coverage=pc.preferred_coverage)

    def tier(gr: Grasp) -> int:
        return 0 if gr.placement is None else gr.placement.risk

    ranked = ranked_under(pc.max_hold_force)
    fallback = not ranked and cfg.unheld == "fallback"
    if fallback:
        # those that hold at some force first (the others are squeezed out of the hand at
        # any force), then those whose contacts were all seen, then the planner's order
        # (fit): what is in doubt is the hold, and the risk tiers (the approach and the
        # closed hand in unseen space, a close pass) ordered these worse in MuJoCo
        # (docs/cell.md)
        def doubt(gr: Grasp) -> tuple[bool, bool]:
            seen = gr.placement is None or bool(np.all(gr.placement.contact_seen))
            return not np.isfinite(gr.hold_force), not seen

        if recheck is not None:
            samples = [recheck(gr) for gr in samples]
        ranked = sorted(ranked_under(float("inf")), key=doubt)
    else:
        ranked = sorted(ranked, key=tier)  # stable: keeps the planner's order within a tier
    if cfg.unseen == "reject":
        kept = [r for r in ranked if r.placement is None or not r.placement.in_unseen]
        if len(kept) < len(ranked):
            logger.warning("unseen='reject' (--unseen reject) dropped %d of %d grasps: they "
                           "put the hand where no camera saw free space; a second view "
                           "sees more of it", len(ranked) - len(kept), len(ranked))
        ranked = kept
    if fallback and ranked:
        logger.warning("no grasp passed the hold check (grip force %g N, safety %g); "
                       "returning %d that pass every other test, marked executable "
                       "false (CellConfig.unheld='fallback'; 'drop' returns none)",
                       pc.grip_force, pc.hold_safety, len(ranked))
    return ranked
