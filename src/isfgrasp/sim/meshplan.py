"""Grasps planned on the true meshes of parts lying on a table: what the geometry allows.

:func:`plan_on_table` runs the ordinary :class:`~isfgrasp.planner.Planner` on each part's
whole mesh, posed in the table frame (table ``z = 0``, normal ``+z``), and keeps the
grasps a robot can execute from above: the gripper's approach axis within
``approach_cone_deg`` of straight down, a pre-grasp ``pregrasp_distance`` back along it
with the fingers opened by ``open_distance`` each, and every link, at the pre-grasp, at
points along the straight path and at the grasp, above the table by ``clearance`` and
clear of the other parts (exact mesh test, python-fcl). It is the reference beside
grasps planned from camera views (:mod:`isfgrasp.cell`), and the planner of
:func:`isfgrasp.sim.pick.pick` with ``planner="mesh"``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from ..frames import make_pose
from ..gripper import Gripper
from ..objects import object_from_mesh
from ..planner import PlanConfig, Planner
from .trial import closing_gains

__all__ = ["TableGrasp", "plan_on_table", "open_joints", "path_clear"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TableGrasp:
    """A grasp of one part on the table (table frame).

    Attributes
    ----------
    part : int
        Index of the part it holds.
    gripper2table, pregrasp2table : (4, 4) float
    joints, open_joints : (k,) float
    approach : (3,) float
        Unit direction from the pre-grasp to the grasp.
    hold_force_n, fit_error_mm : float
    """

    part: int
    gripper2table: Array
    pregrasp2table: Array
    joints: Array
    open_joints: Array
    approach: Array
    hold_force_n: float
    fit_error_mm: float


def open_joints(gripper: Gripper, q: Array, distance: float) -> Array:
    """``q`` with every finger opened by ``distance`` (m of travel), within the limits."""
    signed, count = closing_gains(gripper, q)
    per_finger = np.where(np.abs(signed) > 1e-9, np.abs(signed) / count, 1.0)
    return np.clip(q - np.sign(signed) * distance / per_finger, gripper.lower, gripper.upper)


def _links(gripper: Gripper, T: Array, q: Array) -> list[trimesh.Trimesh]:
    return list(gripper.posed_meshes(T, q).values())


def path_clear(gripper: Gripper, pre: Array, grasp: Array, q_open: Array,
               others: trimesh.collision.CollisionManager | None, *, clearance: float,
               steps: int = 6) -> bool:
    """Whether the hand with ``q_open`` clears the table (``z > clearance``) and the
    ``others`` at ``steps + 1`` poses from ``pre`` to ``grasp``."""
    for s in np.linspace(0.0, 1.0, steps + 1):
        T = grasp.copy()
        T[:3, 3] = (1.0 - s) * pre[:3, 3] + s * grasp[:3, 3]
        for link in _links(gripper, T, q_open):
            if float(np.asarray(link.vertices)[:, 2].min()) < clearance:
                return False
            if others is not None and others.in_collision_single(link):
                return False
    return True


def plan_on_table(gripper: Gripper, parts: Sequence[trimesh.Trimesh], *,
                  config: PlanConfig | None = None, pregrasp_distance: float = 0.05,
                  open_distance: float = 0.003, clearance: float = 0.0005,
                  approach_cone_deg: float = 45.0, per_part: int = 3,
                  ) -> tuple[list[TableGrasp], float]:
    """Executable grasps of each part (table frame), best first; ``(grasps, seconds)``.

    Parts are taken highest first; within a part, the planner's order. ``per_part`` grasps
    are kept per part at most.
    """
    t0 = time.perf_counter()
    cfg = config or PlanConfig(samples=120)
    planner = Planner(gripper, cfg)
    cos_cone = math.cos(math.radians(approach_cone_deg))
    order = sorted(range(len(parts)), key=lambda i: -float(parts[i].bounds[1, 2]))
    out: list[TableGrasp] = []
    for i in order:
        others = None
        if len(parts) > 1:
            others = trimesh.collision.CollisionManager()
            for j, other in enumerate(parts):
                if j != i:
                    others.add_object(f"p{j}", other)
        result = planner.plan(object_from_mesh(parts[i]))
        kept = 0
        for g in result.grasps:
            T = g.gripper2object
            a = T[:3, :3] @ gripper.approach
            a = a / np.linalg.norm(a)
            if -a[2] < cos_cone:
                continue
            q = np.asarray(g.joints, dtype=np.float64)
            qo = open_joints(gripper, q, open_distance)
            pre = make_pose(T[:3, :3], T[:3, 3] - pregrasp_distance * a)
            if any(float(np.asarray(m.vertices)[:, 2].min()) < clearance
                   for m in _links(gripper, T, q)):
                continue
            if others is not None and any(others.in_collision_single(m)
                                          for m in _links(gripper, T, q)):
                continue
            if not path_clear(gripper, pre, T, qo, others, clearance=clearance):
                continue
            out.append(TableGrasp(i, T, pre, q, qo, a, float(g.hold_force),
                                  float(g.fit_error * 1e3)))
            kept += 1
            if kept >= per_part:
                break
    return out, time.perf_counter() - t0
