"""Sequential picking in MuJoCo: the paper's clutter experiment, repeatable.

:func:`pick` drops the parts onto a table from seeded random poses and lets MuJoCo settle
them (:class:`~isfgrasp.sim.cell.CellSim`), then repeats until the table is clear (or no
camera sees a part on it) or ``2 N`` attempts were made:

1. render a depth image from each camera by ray casting the *true* meshes at their
   settled poses and the table (:mod:`isfgrasp.camera`: 640 x 480, 60 degree field of
   view, 0.4 m from the table centre at 45 degrees elevation; the second view from the
   opposite azimuth; 0.5 mm depth noise);
2. plan on the unsegmented cloud of the views with :func:`isfgrasp.cell.plan_cell`, the
   table given (``planner="cell"``), or on the true meshes one by one with
   :func:`isfgrasp.cell.plan_on_table` (``planner="mesh"``, what the geometry allows);
   attempt ``k`` (from 1) plans with the planner's seed plus ``k - 1``, so a retry after
   a miss draws other starts instead of repeating the same plan;
3. execute the top grasp (pre-grasp, straight approach, close under force, lift 10 cm;
   :meth:`CellSim.execute`), take a part that came up in the hand out of the cell,
   re-settle the rest. A grasp whose finger contacts all lie within
   ``PickConfig.retry_distance`` of a grasp that missed is not tried again while the plan
   ranks another (the report's ``rank`` says which was executed).

The world frame of views, plans and the report is the table frame (table ``z = 0``,
``+z`` up). A miss is reported with its kind: ``no_grasp`` (nothing planned),
``pregrasp_collision``, ``approach_collision`` (the hand hit the table, or pushed a part
more than 5 mm / 10 degrees before the fingers closed), ``moved_before_contact`` (a part
moved that much untouched: it was not at rest), ``closed_on_nothing``, ``slipped``,
``lifted_several``, ``simulator``. A smaller push (over 1 mm / 2 degrees) lets the grasp go
on and is noted in the attempt's ``notes``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from ..errors import InputError, NoPartSeen
from ..frames import make_pose, random_rotations
from .cell import CellSim, CellSimConfig, ExecGrasp, ExecResult, build_cell_model
from .config import SimConfig

if TYPE_CHECKING:
    from ..camera import Camera
    from ..cell import CellConfig
    from ..gripper import Gripper
    from ..planner import Grasp
    from ..views import View

__all__ = ["PickConfig", "PickAttempt", "PickReport", "pick", "cameras", "render_views",
           "load_parts", "pick_dict"]

Array = NDArray[np.float64]
PartSpec = tuple["str | os.PathLike[str] | trimesh.Trimesh", float]
Progress = Callable[["PickAttempt"], None]

TABLE_SIZE = 0.6
"""Side (m) of the table square the cameras see."""


@dataclass(frozen=True)
class PickConfig:
    """The cell's cameras, drop and attempt budget.

    Attributes
    ----------
    views : int
        Number of cameras (1 or 2).
    distance, elevation_deg, azimuth_deg : float
        Camera placement about the table centre (0.4 m, 45 degrees, 0); the second camera
        sits at ``azimuth_deg + 180``.
    width, height, fov_y_deg : camera image (640 x 480, 60 degrees).
    noise_std : float, m
        Depth noise (0.0005).
    drop_radius : float, m
        Parts are dropped above a disc of this radius about the table centre (0.03).
    drop_gap : float, m
        Vertical gap between the dropped parts' bounding spheres (0.005).
    max_attempts : int or None
        Default ``2 N``.
    retry_distance : float, m
        A grasp whose finger contacts all lie within this of a missed attempt's (each
        finger to the nearest of them, the table frame) repeats that miss: the next
        ranked grasp is executed instead while there is one (0.005; 0 repeats).
    """

    views: int = 1
    distance: float = 0.4
    elevation_deg: float = 45.0
    azimuth_deg: float = 0.0
    width: int = 640
    height: int = 480
    fov_y_deg: float = 60.0
    noise_std: float = 0.0005
    drop_radius: float = 0.03
    drop_gap: float = 0.005
    max_attempts: int | None = None
    retry_distance: float = 0.005

    def validate(self) -> PickConfig:
        if self.views not in (1, 2):
            raise InputError(f"views must be 1 or 2, got {self.views!r}.", field="--views",
                             fix="use 1 or 2 cameras")
        if self.max_attempts is not None and self.max_attempts < 1:
            raise InputError(f"max_attempts must be at least 1, got {self.max_attempts!r}.",
                             field="--max-attempts",
                             fix="give a positive number of attempts, or leave it out (twice "
                                 "the number of parts)")
        for name in ("distance", "fov_y_deg", "drop_radius"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"PickConfig.{name} must be positive, got {v!r}.",
                                 field=f"PickConfig.{name}", fix="give a number > 0")
        for name, flag in (("noise_std", "PickConfig.noise_std"),
                           ("retry_distance", "--retry-distance")):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be >= 0, got {v!r}.", field=flag,
                                 fix="give a distance in metres, >= 0 (0 tries a missed "
                                     "grasp again)" if name == "retry_distance" else
                                     "give the depth noise in metres, >= 0")
        return self


@dataclass(frozen=True, eq=False)
class PickAttempt:
    """One attempt: what was planned, what happened.

    Attributes
    ----------
    attempt : int
        1-based.
    on_table : tuple of int
        Parts on the table before the attempt.
    kind : str
        ``ok`` or the failure kind (module docstring).
    reason : str or None
    picked : int or None
        The part that came up in the hand.
    planning_s : float
        Wall-clock planning time (preprocessing and planning).
    grasp : dict or None
        The executed grasp: ``pose``, ``pregrasp_pose``, ``joints``, ``open_joints``,
        ``approach``, ``segment``, ``hold_force_n``, ``in_unseen``, ``hold_checked``,
        ``risk``, ``fragile_hold``, ``push_sideways`` and ``pad_end`` (see
        docs/grasp-output.md),
        ``rank`` (1: the plan's top grasp; more when those above it repeated a miss) and
        ``contacts`` (the finger contact centroids, table frame).
    result : ExecResult or None
    cloud : (n, 3) float
        The fused view points (table frame), for pictures; not in the JSON.
    part_poses : list of (4, 4)
        Every part's pose before the attempt (table frame); removed parts excluded.
    """

    attempt: int
    on_table: tuple[int, ...]
    kind: str
    reason: str | None
    picked: int | None
    planning_s: float
    grasp: dict[str, Any] | None
    result: ExecResult | None
    cloud: Array = field(repr=False)
    part_poses: dict[int, Array] = field(repr=False, default_factory=dict)


@dataclass(frozen=True, eq=False)
class PickReport:
    """The whole run.

    Attributes
    ----------
    parts : tuple of dict
        ``name``, ``scale``, ``mass_kg`` per part.
    attempts : tuple of PickAttempt
    cleared : int
        Parts that came up in the hand.
    gripper_name : str
    config : PickConfig
    planner : str
    seed : int
    settle_s : tuple of float
        Simulated settling time after the drop and after each attempt.
    total_s : float
    notes : tuple of str
    """

    parts: tuple[dict[str, Any], ...]
    attempts: tuple[PickAttempt, ...]
    cleared: int
    gripper_name: str
    config: PickConfig
    planner: str
    seed: int
    settle_s: tuple[float, ...]
    total_s: float
    notes: tuple[str, ...] = ()

    @property
    def n_parts(self) -> int:
        return len(self.parts)

    @property
    def attempts_per_part(self) -> float:
        return len(self.attempts) / max(self.cleared, 1)


def load_parts(parts: Sequence[PartSpec], gripper: Gripper | None = None
               ) -> tuple[list[trimesh.Trimesh], list[str]]:
    """Meshes in metres (their files' frames, so cached decompositions are found) and names
    from ``(mesh or path, scale)`` pairs; with ``gripper``, each part's size is checked
    against its jaw (:func:`isfgrasp.objects.check_scale`).

    Raises
    ------
    InputError
        A missing or unreadable file, a point cloud, a bad scale, a part whose size does
        not fit the jaw by a factor of ten (its units are likely wrong: dropped on the
        table it would be a speck or a boulder, and the run would say only that no part
        was seen or picked).
    """
    from ..objects import check_scale, load_object, object_from_mesh

    jaw = None if gripper is None else gripper.width_range()
    meshes, names = [], []
    for k, (spec, scale) in enumerate(parts):
        if isinstance(spec, trimesh.Trimesh):
            obj = object_from_mesh(spec, scale=scale)
            name = f"part{k}"
        else:
            obj = load_object(Path(spec), scale=scale)
            name = Path(spec).stem
        if obj.mesh is None:
            raise InputError("a part must be a mesh, this file is a point cloud.",
                             path=None if isinstance(spec, trimesh.Trimesh) else str(spec),
                             fix="pass the part's mesh (STL, OBJ, PLY with faces, ...)")
        hint = None if jaw is None else check_scale(obj, jaw_min=jaw[0], jaw_max=jaw[1],
                                                    warn=False)
        if hint is not None:  # the hint names the size, the jaw and the likely units
            raise InputError(f"part {k + 1} does not fit the jaw.",
                             path=None if isinstance(spec, trimesh.Trimesh) else str(spec),
                             field="--scale", fix=hint + ".")
        meshes.append(obj.mesh)
        names.append(name)
    if not meshes:
        raise InputError("pick needs at least one part.", field="PART",
                         fix="give one or more mesh files")
    return meshes, names


def cameras(config: PickConfig) -> list[Camera]:
    """The cell's cameras, looking at the table centre (table frame)."""
    from ..camera import orbit_camera

    return [orbit_camera((0.0, 0.0, 0.0), config.distance, config.elevation_deg,
                         config.azimuth_deg + 180.0 * k, width=config.width,
                         height=config.height, fov_y_deg=config.fov_y_deg)
            for k in range(config.views)]


def _table_mesh() -> trimesh.Trimesh:
    table = trimesh.creation.box([TABLE_SIZE, TABLE_SIZE, 0.01])
    table.apply_translation([0.0, 0.0, -0.005])
    return table


def render_views(meshes: Sequence[trimesh.Trimesh], config: PickConfig, *, seed: int = 0
                 ) -> list[View]:
    """One view per camera of the meshes (table frame) and the table, ray cast."""
    from ..camera import render_depth
    from ..views import view_from_depth

    scene = [*meshes, _table_mesh()]
    return [view_from_depth(render_depth(scene, cam, noise_std=config.noise_std,
                                         seed=seed * 7919 + k))
            for k, cam in enumerate(cameras(config))]


def _drop_poses(meshes: Sequence[trimesh.Trimesh], config: PickConfig,
                rng: np.random.Generator) -> list[Array]:
    """Random orientations, positions above the drop disc, stacked so no two overlap."""
    rotations = random_rotations(rng, len(meshes))
    poses, z = [], 0.0
    for mesh, R in zip(meshes, rotations, strict=True):
        c = np.asarray(mesh.bounds, dtype=np.float64).mean(axis=0)
        r = float(np.linalg.norm(np.asarray(mesh.vertices) - c, axis=1).max())
        z += r + config.drop_gap
        a, rho = rng.uniform(0.0, 2.0 * math.pi), config.drop_radius * math.sqrt(rng.random())
        p = np.array([rho * math.cos(a), rho * math.sin(a), z])
        poses.append(make_pose(R, p - R @ c))  # the bounding box's centre at p
        z += r
    return poses


def _posed(cm_meshes: Sequence[trimesh.Trimesh], poses: dict[int, Array]
           ) -> list[trimesh.Trimesh]:
    out = []
    for i, T in poses.items():
        m = cm_meshes[i].copy()
        m.apply_transform(T)
        out.append(m)
    return out


def contact_points(gripper: Gripper, grasp: Grasp) -> Array:
    """The grasp's finger contact centroids, ``(fingers, 3)`` in the grasp's frame."""
    from ..frames import transform_points

    return transform_points(np.asarray(grasp.gripper2object),
                            gripper.contact_centroids(np.asarray(grasp.joints)))


def repeats(contacts: Array, missed: Sequence[Array], distance: float) -> bool:
    """Whether ``contacts`` (fingers, 3) put every finger within ``distance`` of one of a
    missed grasp's contacts, for some grasp of ``missed`` (fingers matched to the nearest:
    a jaw turned half round about its approach is the same grasp)."""
    for m in missed:
        d = np.linalg.norm(contacts[:, None, :] - m[None, :, :], axis=2).min(axis=1)
        if bool(np.all(d <= distance)):
            return True
    return False


def _first_new(gripper: Gripper, grasps: Sequence[Grasp], missed: Sequence[Array],
               distance: float) -> tuple[Grasp | None, int]:
    """The first of ``grasps`` that does not repeat a miss (or the first when all do) and
    how many were passed over."""
    if not grasps:
        return None, 0
    if distance > 0:
        for k, g in enumerate(grasps):
            if not repeats(contact_points(gripper, g), missed, distance):
                return g, k
    return grasps[0], 0


def _plan(gripper: Gripper, sim: CellSim, config: PickConfig, cell_config: CellConfig,
          planner: str, seed: int, missed: Sequence[Array] = ()
          ) -> tuple[ExecGrasp | None, dict[str, Any] | None, Array, float, str | None]:
    """Plan one pick: ``(grasp, record, cloud, seconds, why none)``; a grasp that repeats
    one of the ``missed`` contacts is passed over (``config.retry_distance``)."""
    from ..cell import plan_cell, plan_on_table
    from ..errors import ObjectFormatError
    from ..objects import object_from_mesh

    on = [int(i) for i in np.flatnonzero(sim.active)]
    poses = {i: sim.part_pose(i) for i in on}
    meshes = _posed(sim.cm.part_meshes, poses)
    t0 = time.perf_counter()
    cloud = np.zeros((0, 3))
    best, passed = None, 0
    try:
        if planner == "cell":
            views = render_views(meshes, config, seed=seed)
            cloud = np.concatenate([v.points for v in views])
            plan = plan_cell(gripper, views, cell_config)
            best, passed = _first_new(gripper, plan.grasps, missed, config.retry_distance)
        else:
            cloud = np.concatenate([np.asarray(m.vertices) for m in meshes])
            for m in sorted(meshes, key=lambda m: -float(m.bounds[1, 2])):
                plan = plan_on_table(gripper, object_from_mesh(m), (0.0, 0.0, 1.0, 0.0),
                                     cell_config)
                if plan.grasps:
                    best, passed = _first_new(gripper, plan.grasps, missed,
                                              config.retry_distance)
                    break
    except NoPartSeen:
        raise  # the table looks clear: the run ends (pick)
    except ObjectFormatError as exc:
        return None, None, cloud, time.perf_counter() - t0, f"no grasp planned: {exc}"
    seconds = time.perf_counter() - t0
    if best is None:
        return None, None, cloud, seconds, "no grasp planned"
    pl = best.placement
    record = {
        "pose": best.gripper2object.tolist(), "pregrasp_pose": pl.pregrasp.tolist(),
        "joints": [float(x) for x in best.joints],
        "open_joints": [float(x) for x in pl.open_joints],
        "approach": [float(x) for x in pl.approach], "segment": int(pl.segment),
        "hold_force_n": float(best.hold_force) if math.isfinite(best.hold_force) else None,
        "in_unseen": bool(pl.in_unseen),
        "hold_checked": bool(best.hold_force <= cell_config.plan.max_hold_force),
        "risk": int(pl.risk), "fragile_hold": bool(pl.fragile), "push_sideways": bool(pl.sideways),
        "pad_end": bool(pl.pad_end),
        "rank": passed + 1, "contacts": contact_points(gripper, best).tolist(),
    }
    return (ExecGrasp(best.gripper2object, np.asarray(best.joints, dtype=np.float64),
                      pl.pregrasp, pl.open_joints), record, cloud, seconds, None)


def pick(parts: Sequence[PartSpec], gripper: Gripper | str | os.PathLike[str], *,
         views: int = 1, seed: int = 0, planner: str = "cell",
         config: PickConfig | None = None, cell_config: CellConfig | None = None,
         sim_config: SimConfig | None = None, cell_sim: CellSimConfig | None = None,
         cache: bool | str = True, progress: Progress | None = None) -> PickReport:
    """Drop ``parts`` on the table and pick them one after another (module docstring).

    Parameters
    ----------
    parts : sequence of (mesh path or Trimesh, scale)
    gripper : Gripper, ``*.gripper.toml`` path or built-in name
    views : 1 or 2
        Cameras (overrides ``config.views``).
    seed : int
        Seed of the drop, the depth noise and the planner (attempt ``k`` plans with the
        planner's seed plus ``k - 1``).
    planner : {"cell", "mesh"}
        Plan on the views (the robot's situation) or on the true meshes.
    config, cell_config, sim_config, cell_sim : optional settings
        ``cell_config`` defaults to :class:`isfgrasp.cell.CellConfig` with the table
        given (``z = 0``), the planner seeded with ``seed`` and ``blind_views="skip"``
        (a camera that no longer sees a part is left out of that attempt's plan). When
        no camera sees a part on the table the run ends, with a note.
    cache : bool or path
        Decomposition cache.
    progress : callable, optional
        Called with each :class:`PickAttempt`.

    Raises
    ------
    InputError
        Bad parts, gripper or settings.
    MissingExtraError
        If mujoco, coacd or embreex is missing.
    """
    from ..cell import CellConfig
    from ..planner import PlanConfig
    from .simulate import resolve_gripper

    t_start = time.perf_counter()
    if planner not in ("cell", "mesh"):
        raise InputError(f"planner must be 'cell' or 'mesh', got {planner!r}.")
    cfg = dataclasses.replace(config or PickConfig(), views=views).validate()
    g, _ = resolve_gripper(gripper)
    meshes, names = load_parts(parts, g)
    scfg = (sim_config or SimConfig()).validate()
    ccfg = cell_config or CellConfig(plan=PlanConfig(seed=seed), table=(0.0, 0.0, 1.0, 0.0),
                                     blind_views="skip")
    cm = build_cell_model(g, meshes, config=scfg, seed=0, cache=cache)
    sim = CellSim(cm, scfg, cell_sim)
    notes = [f"convex parts of {names[int(k[4:])]} stick out by {d.fill_m * 1e3:.2f} mm "
             "(coarse whole-part decomposition)"
             for k, d in cm.decompositions.items() if k.startswith("part") and not d.passed]
    try:
        rng = np.random.default_rng(seed)
        for i, T in enumerate(_drop_poses(meshes, cfg, rng)):
            sim.set_part_pose(i, T)
        settle = [sim.settle()]
        limit = cfg.max_attempts or 2 * len(meshes)
        attempts: list[PickAttempt] = []
        missed: list[Array] = []  # the contacts of every grasp that missed
        for k in range(1, limit + 1):
            on = tuple(int(i) for i in np.flatnonzero(sim.active))
            if not on:
                break
            poses = {i: sim.part_pose(i) for i in on}
            off = [i for i in on if abs(poses[i][0, 3]) > TABLE_SIZE / 2
                   or abs(poses[i][1, 3]) > TABLE_SIZE / 2]
            if off:
                notes.append(f"attempt {k}: part(s) {off} left the table")
            # each attempt plans anew: fresh depth noise and, after the first, other
            # planner samples (the same seed on the same scene would repeat a miss)
            ccfg_k = dataclasses.replace(ccfg, plan=dataclasses.replace(
                ccfg.plan, seed=ccfg.plan.seed + k - 1))
            try:
                grasp, record, cloud, plan_s, why = _plan(g, sim, cfg, ccfg_k, planner,
                                                          seed + k, missed)
            except NoPartSeen as exc:  # what a cell's cameras would show as a clear table
                notes.append(f"attempt {k}: the cameras see no part on the table ({exc}); "
                             f"stopped with part(s) {list(on)} still in the cell")
                break
            if grasp is None:
                attempt = PickAttempt(k, on, "no_grasp", why, None, plan_s, None, None,
                                      _thin(cloud), poses)
            else:
                result = sim.execute(grasp)
                if result.picked is not None:
                    sim.remove_part(result.picked)
                elif record is not None:
                    missed.append(np.asarray(record["contacts"], dtype=np.float64))
                attempt = PickAttempt(k, on, result.kind, result.reason, result.picked, plan_s,
                                      record, result, _thin(cloud), poses)
                settle.append(sim.settle())
            attempts.append(attempt)
            if progress is not None:
                progress(attempt)
    finally:
        sim.restore_model()
    parts_info = tuple({"name": n, "scale": float(s), "mass_kg": float(m)}
                       for n, (_, s), m in zip(names, parts, cm.part_mass, strict=True))
    cleared = sum(a.picked is not None for a in attempts)
    return PickReport(parts_info, tuple(attempts), cleared, g.name, cfg, planner, seed,
                      tuple(settle), time.perf_counter() - t_start, tuple(notes))


ABOVE_TABLE = 0.003
"""Points higher than this over the table (m, six times the camera's depth noise) count as
parts' in the pick picture and in the cloud kept for it."""


def _thin(points: Array, n: int = 20000, parts: int = 15000,
          above: float = ABOVE_TABLE) -> Array:
    """At most ``n`` of the points for the picture, seeded: up to ``parts`` of those more
    than ``above`` over the table (z = 0) first, the table's in what is left (the table
    is most of a view; thinned evenly it left the parts a few hundred points)."""
    if len(points) <= n:
        return points
    rng = np.random.default_rng(0)
    up = np.flatnonzero(points[:, 2] > above)
    down = np.flatnonzero(points[:, 2] <= above)
    if len(up) > parts:
        up = rng.choice(up, parts, replace=False)
    if len(down) > n - len(up):
        down = rng.choice(down, n - len(up), replace=False)
    return points[np.sort(np.concatenate([up, down]))]


def pick_dict(report: PickReport) -> dict[str, Any]:
    """The report as the ``isfgrasp.pickreport/1`` JSON document."""

    def num(x: float | None) -> float | None:
        return None if x is None or not math.isfinite(x) else float(x)

    attempts = []
    for a in report.attempts:
        r = a.result
        attempts.append({
            "attempt": a.attempt, "on_table": list(a.on_table), "success": a.kind == "ok",
            "kind": a.kind, "reason": a.reason, "picked": a.picked,
            "planning_s": a.planning_s, "grasp": a.grasp,
            "lifted": None if r is None else list(r.lifted),
            "touched": None if r is None else list(r.touched),
            "moved_before_contact_mm": None if r is None else num(r.moved_before_contact[0]),
            "moved_before_contact_deg": None if r is None else num(r.moved_before_contact[1]),
            "slip_mm": None if r is None else num(r.slip_mm),
            "slip_deg": None if r is None else num(r.slip_deg),
            "notes": [] if r is None else list(r.notes),
            "sim_time_s": None if r is None else r.sim_time_s,
            "part_poses": {str(i): T.tolist() for i, T in a.part_poses.items()},
        })
    n = report.n_parts
    plan_times = [a.planning_s for a in report.attempts]
    return {
        "format": "isfgrasp.pickreport/1",
        "gripper": report.gripper_name, "planner": report.planner, "seed": report.seed,
        "config": dataclasses.asdict(report.config), "parts": list(report.parts),
        "summary": {"parts": n, "cleared": report.cleared, "attempts": len(report.attempts),
                    "cleared_fraction": report.cleared / n if n else 0.0,
                    "attempts_per_cleared_part": (len(report.attempts) / report.cleared
                                                  if report.cleared else None),
                    "median_planning_s": float(np.median(plan_times)) if plan_times else None},
        "timing": {"total_s": report.total_s, "settle_simulated_s": list(report.settle_s)},
        "notes": list(report.notes), "attempts": attempts,
    }
