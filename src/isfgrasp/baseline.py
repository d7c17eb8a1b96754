"""Antipodal baseline: grasps from pairs of opposing surface points, blind to finger shape.

It exists to measure what surface fitting adds. It uses the same gripper, the same
sampling budget (``samples`` placed and checked grasps, as the planner's ``samples`` ISF
runs), the same :class:`~isfgrasp.planner.Scene` (surface samples, collider) and the same
settle, collision, coverage and ranking steps as :class:`~isfgrasp.planner.Planner`;
only the way a pose is proposed differs.

Pairs
-----
A contact ``p1`` is drawn uniformly from the prepared surface samples (outward normal
``n1``) and the line through it along ``u = -n1`` is followed through the object:

- meshes: every crossing of that line with ``scene.data.mesh`` (trimesh ray
  intersection); the normal ``n2`` at ``p2`` is the hit face's normal, signed like the
  nearest prepared sample's (outward);
- point clouds: the prepared samples within ``line_tolerance`` of the line, ``n2`` the
  normal of the one chosen.

A closing jaw touches the outermost surfaces on the line, so ``p1`` is rejected when
the line meets the surface again outside it (beyond ``p1`` along ``+n1``), and ``p2`` is
the farthest crossing along ``u``. The pair is kept when ``d = |p2 - p1|`` lies in
``[w_min, w_max - width_margin]`` (the jaw's range, :func:`jaw_range`) and the segment lies
in both friction cones (half-angle ``atan(friction)``): ``u . (-n1) >= cos`` and
``u . n2 >= cos``. Along ``-n1`` the first condition holds by construction; it is checked
anyway.

Placement
---------
Joints are set so the jaw width (:meth:`Gripper.width`) is ``d``; the gripper is turned so
its closing axis (finger 0 to finger 1, :meth:`Gripper.closing_axis`) points from ``p1``
to ``p2`` with a uniformly random roll about that axis, and shifted so its contact centre
(:meth:`Gripper.contact_center`) is the midpoint of the pair. Then it is settled, checked
for collision and its coverage and opposition measured exactly as in
:meth:`Planner.run_sample`.

``fit_error`` and ``contact_score`` are measured at the *settled* pose, as the planner
measures them. Each grasp's ``fit`` is a :class:`FitResult` of the placed pose with
``converged=True``, no iterations, an empty history and that error.

Every random draw comes from ``numpy.random.default_rng(config.seed)``: first the pair
search, then one roll per pair.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree

from .errors import InputError
from .fitting import FitResult
from .frames import exp_so3
from .planner import Grasp, PlanConfig, Planner, PlanResult, Scene, rank_grasps

if TYPE_CHECKING:
    import trimesh

    from .gripper import Gripper
    from .objects import ObjectData, PreparedObject

__all__ = ["AntipodalConfig", "AntipodalPair", "Placement", "antipodal_pairs", "jaw_range",
           "joints_for_width", "place_gripper", "plan_antipodal"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]

_OUTSIDE = 1e-5  # metres: a crossing this far beyond p1 (along +n1) means p1 is hidden


@dataclass(frozen=True)
class AntipodalConfig:
    """Settings of the antipodal baseline; the rest (surface spacing, clearance,
    collision tolerance, coverage, merging, outlier distance of the fit error) come from
    the :class:`PlanConfig` given to :func:`plan_antipodal`, so both planners share them.

    Attributes
    ----------
    samples : int
        Grasps placed and checked (the planner's ISF budget, paper: 60).
    friction : float
        Coulomb coefficient mu; the friction cone's half-angle is ``atan(mu)``.
    seed : int
        Seeds the pair search and the rolls.
    max_pair_tries : int
        Draws of ``p1`` allowed per sample: the search stops after
        ``samples * max_pair_tries`` draws even if fewer pairs were found.
    width_margin : float, metres
        Pairs wider than the jaw's maximum minus this are rejected.
    line_tolerance : float or None, metres
        Point clouds only: distance from the line within which samples count as on it;
        ``None`` means the prepared sample spacing.
    """

    samples: int = 60
    friction: float = 0.5
    seed: int = 0
    max_pair_tries: int = 50
    width_margin: float = 0.001
    line_tolerance: float | None = None

    def validate(self) -> None:
        """Raise :class:`InputError` for out-of-range settings."""
        tol = self.line_tolerance
        for name, ok in [
            ("samples", self.samples >= 1), ("max_pair_tries", self.max_pair_tries >= 1),
            ("friction", math.isfinite(self.friction) and self.friction > 0),
            ("width_margin", math.isfinite(self.width_margin) and self.width_margin >= 0),
            ("line_tolerance", tol is None or (math.isfinite(tol) and tol > 0)),
        ]:
            if not ok:
                raise InputError(f"{name} = {getattr(self, name)!r} is out of range.",
                                 field=f"AntipodalConfig.{name}",
                                 fix="see the AntipodalConfig docstring")


@dataclass(frozen=True, eq=False)
class AntipodalPair:
    """Two opposing contacts, object frame: ``p1``/``p2`` (3,) metres with outward unit
    normals ``n1``/``n2``; ``width`` = ``|p2 - p1|``; ``source`` the prepared sample
    index of ``p1``."""

    p1: Array
    n1: Array
    p2: Array
    n2: Array
    width: float
    source: int


@dataclass(frozen=True, eq=False)
class Placement:
    """A proposed gripper pose: ``gripper2object`` (4, 4) and ``joints`` (k,)."""

    gripper2object: Array
    joints: Array


def _require_two_fingers(gripper: Gripper) -> None:
    if len(gripper.fingers) != 2:
        raise InputError(f"antipodal baseline supports two-finger grippers; '{gripper.name}' "
                         f"has {len(gripper.fingers)} fingers.", path=gripper.path,
                         field="fingers", fix="use the ISF planner for this gripper.")


def jaw_range(gripper: Gripper) -> tuple[float, float]:
    """``(w_min, w_max)`` metres: the jaw widths at the two ends of the joint range."""
    lo, hi = gripper.joint_path_ends()
    a, b = gripper.width(lo), gripper.width(hi)
    return min(a, b), max(a, b)


def joints_for_width(gripper: Gripper, width: float, *, iterations: int = 50) -> Array:
    """``(k,)`` joints with :meth:`Gripper.width` equal to ``width`` (metres), by bisection
    along the segment from the lower to the upper joint limits (1-DoF jaws: over the
    joint's range); the jaw's width is assumed monotonic along it. A width outside the
    range gives the nearer end."""
    lo, hi = gripper.joint_path_ends()
    s0, s1 = 0.0, 1.0
    if gripper.width(lo) > gripper.width(hi):
        s0, s1 = 1.0, 0.0
    for _ in range(iterations):
        s = 0.5 * (s0 + s1)
        if gripper.width(lo + s * (hi - lo)) < width:
            s0 = s
        else:
            s1 = s
    return np.asarray(lo + 0.5 * (s0 + s1) * (hi - lo))


def _rotation_taking(a: Array, b: Array) -> Array:
    """The smallest rotation taking unit vector ``a`` to unit vector ``b``."""
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(a @ b)
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        return exp_so3(np.pi * perp / np.linalg.norm(perp))
    return exp_so3(axis / s * math.atan2(s, c))


def place_gripper(gripper: Gripper, p1: ArrayLike, p2: ArrayLike, roll: float) -> Placement:
    """Pose and joints putting the jaw on the pair ``p1``, ``p2`` (3,) metres.

    The joints give a jaw width of ``|p2 - p1|`` (:func:`joints_for_width`); the closing
    axis (finger 0 to finger 1) points from ``p1`` to ``p2``; the contact centre is at
    their midpoint; ``roll`` (radians) turns the gripper about the axis, right-handed.

    Raises
    ------
    InputError
        The gripper does not have two fingers, or the points are not finite and distinct.
    """
    _require_two_fingers(gripper)
    a1, a2 = np.asarray(p1, dtype=np.float64), np.asarray(p2, dtype=np.float64)
    if a1.shape != (3,) or a2.shape != (3,) or not np.all(np.isfinite([*a1, *a2, roll])):
        raise InputError(f"expected two finite (3,) points and a finite roll, got {p1!r}, "
                         f"{p2!r}, {roll!r}.", field="place_gripper",
                         fix="pass object-frame points in metres.")
    d = float(np.linalg.norm(a2 - a1))
    if d < 1e-9:
        raise InputError(f"the contacts coincide at {a1!r}.", field="place_gripper",
                         fix="pass two distinct points.")
    u = (a2 - a1) / d
    q = joints_for_width(gripper, d)
    R = exp_so3(u * float(roll)) @ _rotation_taking(gripper.closing_axis(q), u)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = 0.5 * (a1 + a2) - R @ gripper.contact_center(q)
    return Placement(T, q)


def antipodal_pairs(prepared: PreparedObject, rng: np.random.Generator, count: int, *,
                    jaw: tuple[float, float], friction: float = 0.5, max_draws: int,
                    line_tolerance: float | None = None) -> tuple[list[AntipodalPair], int]:
    """Up to ``count`` antipodal pairs (see the module docstring), in the order found.

    Parameters
    ----------
    prepared : PreparedObject
        Surface samples; ``prepared.data.mesh`` is ray-cast when present.
    rng : numpy.random.Generator
    count : int
    jaw : (float, float), metres
        Accepted pair widths ``[low, high]``.
    friction : float
        mu; cone half-angle ``atan(mu)``.
    max_draws : int
        Draws of ``p1`` before giving up.
    line_tolerance : float, metres, optional
        Clouds: on-line distance (default: ``prepared.spacing``).

    Returns
    -------
    pairs : list of AntipodalPair
    draws : int
        Draws of ``p1`` made.
    """
    pts, nrm = prepared.points, prepared.normals
    mesh = prepared.data.mesh
    cos_cone = 1.0 / math.sqrt(1.0 + friction**2)
    tol = prepared.spacing if line_tolerance is None else float(line_tolerance)
    tree = KDTree(np.ascontiguousarray(pts)) if mesh is not None else None
    pairs: list[AntipodalPair] = []
    draws = 0
    while len(pairs) < count and draws < max_draws:
        size = min(max_draws - draws, max(16, 2 * (count - len(pairs))))
        batch = rng.integers(len(pts), size=size)
        draws += len(batch)
        if mesh is not None and tree is not None:
            found = _mesh_candidates(mesh, tree, pts, nrm, batch)
        else:
            found = [_cloud_candidate(pts, nrm, i, tol) for i in batch]
        for i, hit in zip(batch, found, strict=True):
            if hit is None:
                continue
            p2, n2 = hit
            d = float(np.linalg.norm(p2 - pts[i]))
            if not jaw[0] <= d <= jaw[1]:
                continue
            u = (p2 - pts[i]) / d
            if -(u @ nrm[i]) >= cos_cone and u @ n2 >= cos_cone:
                pairs.append(AntipodalPair(pts[i].copy(), nrm[i].copy(), p2, n2, d, int(i)))
                if len(pairs) == count:
                    break
    return pairs, draws


def _mesh_candidates(mesh: trimesh.Trimesh, tree: KDTree, pts: Array, nrm: Array,
                     batch: NDArray[np.int64]) -> list[tuple[Array, Array] | None]:
    """Per drawn sample, the farthest crossing along ``-n1`` and its outward normal, or
    ``None`` when the line crosses the surface outside ``p1`` or nowhere beyond it."""
    reach = 2.0 * float(np.linalg.norm(mesh.extents)) + 1.0
    p, u = pts[batch], -nrm[batch]
    loc, ray, tri = mesh.ray.intersects_location(p - reach * u, u, multiple_hits=True)
    t = np.einsum("ij,ij->i", loc - p[ray], u[ray])
    order = np.argsort(ray, kind="stable")
    bounds = np.searchsorted(ray[order], np.arange(len(batch) + 1))
    far = np.full(len(batch), -1, dtype=np.int64)  # hit index of p2 per ray
    for r in range(len(batch)):
        mine = order[bounds[r]:bounds[r + 1]]
        if len(mine) and not np.any(t[mine] < -_OUTSIDE):
            k = mine[int(np.argmax(t[mine]))]
            if t[k] > _OUTSIDE:
                far[r] = k
    hits = far[far >= 0]
    n2 = np.asarray(mesh.face_normals, dtype=np.float64)[tri[hits]]
    if len(hits):  # sign each face normal like the nearest (outward) prepared sample's
        _, j = tree.query(np.ascontiguousarray(loc[hits], dtype=np.float64))
        n2 *= np.where(np.einsum("ij,ij->i", n2, nrm[j.astype(np.int64)]) < 0, -1.0, 1.0)[:, None]
    out: list[tuple[Array, Array] | None] = [None] * len(batch)
    for m, ray_index in enumerate(np.flatnonzero(far >= 0)):
        out[int(ray_index)] = (np.array(loc[hits[m]], dtype=np.float64), n2[m].copy())
    return out


def _cloud_candidate(pts: Array, nrm: Array, i: int, tol: float) -> tuple[Array, Array] | None:
    """The sample within ``tol`` of the line through sample ``i`` along ``-n_i`` that lies
    farthest along it, or ``None`` (see :func:`_mesh_candidates`)."""
    u = -nrm[i]
    rel = pts - pts[i]
    t = rel @ u
    near = np.einsum("ij,ij->i", rel, rel) - t * t <= tol * tol
    if np.any(t[near] < -tol):
        return None
    k = int(np.flatnonzero(near)[int(np.argmax(t[near]))])
    if t[k] <= tol:
        return None
    return pts[k].copy(), nrm[k].copy()


def _evaluate(scene: Scene, gripper: Gripper, cfg: PlanConfig, placed: Placement,
              sample: int) -> Grasp:
    """The planner's own evaluation of a placed gripper (settle, collision, coverage,
    opposition), with the fit error at the settled grasp (module docstring)."""
    fit = FitResult(placed.gripper2object, placed.joints, float("nan"), True, 0,
                    np.zeros((0, 4)))
    grasp = Planner(gripper, cfg).evaluate(scene, placed.gripper2object, placed.joints, fit=fit,
                                           cluster=-1, sample=sample)
    return replace(grasp, fit=replace(fit, error=grasp.fit_error))


def plan_antipodal(gripper: Gripper, obj: ObjectData | Scene,
                   config: AntipodalConfig | None = None, *,
                   plan_config: PlanConfig | None = None) -> PlanResult:
    """Plan grasps with the antipodal baseline (module docstring).

    Parameters
    ----------
    gripper : Gripper
        A two-finger gripper.
    obj : ObjectData or Scene
        The object, or a scene prepared for ``gripper`` (e.g. ``Planner.prepare``) to
        share with the ISF planner; it should have been prepared with ``plan_config``.
    config : AntipodalConfig, optional
    plan_config : PlanConfig, optional
        Preparation, settle, collision, coverage, merging and fit-error settings
        (its ``samples``, ``clusters``, ``gamma`` and ``seed`` only affect preparation).

    Returns
    -------
    PlanResult
        ``grasps`` ranked by :func:`rank_grasps`; ``samples`` every placed grasp
        (``cluster = -1``), fewer than ``config.samples`` if the pair search ran out of
        draws; ``config`` is ``plan_config``; ``timing`` also has ``pair_search_s``.

    Raises
    ------
    InputError
        Bad settings, a gripper without exactly two fingers, or a scene prepared for
        another gripper.
    """
    cfg = config or AntipodalConfig()
    pcfg = plan_config or PlanConfig()
    cfg.validate()
    pcfg.validate()
    _require_two_fingers(gripper)
    if isinstance(obj, Scene):
        scene = obj
        if scene.collider.gripper is not gripper:
            raise InputError(f"the scene was prepared for gripper "
                             f"'{scene.collider.gripper.name}', not '{gripper.name}'.",
                             field="obj", fix="prepare the scene with this gripper.")
    else:
        scene = Planner(gripper, pcfg).prepare(obj)
    t0 = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    w_min, w_max = jaw_range(gripper)
    pairs, draws = antipodal_pairs(scene.prepared, rng, cfg.samples,
                                   jaw=(w_min, w_max - cfg.width_margin),
                                   friction=cfg.friction,
                                   max_draws=cfg.samples * cfg.max_pair_tries,
                                   line_tolerance=cfg.line_tolerance)
    pair_s = time.perf_counter() - t0
    if len(pairs) < cfg.samples:
        log.warning("antipodal search found %d of %d pairs in %d draws", len(pairs),
                    cfg.samples, draws)
    rolls = rng.uniform(0.0, 2.0 * np.pi, len(pairs))
    records = [_evaluate(scene, gripper, pcfg, place_gripper(gripper, pr.p1, pr.p2, roll), i)
               for i, (pr, roll) in enumerate(zip(pairs, rolls, strict=True))]
    ranked = rank_grasps(records, min_coverage=pcfg.min_coverage,
                         merge_distance=pcfg.merge_distance,
                         merge_angle_deg=pcfg.merge_angle_deg,
                         max_hold_force=pcfg.max_hold_force,
                         rank_by=pcfg.rank_by, preferred_coverage=pcfg.preferred_coverage)
    plan_s = time.perf_counter() - t0
    log.info("antipodal: %d pairs from %d draws, %d collision-free, %d executable after "
             "merging, %.3f s", len(pairs), draws, sum(r.collision_free for r in records),
             len(ranked), plan_s)
    return PlanResult(ranked, records, {"preprocess_s": scene.preprocess_s, "plan_s": plan_s,
                                        "pair_search_s": pair_s}, pcfg, scene)
