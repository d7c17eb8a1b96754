"""The robot cell against independent truth: rendered depth views of boxes on a table."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import trimesh
from pykdtree.kdtree import KDTree

from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.camera import orbit_camera, render_depth, write_view
from isfgrasp.cell import CellConfig, CellConstraints, observe, open_joints, plan_cell
from isfgrasp.cli import main
from isfgrasp.errors import InputError, ObjectFormatError
from isfgrasp.fitting import FitResult
from isfgrasp.gripper import load_gripper
from isfgrasp.objects import ObjectData, PreparedObject
from isfgrasp.planner import PlanConfig, Planner
from isfgrasp.tabletop import fit_plane, height
from isfgrasp.views import preprocess_views, view_from_depth
from isfgrasp.visibility import SeenSpace, ViewDepth

TABLE = np.array([0.0, 0.0, 1.0, 0.0])
SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "grasps.schema.json"


@pytest.fixture(scope="module")
def gripper():
    return load_gripper(builtin_gripper_path("groove-r10"))


def box(extents, centre_xy=(0.0, 0.0)) -> trimesh.Trimesh:
    """A box resting on the table z = 0."""
    m = trimesh.creation.box(extents)
    m.apply_translation([centre_xy[0], centre_xy[1], extents[2] / 2])
    return m


def table_mesh(transform: np.ndarray | None = None) -> trimesh.Trimesh:
    t = trimesh.creation.box([0.5, 0.5, 0.02])
    t.apply_translation([0, 0, -0.01])
    if transform is not None:
        t.apply_transform(transform)
    return t


def view(meshes, azimuth: float, *, noise: float = 0.0005, seed: int = 0, size=(320, 240)):
    cam = orbit_camera([0, 0, 0.01], 0.4, 45, azimuth, width=size[0], height=size[1])
    return view_from_depth(render_depth(meshes, cam, noise_std=noise, seed=seed))


def top_down(rotation_closing_y: bool, centre: np.ndarray, gripper, q: np.ndarray,
             tilt_deg: float = 0.0) -> np.ndarray:
    """Base pose with the approach (base +z) pointing down, tilted about world y, and the
    closing axis (base x) along world y or x, the contact centre at ``centre``."""
    R0 = (np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]]) if rotation_closing_y
          else np.diag([1.0, -1.0, -1.0]))
    t = np.radians(tilt_deg)
    Ry = np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])
    T = np.eye(4)
    T[:3, :3] = Ry @ R0
    T[:3, 3] = centre - T[:3, :3] @ gripper.contact_center(q)
    return T


def test_table_plane_found_within_half_mm_and_half_degree() -> None:
    tilt = trimesh.transformations.rotation_matrix(np.radians(10), [1, 0, 0])
    part = box([0.04, 0.03, 0.02])
    part.apply_transform(tilt)
    v = view([table_mesh(tilt), part], 30.0, size=(640, 480))
    prep = preprocess_views([v])
    plane, inliers = fit_plane(prep.points, up_towards=v.viewpoint)
    true_n = tilt[:3, :3] @ [0.0, 0.0, 1.0]
    angle = np.degrees(np.arccos(np.clip(plane[:3] @ true_n, -1, 1)))
    assert angle < 0.5
    assert abs(plane[3]) < 0.0005  # the true plane passes through the origin
    # the part's points are not the table's
    on_part = height(np.append(true_n, 0.0), prep.points) > 0.004
    assert not np.any(inliers & on_part)


def test_no_plane_is_a_clear_error() -> None:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(3000, 3))
    sphere = 0.05 * d / np.linalg.norm(d, axis=1, keepdims=True)
    with pytest.raises(ObjectFormatError, match="no plane found"):
        fit_plane(sphere, band=0.0015)


def test_finger_in_the_shadow_of_a_box_is_unseen(gripper) -> None:
    part = box([0.02, 0.016, 0.024])
    v = view([table_mesh(), part], 0.0)  # camera on the +x side
    seen = SeenSpace([ViewDepth(v.points, v.viewpoint)])
    # independent truth: just behind the box is in its shadow, in front and above are not
    assert seen.hidden(np.array([[-0.013, 0.0, 0.01]]), tolerance=0.002)[0]
    assert seen.free(np.array([[0.02, 0.0, 0.01], [0.0, 0.0, 0.04]]), tolerance=0.002).all()
    q = gripper.upper.copy()
    cons = _constraints(gripper, [part], seen=seen)
    scene = _scene(gripper, [part])
    across_view = top_down(False, np.array([0.0, 0.0, 0.014]), gripper, q)
    depth, links = cons._unseen(scene, across_view, q)
    assert "finger_right" in links and depth > 0.002  # finger_right lies at -x, behind
    beside = top_down(True, np.array([0.0, 0.0, 0.014]), gripper, q)
    assert cons._unseen(scene, beside, q) == (0.0, ())


def test_grasps_resting_least_on_unseen_space_rank_first(gripper) -> None:
    """Two cameras on opposite sides of a box: some grasps have all three of contacts,
    approach and closed hand in seen space, others not; the ranking puts fewer risks (those
    and a close pass on the approach) first."""
    part = box([0.02, 0.016, 0.024])
    views = [view([table_mesh(), part], az) for az in (0.0, 180.0)]
    plan = plan_cell(gripper, views, CellConfig(plan=PlanConfig(samples=30, seed=1)))
    unseen = [g.placement.unseen_risk for g in plan.grasps]
    risk = [g.placement.risk for g in plan.grasps]
    assert len(set(unseen)) >= 2 and risk == sorted(risk)
    for g in plan.grasps:
        p = g.placement
        assert p.risk == p.unseen_risk + (p.path_gap < p.rank_gap) + p.fragile
        assert p.unseen_risk == ((not p.contact_seen.all()) + (p.path_unseen_depth > 0)
                                 + bool(p.unseen_links))
        assert p.in_unseen == (p.path_unseen_depth > 0 or bool(p.unseen_links))


def test_unseen_reject_returns_only_grasps_in_seen_space(gripper, caplog) -> None:
    part = box([0.02, 0.016, 0.024])
    v = view([table_mesh(), part], 0.0)
    cfg = CellConfig(plan=PlanConfig(samples=30, seed=1), unseen="reject")
    plan = plan_cell(gripper, [v], cfg)
    allow = plan_cell(gripper, [v], CellConfig(plan=PlanConfig(samples=30, seed=1)))
    assert all(not g.placement.in_unseen for g in plan.grasps)
    # the grasps dropped are exactly those the default ranks after, as entering unseen space
    dropped = sum(g.placement.in_unseen for g in allow.grasps)
    assert dropped > 0 and len(plan.grasps) == len(allow.grasps) - dropped
    # and a warning says how many went (with one view they may be all of them)
    assert f"dropped {dropped} of {len(allow.grasps)} grasps" in caplog.text
    for g in allow.grasps:
        p = g.placement
        assert p.ok and p.table_clearance >= cfg.table_clearance
        assert np.allclose(p.pregrasp[:3, 3], g.gripper2object[:3, 3] - 0.05 * p.approach)
        assert p.approach @ np.array([0, 0, -1.0]) >= np.cos(np.radians(45)) - 1e-6


def test_unheld_fallback_returns_grasps_that_fail_only_the_hold_check(gripper, caplog) -> None:
    # a grip force of 1 mN cannot hold a 7.7 g box (with friction 0.5 two opposed pads need
    # W / (2 mu) = 75 mN each): "drop" returns nothing, "fallback" the grasps that pass every
    # other test, with a warning, marked executable false in the file
    part = box([0.02, 0.016, 0.024])
    v = view([table_mesh(), part], 0.0)
    weak = PlanConfig(samples=30, seed=1, grip_force=0.001)
    assert plan_cell(gripper, [v], CellConfig(plan=weak, unheld="drop")).grasps == []
    with caplog.at_level("WARNING", logger="isfgrasp.cell_constraints"):
        plan = plan_cell(gripper, [v], CellConfig(plan=weak))
    assert plan.grasps and "no grasp passed the hold check" in caplog.text
    assert plan.executable == []
    # those that could hold at some force first, then those whose contacts were all seen
    key = [(not np.isfinite(g.hold_force), not g.placement.contact_seen.all())
           for g in plan.grasps]
    assert key == sorted(key)
    for g in plan.grasps:
        assert g.hold_force > weak.grip_force / weak.hold_safety
        assert g.executable(weak.min_coverage) and g.placement.ok
    # their pre-grasps, paths and unseen space were tested like any other grasp's: the
    # camera sees the box from +x, so a jaw closing across x puts a finger in its shadow
    assert any(g.placement.in_unseen for g in plan.grasps)
    from isfgrasp.cell import cell_document

    doc = cell_document(plan, gripper, object_path=None, scale=1.0, sources=["view"])
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    assert doc["scene"]["unheld"] == "fallback"
    assert doc["summary"]["executable"] == 0
    assert not any(e["executable"] for e in doc["grasps"])


def test_pregrasp_through_a_neighbour_is_rejected(gripper) -> None:
    target = box([0.02, 0.016, 0.024])
    neighbour = box([0.02, 0.04, 0.06], centre_xy=(0.045, 0.0))
    cons = _constraints(gripper, [target, neighbour])
    scene = _scene(gripper, [target, neighbour])
    q = np.array([0.013])
    qo = open_joints(gripper, q, 0.01)
    centre = np.array([0.0, 0.0, 0.02])
    tilted = top_down(True, centre, gripper, q, tilt_deg=40.0)
    a = tilted[:3, :3] @ [0.0, 0.0, 1.0]
    reason, _, _ = cons._path(scene, tilted, q, qo, a, seg=0)
    assert reason in ("the approach path collides", "the pre-grasp collides")
    straight = top_down(True, centre, gripper, q)
    reason, _, _ = cons._path(scene, straight, q, qo, straight[:3, :3] @ [0.0, 0.0, 1.0],
                              seg=0)
    assert reason is None


@pytest.mark.parametrize("gap_mm, clear", [(0.5, False), (1.6, True)])
def test_a_path_that_grazes_a_neighbour_is_rejected(gripper, gap_mm, clear) -> None:
    """The open hand comes straight down beside a tall neighbour whose face lies gap_mm
    beyond the hand's outermost point: within a 1 mm path clearance it is rejected."""
    target = box([0.02, 0.016, 0.024])
    q = np.array([0.013])
    qo = open_joints(gripper, q, 0.01)
    straight = top_down(True, np.array([0.0, 0.0, 0.02]), gripper, q)
    poses = gripper.table.link_poses(qo)
    outer = -np.inf
    for name, mesh in gripper.link_meshes.items():
        M = straight @ poses[gripper.table.link_index(name)]
        v = np.asarray(mesh.vertices) @ M[:3, :3].T + M[:3, 3]
        outer = max(outer, float(v[:, 1].max()))
    width = 0.01
    neighbour = box([0.03, width, 0.08], centre_xy=(0.0, outer + gap_mm * 1e-3 + width / 2))
    cons = _constraints(gripper, [target, neighbour], path_clearance=0.001)
    scene = _scene(gripper, [target, neighbour])
    reason, _, gap = cons._path(scene, straight, q, qo, straight[:3, :3] @ [0.0, 0.0, 1.0],
                                seg=0)
    if clear:
        assert reason is None
        # the least distance on the way is the neighbour's face beyond the hand's outermost
        # point (its surface samples lie on that face; 1 mm link samples)
        assert gap == pytest.approx(gap_mm * 1e-3, abs=0.0004)
    else:
        assert reason == "the approach path collides"
        assert gap == pytest.approx(gap_mm * 1e-3, abs=0.0004)


def _prism(theta_deg: float, h: float = 0.02, b: float = 0.011,
           length: float = 0.03) -> trimesh.Trimesh:
    """A prism along x on the table, ``2 b`` wide at its foot, its two long sides leaning
    in by ``theta_deg`` from the vertical."""
    t = b - h * np.tan(np.radians(theta_deg))
    yz = [(-b, 0.0), (b, 0.0), (t, h), (-t, h)]
    return trimesh.convex.convex_hull(np.array([(x, y, z) for x in (-length / 2, length / 2)
                                                for y, z in yz]))


@pytest.mark.parametrize("theta_deg, fragile", [(0.0, False), (16.0, False), (22.0, True)])
def test_a_hold_that_needs_more_friction_than_the_rank_friction_is_fragile(
        gripper, theta_deg, fragile) -> None:
    """Squeezed across two faces leaning in by theta, a part stays in the hand only while
    tan(theta) < mu (closed form): 22 degrees holds with the planner's friction 0.5
    (26.6 degrees) but not with the ranking's 0.35 (19.3 degrees)."""
    from isfgrasp.hold import finger_contacts, required_grip_force
    from isfgrasp.quality import settle

    part = _prism(theta_deg)
    scene = _scene(gripper, [part])
    cons = _constraints(gripper, [part], rank_friction=0.35)
    q = gripper.upper.copy()
    s = settle(scene.collider, top_down(True, np.array([0.0, 0.0, 0.01]), gripper, q), q)
    contacts = finger_contacts(scene.collider, s.gripper2object, s.joints,
                               distance=PlanConfig().contact_distance)
    assert required_grip_force(contacts, part.center_mass, 0.01 * 9.81, friction=0.5) < 5.0
    assert cons._fragile(contacts, 0) == fragile
    assert not _constraints(gripper, [part])._fragile(contacts, 0)  # the default: unchecked


def test_open_joints_widen_by_the_margin(gripper) -> None:
    q = np.array([0.009])
    qo = open_joints(gripper, q, 0.01)
    assert gripper.width(qo) - gripper.width(q) == pytest.approx(0.01, abs=2e-4)
    assert np.allclose(open_joints(gripper, np.array([0.014]), 0.01), gripper.upper)


@pytest.mark.parametrize("views", [1, 2])
def test_mass_of_a_segmented_box_within_ten_percent(views: int) -> None:
    part = box([0.04, 0.03, 0.02], centre_xy=(0.01, -0.005))
    clutter = box([0.02, 0.02, 0.02], centre_xy=(-0.06, 0.04))
    vs = [view([table_mesh(), part, clutter], 30.0 + 180.0 * k, seed=k) for k in range(views)]
    obs = observe(vs, CellConfig())
    assert len(obs.segments) == 2
    seg = min(obs.segments, key=lambda s: np.linalg.norm(s["centroid"][:2] - [0.01, -0.005]))
    assert seg["mass_kg"] == pytest.approx(1000 * 0.04 * 0.03 * 0.02, rel=0.10)
    assert np.linalg.norm(np.asarray(seg["com"]) - [0.01, -0.005, 0.01]) < 0.003
    assert obs.table is not None and abs(obs.table[3]) < 0.0005


@pytest.mark.parametrize("views", [1, 2])
def test_two_touching_bars_in_an_l_weigh_as_the_two(views: int) -> None:
    # one segment (they touch), weighed as the sum of the bars: the convex hull of the L
    # would more than double it
    a = box([0.06, 0.012, 0.012], centre_xy=(0.0, 0.0))
    b = box([0.012, 0.06, 0.012], centre_xy=(0.036, 0.024))
    vs = [view([table_mesh(), a, b], 30.0 + 180.0 * k, seed=k, size=(640, 480))
          for k in range(views)]
    obs = observe(vs, CellConfig())
    assert len(obs.segments) == 1
    true = 1000 * (a.volume + b.volume)
    assert obs.segments[0]["mass_kg"] == pytest.approx(true, rel=0.10)
    com = (a.volume * a.center_mass + b.volume * b.center_mass) / (a.volume + b.volume)
    assert np.linalg.norm(np.asarray(obs.segments[0]["com"]) - com) < 0.003


def test_cli_plans_a_view_with_negative_viewpoint_numbers(tmp_path: Path) -> None:
    part = box([0.02, 0.016, 0.024])
    cam = orbit_camera([0, 0, 0.01], 0.4, 45, 90.0, width=320, height=240)
    img = render_depth([table_mesh(), part], cam, noise_std=0.0005)
    pcd = write_view(tmp_path / "view.pcd", img)
    out = tmp_path / "g.json"
    # azimuth 90: the camera's x is about -1e-17; written in exponent notation it must be
    # read as a number, not as an option
    vp = [f"{x:.6e}" for x in cam.position]
    vp[0] = f"{-abs(cam.position[0]) - 1e-9:.3e}"
    assert vp[0].startswith("-") and "e-" in vp[0]
    code = main(["plan", str(pcd), "--gripper", "groove-r10", "--viewpoint", *vp,
                 "--table", "auto", "--samples", "10", "-o", str(out)])
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "isfgrasp.grasps/2"
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    assert np.allclose(doc["scene"]["table"], TABLE, atol=1e-3)
    assert len(doc["scene"]["segments"]) == 1
    for g in doc["grasps"]:
        assert np.asarray(g["pregrasp_pose"]).shape == (4, 4)
        assert set(g["contact_seen"]) == {"finger_left", "finger_right"}
    assert doc["scene"]["completion"] == "ridge"
    assert doc["scene"]["normal_fit"] == "quadric"
    assert doc["scene"]["segments"][0]["completed_points"] > 0
    out2 = tmp_path / "g2.json"
    assert main(["plan", str(pcd), "--gripper", "groove-r10", "--viewpoint", *vp,
                 "--table", "auto", "--samples", "4", "--completion", "none",
                 "--normal-fit", "plane", "-o", str(out2)]) == 0
    doc2 = json.loads(out2.read_text())
    jsonschema.validate(doc2, json.loads(SCHEMA.read_text()))
    assert doc2["scene"]["completion"] == "none"
    assert doc2["scene"]["normal_fit"] == "plane"
    assert doc2["scene"]["segments"][0]["completed_points"] == 0


def test_cli_bad_clouds_exit_2_with_one_line(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    cam = orbit_camera([0, 0, 0.01], 0.4, 45, 0.0, width=160, height=120)
    only_table = write_view(tmp_path / "table.pcd", render_depth([table_mesh()], cam))
    out = tmp_path / "g.json"
    out.write_text("keep me")
    code = main(["plan", str(only_table), "--gripper", "groove-r10", "--table", "auto",
                 "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "shows no part" in err and len(err.splitlines()) == 1
    assert out.read_text() == "keep me"
    nan = tmp_path / "nan.pcd"
    nan.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\n"
                   "HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\nnan nan nan\n"
                   "nan nan nan\n")
    code = main(["plan", str(nan), "--gripper", "groove-r10", "--table", "auto", "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and str(nan) in err and len(err.splitlines()) == 1
    assert out.read_text() == "keep me"


# -- helpers: a cell scene straight from mesh samples (every point seen)


def _samples(meshes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pts, nrm, lab = [], [], []
    for i, m in enumerate(meshes):
        p, f = trimesh.sample.sample_surface_even(m, 4000, radius=0.0008, seed=i)
        keep = p[:, 2] > 0.0005
        pts.append(p[keep])
        nrm.append(m.face_normals[f][keep])
        lab.append(np.full(keep.sum(), i))
    return np.concatenate(pts), np.concatenate(nrm), np.concatenate(lab)


def _scene(gripper, meshes):
    pts, nrm, _ = _samples(meshes)
    data = ObjectData(None, 1.0, pts, nrm, None)
    return Planner(gripper, PlanConfig()).scene(PreparedObject(data, pts, nrm, 0.0015),
                                                mass=0.01, com=pts.mean(axis=0))


def _constraints(gripper, meshes, seen=None, **config):
    pts, _, lab = _samples(meshes)
    return CellConstraints(gripper, CellConfig(**config), table=TABLE,
                           approach=np.array([0, 0, -1.0]),
                           seen=seen, points=pts, labels=lab,
                           observed=np.ones(len(pts), dtype=bool),
                           masses=[(0.01, pts.mean(axis=0))] * len(meshes))


def _lying_cylinder(r: float = 0.010, length: float = 0.08) -> trimesh.Trimesh:
    cyl = trimesh.creation.cylinder(radius=r, height=length, sections=96)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    cyl.apply_translation([0, 0, r])
    return cyl


def test_ridge_completion_puts_the_far_side_of_a_lying_cylinder_on_it() -> None:
    """A cylinder (R 10 mm) lying along x, seen by one camera across it: the completed
    hidden side lies on the true surface (closed form |sqrt(y^2 + (z-R)^2) - R|) and covers
    most of the far side the camera did not see, 3-12 mm up, where a jaw takes it."""
    r = 0.010
    cyl = _lying_cylinder(r)
    ob = observe([view([cyl, table_mesh()], 90.0, size=(640, 480))],
                 CellConfig(table=TABLE, completion="ridge"))
    done = ob.points[~ob.observed]
    err = np.abs(np.hypot(done[:, 1], done[:, 2] - r) - r)
    assert len(done) > 200
    assert np.median(err) < 0.0006 and np.percentile(err, 95) < 0.0015
    pts, _ = trimesh.sample.sample_surface_even(cyl, 6000, seed=1)
    far = pts[(ob.seen.excess(pts) > 0.003) & (pts[:, 2] > 0.003) & (pts[:, 2] < 0.012)
              & (np.abs(pts[:, 0]) < 0.03)]
    assert len(far) > 300
    d, _ = KDTree(done).query(far, k=1)
    assert np.mean(d < 0.002) > 0.5


def test_ridge_completion_keeps_the_far_side_out_of_the_part() -> None:
    """The ridge is the top of the parabola fitted to the cross-section's crest, not the
    middle of the seen part of it (the far slope is seen at a grazing angle and thinned):
    95 % of the completed far side of the lying cylinder lies less than 1 mm inside it."""
    r = 0.010
    ob = observe([view([_lying_cylinder(r), table_mesh()], 90.0, size=(640, 480))],
                 CellConfig(table=TABLE, completion="ridge"))
    done = ob.points[~ob.observed]
    signed = np.hypot(done[:, 1], done[:, 2] - r) - r  # < 0 inside
    assert len(done) > 200
    assert np.percentile(signed, 5) > -0.001


def test_parabola_vertex_finds_the_top_of_a_circle_from_a_one_sided_window() -> None:
    """The top of a circle's cap (R 10 mm, centre at t = 2 mm) from points 6 mm to one
    side and 7 mm to the other: within 0.05 mm (the cap is nearly a parabola); a valley,
    a line and too few points give NaN."""
    from isfgrasp.completion import _parabola_vertex

    t = np.linspace(-0.004, 0.009, 40)
    cap = np.sqrt(0.010 ** 2 - (t - 0.002) ** 2)
    rows = np.stack([t, t, t, t])
    h = np.stack([cap, -cap, 0.3 * t, cap])
    mask = np.ones(rows.shape, dtype=bool)
    mask[3, 5:] = False  # five points
    v = np.array([_parabola_vertex(rows[i:i + 1], h[i], mask[i:i + 1])[0] for i in range(4)])
    assert abs(v[0] - 0.002) < 5e-5
    assert np.all(np.isnan(v[1:]))


def test_completion_adds_nothing_inside_a_part_two_cameras_see() -> None:
    """Two cameras on either side of the lying cylinder see all of it above the table:
    a reflection that faces a camera and lies behind what that camera saw would be a
    surface the camera had to see, so it is inside the part and is not kept (nothing
    completed lies more than 1.5 mm inside)."""
    r = 0.010
    cyl = _lying_cylinder(r)
    for azimuths in ((90.0, 270.0), (30.0, 210.0)):
        ob = observe([view([cyl, table_mesh()], a, size=(640, 480)) for a in azimuths],
                     CellConfig(table=TABLE, completion="ridge"))
        done = ob.points[~ob.observed]
        signed = np.hypot(done[:, 1], done[:, 2] - r) - r
        assert np.all(signed > -0.0015), (azimuths, np.sort(signed)[:5])


def test_a_view_that_sees_no_part_is_an_error_or_left_out(caplog) -> None:
    """Two views, the second of the bare table: by default that is an error naming the
    field (a wrong camera pose is likely); with ``blind_views="skip"`` the part is found
    from the first view alone, with a warning. A table alone is ``NoPartSeen``."""
    from isfgrasp.errors import NoPartSeen

    cyl = _lying_cylinder(0.010)
    seen = view([cyl, table_mesh()], 90.0)
    bare = view([table_mesh()], 270.0)
    with pytest.raises(NoPartSeen, match="sees no part"):
        observe([seen, bare], CellConfig(table=TABLE))
    with caplog.at_level("WARNING"):
        ob = observe([seen, bare], CellConfig(table=TABLE, blind_views="skip"))
    assert "view 1" in caplog.text and "sees no part" in caplog.text
    assert len(ob.segments) == 1
    only = observe([seen], CellConfig(table=TABLE))
    assert ob.segments[0]["points"] == only.segments[0]["points"]
    with pytest.raises(NoPartSeen):
        observe([bare], CellConfig(table=TABLE))


def test_a_stray_reflection_is_not_kept() -> None:
    """Reflections where no camera saw (no views): a 1.5 mm grid patch is kept whole, a
    point 10 mm from it and a pair of points are not (each has fewer than three others
    within three spacings)."""
    from pykdtree.kdtree import KDTree as PyKDTree

    from isfgrasp.completion import _hidden_reflections
    from isfgrasp.visibility import SeenSpace

    g = np.stack(np.meshgrid(np.arange(8), np.arange(8)), -1).reshape(-1, 2) * 0.0015
    patch = np.c_[g, np.full(len(g), 0.01)]
    stray = np.array([[0.03, 0.0, 0.01], [0.0, 0.03, 0.01], [0.0015, 0.03, 0.01]])
    refl = np.vstack([patch, stray])
    normals = np.tile([0.0, 0.0, 1.0], (len(refl), 1))
    far = PyKDTree(np.array([[1.0, 1.0, 1.0]]))
    kept, _ = _hidden_reflections(refl, normals, far, TABLE, SeenSpace([]), 0.0015, 0.002,
                                  True)
    np.testing.assert_array_equal(kept, patch)


def test_ridge_completion_adds_no_wall_inside_a_part_seen_end_on() -> None:
    """Seen along its axis the cylinder's top runs beyond the 4 cm window: that
    cross-section has no middle, and the end cap is not reflected into the part (what is
    completed lies within 2 mm of the surface)."""
    r = 0.010
    ob = observe([view([_lying_cylinder(r), table_mesh()], 0.0, size=(640, 480))],
                 CellConfig(table=TABLE, completion="ridge"))
    done = ob.points[~ob.observed]
    err = np.abs(np.hypot(done[:, 1], done[:, 2] - r) - r)
    inside_ends = np.abs(done[:, 0]) < 0.038
    assert np.all(err[inside_ends] < 0.002)


def test_start_rotations_are_rotations_with_the_approach_in_the_cone(gripper) -> None:
    """Every start orientation is a rotation whose approach axis lies in the cone about
    the approach direction, the directions fill the cone's cap uniformly (the mean of
    cos(angle) is the cap's, (1 + cos 45) / 2) and the roll about them is uniform."""
    cfg = CellConfig(table=TABLE, approach_cone_deg=45.0)
    cons = CellConstraints(gripper, cfg, table=TABLE, approach=np.array([0.0, 0.0, -1.0]),
                           seen=None, points=np.zeros((1, 3)),
                           labels=np.zeros(1, dtype=np.int64),
                           observed=np.ones(1, dtype=np.bool_), masses=[(0.01, np.zeros(3))])
    R = cons.start_rotations(np.random.default_rng(0), 4000)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    axis = np.asarray(gripper.approach, dtype=np.float64)
    a = R @ (axis / np.linalg.norm(axis))
    cos = -a[:, 2]
    assert cos.min() >= np.cos(np.radians(45.0)) - 1e-12
    assert np.mean(cos) == pytest.approx((1 + np.cos(np.radians(45.0))) / 2, abs=0.01)
    # the roll: the closing axis's direction about the approach, uniform on the circle
    c = R @ np.array([1.0, 0.0, 0.0])
    ang = np.arctan2(c[:, 1], c[:, 0])
    hist, _ = np.histogram(ang, bins=8, range=(-np.pi, np.pi))
    assert hist.min() > 0.8 * len(ang) / 8


def _leaning_block(theta_deg: float, h: float = 0.02, b: float = 0.011,
                   length: float = 0.03) -> trimesh.Trimesh:
    """A block standing on the table, its face at ``y = -b`` upright and across x, the
    opposite face turned about the vertical by ``theta_deg`` (through ``(0, b)``)."""
    t = np.tan(np.radians(theta_deg))
    xy = [(-length / 2, -b), (length / 2, -b), (length / 2, b + t * length / 2),
          (-length / 2, b - t * length / 2)]
    return trimesh.convex.convex_hull(np.array([(x, y, z) for x, y in xy for z in (0.0, h)]))


@pytest.mark.parametrize("theta_deg", [10.0, 20.0])
def test_a_finger_on_a_face_turned_past_the_friction_angle_pushes_sideways(
        gripper, theta_deg) -> None:
    """The jaw closes across y on a block whose one face is turned by theta about the
    vertical: that finger's contacts lean by theta in the table's plane, the other's by 0.
    With friction 0.3 (a friction angle of 16.7 degrees) both grasps hold, but at 20
    degrees a finger touching first pushes the block sideways, and with ``rank_push`` the
    grasp counts one more risk."""
    from isfgrasp.closing import push_lean
    from isfgrasp.quality import settle

    part = _leaning_block(theta_deg)
    scene = _scene(gripper, [part])
    q = gripper.upper.copy()
    s = settle(scene.collider, top_down(True, np.array([0.0, 0.0, 0.013]), gripper, q), q)
    pc = PlanConfig(friction=0.3)
    fit = FitResult(s.gripper2object, s.joints, 0.0, True, 0, np.zeros((0, 4)))
    grasp = Planner(gripper, pc).evaluate(scene, s.gripper2object, s.joints, fit=fit)
    assert grasp.collision_free and grasp.hold_force < 5.0
    assert grasp.contacts is not None and all(len(p) for p in grasp.contacts.points)
    lean = np.sort(np.degrees(push_lean(grasp.contacts, TABLE[:3])))
    assert lean == pytest.approx([0.0, theta_deg], abs=1.0)
    for flag in (True, False):
        cons = _constraints(gripper, [part], plan=pc, rank_push=flag)
        pl = cons.check(scene, grasp).placement
        assert pl.sideways == (flag and theta_deg > 16.7)
        assert pl.risk == (int(pl.sideways) + pl.unseen_risk + int(pl.path_gap < pl.rank_gap)
                           + int(pl.shift_fragile))


@pytest.mark.parametrize("shift_mm", [0.0, 5.0, 8.0, 10.0])
def test_a_short_cylinder_held_off_the_pads_middle_sits_at_its_end(gripper,
                                                                    shift_mm) -> None:
    """A cylinder (R 10 mm, 10 mm long) lying along x in the grooves, the pads' middle
    ``shift`` along x from its middle: the fingers touch it where the pad and the cylinder
    overlap, so the contacts' centroid is the overlap's middle (closed form), measured in
    the pad's half-length; past 3/4 of it the part sits at the pad's end."""
    from isfgrasp.closing import PAD_END, pad_offsets
    from isfgrasp.hold import finger_contacts
    from isfgrasp.quality import settle

    r, length, shift = 0.010, 0.010, shift_mm * 1e-3
    part = _lying_cylinder(r, length)
    scene = _scene(gripper, [part])
    q = gripper.upper.copy()
    s = settle(scene.collider, top_down(True, np.array([shift, 0.0, r]), gripper, q), q)
    contacts = finger_contacts(scene.collider, s.gripper2object, s.joints,
                               distance=PlanConfig().contact_distance)
    assert all(len(p) > 5 for p in contacts.points)
    # the pads' half-length along the groove (base y, world x here), from the patch meshes
    half = [float(np.ptp(f.patch.vertices[:, 1])) / 2 for f in gripper.fingers]
    lo, hi = max(-length / 2, shift - half[0]), min(length / 2, shift + half[0])
    expected = abs((lo + hi) / 2 - shift) / half[0]
    got = pad_offsets(gripper, s.gripper2object, s.joints, contacts)
    assert got == pytest.approx([expected, expected], abs=0.06)
    assert bool(np.any(got > PAD_END)) == (expected > PAD_END)


def test_the_closing_flags_count_in_the_risk_and_the_file_says_so(gripper) -> None:
    """With ``rank_push`` and ``rank_pad_end`` the grasps file records both flags per grasp
    and both settings in its scene; each grasp's risk is the sum of what it counts."""
    from isfgrasp.cell import cell_document

    v = view([table_mesh(), box([0.03, 0.016, 0.02])], 30.0)
    cfg = CellConfig(plan=PlanConfig(samples=20, seed=2), rank_push=True, rank_pad_end=True)
    plan = plan_cell(gripper, [v], cfg)
    assert any(g.placement.sideways for g in plan.grasps)
    assert any(g.placement.pad_end for g in plan.grasps)
    doc = cell_document(plan, gripper, object_path=None, scale=1.0, sources=["view"])
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    assert doc["scene"]["rank_push"] is True and doc["scene"]["rank_pad_end"] is True
    for g, e in zip(plan.grasps, doc["grasps"], strict=True):
        pl = g.placement
        assert e["push_sideways"] == pl.sideways and e["pad_end"] == pl.pad_end
        assert e["shift_fragile"] == pl.shift_fragile
        assert e["risk"] == (pl.unseen_risk + int(pl.path_gap < pl.rank_gap)
                             + int(pl.fragile) + int(pl.sideways) + int(pl.pad_end)
                             + int(pl.shift_fragile))


@pytest.mark.parametrize(("length_mm", "overlap_mm", "fragile"),
                         [(40.0, None, False), (10.0, 1.5, True)])
def test_a_grasp_that_a_shift_along_the_pad_takes_off_the_part_is_marked(
        gripper, length_mm, overlap_mm, fragile) -> None:
    """A cylinder (R 10 mm) lying along x in the grooves. Long (40 mm) and held in its
    middle, a 6 mm shift either way along the pad meets the same section: it still holds.
    Short (10 mm, ends at +-5 mm) and held with the pads overlapping only its last 1.5 mm:
    shifted 6 mm outward the fingers end 4.5 mm past it, farther than any finger sample
    counts as touching (``collision.NEAR``, 3 mm), so nothing holds it. (A 3 mm shift
    leaves the fingers' ends within reach of its rim, which the contact model counts.)"""
    from isfgrasp.quality import settle

    r = 0.010
    half = [float(np.ptp(f.patch.vertices[:, 1])) / 2 for f in gripper.fingers]
    assert half[0] == pytest.approx(half[1]) and half[0] > 0.005
    # the pads span centre +- half; against the cylinder's end at +L/2 they overlap
    # L/2 - (centre - half)
    centre = 0.0 if overlap_mm is None else length_mm / 2e3 + half[0] - overlap_mm * 1e-3
    part = _lying_cylinder(r, length_mm * 1e-3)
    scene = _scene(gripper, [part])
    q = gripper.upper.copy()
    # the grooves' middle 2 mm above the axis, so the fingertips clear the table by 1 mm
    s = settle(scene.collider, top_down(True, np.array([centre, 0.0, r + 0.002]), gripper,
                                        q), q)
    fit = FitResult(s.gripper2object, s.joints, 0.0, True, 0, np.zeros((0, 4)))
    grasp = Planner(gripper, PlanConfig()).evaluate(scene, s.gripper2object, s.joints,
                                                    fit=fit)
    assert grasp.collision_free and grasp.hold_force < PlanConfig().max_hold_force
    on = _constraints(gripper, [part], rank_shift=0.006).check(scene, grasp).placement
    off = _constraints(gripper, [part], rank_shift=0.0).check(scene, grasp).placement
    assert on.ok and off.ok, on.reason  # every other test passed: the shift test ran
    assert on.shift_fragile == fragile and not off.shift_fragile
    assert on.risk == off.risk + int(fragile)


def test_an_approach_from_under_the_table_is_refused_before_any_work(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # --approach 0 0 1 moves the hand up, away from the table z = 0: no direction of the
    # 45 degree cone comes down onto it (before: planned, "no executable grasp")
    cam = orbit_camera([0, 0, 0.01], 0.4, 45, 0.0, width=160, height=120)
    pcd = write_view(tmp_path / "view.pcd",
                     render_depth([table_mesh(), box([0.02, 0.016, 0.024])], cam))
    out = tmp_path / "g.json"
    out.write_text("keep me")
    for table in (["auto"], ["0", "0", "1", "0"]):
        code = main(["plan", str(pcd), "--gripper", "groove-r10", "--table", *table,
                     "--approach", "0", "0.3", "1", "--samples", "4", "-o", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert "--approach" in err[0] and "away from the table" in err[0], err
        assert "--approach 0 0 -1" in err[0], err
        assert out.read_text() == "keep me"
    # sideways, within reach of the cone: planned
    cfg = CellConfig(table=tuple(TABLE), approach=(1.0, 0.0, 0.0), approach_cone_deg=45)
    from isfgrasp.cell import _approach

    np.testing.assert_allclose(_approach(cfg, TABLE), [1.0, 0.0, 0.0])
    with pytest.raises(InputError, match="away from the table"):
        _approach(CellConfig(approach=(1.0, 0.0, 0.1), approach_cone_deg=5), TABLE)


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("approach_cone_deg", 200.0, "[0, 180]"), ("pregrasp_distance", -1.0, ">= 0"),
    ("unseen", "maybe", "'allow' or 'reject'"), ("rank_friction", 0.9, "(0, 0.5]")])
def test_a_cell_setting_out_of_range_names_its_range(field: str, value, allowed: str) -> None:
    with pytest.raises(InputError) as err:
        CellConfig(**{field: value}).validate()
    assert err.value.field == f"CellConfig.{field}"
    assert allowed in err.value.fix, err.value.fix


def test_a_view_registered_off_the_others_table_is_warned_about(caplog) -> None:
    import dataclasses

    part = box([0.02, 0.016, 0.024])
    a, b = view([table_mesh(), part], 0.0), view([table_mesh(), part], 180.0)
    observe([a, b], CellConfig(table="auto"))
    assert "its table lies" not in caplog.text
    # the second camera's pose 5 mm off in height: its table (and part) 5 mm up
    up = dataclasses.replace(b, points=b.points + [0.0, 0.0, 0.005],
                             viewpoint=b.viewpoint + [0.0, 0.0, 0.005])
    observe([a, up], CellConfig(table=tuple(TABLE)))
    assert "view 1 (no file): its table lies 5.0 mm above the support plane" in caplog.text


def test_a_mesh_on_a_table_is_recorded_in_its_own_frame_with_nothing_completed(
        gripper) -> None:
    from isfgrasp.cell import cell_document, plan_on_table
    from isfgrasp.objects import object_from_mesh

    plan = plan_on_table(gripper, object_from_mesh(box([0.02, 0.016, 0.024])), TABLE,
                         CellConfig(plan=PlanConfig(samples=4)))
    doc = cell_document(plan, gripper, sources=["part.stl"])
    jsonschema.validate(doc, json.loads(SCHEMA.read_text()))
    assert doc["scene"]["viewpoints"] == [] and doc["scene"]["completion"] == "none"
    assert "clouds" not in doc["object"]["frame"]
    assert doc["object"]["frame"].startswith("object file coordinates after scale")


@pytest.mark.parametrize(("lift", "said"), [(0.0, None), (0.01, "10.0 mm above"),
                                            (-0.004, "4.0 mm below")])
def test_a_mesh_not_touching_the_table_given_is_warned_about(
        tmp_path: Path, caplog, lift: float, said: str | None) -> None:
    part = box([0.02, 0.016, 0.024])
    part.apply_translation([0.0, 0.0, lift])
    mesh = tmp_path / "part.stl"
    part.export(mesh)
    assert main(["plan", str(mesh), "--table", "0", "0", "1", "0", "--gripper", "groove-r10",
                 "--samples", "2", "-o", str(tmp_path / "g.json")]) == 0
    if said is None:
        assert "lowest point" not in caplog.text
    else:
        assert f"its lowest point is {said} the table" in caplog.text
