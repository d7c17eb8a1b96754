"""The robot cell: parts lying on a table, seen by depth cameras, picked from above.

:func:`plan_cell` plans on the unsegmented cloud of one or more views (or on a mesh lying
on a table, :func:`plan_on_table`). Data flow::

    views (isfgrasp.views) -> preprocess_views: fused and thinned points
      -> table plane on them (given, or RANSAC: tabletop.fit_plane); its points are not the
         part, and only the rest is cleaned, smoothed, and given normals facing its camera
      -> segments above the table (tabletop.segment), their hidden sides completed by
         reflection (CellConfig.completion: completion.ridge_completion, mirror_completion
         or both; with no table and one view: completion.axis_mirror_completion, see
         PlanConfig.hidden_side), mass and centre of mass per segment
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

from .cell_config import CellConfig
from .cell_constraints import CellConstraints, Placement, open_joints, rank_cell
from .completion import axis_mirror_completion, mirror_completion, ridge_completion
from .errors import InputError, NoPartSeen, ObjectFormatError
from .objects import ObjectData, PreparedObject, prepare_object, voxel_downsample
from .planner import Grasp, PlanConfig, Planner, PlanResult, object_mass
from .tabletop import fit_plane, height, plane_from_coefficients, segment, segment_mass
from .visibility import SeenSpace, ViewDepth

if TYPE_CHECKING:
    from .gripper import Gripper
    from .views import View

__all__ = ["CellConfig", "Placement", "CellPlan", "CellConstraints", "Observation", "observe",
           "plan_cell",
           "plan_on_table", "open_joints", "cell_document"]

log = logging.getLogger(__name__)
Array = NDArray[np.float64]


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

    @property
    def executable(self) -> list[Grasp]:
        """The ranked grasps that pass the hold check: all of them, unless none did and
        ``CellConfig.unheld="fallback"`` returned the others."""
        limit = self.config.plan.max_hold_force
        return [g for g in self.result.grasps if g.hold_force <= limit]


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
    doc["object"]["frame"] = ("world: the clouds' common frame" if plan.viewpoints else
                              "object file coordinates after scale (the table's frame)")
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
        "rank_friction": cfg.rank_friction,
        "rank_push": cfg.rank_push,
        "rank_pad_end": cfg.rank_pad_end,
        "rank_shift_m": cfg.rank_shift,
        "completion": _completion_name(cfg, plan.table, len(plan.viewpoints)),
        "normal_fit": cfg.normal_fit,
        "unheld": cfg.unheld,
        "segments": [{"points": s["points"], "completed_points": s["completed_points"],
                      "mass_kg": float(s["mass_kg"]),
                      "centre_of_mass": [float(x) for x in s["com"]],
                      "centroid": [float(x) for x in s["centroid"]]} for s in plan.segments],
    }
    return doc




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
    prep = preprocess_views(list(views), spacing=pc.spacing, crop=cfg.crop, select=above_table,
                            normal_fit=cfg.normal_fit)  # type: ignore[arg-type]
    c_views = time.process_time() - c_views
    pts, nrm = prep.points, prep.normals
    table = found[0]
    _approach(cfg, table)  # an approach from under the table fails before the parts' work
    if table is not None:
        _check_views_on_table(table, views, cfg.table_band)
    keep = np.ones(len(pts), dtype=np.bool_)
    if table is not None:
        keep = height(table, pts) > cfg.table_band
    if keep.sum() < cfg.min_segment_points:
        found_it = isinstance(cfg.table, str) and cfg.table == "auto"
        raise NoPartSeen(f"only {int(keep.sum())} points lie above the "
                         f"{'table found in the cloud' if found_it else 'table'}: the cloud "
                         "shows no part.", path=_paths(views), field="points",
                         fix="check the crop and the camera pose, or give --table A B C D"
                         + ("; a cloud of a part with no table under it (a scan) takes "
                            "--table none" if found_it else ""))
    obj_pts, obj_nrm, obj_view = pts[keep], nrm[keep], prep.view_index[keep]
    segs = segment(obj_pts, distance=cfg.segment_distance,
                   min_points=cfg.min_segment_points)
    if segs.count == 0:
        raise NoPartSeen("no part found above the table (every group of points is smaller "
                         f"than {cfg.min_segment_points}).", path=_paths(views), field="points",
                         fix="check the crop, or lower min_segment_points")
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
            if cfg.blind_views == "skip":  # its depth still shows free space
                log.warning("view %d (%s) sees no part above the table; planning on the "
                            "others' points", i, _path(views[i]) or "no file")
                continue
            raise NoPartSeen("this view sees no part above the table.",
                             path=_path(views[i]), field="points",
                             fix="check its camera pose, or leave the view out.")
    seen = SeenSpace([ViewDepth(v.points, e) for v, e in zip(views, eyes, strict=True)])
    lab = segs.labels
    good = lab >= 0
    obj_pts, obj_nrm, lab = obj_pts[good], obj_nrm[good], lab[good]
    comp_p, comp_n, comp_l = [obj_pts], [obj_nrm], [lab]
    observed = [np.ones(len(obj_pts), dtype=np.bool_)]
    seg_info: list[dict[str, Any]] = []
    method = _completion_name(cfg, table, len(views))
    for s in range(segs.count):
        sp, sn = obj_pts[lab == s], obj_nrm[lab == s]
        cp, cn, contra = (np.zeros((0, 3)), np.zeros((0, 3)), 1.0)
        if method == "axis_mirror":  # no table, one view
            cp, cn, contra = axis_mirror_completion(sp, sn, seen, spacing=pc.spacing,
                                                    tolerance=cfg.unseen_tolerance,
                                                    seed=pc.seed)
        elif cfg.complete and table is not None:
            cp, cn, contra = _complete(sp, sn, table, seen, cfg)
        comp_p.append(cp)
        comp_n.append(cn)
        comp_l.append(np.full(len(cp), s, dtype=np.int64))
        observed.append(np.zeros(len(cp), dtype=np.bool_))
        m, com = _segment_mass(np.concatenate([sp, cp]), table, pc)
        seg_info.append({"points": int(len(sp)), "completed_points": int(len(cp)),
                         "mirror_contradiction": float(contra), "mass_kg": m,
                         "com": com, "centroid": sp.mean(axis=0)})
    if method == "axis_mirror":
        log.warning("one view and no table: each part's hidden side is assumed to mirror its "
                    "seen side about the plane through its axis (completed points: %s); "
                    "--completion none plans on the seen points only",
                    ", ".join(str(s["completed_points"]) for s in seg_info))
    if pc.object_mass is None:
        how = ("heights over the table" if table is not None else
               "convex hull of the seen and completed points")
        log.warning("part masses estimated from the seen points at %g kg/m^3 (%s: %s g); "
                    "pass --mass if it is known", pc.density, how,
                    ", ".join(f"{s['mass_kg'] * 1e3:.1f}" for s in seg_info))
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
    prepared = PreparedObject(data, obs.points, obs.normals, pc.spacing, obs.observed)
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
    ranked = rank_cell(result, cfg, lambda g: cons.recheck(scene, g))
    # CPU seconds of this process beside the wall times: on a loaded machine they say
    # what one core needs
    timing = {"preprocess_s": t_prep, "plan_s": result.timing["plan_s"],
              "views_cpu_s": obs.views_cpu_s, "observe_cpu_s": c_obs - c0,
              "preprocess_cpu_s": c_prep - c0,
              "plan_cpu_s": time.process_time() - c_prep}
    result = replace(result, grasps=ranked, timing=timing)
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
    ranked = rank_cell(result, cfg, lambda g: cons.recheck(scene, g))
    result = replace(result, grasps=ranked)
    # lowest_m: the part's lowest point over the table (0 for a part lying on it)
    info = [{"points": int(len(prepared.points)), "completed_points": 0,
             "mirror_contradiction": 0.0, "mass_kg": mass, "com": com,
             "centroid": prepared.points.mean(axis=0),
             "lowest_m": float(np.min(height(plane, obj.points)))}]
    return CellPlan(result, plane, info, [], approach, cfg, dict(result.timing))


def _completion_name(cfg: CellConfig, table: Array | None, views: int) -> str:
    """How the parts' hidden sides are completed: ``CellConfig.completion`` on a table,
    ``"axis_mirror"`` with no table and one view (``PlanConfig.hidden_side`` "mirror"),
    else ``"none"`` (and for a whole mesh, no views: nothing is hidden)."""
    if not cfg.complete or views == 0:
        return "none"
    if table is not None:
        return cfg.completion
    return "axis_mirror" if views == 1 and cfg.plan.hidden_side == "mirror" else "none"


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


def _check_views_on_table(table: Array, views: Sequence[View], band: float) -> None:
    """Warn about a view whose table lies off the plane: the median height of its points
    within 1 cm of the plane more than ``band / 2`` from it (with 0.5 mm depth noise a
    view's own table gives a few micrometres). Two views registered that far apart put
    each part's surface in twice, and a given plane that far off the cloud's table cuts
    the parts or leaves the table in them."""
    for i, v in enumerate(views):
        h = height(table, v.points)
        near = h[np.abs(h) < 0.01]
        if len(near) < 100:
            continue
        off = float(np.median(near))
        if abs(off) > band / 2:
            log.warning("view %d (%s): its table lies %.1f mm %s the support plane %s; "
                        "check its camera pose (the views' registration) or the plane",
                        i, _path(v) or "no file", abs(off) * 1e3,
                        "above" if off > 0 else "below",
                        np.round(table, 4).tolist())


def _approach(cfg: CellConfig, table: Array | None) -> Array | None:
    if cfg.approach is not None:
        a = np.asarray(cfg.approach, dtype=np.float64)
        a = a / np.linalg.norm(a)
        if table is not None:
            # the angle between the approach and straight down onto the table: past 90
            # degrees even at the cone's edge, every direction in the cone moves the hand
            # up from under the table
            down = float(np.degrees(np.arccos(np.clip(-a @ table[:3], -1.0, 1.0))))
            if down - cfg.approach_cone_deg >= 90.0:
                n, d = (" ".join(f"{x:g}" for x in np.round(v, 3) + 0.0)
                        for v in (table[:3], -table[:3]))
                raise InputError(
                    f"--approach {' '.join(f'{x:g}' for x in cfg.approach)} points away "
                    f"from the table (its normal, up, is {n}): within the "
                    f"{cfg.approach_cone_deg:g} degree cone the hand would come up from "
                    "under it.", field="--approach",
                    fix="give the direction the hand moves in towards the grasp, e.g. "
                        f"straight down: --approach {d}")
        return a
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
