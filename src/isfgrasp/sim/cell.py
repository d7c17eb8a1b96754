"""The robot cell in MuJoCo: parts resting on a table, a grasp executed as a robot would.

The simulated world is the *table frame*: the table is the plane ``z = 0``, its normal
``+z`` points up, gravity is ``-z``. :func:`table_frame` gives the transform from a
cloud's world frame with a support plane ``(a, b, c, d)`` (unit normal up,
``n . x + d = 0`` on the table) to it.

Execution of one grasp (:meth:`CellSim.execute`), all settings in :class:`CellSimConfig`
and :class:`~isfgrasp.sim.config.SimConfig`:

1. **Pre-grasp.** The hand is put at the pre-grasp pose with the open joints. A hand that
   penetrates a part or the table deeper than ``penetration_tol`` there is a
   *collision at the pre-grasp*.
2. **Approach.** The hand moves straight from the pre-grasp to the grasp pose
   (minimum-jerk, ``approach_speed`` on average), its servos holding the open joints,
   then dwells ``dwell_time``. Touching the table deeper than ``penetration_tol``, or
   pushing a part more than ``max_rest_mm`` / ``max_rest_deg`` (1 mm, 2 degrees) from
   where it rested, is a *collision on approach*; a part that moves that much without
   the hand touching it was not at rest (*moved before contact*).
3. **Close** under the force limit of :mod:`isfgrasp.sim.trial` (servos ``overshoot``
   past the planned joints, force ``F`` per finger). No finger touching a part after
   closing: *closed on nothing*.
4. **Lift** ``lift_height`` along ``+z`` (away from the table, against gravity), hold
   ``hold_time``. A part counts as lifted when its centre of mass rose by more than half
   the lift height and it touches the hand. One part lifted: success; none: *slipped*
   (or *closed on nothing*); more: *lifted N parts*.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..frames import invert_pose, is_rotation, make_pose
from ..hold import mass_properties
from ._deps import require_mujoco
from .config import SimConfig
from .decomposition import DEFAULT_THRESHOLDS, ConvexDecomposition, decompose
from .mjcf import (
    HandModel,
    add_free_body,
    add_hand,
    add_mesh_geoms,
    add_table,
    body_id,
    compile_xml,
    hand_decompositions,
    hand_indices,
    joint_id,
    model_root,
)
from .trial import configure_servos, min_jerk, pose_qpos, qpos_pose, setup_grasp

if TYPE_CHECKING:
    from ..gripper import Gripper

__all__ = ["CellModel", "CellSim", "CellSimConfig", "ExecGrasp", "ExecResult",
           "build_cell_model", "table_frame", "pose_change", "check_plane", "check_pose"]

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

PARK_HEIGHT = 1.0
"""Height (m) above the table where the hand waits between grasps."""


@dataclass(frozen=True)
class CellSimConfig:
    """How a grasp is executed in the cell (lengths in metres, times in seconds).

    Attributes
    ----------
    approach_speed : float, m/s
        Mean speed from the pre-grasp to the grasp (0.1).
    dwell_time : float
        Wait at the grasp pose before closing (0.05).
    rest_time : float
        How long a part placed where it lies must stay put before the hand moves (0.3).
    max_rest_mm, max_rest_deg : float
        A part that moves more than this before the fingers close has not been grasped
        where it lay (1 mm, 2 degrees): the execution goes on and the result's ``notes``
        say so.
    max_push_mm, max_push_deg : float
        A part moved more than this on the approach (pushed by the hand, or by itself)
        stops the execution: ``approach_collision`` or ``moved_before_contact`` (5 mm,
        10 degrees).
    settle_time_max : float
        Longest settling of dropped parts (3.0).
    still_speed : float, m/s
        Parts are settled once every part's speed (and its angular speed times 1 cm)
        stays below this for 0.2 s (0.0005).
    """

    approach_speed: float = 0.1
    dwell_time: float = 0.05
    rest_time: float = 0.3
    max_rest_mm: float = 1.0
    max_rest_deg: float = 2.0
    max_push_mm: float = 5.0
    max_push_deg: float = 10.0
    settle_time_max: float = 3.0
    still_speed: float = 0.0005

    def validate(self) -> CellSimConfig:
        """Check every value is finite and positive; return ``self``."""
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise InputError(f"CellSimConfig.{f.name} must be a positive number, got {v!r}",
                                 fix="use the default or a positive value")
        return self


def check_plane(plane: ArrayLike, *, path: str | None = None,
                field_name: str = "scene.table") -> Array:
    """A support plane ``(a, b, c, d)`` with a unit normal, checked.

    Raises
    ------
    InputError
        If it is not 4 finite numbers or its normal is not of unit length (within 1e-3).
    """
    try:
        p = np.asarray(plane, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"the support plane must be 4 numbers a b c d, got {plane!r}.",
                         path=path, field=field_name, fix="write [a, b, c, d]") from None
    if p.shape != (4,) or not np.all(np.isfinite(p)):
        raise InputError(f"the support plane must be 4 finite numbers a b c d, got {plane!r}.",
                         path=path, field=field_name, fix="write [a, b, c, d]")
    n = float(np.linalg.norm(p[:3]))
    if abs(n - 1.0) > 1e-3:
        raise InputError(f"the support plane's normal (a, b, c) must have unit length, got "
                         f"length {n:.6g}.", path=path, field=field_name,
                         fix="divide a, b, c and d by the normal's length")
    return p / n


def check_pose(value: Any, *, path: str | None = None, field_name: str = "pose") -> Array:
    """A (4, 4) finite rigid pose from nested lists, checked.

    Raises
    ------
    InputError
        If it is not 4 rows of 4 finite numbers with a rotation block and last row
        ``0 0 0 1``.
    """
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        T = np.zeros(0)
    if T.shape != (4, 4):
        raise InputError(f"a pose must be 4 rows of 4 numbers, got shape {T.shape}.",
                         path=path, field=field_name,
                         fix="write the 4x4 object-to-cloud matrix as a list of 4 rows")
    if not np.all(np.isfinite(T)):
        raise InputError("the pose has non-finite entries (NaN or infinity).", path=path,
                         field=field_name, fix="write finite numbers")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9) or not is_rotation(T[:3, :3],
                                                                                    1e-4):
        raise InputError("the pose is not rigid: its upper-left 3x3 block must be a rotation "
                         "(orthonormal, determinant +1) and its last row 0 0 0 1.", path=path,
                         field=field_name, fix="write a rigid 4x4 transform, metres")
    return T


def table_frame(plane: ArrayLike) -> Array:
    """``world2table`` (4, 4): the plane ``(a, b, c, d)`` becomes ``z = 0`` with its normal
    ``+z``. The table frame's origin is the world origin's foot on the plane; its ``x``
    axis the world ``x`` (or ``y``) projected onto the plane."""
    p = check_plane(plane)
    n = p[:3]
    ref = np.eye(3)[int(np.argmin(np.abs(n)))]
    x = ref - (ref @ n) * n
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(n, x), n])  # rows: table axes in world
    origin = -p[3] * n
    return make_pose(R, -R @ origin)


def pose_change(A: ArrayLike, B: ArrayLike) -> tuple[float, float]:
    """``(mm, deg)``: translation and rotation angle between two poses."""
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    mm = float(np.linalg.norm(A[:3, 3] - B[:3, 3])) * 1e3
    cos = (np.trace(A[:3, :3].T @ B[:3, :3]) - 1.0) / 2.0
    return mm, math.degrees(math.acos(min(1.0, max(-1.0, cos))))


@dataclass(frozen=True, eq=False)
class CellModel(HandModel):
    """A compiled MuJoCo model of the gripper, ``N`` parts and the table ``z = 0``.

    Attributes
    ----------
    part_meshes : tuple of trimesh.Trimesh
        Each part in metres, its own frame (the body frame).
    part_mass : (N,) float, kg
    part_com : (N, 3) float, part frame
    part_body, part_qpos, part_dof : (N,) int
    geom_part : (ngeom,) int
        The part a geom belongs to, ``-1`` for the hand and the table.
    table_geom : int
    geom_contype, geom_conaffinity : (ngeom,) int
        The compiled collision bits (a removed part's are zeroed in ``model``).
    """

    part_meshes: tuple[trimesh.Trimesh, ...]
    part_mass: Array
    part_com: Array
    part_body: IntArray
    part_qpos: IntArray
    part_dof: IntArray
    geom_part: IntArray
    table_geom: int
    geom_contype: IntArray
    geom_conaffinity: IntArray


def build_cell_model(gripper: Gripper, parts: Sequence[trimesh.Trimesh], *,
                     config: SimConfig | None = None,
                     regions: Sequence[ArrayLike | None] | None = None,
                     frees: Sequence[ArrayLike | None] | None = None,
                     seed: int = 0, cache: bool | str = True,
                     whole: tuple[float, ...] = (0.05,)) -> CellModel:
    """Decompose the hand and the parts and compile the cell's model.

    Parameters
    ----------
    gripper : Gripper
    parts : sequence of trimesh.Trimesh
        The parts, metres, each in its own frame; a convex part stays its hull.
    regions, frees : per part, optional
        Where the part's decomposition must keep its shape / leave space free (part
        frame), see :func:`~isfgrasp.sim.decomposition.decompose`.
    seed : int
        CoACD's seed.
    cache : bool or path
        Decomposition cache.
    whole : tuple of float
        CoACD thresholds tried for a part without a region (decomposed as a whole, not
        shelled; a convex part stays its hull): one coarse pass, as a clutter of many
        parts would otherwise take minutes each; the fill is in ``decompositions``.

    Raises
    ------
    InputError
        If there are no parts or a part has no triangles.
    MissingExtraError
        If mujoco or coacd is missing.
    """
    cfg = (config or SimConfig()).validate()
    if not parts:
        raise InputError("the cell needs at least one part.", fix="pass one or more meshes")
    decs: dict[str, ConvexDecomposition] = hand_decompositions(gripper, cfg, seed=seed,
                                                               cache=cache)
    root, sections, common = model_root(gripper, cfg)
    world, asset = sections["worldbody"], sections["asset"]
    hand = add_hand(sections, gripper, cfg, decs)
    add_table(world, common, 0.0)
    meshes, masses, coms = [], [], []
    for i, mesh in enumerate(parts):
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise InputError(f"part {i} is not a mesh with triangles.",
                             fix="pass a closed triangle mesh per part")
        mesh = mesh.copy()
        if mesh.is_watertight and mesh.volume < 0:
            mesh.invert()
        region = None if regions is None else regions[i]
        free = None if frees is None else frees[i]
        dec = decompose(mesh, region_points=region, free_points=free, seed=seed, cache=cache,
                        max_fill=cfg.max_fill,
                        thresholds=DEFAULT_THRESHOLDS if region is not None else whole)
        decs[f"part{i}"] = dec
        m, com, inertia = mass_properties(mesh, cfg.density, cfg.object_mass)
        body = add_free_body(world, f"isf_part{i}", m, com, inertia,
                             pos=[10.0 + i, 0.0, 1.0])
        add_mesh_geoms(asset, body, f"part{i}", dec, None, "object")
        meshes.append(mesh)
        masses.append(m)
        coms.append(com)
    model, xml = compile_xml(root)
    bodies = np.array([body_id(model, f"isf_part{i}") for i in range(len(parts))], np.int64)
    jids = [joint_id(model, f"isf_part{i}_free") for i in range(len(parts))]
    geom_body = np.asarray(model.geom_bodyid)
    geom_part = np.full(len(geom_body), -1, dtype=np.int64)
    for i, b in enumerate(bodies):
        geom_part[geom_body == b] = i
    mujoco = require_mujoco()
    return CellModel(
        **hand_indices(model, xml, gripper, hand, decs, cfg),
        part_meshes=tuple(meshes), part_mass=np.asarray(masses), part_com=np.asarray(coms),
        part_body=bodies,
        part_qpos=np.array([model.jnt_qposadr[j] for j in jids], np.int64),
        part_dof=np.array([model.jnt_dofadr[j] for j in jids], np.int64),
        geom_part=geom_part,
        table_geom=int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "isf_table")),
        geom_contype=np.asarray(model.geom_contype, dtype=np.int64).copy(),
        geom_conaffinity=np.asarray(model.geom_conaffinity, dtype=np.int64).copy(),
    )


@dataclass(frozen=True)
class ExecGrasp:
    """A grasp to execute, table frame.

    Attributes
    ----------
    gripper2table : (4, 4) float
    joints : (k,) float
        Planned (just touching) joints.
    pregrasp2table : (4, 4) float or None
        None: start at the grasp pose with the fingers opened by ``open_margin`` (the
        lift test's start), no approach.
    open_joints : (k,) float or None
        Joints at the pre-grasp and along the approach (None: ``open_margin`` opening).
    """

    gripper2table: Array
    joints: Array
    pregrasp2table: Array | None = None
    open_joints: Array | None = None


@dataclass(frozen=True)
class ExecResult:
    """The outcome of executing one grasp.

    Attributes
    ----------
    success : bool
        Exactly one part came up in the hand.
    reason : str or None
        Why not: ``"collision at the pre-grasp: ..."``, ``"collision on approach: ..."``,
        ``"closed on nothing"``, ``"slipped: ..."``, ``"lifted N parts"``, ...
    kind : str
        Short failure class: ``ok``, ``pregrasp_collision``, ``approach_collision``,
        ``moved_before_contact``, ``closed_on_nothing``, ``slipped``, ``lifted_several``,
        ``simulator``.
    picked : int or None
        Index of the part that came up.
    lifted : tuple of int
    touched : tuple of int
        Parts a finger touched after closing.
    moved_before_contact : (float, float)
        Largest ``(mm, deg)`` motion of a part between the start and the end of the
        approach.
    slip_mm, slip_deg : float
        The picked part's motion in the hand from the end of closing to the end (NaN
        when nothing was picked).
    object2gripper_end : (4, 4) float or None
        The picked (else the most touched) part's pose in the hand frame at the end.
    joints_end : (k,) float or None
    fingers_touching : tuple of bool
    sim_time_s, simulated_s : float
    """

    success: bool
    reason: str | None
    kind: str
    picked: int | None = None
    lifted: tuple[int, ...] = ()
    touched: tuple[int, ...] = ()
    moved_before_contact: tuple[float, float] = (0.0, 0.0)
    slip_mm: float = math.nan
    slip_deg: float = math.nan
    object2gripper_end: Array | None = None
    joints_end: Array | None = None
    fingers_touching: tuple[bool, ...] = ()
    sim_time_s: float = 0.0
    simulated_s: float = 0.0
    notes: tuple[str, ...] = field(default=())


class CellSim:
    """The cell's physics state: parts on the table, the hand parked above.

    Parameters
    ----------
    cm : CellModel
    config : SimConfig, optional
    cell : CellSimConfig, optional
    """

    def __init__(self, cm: CellModel, config: SimConfig | None = None,
                 cell: CellSimConfig | None = None) -> None:
        self.mj = require_mujoco()
        self.cm = cm
        self.cfg = (config or cm.config).validate()
        cm.check_config(self.cfg)
        self.cell = (cell or CellSimConfig()).validate()
        self.data = self.mj.MjData(cm.model)
        self.mj.mj_resetData(cm.model, self.data)
        self.active = np.ones(len(cm.part_body), dtype=bool)
        self.restore_model()
        self.park()

    # ------------------------------------------------------------------ state
    def park(self) -> None:
        """Hand far above the table, joints at the gripper's initial values, at rest."""
        cm, d = self.cm, self.data
        far = make_pose(translation=[0.0, 0.0, PARK_HEIGHT])
        d.qpos[cm.base_qpos:cm.base_qpos + 7] = pose_qpos(far)
        d.qvel[cm.base_dof:cm.base_dof + 6] = 0.0
        self._set_target(far)
        q = cm.joint_values(cm.gripper.initial)
        d.qpos[cm.joint_qpos] = q
        d.qvel[cm.joint_dof] = 0.0
        d.ctrl[cm.actuator] = q
        self.mj.mj_forward(cm.model, d)

    def _set_target(self, T: Array) -> None:
        q = pose_qpos(T)
        self.data.mocap_pos[self.cm.mocap] = q[:3]
        self.data.mocap_quat[self.cm.mocap] = q[3:]

    def part_pose(self, i: int) -> Array:
        """Pose (4, 4) of part ``i`` in the table frame."""
        a = int(self.cm.part_qpos[i])
        return qpos_pose(np.asarray(self.data.qpos[a:a + 7]))

    def part_poses(self) -> list[Array]:
        return [self.part_pose(i) for i in range(len(self.cm.part_body))]

    def set_part_pose(self, i: int, T: ArrayLike) -> None:
        a, v = int(self.cm.part_qpos[i]), int(self.cm.part_dof[i])
        self.data.qpos[a:a + 7] = pose_qpos(np.asarray(T, dtype=np.float64))
        self.data.qvel[v:v + 6] = 0.0
        self.mj.mj_forward(self.cm.model, self.data)

    def remove_part(self, i: int) -> None:
        """Take part ``i`` out of the cell: no contacts, no gravity, parked far away."""
        cm = self.cm
        self.active[i] = False
        geoms = cm.geom_part == i
        cm.model.geom_contype[geoms] = 0
        cm.model.geom_conaffinity[geoms] = 0
        cm.model.body_gravcomp[cm.part_body[i]] = 1.0
        self.set_part_pose(i, make_pose(translation=[10.0 + i, 0.0, 1.0]))

    def restore_model(self) -> None:
        """Undo :meth:`remove_part`'s changes to the shared model (contacts, gravity); a
        new :class:`CellSim` does it too."""
        cm = self.cm
        cm.model.geom_contype[:] = cm.geom_contype
        cm.model.geom_conaffinity[:] = cm.geom_conaffinity
        cm.model.body_gravcomp[cm.part_body] = 0.0

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.mj.mj_step(self.cm.model, self.data)

    def settle(self, max_time: float | None = None) -> float:
        """Step with the hand parked until every active part is still; returns the
        simulated time it took (``settle_time_max`` if they never came to rest)."""
        cm, d = self.cm, self.data
        self.park()
        limit = self.cell.settle_time_max if max_time is None else max_time
        dt = cm.model.opt.timestep
        need = max(1, int(round(0.2 / dt)))
        still, t0 = 0, d.time
        while d.time - t0 < limit:
            self.step()
            v = 0.0
            for i in np.flatnonzero(self.active):
                a = int(cm.part_dof[i])
                v = max(v, float(np.linalg.norm(d.qvel[a:a + 3])),
                        0.01 * float(np.linalg.norm(d.qvel[a + 3:a + 6])))
            still = still + 1 if v < self.cell.still_speed else 0
            if still >= need:
                break
        return float(d.time - t0)

    def rest_check(self) -> tuple[int, float, float]:
        """Let the parts lie ``rest_time`` with the hand parked; returns the part that
        moved most and its ``(mm, deg)``."""
        cm = self.cm
        self.park()
        before = self.part_poses()
        self.step(max(1, int(round(self.cell.rest_time / cm.model.opt.timestep))))
        return self._most_moved(before)

    def _most_moved(self, before: list[Array]) -> tuple[int, float, float]:
        worst, mm, deg = -1, 0.0, 0.0
        for i in np.flatnonzero(self.active):
            a, b = pose_change(before[i], self.part_pose(int(i)))
            if max(a / self.cell.max_rest_mm, b / self.cell.max_rest_deg) > max(
                    mm / self.cell.max_rest_mm, deg / self.cell.max_rest_deg):
                worst, mm, deg = int(i), a, b
        return worst, mm, deg

    def contacts(self) -> tuple[dict[int, set[int]], float, float]:
        """Per active part, the hand bodies touching it; deepest hand-part and hand-table
        penetration (metres, positive)."""
        d, cm = self.data, self.cm
        touching: dict[int, set[int]] = {}
        deepest = table_deepest = 0.0
        body = cm.model.geom_bodyid
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            h1, h2 = cm.hand_geom_mask[g1], cm.hand_geom_mask[g2]
            if not (h1 or h2):
                continue
            other = g2 if h1 else g1
            hand_body = int(body[g1] if h1 else body[g2])
            p = int(cm.geom_part[other])
            if p >= 0:
                touching.setdefault(p, set()).add(hand_body)
                deepest = min(deepest, float(c.dist))
            elif other == cm.table_geom:
                table_deepest = min(table_deepest, float(c.dist))
        return touching, -deepest, -table_deepest

    # ---------------------------------------------------------------- execute
    def execute(self, grasp: ExecGrasp, force: float | None = None) -> ExecResult:
        """Pre-grasp, approach, close, lift (module docstring); the state is left as the
        lift ended (call :meth:`park` / :meth:`remove_part` after)."""
        wall = time.perf_counter()
        cm, d, cfg, cell = self.cm, self.data, self.cfg, self.cell
        mj, m = self.mj, cm.model
        F = cfg.grip_force if force is None else float(force)
        setup = setup_grasp(cm, grasp.gripper2table, grasp.joints, config=cfg)
        q_open = setup.q_open if grasp.open_joints is None else np.asarray(
            grasp.open_joints, dtype=np.float64)
        setup = replace(setup, q_open=q_open)
        configure_servos(cm, setup, F, cfg)
        start = setup.gripper2world if grasp.pregrasp2table is None else np.asarray(
            grasp.pregrasp2table, dtype=np.float64)
        t_sim0 = d.time
        rest = self.part_poses()

        def out(kind: str, reason: str | None, **kw: Any) -> ExecResult:
            return ExecResult(kind == "ok", reason, kind, sim_time_s=time.perf_counter() - wall,
                              simulated_s=float(d.time - t_sim0),
                              joints_end=cm.actuated_values(d.qpos[cm.joint_qpos]), **kw)

        d.qpos[cm.base_qpos:cm.base_qpos + 7] = pose_qpos(start)
        d.qvel[cm.base_dof:cm.base_dof + 6] = 0.0
        d.qpos[cm.joint_qpos] = cm.joint_values(q_open)
        d.qvel[cm.joint_dof] = 0.0
        d.ctrl[cm.actuator] = cm.joint_values(q_open)
        self._set_target(start)
        mj.mj_forward(m, d)
        touch, pen, table_pen = self.contacts()
        where = "at the grasp pose (opened)" if grasp.pregrasp2table is None else \
            "at the pre-grasp"
        if table_pen > cfg.penetration_tol:
            return out("pregrasp_collision", f"collision {where}: the hand is "
                       f"{table_pen * 1e3:.1f} mm into the table")
        if pen > cfg.penetration_tol:
            return out("pregrasp_collision", f"collision {where}: the hand is "
                       f"{pen * 1e3:.1f} mm into part {min(touch)}")

        # approach
        dt = m.opt.timestep
        check = max(1, int(round(0.005 / dt)))
        moved: tuple[float, float] = (0.0, 0.0)
        moved_part = -1
        pushed: set[int] = set()  # parts the hand touched on the way
        if grasp.pregrasp2table is not None:
            goal = setup.gripper2world
            dist = float(np.linalg.norm(goal[:3, 3] - start[:3, 3]))
            n = max(1, int(math.ceil(dist / cell.approach_speed / dt)))
            n_dwell = max(1, int(round(cell.dwell_time / dt)))
            for k in range(1, n + n_dwell + 1):
                s = min_jerk(min(1.0, k / n))
                T = goal.copy()
                T[:3, 3] = (1.0 - s) * start[:3, 3] + s * goal[:3, 3]
                self._set_target(T)
                self.step()
                if k % check and k != n + n_dwell:
                    continue
                touch, _, table_pen = self.contacts()
                pushed |= set(touch)
                if table_pen > cfg.penetration_tol:
                    return out("approach_collision", "collision on approach: the hand hit the "
                               f"table ({table_pen * 1e3:.1f} mm deep, "
                               f"{(1.0 - s) * dist * 1e3:.0f} mm before the grasp pose)")
                i, mm, deg = self._most_moved(rest)
                if mm > moved[0] or deg > moved[1]:
                    moved = (max(mm, moved[0]), max(deg, moved[1]))
                    moved_part = i
                if mm > cell.max_push_mm or deg > cell.max_push_deg:
                    at = f"{(1.0 - s) * dist * 1e3:.0f} mm before the grasp pose"
                    if i in pushed:
                        return out("approach_collision", f"collision on approach: the hand "
                                   f"pushed part {i} by {mm:.1f} mm / {deg:.1f} deg before the "
                                   f"fingers closed ({at})", moved_before_contact=moved)
                    return out("moved_before_contact", f"moved before contact: part {i} moved "
                               f"{mm:.1f} mm / {deg:.1f} deg on the table before the hand "
                               f"touched it ({at}): it was not at rest",
                               moved_before_contact=moved)
        notes: tuple[str, ...] = ()
        if moved[0] > cell.max_rest_mm or moved[1] > cell.max_rest_deg:
            how = "pushed by the hand" if moved_part in pushed else "by itself"
            notes = (f"part {moved_part} moved {moved[0]:.1f} mm / {moved[1]:.1f} deg on the "
                     f"approach ({how}); the grasp went on",)

        # close
        d.ctrl[cm.actuator] = setup.target
        t_close = d.time
        qdot_still = 0.02 * cfg.closing_speed / setup.travel
        still = 0
        while d.time - t_close < cfg.close_time_max - 0.5 * dt:
            self.step()
            moving = np.abs(d.qvel[cm.joint_dof]) > qdot_still
            still = 0 if moving.any() else still + 1
            if d.time - t_close >= cfg.close_time_min and still >= 10:
                break
        full = (mj.mjtWarning.mjWARN_CNSTRFULL, mj.mjtWarning.mjWARN_CONTACTFULL)
        if any(d.warning[w].number for w in full):
            return out("simulator", "simulator limit: MuJoCo ran out of memory for contacts "
                       "while the fingers closed", moved_before_contact=moved, notes=notes)
        touch, _, _ = self.contacts()
        fingers = set(cm.finger_bodies)
        touched = tuple(sorted(p for p, b in touch.items() if b & fingers))
        fingers_touching = tuple(any(fb in b for b in touch.values())
                                 for fb in cm.finger_bodies)
        if not touched:
            return out("closed_on_nothing", "closed on nothing: no finger touches a part "
                       "after closing", moved_before_contact=moved,
                       fingers_touching=fingers_touching, notes=notes)
        Tc = self._hand_pose()
        in_hand0 = {p: invert_pose(Tc) @ self.part_pose(p) for p in touched}

        # lift along +z, hold
        T0 = setup.gripper2world
        n = max(1, int(round(cfg.lift_time / dt)))
        for k in range(1, n + int(round(cfg.hold_time / dt)) + 1):
            T = T0.copy()
            T[2, 3] += cfg.lift_height * min_jerk(min(1.0, k / n))
            self._set_target(T)
            self.step()
        unstable = (mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS,
                    mj.mjtWarning.mjWARN_BADQVEL)
        if any(d.warning[w].number for w in unstable + full):
            return out("simulator", "simulator limit: the simulation became unstable or ran "
                       "out of contact memory during the lift", moved_before_contact=moved,
                       touched=touched, fingers_touching=fingers_touching, notes=notes)
        touch, _, _ = self.contacts()
        lifted = tuple(int(i) for i in np.flatnonzero(self.active)
                       if int(i) in touch and self.part_pose(int(i))[2, 3]
                       - rest[int(i)][2, 3] > 0.5 * cfg.lift_height)
        Th = self._hand_pose()
        focus = lifted[0] if lifted else touched[0]
        o2g = invert_pose(Th) @ self.part_pose(focus)
        common: dict[str, Any] = dict(lifted=lifted, touched=touched, moved_before_contact=moved,
                                      fingers_touching=fingers_touching, object2gripper_end=o2g,
                                      notes=notes)
        if len(lifted) > 1:
            return out("lifted_several", f"lifted {len(lifted)} parts at once "
                       f"({', '.join(map(str, lifted))})", **common)
        if not lifted:
            return out("slipped", "slipped: the part touched after closing did not come up "
                       "with the hand", **common)
        mm, deg = pose_change(in_hand0.get(focus, o2g), o2g)
        return out("ok", None, picked=focus, slip_mm=mm, slip_deg=deg, **common)

    def _hand_pose(self) -> Array:
        a = self.cm.base_qpos
        return qpos_pose(np.asarray(self.data.qpos[a:a + 7]))
