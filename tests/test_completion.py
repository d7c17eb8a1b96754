"""The hidden side of a part seen from one viewpoint with no table (isfgrasp.completion),
checked against the true mesh it was scanned from."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh
from pykdtree.kdtree import KDTree

from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.camera import depth_to_points, orbit_camera, render_depth
from isfgrasp.cell import CellConfig, observe
from isfgrasp.completion import axis_mirror_completion, symmetry_axis
from isfgrasp.gripper import load_gripper
from isfgrasp.io import grasps_document
from isfgrasp.objects import object_from_mesh, object_from_points, prepare_object
from isfgrasp.planner import PlanConfig, Planner
from isfgrasp.views import view_from_depth
from isfgrasp.visibility import SeenSpace, ViewDepth

R, LENGTH = 0.010, 0.060
TILT = trimesh.transformations.rotation_matrix(np.radians(70), [1.0, 0.3, 0.0])


def cylinder() -> trimesh.Trimesh:
    """A cylinder (R 10 mm, 60 mm long) about the origin, its axis tilted 70 degrees."""
    cyl = trimesh.creation.cylinder(radius=R, height=LENGTH, sections=96)
    cyl.apply_transform(TILT)
    return cyl


def cylinder_distance(points: np.ndarray) -> np.ndarray:
    """Unsigned distance of ``points`` to the surface of :func:`cylinder` (closed form in
    its own frame, end faces included)."""
    local = points @ TILT[:3, :3]  # rows times R is R^T applied: world -> cylinder frame
    dr = np.hypot(local[:, 0], local[:, 1]) - R
    dz = np.abs(local[:, 2]) - LENGTH / 2
    inside = (dr < 0) & (dz < 0)
    return np.where(inside, np.minimum(-dr, -dz),
                    np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0)))


def camera(azimuth: float = 30.0, elevation: float = 35.0):
    return orbit_camera(np.zeros(3), 0.25, elevation, azimuth, width=480, height=360,
                        fov_y_deg=25.0)


def scan(mesh: trimesh.Trimesh, cam, seed: int = 1) -> np.ndarray:
    """A single-view scan: ray-cast depth with 0.3 mm noise, no table, no background."""
    image = render_depth(mesh, cam, noise_std=0.0003, seed=seed)
    pts = depth_to_points(image.depth, cam).reshape(-1, 3)
    return np.ascontiguousarray(pts[np.all(np.isfinite(pts), axis=1)])


def complete(mesh: trimesh.Trimesh, cam):
    raw = scan(mesh, cam)
    prep = prepare_object(object_from_points(raw), spacing=0.0015, viewpoint=cam.position)
    seen = SeenSpace([ViewDepth(raw, cam.position)])
    cp, cn, contra = axis_mirror_completion(prep.points, prep.normals, seen, spacing=0.0015)
    return prep, seen, cp, cn, contra


def test_the_axis_of_a_scanned_cylinder_is_found_from_its_normals() -> None:
    """Direction within 2 degrees of the true axis, point within 0.5 mm of it (across it),
    and the normals' lines spread enough to fix it."""
    prep, *_ = complete(cylinder(), camera())
    a, x0, spread = symmetry_axis(prep.points, prep.normals)
    axis = TILT[:3, 2]
    assert np.degrees(np.arccos(abs(a @ axis))) < 2.0
    assert np.linalg.norm(x0 - (x0 @ axis) * axis) < 0.0005
    assert spread > 0.2


def test_completed_hidden_side_of_a_cylinder_lies_on_it_and_covers_it() -> None:
    """The completed points lie on the true surface (median within 0.5 mm, 90 % within
    1.5 mm) and come within 2 mm of most of the surface the camera did not see; their
    normals point out of the cylinder."""
    cyl = cylinder()
    cam = camera()
    prep, seen, cp, cn, contra = complete(cyl, cam)
    assert len(cp) > 300 and contra < 0.05
    d = cylinder_distance(cp)
    assert np.median(d) < 0.0005 and np.percentile(d, 90) < 0.0015
    truth, _ = trimesh.sample.sample_surface_even(cyl, 8000, seed=2)
    near_seen, _ = KDTree(prep.points).query(np.ascontiguousarray(truth), k=1)
    hidden = truth[(seen.excess(truth) > 0.003) & (np.asarray(near_seen) > 0.004)]
    assert len(hidden) > 1000
    reach, _ = KDTree(cp).query(np.ascontiguousarray(hidden), k=1)
    assert np.mean(np.asarray(reach) < 0.002) > 0.7
    local = cp @ TILT[:3, :3]
    radial = local.copy()
    radial[:, 2] = 0.0
    side = np.abs(local[:, 2]) < LENGTH / 2 - 0.004
    out = np.einsum("ij,ij->i", cn[side] @ TILT[:3, :3], radial[side])
    assert np.mean(out > 0) > 0.95


def test_nothing_is_completed_where_the_normals_do_not_fix_an_axis() -> None:
    """A plate seen face-on (one flat face: no axis), and an upright cylinder seen 18 and
    5 degrees off its axis (its far end could be anywhere). Seen from 5 degrees off, most
    normals are the top's and their least direction lies across the part, but the top's
    parallel normal lines meet nowhere while the side's meet on the axis, so the axis is
    found and the view is known to be end-on: nothing is added."""
    plate = trimesh.creation.box([0.04, 0.04, 0.003])
    *_, cp, _, contra = complete(plate, camera(0.0, 89.0))
    assert len(cp) == 0 and contra == 1.0
    upright = trimesh.creation.cylinder(radius=R, height=LENGTH, sections=96)
    for elevation in (72.0, 85.0):
        prep, _, cp, _, contra = complete(upright, camera(0.0, elevation))
        a, _, _ = symmetry_axis(prep.points, prep.normals)
        assert abs(a[2]) > np.cos(np.radians(2.0))
        assert len(cp) == 0 and contra == 1.0


def test_reflections_outside_the_outline_a_view_shows_are_not_kept() -> None:
    """The view is taken to show the whole part: a reflection where it saw nothing is not
    the part's. With a view that shows only one end of the cylinder, the reflections of
    the other end's points are dropped and every point kept lies inside its outline."""
    cyl = cylinder()
    cam = camera()
    raw = scan(cyl, cam)
    prep = prepare_object(object_from_points(raw), spacing=0.0015, viewpoint=cam.position)
    axis = TILT[:3, 2]
    half = ViewDepth(raw[raw @ axis < 0.0], cam.position)
    assert half.shows(-0.01 * axis[None, :])[0] and not half.shows(0.02 * axis[None, :])[0]
    cp, _, _ = axis_mirror_completion(prep.points, prep.normals, SeenSpace([half]),
                                      spacing=0.0015)
    assert len(cp) > 100 and half.shows(cp).all()
    assert np.max(cp @ axis) < 0.004


@pytest.fixture(scope="module")
def hand():
    return load_gripper(builtin_gripper_path("three-finger"))


def plan_scan(hand, hidden_side: str, samples: int = 40):
    cyl = cylinder()
    cam = camera()
    cfg = PlanConfig(samples=samples, viewpoint=tuple(cam.position), hidden_side=hidden_side)
    planner = Planner(hand, cfg)
    scene = planner.prepare(object_from_points(scan(cyl, cam)))
    return cyl, planner, scene, planner.plan(scene)


def test_three_finger_hand_grasps_a_single_view_scan_with_every_finger_on_the_part(
        hand, caplog) -> None:
    """A single-view scan of the cylinder: with its hidden side completed the hand gets
    executable grasps with every finger covering 15 % of its patch, and the best of them,
    settled on the true mesh, is collision-free with every finger in contact. On the seen
    side alone it gets no such grasp (the third finger lands where no point is)."""
    with caplog.at_level(logging.WARNING, logger="isfgrasp.completion"):
        cyl, _, scene, result = plan_scan(hand, "mirror")
    assert any("assumed to mirror" in r.getMessage() for r in caplog.records)
    covering = [g for g in result.grasps if np.all(g.coverage >= 0.15)]
    assert covering
    truth = Planner(hand, PlanConfig())
    mesh_scene = truth.prepare(object_from_mesh(cyl))
    best = truth.evaluate(mesh_scene, covering[0].gripper2object, covering[0].joints,
                          fit=covering[0].fit)
    assert best.collision_free and np.all(best.coverage > 0.1)
    _, _, _, seen_only = plan_scan(hand, "none")
    assert not [g for g in seen_only.grasps if np.all(g.coverage >= 0.15)]


def test_completed_points_are_marked_unseen_and_counted_in_the_grasps_file(hand) -> None:
    _, _, scene, result = plan_scan(hand, "mirror", samples=4)
    prep = scene.prepared
    assert prep.observed is not None and len(prep.observed) == len(prep.points)
    added = int(np.count_nonzero(~prep.observed))
    assert added > 300 and prep.observed[:-added].all()
    # the collision test and the coverage see the completed side too
    assert len(scene.data.points) >= len(scan(cylinder(), camera())) + added
    doc = grasps_document(result, hand, object_path=None, scale=1.0)
    assert doc["object"]["completed_points"] == added
    assert doc["settings"]["plan"]["hidden_side"] == "mirror"
    _, _, scene_none, _ = plan_scan(hand, "none", samples=4)
    assert scene_none.prepared.observed is None


def test_the_cell_completes_one_view_without_a_table_and_not_two() -> None:
    """``--table none``: one view's part is completed about its axis (points on the true
    surface, marked unseen); with two views, or ``complete=False``, nothing is."""
    cyl = cylinder()
    one = [view_from_depth(render_depth(cyl, camera(), noise_std=0.0003, seed=1))]
    ob = observe(one, CellConfig(table="none"))
    done = ob.points[~ob.observed]
    assert ob.segments[0]["completed_points"] == len(done) > 300
    assert np.median(cylinder_distance(done)) < 0.001
    assert not (~observe(one, CellConfig(table="none", complete=False)).observed).any()
    two = one + [view_from_depth(render_depth(cyl, camera(210.0), noise_std=0.0003, seed=2))]
    assert not (~observe(two, CellConfig(table="none")).observed).any()


def test_the_cells_file_of_one_view_without_a_table_names_its_completion(hand) -> None:
    """The grasps file of that plan validates against the schema and says how the hidden
    side was completed (``axis_mirror``), with the completed points counted per part."""
    import json
    from pathlib import Path

    import jsonschema

    from isfgrasp.cell import cell_document, plan_cell

    one = [view_from_depth(render_depth(cylinder(), camera(), noise_std=0.0003, seed=1))]
    plan = plan_cell(hand, one, CellConfig(plan=PlanConfig(samples=6, seed=0), table="none"))
    doc = cell_document(plan, hand, object_path=None, scale=1.0, sources=["view"])
    schema = json.loads((Path(__file__).parents[1] / "docs" / "grasps.schema.json").read_text())
    jsonschema.validate(doc, schema)
    assert doc["scene"]["completion"] == "axis_mirror"
    assert doc["scene"]["segments"][0]["completed_points"] > 300


def test_a_scan_without_a_table_planned_with_the_table_found_says_to_give_none() -> None:
    """A scan of a part alone, planned as a cell cloud with the table to be found: the
    plane found is one of the part's own faces, so nothing lies above it; the error names
    the fix (``--table none``), and with it the part is found and completed."""
    from isfgrasp.errors import NoPartSeen

    one = [view_from_depth(render_depth(cylinder(), camera(), noise_std=0.0003, seed=1))]
    with pytest.raises(NoPartSeen, match="--table none"):
        observe(one, CellConfig(table="auto"))
    assert len(observe(one, CellConfig(table="none")).segments) == 1


def test_the_picture_draws_the_completed_side_apart_from_what_was_seen(hand) -> None:
    """The overview of a scan's plan draws the completed points in their own colour, as
    many as the scene marks unseen (up to the drawing's thinning), and says so in its
    legend; with ``hidden_side="none"`` there is no such entry."""
    from matplotlib.colors import to_rgb
    from matplotlib.figure import Figure

    from isfgrasp import render
    from isfgrasp._drawing import COMPLETED_RGB

    def overview(hidden_side: str) -> tuple[list[str], int, int]:
        _, _, scene, result = plan_scan(hand, hidden_side, samples=4)
        ax = Figure().add_subplot(projection="3d", computed_zorder=False)
        render.render_overview(ax, result, hand)
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        pale = sum(len(c.get_offsets()) for c in ax.collections
                   if hasattr(c, "get_facecolor") and len(c.get_facecolor())
                   and np.allclose(np.asarray(c.get_facecolor())[0, :3], to_rgb(COMPLETED_RGB)))
        unseen = (0 if scene.prepared.observed is None
                  else int(np.count_nonzero(~scene.prepared.observed)))
        return labels, pale, unseen

    labels, pale, unseen = overview("mirror")
    assert "hidden side, completed (not seen)" in labels and "object, seen" in labels
    assert unseen > 300 and pale == pytest.approx(unseen, rel=0.05)
    labels, pale, unseen = overview("none")
    assert "hidden side, completed (not seen)" not in labels and pale == 0 and unseen == 0
