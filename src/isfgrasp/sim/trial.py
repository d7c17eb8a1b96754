"""One lift-and-shake trial of one grasp at one grip force.

Protocol of one trial at grip force ``F`` (all times and distances in :class:`SimConfig`):

1. The object is at its pose (floating: the object frame is the world frame; table: the
   pose it settled into on the table). The hand is at the planned pose, each finger
   ``open_margin`` farther from the workpiece than planned. A start pose where the hand
   penetrates the object (or the table) deeper than ``penetration_tol`` is not simulated.
2. Close: every hand joint's position servo targets ``overshoot`` past its planned value,
   so the servo saturates at its force limit ``tau = F * G`` (``G``: the sum over fingers
   of the finger's travel towards the workpiece per unit of the joint value, at the
   planned joints, from MuJoCo's Jacobian), which puts ``F`` on each finger's patch
   centroid along the patch's mean normal. Joint damping caps the closing speed at
   ``closing_speed``; joint armature (the drive's reflected inertia) is sized so that
   ``tau`` accelerates a free finger at ``finger_acceleration`` -- without it a 15 g
   finger pushed by 10 N sinks half a millimetre into MuJoCo's soft contacts and rings.
   Floating: gravity is off while closing; table: on.
3. Gravity on, hold; lift ``lift_height`` along world ``+z`` (minimum-jerk); hold; shake:
   rotate ``+-shake_angle`` about world ``x``, then world ``y``, through the object's
   centre of mass; hold.
4. Slip: the object's pose relative to the hand base at the end versus after closing
   (centre of mass displacement, mm; rotation angle, degrees). The grasp holds if the
   object still touches the hand and both slips are within ``max_slip_mm`` /
   ``max_slip_deg``. The object's pose in the hand base frame and the hand's joints at
   the end (or where the trial stopped) are kept, for pictures.

MuJoCo is deterministic, and every trial starts from a reset state with all per-trial
model fields set, so the same input gives bit-identical results.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..frames import (
    is_rotation,
    make_pose,
    matrix_from_quaternion_xyzw,
    quaternion_xyzw_from_matrix,
)
from ._deps import require_mujoco
from .config import SimConfig
from .mjcf import HandModel, SimModel

if TYPE_CHECKING:
    from ..gripper import Gripper

__all__ = ["TrialResult", "GraspSetup", "setup_grasp", "run_trial", "settle_on_table",
           "closing_gains", "joint_gains", "configure_servos", "pose_qpos", "qpos_pose",
           "min_jerk"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TrialResult:
    """One trial at one grip force.

    Attributes
    ----------
    held : bool
    grip_force_n : float
    slip_mm, slip_deg : float
        Object pose change relative to the hand between the end of closing and the end
        (NaN when the trial stopped before closing ended).
    closing_motion_mm : float
        How far the object's centre of mass moved while the fingers closed.
    reason : str or None
        Why the grasp did not hold.
    fingers_touching : tuple of bool
        Per finger, whether it touched the object after closing.
    penetration_mm : float
        Deepest hand-object penetration at the start pose (0 if none).
    sim_time_s : float
        Wall-clock time of the trial.
    simulated_s : float
        Simulated time.
    object2gripper : (4, 4) float or None
        Pose of the object frame in the hand base frame at the end of the trial, or
        where it stopped (translation in metres); None when nothing was simulated (the
        start pose was rejected).
    joints : (k,) float or None
        The hand's actuated joint values at that moment (``gripper.joint_names`` order).
    """

    held: bool
    grip_force_n: float
    slip_mm: float
    slip_deg: float
    closing_motion_mm: float
    reason: str | None
    fingers_touching: tuple[bool, ...]
    penetration_mm: float
    sim_time_s: float
    simulated_s: float
    object2gripper: Array | None = None
    joints: Array | None = None


@dataclass(frozen=True, eq=False)
class GraspSetup:
    """Everything a trial needs that does not depend on the grip force.

    Attributes
    ----------
    gripper2world, object2world : (4, 4) float
        Start poses.
    q : (k,) float
        Planned joint values.
    q_open : (k,) float
        Start joint values (opened by ``open_margin`` per finger, within the limits).
    target : (n,) float
        Servo target of every hand joint (``overshoot`` past the planned value, may lie
        beyond a limit).
    gain : (n,) float
        ``G`` of every hand joint: metres of finger travel towards the workpiece, summed
        over fingers, per unit of the joint value; the servo's force limit is ``F * G``.
    travel : (n,) float
        Travel of one moving finger per unit of the joint value (``G`` over the number
        of fingers the joint moves).
    notes : tuple of str
    """

    gripper2world: Array
    object2world: Array
    q: Array
    q_open: Array
    target: Array
    gain: Array
    travel: Array
    notes: tuple[str, ...] = field(default=())


def pose_qpos(T: Array) -> Array:
    x, y, z, w = quaternion_xyzw_from_matrix(T)
    return np.array([T[0, 3], T[1, 3], T[2, 3], w, x, y, z])


def qpos_pose(qpos: Array) -> Array:
    w, x, y, z = qpos[3:7]
    return make_pose(matrix_from_quaternion_xyzw([x, y, z, w]), qpos[:3])


def closing_gains(gripper: Gripper, q: ArrayLike) -> tuple[Array, Array]:
    """Per actuated joint: ``(G, n)``, the summed finger travel towards the workpiece per
    unit joint value (signed: positive when increasing the joint closes) and the number of
    fingers it moves. A finger's travel is its patch centroid's motion along the patch's
    mean normal (base frame)."""
    qa = np.asarray(q, dtype=np.float64)
    t = gripper.table
    signed = np.zeros(t.n_actuated)
    total = np.zeros(t.n_actuated)
    count = np.zeros(t.n_actuated)
    for f, (_, n) in zip(gripper.fingers, _finger_centroids(gripper, qa), strict=True):
        J = t.point_jacobian(f.link_index, qa, f.centroid[None, :])[0]  # (3, k)
        g = n @ J
        signed += g
        total += np.abs(g)
        count += np.abs(g) > 1e-9
    return np.where(signed < 0, -total, total), np.maximum(count, 1)


def _finger_centroids(gripper: Gripper, q: Array) -> list[tuple[Array, Array]]:
    """Per finger: patch centroid and unit mean patch normal in the base frame."""
    out = []
    for f in gripper.fingers:
        T = gripper.link_pose(f.link_index, q)
        n = T[:3, :3] @ f.normals.mean(axis=0)
        out.append((T[:3, :3] @ f.centroid + T[:3, 3], n / max(float(np.linalg.norm(n)), 1e-12)))
    return out


def joint_gains(sm: HandModel, q: Array) -> tuple[Array, Array]:
    """Per MuJoCo hand joint: signed ``G`` and the number of fingers it moves, from
    MuJoCo's Jacobian at the patch centroids (hand base at the origin)."""
    mj = require_mujoco()
    m = sm.model
    d = mj.MjData(m)
    d.qpos[sm.base_qpos:sm.base_qpos + 7] = (0, 0, 0, 1, 0, 0, 0)
    d.qpos[sm.joint_qpos] = sm.joint_values(q)
    mj.mj_kinematics(m, d)
    mj.mj_comPos(m, d)
    signed = np.zeros(len(sm.joint_dof))
    total = np.zeros(len(sm.joint_dof))
    count = np.zeros(len(sm.joint_dof))
    jacp = np.zeros((3, m.nv))
    for body, (c, n) in zip(sm.finger_bodies, _finger_centroids(sm.gripper, q), strict=True):
        mj.mj_jac(m, d, jacp, None, c, body)
        g = n @ jacp[:, sm.joint_dof]
        signed += g
        total += np.abs(g)
        count += np.abs(g) > 1e-9
    return np.where(signed < 0, -total, total), np.maximum(count, 1)


def trial_start_joints(gripper: Gripper, q: ArrayLike, margin: float) -> tuple[Array, bool]:
    """The joints ``q`` with each actuated DOF opened by ``margin`` (metres) of finger
    travel, clamped to the limits, and whether a limit cut the opening short: where a
    trial starts the hand."""
    qa = np.asarray(q, dtype=np.float64)
    signed, count = closing_gains(gripper, qa)
    per_finger = np.where(np.abs(signed) > 1e-9, np.abs(signed) / count, 1.0)
    wanted = qa - np.sign(signed) * margin / per_finger
    q_open = np.clip(wanted, gripper.table.lower, gripper.table.upper)
    return q_open, bool(np.any(np.abs(q_open - wanted) > 1e-12))


def setup_grasp(sm: HandModel, gripper2object: ArrayLike, q: ArrayLike, *,
                config: SimConfig, object2world: ArrayLike | None = None) -> GraspSetup:
    """Start poses, start joints and servo targets of one grasp.

    Raises
    ------
    InputError
        If the pose is not a finite rigid transform or ``q`` has the wrong shape or lies
        outside the joint limits.
    """
    g = sm.gripper
    G = np.asarray(gripper2object, dtype=np.float64)
    if G.shape != (4, 4) or not np.all(np.isfinite(G)) or not is_rotation(G[:3, :3], 1e-5):
        raise InputError(f"gripper2object must be a finite (4, 4) rigid pose, got {G!r}.")
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (g.table.n_actuated,) or not np.all(np.isfinite(qa)):
        raise InputError(f"joints must be {g.table.n_actuated} finite values "
                         f"({', '.join(g.joint_names)}), got {qa!r}.")
    lo, hi = g.table.lower, g.table.upper
    notes: list[str] = []
    bad = (qa < lo - 1e-9) | (qa > hi + 1e-9)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"joint '{g.joint_names[k]}' = {float(qa[k])!r} is outside its limits "
                         f"[{lo[k]}, {hi[k]}].", fix="re-plan with this gripper.")
    q_open, limited = trial_start_joints(g, qa, config.open_margin)
    if limited:
        notes.append("a joint limit kept the fingers from opening the full open_margin")
    # servo of every MuJoCo joint: target past the plan, force limit F * G
    jsigned, jcount = joint_gains(sm, qa)
    moves = np.abs(jsigned) > 1e-9
    # a joint that moves no finger holds its value, as stiff as a 5 cm lever
    gain = np.where(moves, np.abs(jsigned), 0.05)
    travel = np.where(moves, np.abs(jsigned) / jcount, 0.05)
    target = sm.joint_values(qa) + np.sign(jsigned) * config.overshoot / travel
    O2W = np.eye(4) if object2world is None else np.asarray(object2world, dtype=np.float64)
    return GraspSetup(O2W @ G, O2W, qa, q_open, target, gain, travel, tuple(notes))


def min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _shake_angle(t: float, period: float, amplitude: float) -> float:
    """0 -> +A -> -A -> 0 in one period, minimum-jerk segments (zero speed at the turns)."""
    u = t / period
    if u <= 0.25:
        return amplitude * min_jerk(u / 0.25)
    if u <= 0.75:
        return amplitude * (1.0 - 2.0 * min_jerk((u - 0.25) / 0.5))
    return -amplitude * (1.0 - min_jerk((u - 0.75) / 0.25))


def _rot(axis: int, angle: float) -> Array:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i] = R[j, j] = c
    R[i, j], R[j, i] = -s, s
    return R


def configure_servos(sm: HandModel, setup: GraspSetup, force: float, cfg: SimConfig) -> None:
    """Set the hand's servos for grip force ``force`` (N): force limit ``F * G`` per joint,
    a gain that saturates beyond half the overshoot, damping for ``closing_speed`` and
    armature for ``finger_acceleration`` (see the module docstring)."""
    m = sm.model
    tau = force * setup.gain
    kp = 2.0 * tau / (cfg.overshoot / setup.travel)  # saturates beyond half the overshoot
    act = sm.actuator
    m.actuator_forcerange[act] = np.stack([-tau, tau], axis=1)
    m.actuator_gainprm[act, 0] = kp
    m.actuator_biasprm[act, 0] = 0.0
    m.actuator_biasprm[act, 1] = -kp
    m.actuator_biasprm[act, 2] = 0.0
    m.dof_damping[sm.joint_dof] = tau / (cfg.closing_speed / setup.travel)
    m.dof_armature[sm.joint_dof] = tau / (cfg.finger_acceleration / setup.travel)


class _Sim:
    """One reset MuJoCo data with the per-trial model fields set."""

    def __init__(self, sm: SimModel, setup: GraspSetup, force: float, cfg: SimConfig) -> None:
        self.mj = require_mujoco()
        self.sm, self.setup, self.cfg = sm, setup, cfg
        m = sm.model
        configure_servos(sm, setup, force, cfg)
        self.data = d = self.mj.MjData(m)
        self.mj.mj_resetData(m, d)
        d.qpos[sm.base_qpos:sm.base_qpos + 7] = pose_qpos(setup.gripper2world)
        d.qpos[sm.object_qpos:sm.object_qpos + 7] = pose_qpos(setup.object2world)
        d.qpos[sm.joint_qpos] = sm.joint_values(setup.q_open)
        d.ctrl[sm.actuator] = setup.target
        self.set_target(setup.gripper2world)

    def set_target(self, T: Array) -> None:
        q = pose_qpos(T)
        self.data.mocap_pos[self.sm.mocap] = q[:3]
        self.data.mocap_quat[self.sm.mocap] = q[3:]

    def gravity(self, on: bool) -> None:
        self.sm.model.opt.gravity[:] = (0.0, 0.0, -9.81 if on else 0.0)

    def object_in_hand(self) -> tuple[Array, Array]:
        """Object COM in the hand frame (3,) and object rotation in the hand frame."""
        d, sm = self.data, self.sm
        Rg = d.xmat[sm.base_body].reshape(3, 3)
        com = Rg.T @ (d.xipos[sm.object_body] - d.xpos[sm.base_body])
        return com, Rg.T @ d.xmat[sm.object_body].reshape(3, 3)

    def object2gripper(self) -> Array:
        """Pose (4, 4) of the object frame in the hand base frame, metres."""
        d, sm = self.data, self.sm
        Rg = d.xmat[sm.base_body].reshape(3, 3)
        return make_pose(Rg.T @ d.xmat[sm.object_body].reshape(3, 3),
                         Rg.T @ (d.xpos[sm.object_body] - d.xpos[sm.base_body]))

    def contacts(self) -> tuple[set[int], float, float]:
        """Hand bodies touching the object, deepest hand-object and hand-table penetration."""
        d, sm = self.data, self.sm
        touching: set[int] = set()
        deepest = table_deepest = 0.0
        body = sm.model.geom_bodyid
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            hand1, hand2 = sm.hand_geom_mask[g1], sm.hand_geom_mask[g2]
            obj1, obj2 = sm.object_geom_mask[g1], sm.object_geom_mask[g2]
            if (hand1 and obj2) or (hand2 and obj1):
                touching.add(int(body[g1] if hand1 else body[g2]))
                deepest = min(deepest, float(c.dist))
            elif (hand1 or hand2) and not (obj1 or obj2):
                table_deepest = min(table_deepest, float(c.dist))
        return touching, -deepest, -table_deepest

    def step(self) -> None:
        self.mj.mj_step(self.sm.model, self.data)


def run_trial(sm: SimModel, setup: GraspSetup, force: float, *, config: SimConfig,
              table: bool = False) -> TrialResult:
    """Simulate the protocol of the module docstring once, at grip force ``force`` (N)."""
    cfg = config
    sm.check_config(cfg)
    wall = time.perf_counter()
    sim = _Sim(sm, setup, force, cfg)
    mj, m, d = sim.mj, sm.model, sim.data
    sim.gravity(table)
    mj.mj_forward(m, d)
    nf = len(sm.finger_bodies)

    def result(held: bool, reason: str | None, slip: tuple[float, float] = (math.nan, math.nan),
               closing: float = math.nan, touching: tuple[bool, ...] = (False,) * nf,
               pen: float = 0.0) -> TrialResult:
        ran = d.time > 0.0
        return TrialResult(held, float(force), slip[0], slip[1], closing, reason, touching, pen,
                           time.perf_counter() - wall, float(d.time),
                           sim.object2gripper() if ran else None,
                           sm.actuated_values(d.qpos[sm.joint_qpos]) if ran else None)

    _, pen, table_pen = sim.contacts()
    if table_pen > cfg.penetration_tol:
        return result(False, f"unreachable: the hand would pass through the table (by "
                      f"{table_pen * 1e3:.1f} mm at the start pose)", pen=pen * 1e3)
    if pen > cfg.penetration_tol:
        return result(False, f"in collision: the hand penetrates the object by {pen * 1e3:.1f} "
                      "mm at the start pose (opened)", pen=pen * 1e3)

    # close
    com_start = d.xipos[sm.object_body].copy()
    dt = m.opt.timestep
    qdot_still = 0.02 * cfg.closing_speed / setup.travel
    still = 0
    while d.time < cfg.close_time_max - 0.5 * dt:
        sim.step()
        moving = np.abs(d.qvel[sm.joint_dof]) > qdot_still
        still = 0 if moving.any() else still + 1
        if d.time >= cfg.close_time_min and still >= 10:
            break
    closing = float(np.linalg.norm(d.xipos[sm.object_body] - com_start)) * 1e3
    full = (mj.mjtWarning.mjWARN_CNSTRFULL, mj.mjtWarning.mjWARN_CONTACTFULL)
    if any(d.warning[w].number for w in full):
        return result(False, "simulator limit: MuJoCo ran out of memory for contacts while "
                      "the fingers closed (not a verdict on the grasp)", closing=closing)
    touching_bodies, _, _ = sim.contacts()
    touching = tuple(b in touching_bodies for b in sm.finger_bodies)
    if not any(touching):
        return result(False, "no finger touches the object after closing", closing=closing)
    com0, R0 = sim.object_in_hand()

    # gravity, lift, hold, shake, hold: the target's path from the pose after closing
    sim.gravity(True)
    T0 = setup.gripper2world
    phases = [("gravity", cfg.gravity_time), ("lift", cfg.lift_time), ("hold", cfg.hold_time),
              ("shake_x", cfg.shake_period), ("shake_y", cfg.shake_period),
              ("hold", cfg.hold_time)]
    lifted = T0.copy()
    lifted[2, 3] += cfg.lift_height
    pivot = np.zeros(3)
    failed: str | None = None
    check_every = max(1, int(round(0.01 / dt)))
    unstable = (mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS,
                mj.mjtWarning.mjWARN_BADQVEL)

    def slip() -> tuple[float, float]:
        com, R = sim.object_in_hand()
        cos = (np.trace(R0.T @ R) - 1.0) / 2.0
        return (float(np.linalg.norm(com - com0)) * 1e3,
                math.degrees(math.acos(min(1.0, max(-1.0, cos)))))

    for name, duration in phases:
        n = int(round(duration / dt))
        if name.startswith("shake"):
            pivot = d.xipos[sm.object_body].copy()
        for i in range(1, n + 1):
            s = i / n
            if name == "lift":
                T = T0.copy()
                T[2, 3] += cfg.lift_height * min_jerk(s)
            elif name.startswith("shake"):
                R = _rot(0 if name == "shake_x" else 1, _shake_angle(s * duration, duration,
                                                                      cfg.shake_angle))
                T = make_pose(R, pivot - R @ pivot) @ lifted
            else:
                T = lifted if name == "hold" else T0
            sim.set_target(T)
            sim.step()
            if i % check_every == 0 or i == n:
                if any(d.warning[w].number for w in unstable):
                    return result(False, f"the simulation became unstable during "
                                  f"{name.replace('_', ' ')}", closing=closing,
                                  touching=touching)
                if any(d.warning[w].number for w in full):
                    return result(False, "simulator limit: MuJoCo ran out of memory for "
                                  f"contacts during {name.replace('_', ' ')} (not a verdict "
                                  "on the grasp)", closing=closing, touching=touching)
                mm, deg = slip()
                if mm > cfg.max_slip_mm:  # decided: stop early
                    failed = (f"slipped more than {cfg.max_slip_mm:g} mm in the hand during "
                              f"{name.replace('_', ' ')}")
                elif deg > cfg.max_slip_deg:
                    failed = (f"rotated more than {cfg.max_slip_deg:g} deg in the hand during "
                              f"{name.replace('_', ' ')}")
                if failed:
                    break
        if failed:
            break
    slips = slip()
    if failed:
        return result(False, failed, slips, closing, touching)
    touching_end, _, _ = sim.contacts()
    if not touching_end:
        return result(False, "the object no longer touches the hand", slips, closing, touching)
    return result(True, None, slips, closing, touching)


def settle_on_table(sm: SimModel, *, config: SimConfig) -> Array:
    """Object pose (4, 4) after dropping it onto the table from ``table_drop`` above."""
    mj = require_mujoco()
    m = sm.model
    if sm.table_z is None:
        raise InputError("settle_on_table needs a model built with table=True.")
    start = make_pose(translation=[0.0, 0.0, config.table_drop])
    far = make_pose(translation=[0.0, 0.0, 1.0 + float(sm.object_mesh.bounds[1, 2])])
    d = mj.MjData(m)
    mj.mj_resetData(m, d)
    m.opt.gravity[:] = (0.0, 0.0, -9.81)
    d.qpos[sm.base_qpos:sm.base_qpos + 7] = pose_qpos(far)
    d.mocap_pos[sm.mocap] = far[:3, 3]
    d.qpos[sm.object_qpos:sm.object_qpos + 7] = pose_qpos(start)
    d.qpos[sm.joint_qpos] = d.ctrl[sm.actuator] = sm.joint_values(sm.gripper.initial)
    for _ in range(int(round(config.table_settle_time / m.opt.timestep))):
        mj.mj_step(m, d)
    return qpos_pose(np.asarray(d.qpos[sm.object_qpos:sm.object_qpos + 7]))


