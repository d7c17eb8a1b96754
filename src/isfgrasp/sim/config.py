"""Settings of the lift-and-shake test, with documented defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..errors import InputError

__all__ = ["SimConfig"]


@dataclass(frozen=True)
class SimConfig:
    """Physics and protocol of one lift test. Lengths in metres, times in seconds.

    The contact and solver settings are those a probe on MuJoCo 4.0.1 found stable and
    insensitive to the step size (issue 3), plus MuJoCo's noslip post-processing, which
    removes the creep of its soft friction constraints below the friction limit.

    Attributes
    ----------
    grip_force : float, N
        Operating grip force: the force each finger applies at its contact patch's
        centroid along the patch's mean normal, in static equilibrium (10 N).
    friction : float
        Sliding friction coefficient hand-object and object-table (0.5).
    torsional_friction : float, m
        MuJoCo's torsional friction coefficient of the contacts (0.001).
    density : float, kg/m^3
        Object density, used when ``object_mass`` is None (1000, a plastic part).
    object_mass : float or None, kg
        Object mass; overrides ``density``.
    link_density : float, kg/m^3
        Density of the gripper links, for their inertia (2700, aluminium). The hand is
        gravity-compensated and welded to its target, so this hardly matters.
    timestep : float, s
        Integration step (0.002; 0.001-0.002 gave the same results).
    noslip_iterations : int
        Iterations of MuJoCo's noslip solver (10; 0 turns it off). MuJoCo's friction is a
        soft constraint: a contact loaded below its friction limit still creeps, slowly,
        in proportion to the tangential load, independent of the normal force. A part
        held far from its centre of mass then turns in the hand during a hold at any grip
        force (measured: the hand's rank-1 grasp of issue 3 crept 4 mm at 40 N over 1 s
        and 10 mm at 10 N over 3 s; with noslip 0.6 mm at both, and the same at 5, 10 and
        30 iterations). Static friction does not creep, so the test turns creep off;
        sliding beyond the friction limit is unchanged.
    solref : (float, float)
        Contact time constant (s) and damping ratio (0.004, 1).
    solimp : (float, float, float)
        Contact impedance (0.95, 0.99, 0.001).
    open_margin : float, m
        How much farther from the workpiece each finger starts than planned (0.001).
    overshoot : float, m
        How far past the planned joint values (as finger travel) the servo target runs,
        so that the force limit, not the servo, sets the grip force (0.005).
    closing_speed : float, m/s
        Finger speed while closing, set by joint damping (0.03).
    finger_acceleration : float, m/s^2
        Acceleration of a free finger under the force limit, which sets the joint armature
        (the drive's reflected inertia) in proportion to the grip force (10).
    close_time_min, close_time_max : float, s
        The closing phase lasts at least / at most this long; it ends early once the
        fingers have stopped (0.1, 1.5).
    gravity_time : float, s
        Hold after gravity is switched on (floating mode) or after closing (0.2).
    lift_height, lift_time : float
        Lift by 0.10 m in 1.0 s (minimum-jerk profile, peak acceleration 0.06 g).
    hold_time : float, s
        Hold after the lift and after the shake (0.3).
    shake_angle : float, rad
        Amplitude of the shake about world x, then world y, through the object's centre
        of mass (30 degrees).
    shake_period : float, s
        One full sine period per axis (1.0).
    max_slip_mm, max_slip_deg : float
        A grasp holds if the object moved less than this relative to the hand between the
        end of closing and the end of the test (5 mm, 15 degrees) and still touches it;
        the test stops as soon as either is exceeded.
    penetration_tol : float, m
        A start pose where the hand penetrates the object (or the table) deeper than this
        is reported as in collision (0.0005).
    table_drop : float, m
        In table mode, the object starts this high above the table and settles (0.001).
    table_settle_time : float, s
        Settling time on the table (0.5).
    margin_rel_tol : float
        The force-margin bisection stops when the bracket is this narrow, relatively
        (0.02).
    margin_min_ratio : float
        Lowest force tried by the bisection, relative to ``grip_force`` (1e-4).
    max_fill : float, m
        Largest allowed height of a convex part above a finger's contact patch or the
        object surface near the contacts (0.0001).
    max_fill_other : float, m
        The same for gripper links without a contact patch (0.001).
    """

    grip_force: float = 10.0
    friction: float = 0.5
    torsional_friction: float = 0.001
    density: float = 1000.0
    object_mass: float | None = None
    link_density: float = 2700.0
    timestep: float = 0.002
    noslip_iterations: int = 10
    solref: tuple[float, float] = (0.004, 1.0)
    solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    open_margin: float = 0.001
    overshoot: float = 0.005
    closing_speed: float = 0.03
    finger_acceleration: float = 10.0
    close_time_min: float = 0.1
    close_time_max: float = 1.5
    gravity_time: float = 0.2
    lift_height: float = 0.10
    lift_time: float = 1.0
    hold_time: float = 0.3
    shake_angle: float = math.radians(30.0)
    shake_period: float = 1.0
    max_slip_mm: float = 5.0
    max_slip_deg: float = 15.0
    penetration_tol: float = 0.0005
    table_drop: float = 0.001
    table_settle_time: float = 0.5
    margin_rel_tol: float = 0.02
    margin_min_ratio: float = 1e-4
    max_fill: float = 1e-4
    max_fill_other: float = 1e-3

    def validate(self) -> SimConfig:
        """Check every value; return ``self``.

        Raises
        ------
        InputError
            If a value is not finite, or not positive where it must be.
        """
        may_be_zero = {"torsional_friction", "open_margin", "shake_angle", "hold_time",
                       "gravity_time", "table_drop", "noslip_iterations"}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if not isinstance(v, int | float) or not math.isfinite(v):
                    raise InputError(f"SimConfig.{f.name} must be a finite number, got {value!r}")
                if v < 0 or (v == 0 and f.name not in may_be_zero):
                    raise InputError(
                        f"SimConfig.{f.name} must be positive, got {value!r}",
                        fix="use the default or a positive value",
                    )
        if not isinstance(self.noslip_iterations, int) or isinstance(self.noslip_iterations,
                                                                      bool):
            raise InputError(f"SimConfig.noslip_iterations must be a whole number, got "
                             f"{self.noslip_iterations!r}", fix="use e.g. 10, or 0 for off")
        if self.margin_min_ratio >= 1.0:
            raise InputError(
                f"SimConfig.margin_min_ratio must be below 1, got {self.margin_min_ratio!r}"
            )
        if self.close_time_max < self.close_time_min:
            raise InputError(
                f"SimConfig.close_time_max ({self.close_time_max}) is below "
                f"close_time_min ({self.close_time_min})"
            )
        return self
