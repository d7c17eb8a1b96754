"""The grasp planner: guided sampling (paper Alg. 3) around ISF, settle, collision and
ranking.

For each of ``samples`` draws: choose the k-means centre of least average regret, a
random orientation, run ISF from there, settle the fingers onto the surface (see
:mod:`isfgrasp.quality`), check the whole posed gripper for collision, measure each
finger's coverage and the grip force it needs to hold the part (:mod:`isfgrasp.hold`),
and update the regret with the contact score of the settled grasp
(:mod:`isfgrasp.score`) and the collision penalty. Grasps that are collision-free, oppose,
and need at most ``grip_force / hold_safety`` are ranked (those covering
``preferred_coverage`` first, then by contact score), near-duplicates merged.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ._progress import Ticker, announce_compile
from .collision import Collider, most_clear_block
from .errors import InputError, ObjectFormatError
from .fitting import FingerSet, FitConfig, FitResult, ObjectIndex, finger_set, index_object, isf
from .frames import exp_so3, random_rotations
from .hold import GRAVITY, Contacts, finger_contacts, mass_properties, required_grip_force
from .objects import ObjectData, PreparedObject, check_scale, prepare_object
from .quality import SurfaceDistance, contact_summary, fit_statistics, settle
from .sampling import RegretSampler, kmeans_centres, start_pose
from .score import contact_score
from .search import (
    aligned_rotations,
    finger_normal_angles,
    local_axes,
    matched_rotation,
    matched_starts,
    patch_axis,
    perturbed_start,
)
from .validate import MAX_OBJECT_EXTENT_M

if TYPE_CHECKING:
    from .gripper import Gripper
    from .seeds import SeedPool

__all__ = ["PlanConfig", "Grasp", "PlanResult", "Scene", "Planner", "plan_grasps",
           "GraspConstraints"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]
MAX_OPPOSITION = 0.7071  # two fingers: contact normals more than 90 degrees apart


@dataclass(frozen=True)
class PlanConfig:
    """Planner settings; defaults are the paper's where it gives them.

    Attributes
    ----------
    samples : int
        Ks, ISF runs (paper: 60).
    clusters : int
        K, k-means centres (paper: 6).
    gamma : float
        Collision penalty of the regret (paper: 0.2).
    seed : int
        Seeds k-means and the random orientations.
    fit : FitConfig
        ISF/IPFO settings (paper's defaults, with one-sided weighting of penetrating pairs).
    spacing : float, metres
        Object surface sample spacing.
    clearance : float, metres
        Distance from the surface at which settled fingers stop.
    collision_tolerance : float, metres
        Sampled penetration allowed before a pose counts as colliding.
    min_coverage : float
        Every finger must have at least this fraction of its patch within
        ``coverage_distance`` of the surface.
    preferred_coverage : float
        Grasps whose every finger covers at least this fraction rank before the others
        (in simulation, grasps that only touch at a groove's rim turn in the hand more
        often; they are kept for parts that offer nothing better).
    coverage_distance : float, metres
    merge_distance : float, metres
    merge_angle_deg : float
        Grasps closer than both are duplicates; the better one is kept.
    viewpoint : (3,) float, optional
        Camera position of a point cloud seen from one viewpoint: its normals are turned
        to face it, and its hidden side is completed as ``hidden_side`` says.
    hidden_side : {"mirror", "none"}
        A cloud with a ``viewpoint`` shows only its near side, and a finger closing across
        the part lands on the far one. "mirror": the seen side reflected about the plane
        through the part's axis that faces the camera is added behind it, the part taken to
        be symmetric about that plane (:func:`isfgrasp.completion.complete_single_view`;
        a warning says so); "none": planned on the seen points only. Meshes, and clouds
        without a ``viewpoint``, are planned as they are. In the robot cell it applies to
        a single view with no table (``--table none``).
    collision_spacing : float, metres
        Spacing of the dense mesh-surface samples tested against the link grids.
    orientation_candidates : int
        Random orientations drawn per sample; the one whose palm starts farthest outside
        the object is used (1: the paper's single random orientation).
    finger_spacing : float or None, metres
        Finest spacing of the finger samples used by ISF (None: as loaded).
    grip_force : float, N
        Force each finger will squeeze with; a grasp is executable only if it needs at
        most ``grip_force / hold_safety`` to hold the object's weight in every direction
        (see :mod:`isfgrasp.hold`).
    hold_safety : float
        Factor between the grip force and the force the grasp is predicted to need.
    friction : float
        Friction coefficient finger-object for the hold prediction.
    density : float, kg/m^3
        Object density, for its weight (meshes: volume; clouds: convex hull).
    object_mass : float or None, kg
        Overrides ``density``.
    contact_distance : float, metres
        Finger samples this close to the surface at the settled grasp count as contacts.
    rank_by : {"hold", "fit"}
        Order of the executable grasps: least predicted holding force first ("hold"), or
        least contact score first ("fit").
    score_truncation : float, metres
        Truncation of the contact score (:mod:`isfgrasp.score`): a finger sample farther
        than this from where it should sit counts this much.
    axis_starts : float
        Share of the fresh starts (two fingers) whose orientation candidates align the
        patch axis with the part's local principal axes (:mod:`isfgrasp.search`) instead
        of being drawn at random.
    local_starts : float
        Once a cluster has a collision-free grasp that touches with every finger, this
        share of its later samples start from that cluster's best grasp, moved a little.
    refit : bool
        ISF once more from each cluster's new best grasp.
    seed_starts : float
        Two fingers, no constraints: share of the samples that start from an antipodal
        seed of the sampled cluster (:mod:`isfgrasp.seeds`: the jaw across the part along
        a surface normal, the patch's axis along the part's local axis); each seed is
        also evaluated as it is and the better of it and its ISF result kept.
    matched_starts : float
        Two fingers, no constraints: share of the fresh starts (those not local) that turn
        the fingers so that their contact normals meet the part's normals near the
        cluster head on (:func:`isfgrasp.search.matched_starts`: a V across an edge, a
        groove along a rod), the contact centre in the middle of the part's slab there.
        0.5 by default since 2026-12-24 (docs/contact-score.md).
    """

    samples: int = 60
    clusters: int = 6
    gamma: float = 0.2
    seed: int = 0
    fit: FitConfig = field(default_factory=lambda: FitConfig(penetration_weight=10.0))
    spacing: float = 0.0015
    clearance: float = 0.00025
    collision_tolerance: float = 0.0005
    min_coverage: float = 0.0
    preferred_coverage: float = 0.15
    coverage_distance: float = 0.0015
    merge_distance: float = 0.002
    merge_angle_deg: float = 10.0
    viewpoint: tuple[float, float, float] | None = None
    hidden_side: str = "mirror"
    collision_spacing: float = 0.0008
    orientation_candidates: int = 4
    finger_spacing: float | None = 0.0012
    grip_force: float = 10.0
    hold_safety: float = 2.0
    friction: float = 0.5
    density: float = 1000.0
    object_mass: float | None = None
    contact_distance: float = 0.001
    rank_by: str = "fit"
    score_truncation: float = 0.0015
    axis_starts: float = 0.0
    local_starts: float = 0.3
    refit: bool = False
    seed_starts: float = 0.0
    matched_starts: float = 0.5

    @property
    def max_hold_force(self) -> float:
        """The most grip force per finger an executable grasp may need to hold the
        object's weight in every direction: ``grip_force / hold_safety`` (N)."""
        return self.grip_force / self.hold_safety

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first field of the wrong type or out of its
        range (ranges: :data:`isfgrasp.settings.PLAN_FIELDS`)."""
        from .fitting import FitConfig
        from .settings import PLAN_FIELDS, check_fields

        check_fields(self, PLAN_FIELDS, "PlanConfig")
        if not isinstance(self.fit, FitConfig):
            raise InputError(f"fit = {self.fit!r} is not a FitConfig.", field="PlanConfig.fit",
                             fix="pass fit=FitConfig(...).")
        self.fit.validate()


@dataclass(frozen=True, eq=False)
class Grasp:
    """One planned grasp.

    Attributes
    ----------
    gripper2object : (4, 4) float
        Pose of the gripper base link in the object frame.
    joints : (k,) float
        Actuated joint values (order of ``gripper.joint_names``).
    width : float, metres
    fit_error : float, metres
        Mean point-to-plane distance (unweighted) of the finest-level kept pairs at the
        grasp (the settled pose and joints).
    kept_fraction : float
        Fraction of contact samples kept by the finest-level filter at the grasp.
    coverage : (F,) float
        Per finger, fraction of the patch within ``coverage_distance`` of the surface at
        the grasp.
    collision_free : bool
    depth : float, metres
        Deepest sampled penetration at the grasp.
    cluster, sample : int
        Start centre and sample index that produced it.
    fit : FitResult
        The ISF run (error history per iteration).
    opposition : float
        ``|sum of the fingers' mean contact normals| / F``: 0 opposed, 1 all alike.
    hold_force : float, N
        Grip force per finger the grasp needs to hold the object's weight in every
        direction (:func:`isfgrasp.hold.required_grip_force`); inf when it cannot hold or
        was not evaluated (colliding, a finger without contact, unopposed).
    contact_score : float, metres
        The contact score at the grasp (:func:`isfgrasp.score.contact_score`): mean
        truncated residual over every finger sample; what the regret learns from and
        what ranks grasps. The truncation when ISF failed.
    contact_errors : (F,) float, metres
        The contact score of each finger.
    isf_fit_error : float, metres
        Mean point-to-plane distance of the kept pairs at the final ISF iterate
        (``fit.error``), before settling.
    placement : object, optional
        What the planner's constraints found (robot cell: :class:`isfgrasp.cell.Placement`
        with the pre-grasp, approach, segment held and unseen space); ``None`` otherwise.
    contacts : Contacts, optional
        The closing fingers' contacts at the grasp (:func:`isfgrasp.hold.finger_contacts`)
        when the hold was computed, so that constraints weighing another part reuse them.
    """

    gripper2object: Array
    joints: Array
    width: float
    fit_error: float
    kept_fraction: float
    coverage: Array
    collision_free: bool
    depth: float
    cluster: int
    sample: int
    fit: FitResult = field(repr=False)
    opposition: float = 0.0
    hold_force: float = float("inf")
    contact_score: float = float("inf")
    contact_errors: Array = field(default_factory=lambda: np.zeros(0))
    isf_fit_error: float = float("inf")
    placement: Any = None
    contacts: Contacts | None = field(default=None, repr=False)

    def executable(self, min_coverage: float, max_opposition: float = MAX_OPPOSITION,
                   max_hold_force: float = float("inf")) -> bool:
        """Collision-free, every finger covering ``min_coverage`` of its patch, contact
        normals that oppose (for two fingers: more than 90 degrees apart), and a predicted
        holding force of at most ``max_hold_force``."""
        return (self.collision_free and bool(np.all(self.coverage >= min_coverage))
                and self.opposition <= max_opposition and self.hold_force <= max_hold_force)


class GraspConstraints(Protocol):
    """What a setting adds to the planner (the robot cell, :mod:`isfgrasp.cell`): start
    orientations, whole start poses with their joints (``start``; ``None`` leaves the
    sample to the planner), a correction of each ISF result, and a check of each evaluated grasp
    (it may mark the grasp colliding, so the regret learns from it)."""

    def start_rotations(self, rng: np.random.Generator, n: int) -> Array: ...

    def place_start(self, gripper2object: Array, q: Array) -> Array: ...

    def start(self, scene: Scene, cluster: int, rng: np.random.Generator
              ) -> tuple[Array, Array] | None: ...

    def adjust(self, gripper2object: Array, q: Array) -> Array: ...

    def check(self, scene: Scene, grasp: Grasp) -> Grasp: ...


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything computed once per object and gripper."""

    data: ObjectData
    prepared: PreparedObject
    index: ObjectIndex
    collider: Collider
    surface: SurfaceDistance
    fingers: FingerSet
    centres: Array
    preprocess_s: float
    mass: float = 0.0
    com: Array = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Ranked grasps plus every sample's record.

    ``grasps`` holds the executable grasps, best first, duplicates merged; ``samples``
    every sample in the order drawn; ``timing`` seconds (preprocess_s, plan_s).
    """

    grasps: list[Grasp]
    samples: list[Grasp]
    timing: dict[str, float]
    config: PlanConfig
    scene: Scene = field(repr=False)

    @property
    def n_collision_free(self) -> int:
        return sum(g.collision_free for g in self.samples)


class Planner:
    """Plans grasps of ``gripper`` on objects; settings are stored unchanged and checked
    when :meth:`plan` runs."""

    def __init__(self, gripper: Gripper, config: PlanConfig | None = None, *,
                 constraints: GraspConstraints | None = None) -> None:
        self.gripper = gripper
        self.config = config or PlanConfig()
        self.constraints = constraints
        self._pool: SeedPool | None = None
        self._palm_cache: tuple[Collider, bytes, Array] | None = None
        unbounded = [f"'{n}'" for n, lo, hi in zip(gripper.joint_names, gripper.lower,
                                                   gripper.upper, strict=True)
                     if not (math.isfinite(lo) and math.isfinite(hi))]
        if unbounded:
            log.warning("%s: joint %s has no finite limits (continuous): the starts and the "
                        "jaw's range hold it at its initial value; give it type revolute "
                        "with <limit lower upper> for the hand's range",
                        gripper.path or gripper.urdf_path, ", ".join(unbounded))

    def prepare(self, obj: ObjectData) -> Scene:
        """Downsample, estimate normals (a cloud with ``config.viewpoint``: its hidden side
        completed, see ``PlanConfig.hidden_side``), build the lookup and collision
        structures and the k-means centres (once per object)."""
        cfg = self.config
        cfg.validate()
        announce_compile()
        t0 = time.perf_counter()
        g = self.gripper
        jaw_min, jaw_max = g.width_range()
        hint = check_scale(obj, jaw_min=jaw_min, jaw_max=jaw_max, warn=False)
        size = float(np.ptp(obj.points, axis=0).max())
        if size > MAX_OBJECT_EXTENT_M:  # the error carries the hint: no warning as well
            raise ObjectFormatError(
                f"the object is {size:.3g} m across; the limit is {MAX_OBJECT_EXTENT_M:g} m "
                "(docs/limits.md).", path=obj.path, field="scale",
                fix=(hint or "check the object's units") + ".")
        if hint is not None:
            log.warning("%s: %s", obj.path, hint)
        prepared = prepare_object(obj, spacing=cfg.spacing,
                                  viewpoint=None if cfg.viewpoint is None else
                                  np.asarray(cfg.viewpoint))
        if len(prepared.points) < cfg.fit.min_pairs:  # a fit keeps one pair per sample
            raise ObjectFormatError(
                f"the object gives {len(prepared.points)} surface samples at the "
                f"{cfg.spacing * 1e3:g} mm spacing; a fit needs at least {cfg.fit.min_pairs} "
                "(fit.min_pairs).", path=obj.path, field="points",
                fix=(hint or "give a denser cloud: a few hundred points over the part") + ".")
        weighed = obj
        if obj.mesh is None and cfg.viewpoint is not None and cfg.hidden_side == "mirror":
            from .completion import complete_single_view

            prepared = complete_single_view(prepared, np.asarray(cfg.viewpoint, np.float64),
                                            seed=cfg.seed)
            if prepared.observed is not None:  # weighed as the hull of both sides' samples
                weighed = ObjectData(obj.path, obj.scale, prepared.points, None, None)
        mass, com = object_mass(weighed, density=cfg.density, mass=cfg.object_mass)
        return self.scene(prepared, mass=mass, com=com, t0=t0)

    def scene(self, prepared: PreparedObject, *, mass: float, com: Array,
              collision_points: Array | None = None, clusters: int | None = None,
              t0: float | None = None) -> Scene:
        """The per-object structures from surface samples already prepared: lookup grid,
        collider (the exact mesh test when ``prepared.data`` has a mesh; otherwise the
        sampled test against ``collision_points``, default the object's points), finger
        set and ``clusters`` k-means centres (default ``config.clusters``)."""
        cfg = self.config
        t0 = time.perf_counter() if t0 is None else t0
        g = self.gripper
        obj = prepared.data
        reach = 0.5 * g.width_range()[1] + 0.005
        index = index_object(prepared.points, prepared.normals, margin=reach,
                             band=max(0.003, 1.5 * cfg.fit.outlier_distance))
        if collision_points is not None:
            cloud = np.ascontiguousarray(collision_points, dtype=np.float64)
        elif obj.mesh is not None:
            cloud = dense_surface_samples(obj.mesh, cfg.collision_spacing, seed=cfg.seed)
        else:
            cloud = np.ascontiguousarray(obj.points)
        collider = Collider(g, index, mesh=obj.mesh, cloud=cloud,
                            tolerance=cfg.collision_tolerance)
        fingers = finger_set(g, cfg.fit.levels, spacing=cfg.finger_spacing)
        k = cfg.clusters if clusters is None else int(clusters)
        centres = kmeans_centres(prepared.points, min(k, len(prepared.points)), seed=cfg.seed)
        return Scene(obj, prepared, index, collider, SurfaceDistance(collider.cloud), fingers,
                     centres, time.perf_counter() - t0, float(mass), np.asarray(com, float))

    def run_sample(self, scene: Scene, start: Array, q0: Array, *, cluster: int = -1,
                   sample: int = -1, keep_start: bool = False) -> Grasp:
        """ISF from ``start`` then :meth:`evaluate`. With ``keep_start`` (a start that is a
        grasp candidate of its own, such as an antipodal seed) the start is settled and
        evaluated as well; when it is executable with every finger covering
        ``preferred_coverage`` it is returned, else the better of it and the ISF result
        (:func:`_evaluation_key`)."""
        g = self.gripper
        fit = isf(scene.index, g, scene.fingers, start, q0, self.config.fit)
        if keep_start:
            alt = self._constrained(scene, start, q0, fit, cluster, sample)
            alt_key = _evaluation_key(alt, self.config)
            if not fit.enough_pairs or not np.isfinite(fit.error) or not any(alt_key[:3]):
                return alt  # the seed itself is a covering grasp: ISF's result is not needed
            grasp = self._constrained(scene, fit.gripper2object, fit.joints, fit, cluster,
                                      sample)
            return grasp if _evaluation_key(grasp, self.config) <= alt_key else alt
        if not fit.enough_pairs or not np.isfinite(fit.error):
            tau = self.config.score_truncation
            return Grasp(fit.gripper2object, fit.joints, g.width(fit.joints), float("inf"), 0.0,
                         np.zeros(len(g.fingers)), False, float("inf"), cluster, sample, fit, 1.0,
                         contact_score=tau, contact_errors=np.full(len(g.fingers), tau),
                         isf_fit_error=fit.error)
        return self._constrained(scene, fit.gripper2object, fit.joints, fit, cluster, sample)

    def _constrained(self, scene: Scene, pose: Array, q: Array, fit: FitResult, cluster: int,
                     sample: int) -> Grasp:
        """:meth:`evaluate` at ``pose``, ``q``, corrected and checked by the constraints."""
        if self.constraints is None:
            return self.evaluate(scene, pose, q, fit=fit, cluster=cluster, sample=sample)
        # the constraints correct the pose; settling may undo part of it, so once more
        for _ in range(2):
            pose = self.constraints.adjust(pose, q)
            grasp = self.evaluate(scene, pose, q, fit=fit, cluster=cluster, sample=sample)
            pose, q = grasp.gripper2object, grasp.joints
            if np.allclose(self.constraints.adjust(pose, q), pose, atol=1e-6):
                break
        return self.constraints.check(scene, grasp)

    def _refit(self, scene: Scene, grasp: Grasp) -> Grasp:
        """ISF again from the settled grasp (the fingers just touching), settled again;
        the better of the two by contact score."""
        fit = isf(scene.index, self.gripper, scene.fingers, grasp.gripper2object, grasp.joints,
                  self.config.fit)
        if not fit.enough_pairs or not np.isfinite(fit.error):
            return grasp
        again = self.evaluate(scene, fit.gripper2object, fit.joints, fit=fit,
                              cluster=grasp.cluster, sample=grasp.sample)
        ok = again.collision_free and np.all(again.coverage > 0)
        return again if ok and again.contact_score < grasp.contact_score else grasp

    def evaluate(self, scene: Scene, gripper2object: Array, q: Array, *, fit: FitResult,
                 cluster: int = -1, sample: int = -1) -> Grasp:
        """Turn a proposed pose into a grasp: settle, collision (exact-test touch-up),
        coverage, opposition, holding force, and the contact score and fit error at the
        settled grasp."""
        cfg = self.config
        g = self.gripper
        st = settle(scene.collider, gripper2object, q, clearance=cfg.clearance)
        rep = scene.collider.check(st.gripper2object, st.joints)
        # The sampled gaps can miss an edge grazing the surface between samples; when only
        # fingers touch (exact test), settle again a little farther out.
        finger_links = {f.link for f in g.fingers}
        clearance = cfg.clearance
        for _ in range(3):
            if not rep.collision or rep.link not in finger_links or rep.depth > 0.002:
                break
            clearance += 0.15e-3
            st = settle(scene.collider, st.gripper2object, st.joints, clearance=clearance)
            rep = scene.collider.check(st.gripper2object, st.joints)
        cov, opp = contact_summary(scene.surface, g, st.gripper2object, st.joints,
                                   distance=cfg.coverage_distance)
        hold = float("inf")
        contacts = None
        if not rep.collision and opp <= MAX_OPPOSITION and np.all(cov > 0):
            contacts = finger_contacts(scene.collider, st.gripper2object, st.joints,
                                       distance=cfg.contact_distance)
            hold = required_grip_force(contacts, scene.com, scene.mass * GRAVITY,
                                       friction=cfg.friction)
        stats = fit_statistics(scene.index, g, scene.fingers, st.gripper2object, st.joints,
                               outlier_distance=cfg.fit.outlier_distance,
                               normal_cos=cfg.fit.normal_cos)
        sc = contact_score(scene.index, g, scene.fingers, st.gripper2object, st.joints,
                           truncation=cfg.score_truncation, clearance=cfg.clearance,
                           normal_cos=cfg.fit.normal_cos)
        return Grasp(st.gripper2object, st.joints, g.width(st.joints), stats.error,
                     stats.kept_fraction, cov, not rep.collision, rep.depth, cluster, sample, fit,
                     opp, hold, contact_score=sc.score, contact_errors=sc.per_finger,
                     isf_fit_error=fit.error, contacts=contacts)

    def _seed(self, scene: Scene, cluster: int, rng: np.random.Generator
              ) -> tuple[Array, Array] | None:
        """With ``seed_starts``, an antipodal seed of ``cluster`` (or None)."""
        cfg = self.config
        if cfg.seed_starts <= 0 or rng.random() >= cfg.seed_starts:
            return None
        if self._pool is None:
            from .seeds import SeedPool

            self._pool = SeedPool(self.gripper, plane=None, seed=cfg.seed)
        return self._pool.draw(scene, cluster, rng)

    def _pick_start(self, scene: Scene, centre: Array, rotations: Array, contact_centre: Array,
                    q0: Array) -> Array:
        """Among random orientations, the start whose palm (the links that carry no
        contact patch) lies farthest outside the object."""
        poses = [start_pose(centre, R, contact_centre) for R in rotations]
        if self.constraints is not None:
            poses = [self.constraints.place_start(T, q0) for T in poses]
        return self._clearest(scene, poses, q0)

    def _matched_start(self, scene: Scene, cands: list[tuple[Array, Array, Array]],
                       contact_centre: Array, q0: Array, rng: np.random.Generator,
                       centre: Array, fallback: Array) -> Array:
        """Of the matched orientations ``(axis, rotation, middle)``, each turned about its
        axis by up to 5 degrees at random and put at its slab's middle, the start whose
        palm lies farthest outside the object (the random orientations when none)."""
        if not cands:
            return self._pick_start(scene, centre, fallback, contact_centre, q0)
        poses = [start_pose(middle, exp_so3(a * np.radians(5.0) * (2.0 * rng.random() - 1.0))
                            @ R, contact_centre) for a, R, middle in cands]
        return self._clearest(scene, poses, q0)

    def _clearest(self, scene: Scene, poses: list[Array], q0: Array) -> Array:
        """The pose whose palm (the links that carry no contact patch) lies farthest
        outside the object."""
        if len(poses) == 1:
            return poses[0]
        palm = self._palm_points(scene, q0)
        if not len(palm):
            return poses[0]
        world = np.concatenate([palm @ T[:3, :3].T + T[:3, 3] for T in poses])
        return poses[most_clear_block(scene.index, world, len(poses))]

    def _palm_points(self, scene: Scene, q0: Array) -> Array:
        """The collider's guard samples of the links that carry no contact patch, in the
        gripper's base frame at joints ``q0`` (remembered per collider and joints)."""
        key = np.asarray(q0, np.float64).tobytes()
        hit = self._palm_cache
        if hit is not None and hit[0] is scene.collider and hit[1] == key:
            return hit[2]
        geo = scene.collider.geometry
        finger_slots = [int(np.flatnonzero(geo.links == f.link_index)[0])
                        for f in self.gripper.fingers]
        guard = scene.collider.guard_rows
        palm = guard[~np.isin(geo.sample_link[guard], finger_slots)]
        link_poses = self.gripper.table.link_poses(q0)
        M = link_poses[geo.links[geo.sample_link[palm]]]
        pts = np.einsum("nij,nj->ni", M[:, :3, :3], geo.samples[palm]) + M[:, :3, 3]
        self._palm_cache = (scene.collider, key, np.ascontiguousarray(pts))
        return self._palm_cache[2]

    def plan(self, obj: ObjectData | Scene) -> PlanResult:
        """Run the guided sampling and rank the grasps."""
        cfg = self.config
        cfg.validate()
        scene = obj if isinstance(obj, Scene) else self.prepare(obj)
        g = self.gripper
        t0 = time.perf_counter()
        rng = np.random.default_rng(cfg.seed)
        n_rot = cfg.samples * cfg.orientation_candidates
        rotations = (random_rotations(rng, n_rot) if self.constraints is None
                     else self.constraints.start_rotations(rng, n_rot))
        rotations = rotations.reshape(cfg.samples, cfg.orientation_candidates, 3, 3)
        sampler = RegretSampler(scene.centres, gamma=cfg.gamma)
        q0 = np.array(g.initial, dtype=np.float64)
        centre0 = g.contact_center(q0)
        records: list[Grasp] = []
        ticker = Ticker("planning: sample", cfg.samples)
        rng_s = np.random.default_rng([cfg.seed, 1])  # the paper's draws stay as they were
        rng_c = np.random.default_rng([cfg.seed, 3])  # the constraints' own starts
        matching = cfg.matched_starts > 0 and self.constraints is None
        searching = cfg.axis_starts > 0 or cfg.local_starts > 0 or matching
        patch = patch_axis(g, q0) if searching else None
        closing = g.closing_axis(q0) if patch is not None else None
        radius = 0.5 * g.width_range()[1] + 0.005
        axes = ([local_axes(scene.prepared.points, c, radius) for c in scene.centres]
                if patch is not None else [])
        best: dict[int, Grasp] = {}
        rng_m = np.random.default_rng([cfg.seed, 5])  # the matched starts' own draws
        matched: dict[int, list[tuple[Array, Array, Array]]] = {}
        angles = (finger_normal_angles(g, q0, closing, patch)
                  if matching and closing is not None and patch is not None else None)
        for i in range(cfg.samples):
            ticker.tick(i, f"{sum(r.collision_free for r in records)} collision-free")
            k = sampler.choose()
            u, v = rng_s.random(2)
            own = (self.constraints.start(scene, k, rng_c) if self.constraints is not None
                   else self._seed(scene, k, rng_c))
            q_start = q0
            if own is not None:
                start, q_start = own
            elif closing is not None and patch is not None and k in best and u < cfg.local_starts:
                b = best[k]
                c_obj = b.gripper2object[:3, :3] @ g.contact_center(b.joints) \
                    + b.gripper2object[:3, 3]
                start = perturbed_start(b.gripper2object, closing, patch, c_obj, rng_s)
            elif (angles is not None and closing is not None and patch is not None
                  and rng_m.random() < cfg.matched_starts):
                if k not in matched:  # the best four within 0.7 of the best score
                    cands = matched_starts(scene.prepared.points, scene.prepared.normals,
                                           scene.centres[k], radius, *angles)
                    top = cands[0][0] if cands else 0.0
                    matched[k] = [(a, matched_rotation(a, c, closing, patch), m)
                                  for score, a, c, m in cands[:4] if score >= 0.7 * top]
                start = self._matched_start(scene, matched[k], centre0, q0, rng_m,
                                            scene.centres[k], rotations[i])
            elif (closing is not None and patch is not None and v < cfg.axis_starts
                  and self.constraints is None):  # a cell's approach cone draws its own
                rots = aligned_rotations(axes[k], closing, patch, rng_s)
                start = self._pick_start(scene, scene.centres[k], rots, centre0, q0)
            else:
                start = self._pick_start(scene, scene.centres[k], rotations[i], centre0, q0)
            grasp = self.run_sample(scene, start, q_start, cluster=k, sample=i,
                                    keep_start=own is not None)
            if (grasp.collision_free and np.all(grasp.coverage > 0)
                    and (k not in best or _better(grasp, best[k], cfg.preferred_coverage))):
                if cfg.refit and self.constraints is None:
                    grasp = self._refit(scene, grasp)
                best[k] = grasp
            sampler.update(k, min(grasp.contact_score, cfg.score_truncation),
                           not grasp.collision_free)
            records.append(grasp)
        ranked = rank_grasps(records, min_coverage=cfg.min_coverage,
                             merge_distance=cfg.merge_distance,
                             merge_angle_deg=cfg.merge_angle_deg,
                             max_hold_force=cfg.max_hold_force, rank_by=cfg.rank_by,
                             preferred_coverage=cfg.preferred_coverage)
        plan_s = time.perf_counter() - t0
        log.info("planned %d samples in %.3f s: %d collision-free, %d executable after merging",
                 cfg.samples, plan_s, sum(r.collision_free for r in records), len(ranked))
        return PlanResult(ranked, records, {"preprocess_s": scene.preprocess_s, "plan_s": plan_s},
                          cfg, scene)


def _evaluation_key(g: Grasp, cfg: PlanConfig) -> tuple[bool, bool, bool, float]:
    """Order of two evaluations of one sample, least first: executable, then
    collision-free, then covering ``preferred_coverage`` with every finger, then lower
    contact score."""
    return (not g.executable(cfg.min_coverage, max_hold_force=cfg.max_hold_force),
            not g.collision_free,
            not bool(np.all(g.coverage >= cfg.preferred_coverage)), g.contact_score)


def _better(a: Grasp, b: Grasp, preferred_coverage: float) -> bool:
    """``a`` ranks before ``b`` by (preferred-coverage tier, contact score)."""
    ta = not bool(np.all(a.coverage >= preferred_coverage))
    tb = not bool(np.all(b.coverage >= preferred_coverage))
    return (ta, a.contact_score) < (tb, b.contact_score)


def object_mass(obj: ObjectData, *, density: float, mass: float | None = None
                ) -> tuple[float, Array]:
    """``(mass kg, centre of mass (3,))``: of the solid mesh, or for a cloud of its convex
    hull (a partial view underestimates it; pass ``mass`` when it is known)."""
    if obj.mesh is not None:
        m, com, _ = mass_properties(obj.mesh, density, mass, where=obj.path)
        return m, com
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(obj.points, dtype=np.float64)
    if mass is not None:
        return float(mass), pts.mean(axis=0)
    try:
        volume = float(ConvexHull(pts).volume)
    except (QhullError, ValueError):
        volume = 0.0
    if not volume > 0:
        log.warning("%s: the cloud's convex hull has no volume (flat or too few points); "
                    "assuming a mass of 1 g (pass --mass)", obj.path or "the object")
        return 1e-3, pts.mean(axis=0)
    return density * volume, pts.mean(axis=0)


def dense_surface_samples(mesh: object, spacing: float, *, seed: int = 0) -> Array:
    """About one point per ``spacing**2`` of a mesh surface, for the sampled tests."""
    import trimesh

    assert isinstance(mesh, trimesh.Trimesh)
    n = int(min(2_000_000, max(1000, mesh.area / spacing**2)))
    pts, _ = trimesh.sample.sample_surface(mesh, n, seed=seed)
    return np.ascontiguousarray(pts, dtype=np.float64)


def rank_grasps(records: list[Grasp], *, min_coverage: float, merge_distance: float,
                merge_angle_deg: float, max_hold_force: float = float("inf"),
                rank_by: str = "fit", preferred_coverage: float = 0.0) -> list[Grasp]:
    """Executable grasps: those whose every finger covers ``preferred_coverage`` first,
    then the others; within each, least contact score first (``rank_by="fit"``; ties by
    holding force) or least predicted holding force first (``"hold"``). Each is
    dropped if a better one lies within ``merge_distance`` and ``merge_angle_deg``."""
    def key(r: Grasp) -> tuple[bool, float, float]:
        tier = not bool(np.all(r.coverage >= preferred_coverage))
        return ((tier, r.hold_force, r.contact_score) if rank_by == "hold"
                else (tier, r.contact_score, r.hold_force))

    good = sorted((r for r in records if r.executable(min_coverage,
                                                      max_hold_force=max_hold_force)), key=key)
    kept: list[Grasp] = []
    cos_lim = np.cos(np.radians(merge_angle_deg))
    for r in good:
        dup = False
        for k in kept:
            if np.linalg.norm(r.gripper2object[:3, 3] - k.gripper2object[:3, 3]) < merge_distance:
                Rrel = k.gripper2object[:3, :3].T @ r.gripper2object[:3, :3]
                if (np.trace(Rrel) - 1.0) / 2.0 > cos_lim:
                    dup = True
                    break
        if not dup:
            kept.append(r)
    return kept


def plan_grasps(gripper: Gripper, obj: ObjectData, config: PlanConfig | None = None,
                **overrides: object) -> PlanResult:
    """Convenience: ``Planner(gripper, replace(config, **overrides)).plan(obj)``."""
    cfg = config or PlanConfig()
    if overrides:
        cfg = replace(cfg, **overrides)  # type: ignore[arg-type]
    return Planner(gripper, cfg).plan(obj)
