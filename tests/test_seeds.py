"""Antipodal and column seeds against closed forms: a horizontal cylinder lying on a table,
boxes side by side."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.cell import CellConfig, plan_on_table
from isfgrasp.gripper import load_gripper
from isfgrasp.objects import object_from_mesh
from isfgrasp.planner import PlanConfig
from isfgrasp.seeds import _runs, antipodal_seeds, column_seeds, jaw_reach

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


def bars(specs: list[tuple[float, float]], height: float = 0.015, length: float = 0.08
         ) -> trimesh.Trimesh:
    """Boxes along y resting on the table, each ``(centre x, width)``."""
    parts = []
    for x, w in specs:
        b = trimesh.creation.box([w, length, height])
        b.apply_translation([x, 0.0, height / 2])
        parts.append(b)
    return trimesh.util.concatenate(parts)


def finger_hulls(gripper, T: np.ndarray, q: np.ndarray) -> list[Delaunay]:
    poses = gripper.table.link_poses(q)
    out = []
    for f in gripper.fingers:
        v = np.asarray(gripper.link_meshes[f.link].convex_hull.vertices)
        M = T @ poses[f.link_index]
        out.append(Delaunay(v @ M[:3, :3].T + M[:3, 3]))
    return out


def test_runs_merge_gaps_too_narrow_for_a_finger():
    line = np.zeros(40, dtype=bool)
    line[10:14] = True
    line[16:20] = True  # 2 free cells: no finger fits there
    line[30:33] = True  # 10 free cells before it
    assert _runs(line, 3) == [(10, 20), (30, 33)]
    # a run with no free cells for a finger at the end of the line is left out
    assert _runs(line, 8) == [(10, 20)]


def test_column_seeds_come_down_beside_the_part(gripper):
    """Bars 12 mm wide; two of them 5 mm apart (less than a finger). Every seed's open
    fingers, lowered from 5 cm above to the seed pose, stay clear of every bar; none
    closes on one of the bars that stand 5 mm apart (taken together they are wider than
    the jaw), nor over a bar's end with only the patches' edges on it; the seeds across
    the lone bar sit over its middle, tips at the clearance, the jaw 4 mm wider than the
    bar (1 mm cells)."""
    reach = jaw_reach(gripper)
    mesh = bars([(0.0, 0.012), (0.06, 0.012), (0.06 + 0.017, 0.012)])
    pts = np.asarray(trimesh.sample.sample_surface_even(mesh, 30000, seed=0)[0])
    poses, joints, seen = column_seeds(pts, TABLE, gripper, reach, np.random.default_rng(0),
                                       clearance=0.001)
    assert seen.all()  # no observed flags: every point counts as seen
    assert len(poses) >= 20
    a = np.asarray(gripper.approach, dtype=np.float64)
    lone = 0
    for T, q in zip(poses, joints, strict=True):
        R = T[:3, :3]
        assert R @ a == pytest.approx([0, 0, -1], abs=1e-9)
        for hull in finger_hulls(gripper, T, q):
            for drop in np.arange(0.0, 0.0501, 0.005):  # the fingers 'drop' higher
                assert (hull.find_simplex(pts - [0.0, 0.0, drop]) < 0).all()
        cc = R @ gripper.contact_center(q) + T[:3, 3]
        if abs(cc[1]) < 0.03:  # away from the ends (a corner can be taken diagonally)
            assert not (abs(cc[0] - 0.06) < 0.007 or abs(cc[0] - 0.077) < 0.007)
        c = R @ gripper.closing_axis(q)
        if abs(cc[0]) < 0.01 and abs(c[0]) > 0.99:
            # the middle of the patches (60 % of their 16 mm) meets the bar: no seed
            # where only the patches' edges overlap its end (y = +-40 mm)
            assert abs(cc[1]) <= 0.04 + 0.6 * 0.008 + 0.0015
        if abs(cc[0]) < 0.01 and abs(cc[1]) < 0.03 and abs(c[0]) > 0.99:
            lone += 1
            assert abs(cc[0]) <= 0.001
            gap_q = reach.gap_lo + (reach.gap_hi - reach.gap_lo) * (
                (gripper.width(q) - gripper.width(gripper.lower))
                / (gripper.width(gripper.upper) - gripper.width(gripper.lower)))
            assert 0.012 + 0.004 - 1e-6 <= gap_q <= 0.012 + 0.004 + 0.0021
            low = min(float((np.asarray(gripper.link_meshes[f.link].convex_hull.vertices)
                             @ (T @ gripper.table.link_poses(q)[f.link_index])[:3, :3].T
                             + (T @ gripper.table.link_poses(q)[f.link_index])[:3, 3])[:, 2].min())
                      for f in gripper.fingers)
            assert low == pytest.approx(0.001, abs=1e-6)
    assert lone >= 3


def test_no_column_seed_on_a_part_wider_than_the_jaw(gripper):
    reach = jaw_reach(gripper)
    wide = trimesh.creation.box([reach.gap_hi + 0.01, reach.gap_hi + 0.01, 0.02])
    wide.apply_translation([0, 0, 0.01])
    pts = np.asarray(trimesh.sample.sample_surface_even(wide, 20000, seed=0)[0])
    poses, _, _ = column_seeds(pts, TABLE, gripper, reach, np.random.default_rng(0))
    # the corners: a diagonal closing line across a corner is narrower than the jaw
    for T in poses:
        cc = T[:3, 3]
        assert np.linalg.norm(np.abs(cc[:2]) - (reach.gap_hi + 0.01) / 2) < 0.02


def test_column_seeds_meet_a_tall_part_at_its_middle_height(gripper):
    """A standing box 12 mm wide and 30 mm tall: the closing patches meet its sides at every
    height, whose mean is 15 mm, above the lowest the fingertips allow (11 mm)."""
    reach = jaw_reach(gripper)
    mesh = bars([(0.0, 0.012)], height=0.030, length=0.04)
    pts = np.asarray(trimesh.sample.sample_surface_even(mesh, 20000, seed=0)[0])
    poses, joints, _ = column_seeds(pts, TABLE, gripper, reach, np.random.default_rng(0))
    across = 0
    for T, q in zip(poses, joints, strict=True):
        c = T[:3, :3] @ gripper.closing_axis(q)
        cc = T[:3, :3] @ gripper.contact_center(q) + T[:3, 3]
        if abs(c[0]) > 0.99 and abs(cc[1]) < 0.01:
            across += 1
            assert cc[2] == pytest.approx(0.015, abs=0.0015)
    assert across >= 3
    assert 0.001 + reach.tip_ahead < 0.015 - 0.0015


def test_column_seeds_flag_features_seen_at_both_ends(gripper):
    """The lone bar with the points of its -x half marked unseen (completed): seeds across
    it (closing along x) have one end unseen and are not flagged; seeds closing along it
    are flagged when the middle of the patches lies over the seen half."""
    reach = jaw_reach(gripper)
    mesh = bars([(0.0, 0.012)], length=0.016)
    pts = np.asarray(trimesh.sample.sample_surface_even(mesh, 20000, seed=0)[0])
    observed = pts[:, 0] > 0.0
    poses, joints, seen = column_seeds(pts, TABLE, gripper, reach, np.random.default_rng(0),
                                       observed=observed)
    across = along = 0
    for T, q, s in zip(poses, joints, seen, strict=True):
        c = T[:3, :3] @ gripper.closing_axis(q)
        if abs(c[0]) > 0.99:
            across += 1
            assert not s
        elif abs(c[1]) > 0.99:
            cc = T[:3, :3] @ gripper.contact_center(q) + T[:3, 3]
            # the end cells' points mostly seen when the patches' middle lies over the
            # seen half (to a 1 mm cell)
            if abs(cc[0]) > 0.001:
                along += 1
                assert s == (cc[0] > 0.0)
    assert across >= 2 and along >= 2
