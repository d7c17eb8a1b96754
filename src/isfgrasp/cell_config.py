"""Settings of the robot cell (:class:`CellConfig`): the table, crop, approach cone, pre-grasp,
unseen space, completion and segmentation; the planner's own settings are its ``plan``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .planner import PlanConfig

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
        :attr:`Placement.risk`); it is not rejected. 2.5 mm: about the completed hidden
        side's error (one view: median 1.5 mm, docs/cell.md); 1 mm before.
    rank_friction : float or None
        Ranking: a grasp that would not hold with this friction coefficient instead of
        the planner's (``plan.friction``, 0.5) counts as one more risk (see
        :attr:`Placement.risk`); it is not rejected. None (the default): not checked.
        0.35 was tried in MuJoCo and not kept: the grasps it marked held as often as the
        others (docs/cell.md).
    rank_push : bool
        Ranking: a grasp with a finger whose contacts lean, across the table, from its
        closing direction by more than the friction angle ``atan(plan.friction)`` counts as
        one more risk: touching first, that finger pushes the part sideways
        (:mod:`isfgrasp.closing`). It is not rejected.
    rank_shift : float, metres
        Ranking: a grasp that fails the hold check (on the cloud) with the hand shifted
        this far either way along the pad (finger 0's patch axis) and settled again counts
        as one more risk: a part that the first finger pushes along the pad while the jaw
        closes is then held where it no longer holds. 0 turns it off. In MuJoCo the top
        grasps it marked slipped four times as often as the others; in clutter with one
        camera it took 102 attempts for 69 of 72 parts against 120 for 66 (docs/cell.md).
    unseen : {"allow", "reject"}
        Grasps whose hand enters space no camera saw free: ranked after the others and
        flagged in the file, or dropped.
    unheld : {"fallback", "drop"}
        When no grasp passes the hold check (:mod:`isfgrasp.hold`; on one view its far
        contacts lie on a completed hidden side whose normals can be tens of degrees off):
        return the grasps that pass every other test, those with a finite holding force
        first, with a warning, the file marking them ``executable`` false (``fallback``,
        the default: in MuJoCo clutter about half of them hold, see docs/cell.md), or none
        (``drop``).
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
        :func:`isfgrasp.completion.mirror_completion`), ``"ridge"`` (each cross-section about
        its own ridge, :func:`isfgrasp.completion.ridge_completion`; the default) or
        ``"both"`` (their union, thinned to the spacing).
    normal_fit : str
        The clouds' normals: ``"quadric"`` (of each point's local quadric; the default) or
        ``"plane"`` (of its neighbours' PCA plane), see :mod:`isfgrasp.views`.
    blind_views : str
        A view that sees no part above the table: ``"error"`` (the default; its camera pose
        is likely wrong) or ``"skip"`` (planned on the other views' points, with a
        warning; its depth still shows free space; a pick cell whose last parts one camera
        does not see).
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
    rank_gap: float = 0.0025
    rank_friction: float | None = None
    rank_push: bool = False
    rank_pad_end: bool = False
    rank_shift: float = 0.003
    unseen: str = "allow"
    unseen_tolerance: float = 0.002
    crop: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    segment_distance: float = 0.004
    min_segment_points: int = 40
    start_height: float | None = None
    start_drop: float = 0.005
    complete: bool = True
    completion: str = "ridge"
    normal_fit: str = "quadric"
    seed_share: float = 0.75
    unheld: str = "fallback"
    blind_views: str = "error"

    def validate(self) -> None:
        self.plan.validate()
        # name, within its range, the range as the fix says it
        checks = [
            ("table_band", self.table_band >= 0, "a number >= 0 (metres)"),
            ("table_clearance", self.table_clearance >= 0, "a number >= 0 (metres)"),
            ("approach_cone_deg", 0 <= self.approach_cone_deg <= 180,
             "a number in [0, 180] (degrees)"),
            ("pregrasp_distance", self.pregrasp_distance >= 0, "a number >= 0 (metres)"),
            ("open_margin", self.open_margin >= 0, "a number >= 0 (metres)"),
            ("path_step", self.path_step > 0, "a number > 0 (metres)"),
            ("path_clearance", 0 <= self.path_clearance <= 0.002,
             "a number in [0, 0.002] (metres)"),
            ("rank_gap", 0 <= self.rank_gap <= 0.01, "a number in [0, 0.01] (metres)"),
            ("rank_shift", 0 <= self.rank_shift <= 0.02, "a number in [0, 0.02] (metres)"),
            ("rank_friction", self.rank_friction is None
             or 0 < self.rank_friction <= self.plan.friction,
             f"None or a number in (0, {self.plan.friction:g}] (at most plan.friction)"),
            ("unseen", self.unseen in ("allow", "reject"), "'allow' or 'reject'"),
            ("unheld", self.unheld in ("drop", "fallback"), "'fallback' or 'drop'"),
            ("blind_views", self.blind_views in ("error", "skip"), "'error' or 'skip'"),
            ("unseen_tolerance", self.unseen_tolerance >= 0, "a number >= 0 (metres)"),
            ("segment_distance", self.segment_distance > 0, "a number > 0 (metres)"),
            ("min_segment_points", self.min_segment_points >= 1, "an integer >= 1"),
            ("seed_share", 0 <= self.seed_share <= 1, "a number in [0, 1]"),
            ("completion", self.completion in ("mirror", "ridge", "both"),
             "'ridge', 'mirror' or 'both'"),
            ("normal_fit", self.normal_fit in ("quadric", "plane"), "'quadric' or 'plane'"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise InputError(f"{name} = {getattr(self, name)!r} is out of range.",
                                 field=f"CellConfig.{name}",
                                 fix=f"give {allowed} (see the CellConfig docstring).")
        if self.approach is not None:
            a = np.asarray(self.approach, dtype=np.float64)
            if a.shape != (3,) or not np.isfinite(a).all() or np.linalg.norm(a) < 1e-9:
                raise InputError(f"approach {self.approach!r} is not a non-zero 3-vector",
                                 field="--approach", fix="give X Y Z of the approach direction")


