"""Matched starts (isfgrasp.search.matched_starts) against geometry known here.

- A box and a 90-degree V-groove: the best candidate lies along the box's long edges
  with the closing axis at 45 degrees to both faces of the cross-section (the bisector of
  an edge's two face normals), and ISF from that start, settled, sets the edges in the V
  (both fingers covering most of their patch).
- The planner with only matched starts finds that grasp in 12 samples.
- A cylinder and a circular groove: the best candidate's axis is the cylinder's, and the
  rotation built from it takes the patch axis and the closing axis where it says.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from isfgrasp.builtin import GroovePad, ParallelJawParams, VGroovePad, write_gripper_package
from isfgrasp.frames import exp_so3
from isfgrasp.gripper import load_gripper
from isfgrasp.objects import object_from_mesh
from isfgrasp.planner import PlanConfig, Planner
from isfgrasp.sampling import start_pose
from isfgrasp.search import finger_normal_angles, matched_rotation, matched_starts, patch_axis

ROT = exp_so3(np.array([0.3, -0.5, 0.7]))  # the part's pose: its axes are ROT's columns


def _gripper(tmp: Path, pad: object, name: str):  # type: ignore[no-untyped-def]
    return load_gripper(write_gripper_package(ParallelJawParams(name, pad), tmp))  # type: ignore[arg-type]


def _surface(mesh: trimesh.Trimesh, n: int = 6000) -> tuple[np.ndarray, np.ndarray]:
    pts, face = trimesh.sample.sample_surface_even(mesh, n, seed=0)
    return np.asarray(pts), np.asarray(mesh.face_normals[face])


def _box() -> trimesh.Trimesh:
    m = trimesh.creation.box(extents=(0.06, 0.018, 0.018))
    m.apply_transform(np.block([[ROT, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    return m


@pytest.fixture(scope="module")
def vee(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    return _gripper(tmp_path_factory.mktemp("vee"), VGroovePad(math.pi / 2, 0.004), "t-vee90")


def test_box_edge_goes_into_the_v(vee) -> None:  # type: ignore[no-untyped-def]
    g = vee
    q0 = np.array(g.initial, dtype=np.float64)
    closing, patch = g.closing_axis(q0), patch_axis(g, q0)
    assert patch is not None
    box = _box()
    pts, nrm = _surface(box)
    centre = ROT @ np.array([0.005, 0.009, 0.0])  # on a long face, off its middle
    radius = 0.5 * max(g.width(g.lower), g.width(g.upper)) + 0.005
    cands = matched_starts(pts, nrm, centre, radius, *finger_normal_angles(g, q0, closing, patch))
    score, axis, cdir, middle = cands[0]
    assert abs(axis @ ROT[:, 0]) > 0.99  # along the long edges
    # the closing axis bisects the two faces of the cross-section (within one 5-degree bin)
    assert abs(abs(cdir @ ROT[:, 1]) - math.sqrt(0.5)) < 0.07
    assert abs(abs(cdir @ ROT[:, 2]) - math.sqrt(0.5)) < 0.07
    assert np.linalg.norm(np.cross(middle - ROT @ np.array([0.005, 0, 0]), axis)) < 0.002
    # ISF from there: both V flanks on the two faces at opposite edges
    pl = Planner(g, PlanConfig(seed=0))
    scene = pl.prepare(object_from_mesh(box))
    start = start_pose(middle, matched_rotation(axis, cdir, closing, patch), g.contact_center(q0))
    grasp = pl.run_sample(scene, start, q0)
    assert grasp.collision_free
    assert float(np.min(grasp.coverage)) > 0.6


def test_cylinder_axis_and_rotation(tmp_path: Path) -> None:
    g = _gripper(tmp_path, GroovePad(0.008, 0.003), "t-groove8")
    q0 = np.array(g.initial, dtype=np.float64)
    closing, patch = g.closing_axis(q0), patch_axis(g, q0)
    assert patch is not None
    cyl = trimesh.creation.cylinder(radius=0.009, height=0.06, sections=96)
    cyl.apply_transform(np.block([[ROT, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    pts, nrm = _surface(cyl)
    centre = ROT @ np.array([0.009, 0.0, 0.004])
    cands = matched_starts(pts, nrm, centre, 0.02, *finger_normal_angles(g, q0, closing, patch))
    _, axis, cdir, middle = cands[0]
    assert abs(axis @ ROT[:, 2]) > 0.99
    assert abs(cdir @ ROT[:, 2]) < 0.05
    # the slab's middle lies on the cylinder's axis, at the centre's height
    assert np.linalg.norm(middle - ROT @ np.array([0.0, 0.0, 0.004])) < 0.0015
    R = matched_rotation(axis, cdir, closing, patch)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ patch, axis, atol=1e-9)
    np.testing.assert_allclose(R @ closing, cdir, atol=1e-9)


def test_planner_with_matched_starts_finds_the_v_on_the_edges(vee) -> None:  # type: ignore[no-untyped-def]
    """12 samples, all fresh starts matched: the top grasp sets the box's edges in the V
    (the same 12 samples from random orientations cover 0.21; 60 of them find the V too)."""
    res = Planner(vee, PlanConfig(samples=12, seed=0, matched_starts=1.0,
                                  local_starts=0.0)).plan(object_from_mesh(_box()))
    assert res.grasps
    top = res.grasps[0]
    assert float(np.min(top.coverage)) > 0.6
    c = top.gripper2object[:3, :3] @ vee.closing_axis(top.joints)
    assert abs(abs(c @ ROT[:, 1]) - math.sqrt(0.5)) < 0.1  # across the diagonal
