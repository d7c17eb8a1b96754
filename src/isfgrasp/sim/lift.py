"""The lift test of one grasp at the operating force, and its force margin.

The protocol of one trial is in :mod:`isfgrasp.sim.trial`. The force margin is the
smallest grip force ``F`` at which the grasp still holds, found by bisection on ``log F``
between ``margin_min_ratio * grip_force`` and ``grip_force`` (about ten trials; a failing
trial stops as soon as the object slips past the limits).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import trimesh
from numpy.typing import ArrayLike

from ..errors import InputError
from .config import SimConfig
from .mjcf import SimModel, build_model
from .trial import GraspSetup, run_trial, settle_on_table, setup_grasp

if TYPE_CHECKING:
    from ..gripper import Gripper
    from ..objects import ObjectData

__all__ = ["LiftResult", "force_margin", "run_lift_test", "lift_test"]


@dataclass(frozen=True)
class LiftResult:
    """The lift test of one grasp at the operating force, and its force margin.

    Attributes
    ----------
    success : bool
        The grasp held at the operating force ``grip_force_n``.
    force_margin_n : float or None
        Smallest grip force (N per finger) at which it still holds; None when it fails at
        the operating force (or the margin was not asked for).
    slip_mm, slip_deg, closing_motion_mm : float
        From the trial at the operating force, see :class:`TrialResult`.
    sim_time_s : float
        Wall-clock time of the trial at the operating force.
    grip_force_n : float
    reason : str or None
        Why it failed, None on success.
    notes : tuple of str
        Remarks that do not decide success (a finger that did not touch, ...).
    margin_trials : int
        Trials run by the bisection.
    margin_time_s : float
        Wall-clock time of the bisection.
    fingers_touching : tuple of bool
    penetration_mm : float
    object2gripper_end : tuple of 4 rows of 4 floats, or None
        From the trial at the operating force: the object frame's pose in the hand base
        frame (translation in metres) at the end of the lift test, or where it stopped;
        None when nothing was simulated.
    joints_end : tuple of float, or None
        The hand's actuated joint values at that moment (``gripper.joint_names`` order).
    """

    success: bool
    force_margin_n: float | None
    slip_mm: float
    slip_deg: float
    closing_motion_mm: float
    sim_time_s: float
    grip_force_n: float
    reason: str | None
    notes: tuple[str, ...] = ()
    margin_trials: int = 0
    margin_time_s: float = 0.0
    fingers_touching: tuple[bool, ...] = ()
    penetration_mm: float = 0.0
    object2gripper_end: tuple[tuple[float, ...], ...] | None = None
    joints_end: tuple[float, ...] | None = None


def force_margin(sm: SimModel, setup: GraspSetup, *, config: SimConfig, table: bool = False,
                 upper: float | None = None) -> tuple[float, int]:
    """Smallest grip force (N) that holds, by bisection on ``log F``; ``(force, trials)``.

    Assumes the grasp holds at ``upper`` (default ``config.grip_force``).
    """
    hi = config.grip_force if upper is None else upper
    lo = hi * config.margin_min_ratio
    trials = 1
    if run_trial(sm, setup, lo, config=config, table=table).held:
        return lo, trials
    while hi / lo > 1.0 + config.margin_rel_tol:
        mid = math.sqrt(lo * hi)
        trials += 1
        if run_trial(sm, setup, mid, config=config, table=table).held:
            hi = mid
        else:
            lo = mid
    return hi, trials


def run_lift_test(
    gripper: Gripper,
    object_data: ObjectData | Any,
    gripper2object: ArrayLike,
    q: ArrayLike,
    *,
    config: SimConfig | None = None,
    table: bool = False,
    margin: bool = True,
    model: SimModel | None = None,
    seed: int = 0,
    cache: bool | str = True,
) -> LiftResult:
    """Lift-and-shake test of one grasp at the operating force, and its force margin.

    Parameters
    ----------
    gripper : Gripper
    object_data : ObjectData or trimesh.Trimesh
        The object (a mesh) in metres, object frame.
    gripper2object : (4, 4) float
        Planned pose of the gripper base in the object frame.
    q : (k,) float
        Planned joint values, ``gripper.joint_names`` order.
    config : SimConfig, optional
    table : bool
        Rest the object on a table (file orientation) instead of floating.
    margin : bool
        Also find the force margin (about ten more trials).
    model : SimModel, optional
        A model from :func:`isfgrasp.sim.mjcf.build_model` for this gripper and object,
        to reuse across grasps; built here otherwise.
    seed : int
        CoACD's seed.
    cache : bool or path
        Decomposition cache.

    Returns
    -------
    LiftResult

    Raises
    ------
    InputError
        For a bad pose or joints, or an object without a mesh.
    MissingExtraError
        If mujoco or coacd is missing.
    """
    cfg = (config or SimConfig()).validate()
    mesh = getattr(object_data, "mesh", object_data)
    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError("the simulation needs the object as a mesh, got a point cloud.",
                         fix="pass a mesh file (STL, OBJ, PLY with faces, ...).")
    sm = model or build_model(gripper, mesh, config=cfg, table=table, seed=seed, cache=cache)
    if table and sm.table_z is None:
        raise InputError("table=True needs a model built with table=True.")
    object2world = settle_on_table(sm, config=cfg) if table else None
    setup = setup_grasp(sm, gripper2object, q, config=cfg, object2world=object2world)
    return lift_test(sm, setup, config=cfg, table=table, margin=margin)


def lift_test(sm: SimModel, setup: GraspSetup, *, config: SimConfig, table: bool = False,
              margin: bool = True) -> LiftResult:
    """:func:`run_lift_test` on a prepared model and setup."""
    trial = run_trial(sm, setup, config.grip_force, config=config, table=table)
    notes = list(setup.notes)
    missing = [f.link for f, ok in zip(sm.gripper.fingers, trial.fingers_touching, strict=True)
               if not ok]
    if trial.reason is None or not trial.reason.startswith(("in collision", "unreachable")):
        if missing and any(trial.fingers_touching):
            notes.append(f"finger(s) {', '.join(missing)} did not touch the object after "
                         "closing")
    value: float | None = None
    trials, margin_time = 0, 0.0
    if trial.held and margin:
        t0 = time.perf_counter()
        value, trials = force_margin(sm, setup, config=config, table=table)
        margin_time = time.perf_counter() - t0
    return LiftResult(
        success=trial.held, force_margin_n=value, slip_mm=trial.slip_mm,
        slip_deg=trial.slip_deg, closing_motion_mm=trial.closing_motion_mm,
        sim_time_s=trial.sim_time_s, grip_force_n=trial.grip_force_n, reason=trial.reason,
        notes=tuple(notes), margin_trials=trials, margin_time_s=margin_time,
        fingers_touching=trial.fingers_touching, penetration_mm=trial.penetration_mm,
        object2gripper_end=None if trial.object2gripper is None else
        tuple(tuple(float(x) for x in row) for row in trial.object2gripper),
        joints_end=None if trial.joints is None else tuple(float(x) for x in trial.joints),
    )
