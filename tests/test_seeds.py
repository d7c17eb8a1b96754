"""Antipodal seeds against closed forms: a horizontal cylinder lying on a table, a box."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.cell import CellConfig, plan_on_table
from isfgrasp.gripper import load_gripper
from isfgrasp.objects import object_from_mesh
from isfgrasp.planner import PlanConfig
from isfgrasp.seeds import antipodal_seeds, jaw_reach

TABLE = np.array([0.0, 0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def gripper():
    return load_gripper(builtin_gripper_path("groove-r10"))


def lying_cylinder(radius: float, length: float) -> trimesh.Trimesh:
    """A cylinder with its axis along world y, resting on the table z = 0."""
    m = trimesh.creation.cylinder(radius=radius, height=length, sections=96)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    m.apply_translation([0, 0, radius])
    return m


def surface(mesh: trimesh.Trimesh, n: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    pts, faces = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.asarray(pts), np.asarray(mesh.face_normals[faces])


def test_jaw_reach_matches_the_gripper(gripper):
    reach = jaw_reach(gripper)
    assert reach is not None
    q_hi, q_lo = np.asarray(gripper.upper), np.asarray(gripper.lower)
    # the jaw's patch-centroid width grows by as much as the inner gap does (parallel jaw)
    assert reach.gap_hi - reach.gap_lo == pytest.approx(
        gripper.width(q_hi) - gripper.width(q_lo), abs=1e-6)
    # the fingertips lie ahead of the contact centre along the approach
    assert reach.tip_ahead > 0
    assert abs(reach.patch @ reach.closing) < 1e-9


def test_seeds_on_a_lying_cylinder_close_across_its_axis(gripper):
    r = 0.008
    mesh = lying_cylinder(r, 0.08)
    pts, nrm = surface(mesh)
    reach = jaw_reach(gripper)
    poses, joints = antipodal_seeds(pts, nrm, TABLE, gripper, reach,
                                    np.random.default_rng(0), n=100, clearance=0.001)
    assert len(poses) >= 50
    a = np.asarray(gripper.approach, dtype=np.float64)
    for T, q in zip(poses, joints, strict=True):
        R = T[:3, :3]
        assert R @ a == pytest.approx([0, 0, -1], abs=1e-9)  # straight down
        c = R @ gripper.closing_axis(q)
        assert abs(c[1]) < 0.02 and abs(c[2]) < 1e-9  # across the axis, horizontal
        cc = R @ gripper.contact_center(q) + T[:3, 3]
        # over the axis (x = 0), at the point's height but never lower than the tips allow
        assert abs(cc[0]) < 0.001
        assert cc[2] >= 0.001 + reach.tip_ahead - 1e-9
        # the jaw opened 4 mm wider than the chord at the seed's height (the far side is
        # found within the 1.5 mm tube, on 0.5 mm steps), or to its limit
        gap_q = reach.gap_lo + (reach.gap_hi - reach.gap_lo) * (
            (gripper.width(q) - gripper.width(gripper.lower))
            / (gripper.width(gripper.upper) - gripper.width(gripper.lower)))
        assert gap_q <= min(2 * r + 0.004, reach.gap_hi) + 1e-3
        if cc[2] > 0.001 + reach.tip_ahead + 1e-6:  # at the seed point's own height
            chord = 2 * np.sqrt(max(r * r - (cc[2] - r) ** 2, 0.0))
            assert min(chord + 0.004, reach.gap_hi) - 0.0021 <= gap_q <= chord + 0.0046


def test_no_seed_where_the_part_is_wider_than_the_jaw(gripper):
    reach = jaw_reach(gripper)
    wide = trimesh.creation.box([reach.gap_hi + 0.02, reach.gap_hi + 0.02, 0.02])
    wide.apply_translation([0, 0, 0.01])
    pts, nrm = surface(wide)
    poses, _ = antipodal_seeds(pts, nrm, TABLE, gripper, reach, np.random.default_rng(0))
    assert len(poses) == 0


def test_free_space_seeds_align_the_groove_with_the_shaft(gripper):
    r = 0.008
    mesh = trimesh.creation.cylinder(radius=r, height=0.08, sections=96)  # axis along z
    pts, nrm = surface(mesh)
    reach = jaw_reach(gripper)
    poses, _ = antipodal_seeds(pts, nrm, None, gripper, reach, np.random.default_rng(0), n=60)
    side = []
    for T in poses:
        R = T[:3, :3]
        side.append(abs((R @ reach.patch)[2]))
    # seeds from the round side: the groove's axis along the shaft (the end caps give
    # seeds too, across the 16 mm only where the jaw reaches)
    assert np.median(side) > 0.99


def test_a_lying_cylinder_gets_grasps_low_across_it(gripper):
    """Planned on the table, the top grasp closes across the cylinder near its middle
    height with every link above the table."""
    r = 0.010  # the groove's radius
    mesh = lying_cylinder(r, 0.08)
    cfg = CellConfig(plan=PlanConfig(samples=20, seed=0), table=tuple(TABLE))
    plan = plan_on_table(gripper, object_from_mesh(mesh), TABLE, cfg)
    assert plan.grasps
    g = plan.grasps[0]
    assert g.placement.table_clearance >= cfg.table_clearance - 1e-9
    c = g.gripper2object[:3, :3] @ gripper.closing_axis(g.joints)
    assert abs(c[1]) < 0.2  # across the axis
    # as low as the fingertips allow: the groove's axis 1.5 mm above the cylinder's (the
    # tips 1 mm + the 0.5 mm margin above the table), so about a third of each patch is
    # within 1.5 mm of the surface
    cc = g.gripper2object[:3, :3] @ gripper.contact_center(g.joints) + g.gripper2object[:3, 3]
    lowest = cfg.table_clearance + jaw_reach(gripper).tip_ahead
    assert lowest - 1e-6 <= cc[2] <= lowest + 0.0015
    assert min(g.coverage) > 0.25
