"""MuJoCo lift-and-shake test (``isfgrasp.sim``): decomposition, model, physics, report.

The physics tests grasp a cylinder (R 10 mm, 40 mm long, axis along object x, 1000 kg/m^3)
with the built-in ``groove-r10`` gripper (R 10 mm groove along the finger width):

- aligned: groove along the cylinder axis, hand above it; gravity pushes the cylinder
  into the grooves' lower halves, so a small grip holds it;
- crossed: groove across the cylinder (hand at its end, approach along the axis, groove
  axis vertical); the cylinder touches the groove rims and only friction holds it, so the
  minimum grip is W / (2 mu) per finger.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from isfgrasp.errors import GraspFileError, InputError, MissingExtraError, ObjectFormatError
from isfgrasp.frames import make_pose, quaternion_xyzw_from_matrix

mujoco = pytest.importorskip("mujoco")

from isfgrasp.builtin import builtin_gripper_path  # noqa: E402
from isfgrasp.gripper import Gripper, load_gripper  # noqa: E402
from isfgrasp.sim import (  # noqa: E402
    SimConfig,
    build_model,
    convex_fill,
    decompose,
    report_dict,
    run_lift_test,
    simulate_grasps,
    write_sim_report,
)
from isfgrasp.sim.mjcf import link_parents  # noqa: E402
from isfgrasp.sim.trial import run_trial, setup_grasp  # noqa: E402

RADIUS, LENGTH = 0.010, 0.040

# ------------------------------------------------------------------------------ builders


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Decomposition cache for this module (``$ISFGRASP_CACHE/coacd`` in the CLI test)."""
    return tmp_path_factory.mktemp("sim-cache") / "coacd"


@pytest.fixture(scope="module")
def groove(cache: Path) -> Gripper:
    return load_gripper(builtin_gripper_path("groove-r10", cache_dir=cache.parent / "grippers"))


def cylinder() -> trimesh.Trimesh:
    """R 10 mm x 40 mm cylinder centred at the origin, axis along x."""
    # 50 sections: a facet, not an edge, faces the groove rims at y = +-R
    mesh = trimesh.creation.cylinder(radius=RADIUS, height=LENGTH, sections=50)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return mesh


def groove_geometry(g: Gripper) -> tuple[float, float, float]:
    """(groove axis x, inner face x, pad centre z) of finger 0 in its link frame."""
    f = g.fingers[0]
    p = f.patch.vertices
    dz = p[:, 2] - f.centroid[2]
    axis_x = float(np.median(p[:, 0] - np.sqrt(np.maximum(0.010**2 - dz**2, 0.0))))
    return axis_x, float(p[:, 0].min()), float(f.centroid[2])


def aligned_grasp(g: Gripper) -> tuple[np.ndarray, np.ndarray]:
    """Hand above the cylinder, groove along its axis, grooves on its surface."""
    axis_x, _, zc = groove_geometry(g)
    R = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])  # hand y = object x, z = down
    return make_pose(R, -R @ [0, 0, zc]), np.array([-axis_x])


def crossed_grasp(g: Gripper) -> tuple[np.ndarray, np.ndarray]:
    """Hand at the cylinder's end, groove across it, rims on its surface."""
    _, face_x, zc = groove_geometry(g)
    R = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])  # hand z = object x, y = up
    return make_pose(R, -R @ [0, 0, zc]), np.array([RADIUS - face_x])


def entry(rank: int, pose: np.ndarray, q: np.ndarray, g: Gripper) -> dict[str, object]:
    return {"rank": rank, "pose": pose.tolist(), "position": pose[:3, 3].tolist(),
            "quaternion_xyzw": quaternion_xyzw_from_matrix(pose).tolist(),
            "joints": dict(zip(g.joint_names, q.tolist(), strict=True)), "width": 2 * q[0],
            "fit_error_mm": 0.0, "coverage": {}, "collision_free": True, "cluster": 0,
            "sample": rank}


def grasps_doc(g: Gripper, object_path: Path, grasps: list[tuple[np.ndarray, np.ndarray]]
               ) -> dict[str, object]:
    return {"format": "isfgrasp.grasps/1",
            "object": {"path": str(object_path), "scale": 1.0},
            "gripper": {"name": g.name, "path": str(g.path), "builtin": None},
            "grasps": [entry(i + 1, T, q, g) for i, (T, q) in enumerate(grasps)]}


@pytest.fixture(scope="module")
def cylinder_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("objects") / "cylinder.stl"
    cylinder().export(path)
    return path


@pytest.fixture(scope="module")
def model(groove: Gripper, cache: Path):  # type: ignore[no-untyped-def]
    return build_model(groove, cylinder(), cache=str(cache))


# ---------------------------------------------------------------------- import / extras


def test_import_does_not_load_mujoco() -> None:
    code = ("import sys, isfgrasp, isfgrasp.sim; isfgrasp.sim.SimConfig; "
            "print('mujoco' in sys.modules, 'coacd' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "False"]


def test_missing_mujoco_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    from isfgrasp.sim._deps import require_coacd, require_mujoco

    monkeypatch.setitem(sys.modules, "mujoco", None)
    monkeypatch.setitem(sys.modules, "coacd", None)
    with pytest.raises(MissingExtraError, match=r"isfgrasp\[sim\]"):
        require_mujoco()
    with pytest.raises(MissingExtraError, match="coacd"):
        require_coacd()


# -------------------------------------------------------------------------- decomposition


def test_groove_keeps_its_shape(groove: Gripper, cache: Path) -> None:
    for f in groove.fingers:
        mesh = groove.link_meshes[f.link]
        hull = mesh.convex_hull
        hull_fill = convex_fill(mesh, [(hull.vertices, hull.faces)], f.patch.vertices)
        assert hull_fill > 0.5e-3  # the plain hull fills the 4 mm deep groove
        dec = decompose(mesh, region_points=f.patch.vertices, cache=str(cache))
        assert dec.passed and dec.fill_m <= 1e-4
        assert len(dec.parts) > 1
        # exact cross-check: points on the parts near the patch, signed distance to the mesh
        rng = np.random.default_rng(0)
        points = []
        for v, faces in dec.parts:
            part = trimesh.Trimesh(v, faces, process=False)
            p, _ = trimesh.sample.sample_surface(part, 4000, seed=int(rng.integers(1 << 30)))
            near = np.linalg.norm(p[:, None] - f.patch.vertices[None], axis=2).min(1) < 2e-3
            points.append(p[near][:40])
        outside = -trimesh.proximity.signed_distance(mesh, np.vstack(points))  # > 0 outside
        assert outside.max() <= 1e-4, outside.max()
        again = decompose(mesh, region_points=f.patch.vertices, cache=str(cache))
        assert len(again.parts) == len(dec.parts)
        for (v1, f1), (v2, f2) in zip(dec.parts, again.parts, strict=True):
            assert np.array_equal(v1, v2) and np.array_equal(f1, f2)


def bumpy_sphere() -> trimesh.Trimesh:
    """R 20 mm sphere with +-0.8 mm bumps: its convex hull bridges every dip."""
    base = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    u = np.asarray(base.vertices)
    bump = 1.0 + 0.04 * np.sin(6 * np.arctan2(u[:, 1], u[:, 0])) * np.sin(6 * np.arccos(u[:, 2]))
    return trimesh.Trimesh(u * (0.02 * bump)[:, None], base.faces)


def test_shell_keeps_a_bumpy_surface_exactly(tmp_path: Path) -> None:
    from isfgrasp.sim.decomposition import _inside, _SurfaceProbe

    mesh = bumpy_sphere()
    surface, _ = trimesh.sample.sample_surface(mesh, 40000, seed=1)
    region = surface[surface[:, 2] > 0.016]  # a cap: where a finger would touch
    hull = mesh.convex_hull
    assert convex_fill(mesh, [(hull.vertices, hull.faces)], region) > 3e-4
    dec = decompose(mesh, region_points=region, thresholds=(), cache=str(tmp_path))
    assert dec.method.endswith("+shell") and dec.passed and dec.fill_m <= 1e-4
    shelled = _SurfaceProbe(mesh, region, radius=0.003, spacing=1e-4, seed=0).face_ids
    # convex bumps share prisms: far fewer parts than triangles kept
    assert len(dec.parts) < 0.5 * len(shelled)
    cap_faces = np.flatnonzero(mesh.triangles_center[:, 2] > 0.017)

    def inside_any(points: np.ndarray) -> np.ndarray:
        return np.any([_inside(p, points) for p in dec.parts], axis=0)

    # independent check on the original triangles of the cap: just below the surface is
    # solid, 0.1 mm above it is free (no part bridges a dip), to the triangles
    p, fi = trimesh.sample.sample_surface(mesh.submesh([cap_faces], append=True), 3000, seed=2)
    n = mesh.submesh([cap_faces], append=True).face_normals[fi]
    assert inside_any(p - 2e-5 * n).all()
    assert not inside_any(p + 1e-4 * n).any()
    # exact cross-check as for the groove: part points near the cap never stick out
    rng = np.random.default_rng(0)
    points = []
    for v, faces in dec.parts:
        q, _ = trimesh.sample.sample_surface(trimesh.Trimesh(v, faces, process=False), 200,
                                             seed=int(rng.integers(1 << 30)))
        points.append(q[q[:, 2] > 0.018])
    outside = -trimesh.proximity.signed_distance(mesh, np.vstack(points))
    assert outside.max() <= 1e-4, outside.max()
    # away from the region the solid is still there (the hull, only pushed back at the cap)
    far = surface[surface[:, 2] < -0.01]
    far_n = far / np.linalg.norm(far, axis=1, keepdims=True)
    assert inside_any(far - 2e-5 * far_n).all()


def two_boxes() -> trimesh.Trimesh:
    """Two 10 mm cubes 10 mm apart along x (x in [0, 10] and [20, 30] mm)."""
    a = trimesh.creation.box(extents=[0.01] * 3)
    a.apply_translation([0.005, 0.005, 0.005])
    b = a.copy()
    b.apply_translation([0.02, 0.0, 0.0])
    return trimesh.util.concatenate([a, b])


def test_a_hull_that_fills_the_grippers_space_does_not_pass(tmp_path: Path) -> None:
    mesh = two_boxes()
    grid = np.stack(np.meshgrid(np.linspace(0.001, 0.009, 9), np.linspace(0.001, 0.009, 9)),
                    axis=-1).reshape(-1, 2)
    outer = np.column_stack([np.zeros(len(grid)), grid])  # face x = 0 of the first cube
    # the hull is exact on that face ...
    plain = decompose(mesh, region_points=outer, thresholds=(), shell=False, cache=False)
    assert plain.method == "hull" and plain.passed
    # ... but fills the gap between the cubes, where a finger would be: its centre lies
    # 5 mm inside the hull (box [0, 30] x [0, 10] x [0, 10] mm)
    finger = np.array([[0.015, 0.005, 0.005]])
    bridged = decompose(mesh, region_points=outer, thresholds=(), shell=False, cache=False,
                        free_points=finger)
    assert not bridged.passed
    assert bridged.fill_m == pytest.approx(0.005, abs=1e-9)


def test_parts_that_leave_the_region_uncovered_do_not_pass() -> None:
    from isfgrasp.sim.decomposition import _result, _SurfaceProbe

    mesh = two_boxes()
    far_face = np.array([[0.03, 0.005, 0.005]])  # face x = 30 mm of the second cube
    probe = _SurfaceProbe(mesh, far_face, radius=0.003, spacing=2e-4, seed=0)
    first = trimesh.creation.box(extents=[0.01] * 3)
    first.apply_translation([0.005, 0.005, 0.005])
    only_first = [(np.asarray(first.vertices), np.asarray(first.faces, dtype=np.int64))]
    dec = _result(probe, only_first, "test", None, 1e-4)
    # no part sticks out, yet the face at x = 30 mm lies 20 mm outside the only part
    assert not dec.passed
    assert dec.fill_m == pytest.approx(0.02, abs=1e-3)


def test_free_space_holds_the_hand_where_a_trial_starts_it(groove: Gripper) -> None:
    from isfgrasp.sim.simulate import grasp_space
    from isfgrasp.sim.trial import trial_start_joints

    T, q = aligned_grasp(groove)
    margin = 0.002
    q_open, limited = trial_start_joints(groove, q, margin)
    assert not limited
    # each patch centroid backs off along its own mean normal by the margin
    for f in groove.fingers:
        at = groove.link_pose(f.link_index, q)
        opened = groove.link_pose(f.link_index, q_open)
        n = at[:3, :3] @ f.normals.mean(axis=0)
        n /= np.linalg.norm(n)
        shift = (opened[:3, :3] @ f.centroid + opened[:3, 3]) - (at[:3, :3] @ f.centroid
                                                                  + at[:3, 3])
        assert float(shift @ n) == pytest.approx(-margin, abs=1e-9)
        assert float(np.linalg.norm(shift)) == pytest.approx(margin, rel=1e-3)
    # the opened grooves lie about 2 mm off the cylinder: free space there counts only
    # when the opened hand is asked for (closed form: distance |hypot(y, z) - R|)
    _, planned = grasp_space(groove, cylinder(), [T], [q])
    _, started = grasp_space(groove, cylinder(), [T], [q], open_margin=margin)
    assert planned is not None and started is not None

    def near_groove(points: np.ndarray) -> int:
        gap = np.abs(np.hypot(points[:, 1], points[:, 2]) - RADIUS)
        return int(np.count_nonzero((np.abs(points[:, 0]) < 0.004) & (gap > 0.0015)
                                    & (gap < 0.0025)))
    assert near_groove(started) > near_groove(planned) + 100


def test_coacd_parts_are_cached(tmp_path: Path) -> None:
    pytest.importorskip("coacd")
    from isfgrasp.sim.decomposition import coacd_parts

    solid = trimesh.creation.torus(0.02, 0.006, major_sections=24, minor_sections=12)
    first = coacd_parts(solid, 0.05, folder=tmp_path)
    assert first and list(tmp_path.glob("*.npz"))
    second = coacd_parts(solid, 0.05, folder=tmp_path)
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(first, second, strict=True))


# ---------------------------------------------------------------------------- the model


def test_model_follows_the_kinematics(groove: Gripper, model) -> None:  # type: ignore[no-untyped-def]
    assert link_parents(groove.table) == [-1, 0, 0]
    m = model.model
    assert m.neq == 2  # weld + one mimic equality
    assert m.nu == 2  # one servo per finger joint
    d = mujoco.MjData(m)
    q = np.array([0.011])
    d.qpos[model.base_qpos:model.base_qpos + 7] = (0, 0, 0, 1, 0, 0, 0)
    d.qpos[model.joint_qpos] = model.joint_values(q)
    mujoco.mj_kinematics(m, d)
    for link, T in groove.link_poses(q).items():
        b = model.link_body[link]
        assert np.allclose(d.xpos[b], T[:3, 3], atol=1e-12)
        assert np.allclose(d.xmat[b].reshape(3, 3), T[:3, :3], atol=1e-12)


def test_three_finger_revolute_mimics_close(cache: Path) -> None:
    """A revolute gripper with mimic joints closes on a cylinder along its approach axis."""
    g = load_gripper(builtin_gripper_path("three-finger", cache_dir=cache.parent / "grippers"))
    mesh = trimesh.creation.cylinder(radius=0.0095, height=0.03, sections=48)
    sm = build_model(g, mesh, cache=str(cache))
    assert sm.model.nu == len(g.fingers)
    # rotated hinge frames and mimic multipliers: MuJoCo's kinematics = the table's
    m, d = sm.model, mujoco.MjData(sm.model)
    q = np.array([0.6 * g.upper[0]])
    d.qpos[sm.base_qpos:sm.base_qpos + 7] = (0, 0, 0, 1, 0, 0, 0)
    d.qpos[sm.joint_qpos] = sm.joint_values(q)
    mujoco.mj_forward(m, d)  # runs the equality constraints too: they must be satisfied
    equality = d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]
    assert len(equality) == 6 + 2 and np.allclose(equality, 0, atol=1e-12)  # weld + 2 mimics
    for link, T in g.link_poses(q).items():
        b = sm.link_body[link]
        assert np.allclose(d.xpos[b], T[:3, 3], atol=1e-12)
        assert np.allclose(d.xmat[b].reshape(3, 3), T[:3, :3], atol=1e-12)
    cfg = SimConfig(lift_time=0.2, hold_time=0.0, shake_angle=0.0, shake_period=0.01)  # short
    zc = float(g.contact_center(np.zeros(1))[2])
    setup = setup_grasp(sm, make_pose(translation=[0, 0, -zc]), np.zeros(1), config=cfg)
    assert np.all(setup.gain > 0)
    trial = run_trial(sm, setup, 5.0, config=cfg)
    assert all(trial.fingers_touching), trial
    assert trial.closing_motion_mm < 1.0


# ------------------------------------------------------------------------------- physics


@pytest.fixture(scope="module")
def margins(groove: Gripper, model):  # type: ignore[no-untyped-def]
    cfg = SimConfig()
    return {name: run_lift_test(groove, cylinder(), *make(groove), config=cfg, model=model)
            for name, make in (("aligned", aligned_grasp), ("crossed", crossed_grasp))}


def test_aligned_and_crossed_hold_at_the_operating_force(margins) -> None:  # type: ignore[no-untyped-def]
    for result in margins.values():
        assert result.success, result
        assert result.slip_mm < 1.0 and result.closing_motion_mm < 0.5
        assert all(result.fingers_touching)


def test_force_margin_tells_aligned_from_crossed(margins, model) -> None:  # type: ignore[no-untyped-def]
    aligned, crossed = margins["aligned"].force_margin_n, margins["crossed"].force_margin_n
    predicted = model.object_mass * 9.81 / (2 * SimConfig().friction)  # W / (2 mu)
    assert aligned is not None and crossed is not None
    assert aligned < 0.5 * crossed
    assert abs(crossed - predicted) <= 0.2 * predicted, (crossed, predicted)


def test_native_sdf_geometry_agrees_with_the_friction_prediction(groove: Gripper) -> None:
    # the exact cross-check: meshes collided whole as MuJoCo SDFs, no decomposition; the
    # crossed grasp (rims on the cylinder) fails below W/(2 mu) and holds above it
    sm = build_model(groove, cylinder(), geometry="sdf")
    assert not sm.decompositions
    predicted = sm.object_mass * 9.81 / (2 * SimConfig().friction)
    cfg = SimConfig()
    setup = setup_grasp(sm, *crossed_grasp(groove), config=cfg)
    weak = run_trial(sm, setup, 0.6 * predicted, config=cfg)
    strong = run_trial(sm, setup, 1.6 * predicted, config=cfg)
    assert not weak.held and strong.held, (weak, strong)
    with pytest.raises(InputError, match="geometry"):
        build_model(groove, cylinder(), geometry="voxels")


def test_grasp_1cm_off_the_object_fails(groove: Gripper, model) -> None:  # type: ignore[no-untyped-def]
    T, q = aligned_grasp(groove)
    # slide the hand along the cylinder axis until its fingers are 1 cm past the end
    off = T.copy()
    off[0, 3] += LENGTH / 2 + 0.008 + 0.010
    result = run_lift_test(groove, cylinder(), off, q, model=model, margin=False)
    assert not result.success
    assert result.force_margin_n is None
    assert "no finger touches" in (result.reason or "")


def test_grasp_in_collision_is_reported(groove: Gripper, model) -> None:  # type: ignore[no-untyped-def]
    T, q = aligned_grasp(groove)
    inside = T.copy()
    inside[2, 3] -= 0.02  # palm 1 cm into the cylinder
    result = run_lift_test(groove, cylinder(), inside, q, model=model)
    assert not result.success and result.reason.startswith("in collision")


def test_table_mode(groove: Gripper, cache: Path) -> None:
    sm = build_model(groove, cylinder(), table=True, cache=str(cache))
    T, q = aligned_grasp(groove)
    ok = run_lift_test(groove, cylinder(), T, q, model=sm, table=True, margin=False)
    assert ok.success, ok
    below = make_pose(np.diag([1.0, -1.0, -1.0]) @ T[:3, :3], -T[:3, 3])  # from under
    bad = run_lift_test(groove, cylinder(), below, q, model=sm, table=True, margin=False)
    assert not bad.success and bad.reason.startswith("unreachable")


# ------------------------------------------------------------------- grasps file, report


def test_report_is_deterministic_and_bad_grasps_do_not_stop_it(
        groove: Gripper, cylinder_file: Path, cache: Path, tmp_path: Path) -> None:
    T, q = aligned_grasp(groove)
    doc = grasps_doc(groove, cylinder_file, [(T, q), (T, np.array([0.5]))])
    doc["grasps"][1]["joints"] = {"finger_joint": 0.5}  # outside the joint limits
    runs = [simulate_grasps(doc, cache=str(cache), margin=False) for _ in range(2)]
    first, second = (report_dict(r, timing=False) for r in runs)
    assert first == second
    assert [g["success"] for g in first["grasps"]] == [True, False]
    assert "outside its limits" in first["grasps"][1]["reason"]
    path = write_sim_report(runs[0], tmp_path / "report.json")
    data = json.loads(path.read_text())
    assert data["format"] == "isfgrasp.simreport/1"
    keys = {"rank", "success", "force_margin_n", "slip_mm", "slip_deg", "closing_motion_mm",
            "sim_time_s"}
    assert keys <= set(data["grasps"][0]) and data["grasps"][1]["slip_mm"] is None


def test_report_keeps_the_pose_after_the_lift(groove: Gripper, cylinder_file: Path,
                                             cache: Path) -> None:
    T, q = aligned_grasp(groove)
    inside = T.copy()
    inside[2, 3] -= 0.02  # palm 1 cm into the cylinder: not simulated
    report = simulate_grasps(grasps_doc(groove, cylinder_file, [(T, q), (inside, q)]),
                             cache=str(cache), margin=False)
    held, failed = report.grasps
    assert held.success and not failed.success
    end = np.asarray(held.lift.object2gripper_end)
    planned = np.linalg.inv(T)  # object in the gripper frame as planned
    assert np.linalg.norm(end[:3, 3] - planned[:3, 3]) < 1e-3  # it held: within 1 mm
    assert np.allclose(end[:3, :3], planned[:3, :3], atol=0.02)
    assert np.allclose(end[3], [0, 0, 0, 1])
    assert held.lift.joints_end is not None and abs(held.lift.joints_end[0] - q[0]) < 1e-3
    assert failed.lift.object2gripper_end is None and failed.lift.joints_end is None
    entries = report_dict(report)["grasps"]
    assert np.allclose(entries[0]["object2gripper_end"], end)
    assert list(entries[0]["joints_end"]) == list(groove.joint_names)
    assert entries[1]["object2gripper_end"] is None


def test_picture_of_the_simulated_grasps(groove: Gripper, cylinder_file: Path, cache: Path,
                                         tmp_path: Path) -> None:
    Image = pytest.importorskip("PIL.Image")
    from isfgrasp.sim import render_sim_grasps
    from isfgrasp.sim.image import sim_figure

    T, q = aligned_grasp(groove)
    inside = T.copy()
    inside[2, 3] -= 0.02
    doc = grasps_doc(groove, cylinder_file, [(T, q), (inside, q), (T, np.array([0.5]))])
    doc["grasps"][2]["joints"] = {"finger_joint": 0.5}  # outside the limits
    report = simulate_grasps(doc, cache=str(cache), margin=False)
    assert [g.success for g in report.grasps] == [True, False, False]
    path = render_sim_grasps(tmp_path / "new" / "sim.png", report)  # gripper, object: report
    assert path.stat().st_size > 0 and not list(path.parent.glob(".*tmp"))
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] > 600 and im.size[1] > 300
        im.verify()
    fig = sim_figure(report, groove, cylinder())
    assert len(fig.axes) == 3  # one panel per grasp, failed ones too
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0].startswith("rank 1: holds\nslip ")
    assert titles[1].startswith("rank 2: fails") and "in collision" in titles[1]
    assert titles[2].startswith("rank 3: fails") and "joint 'finger_joint' = 0.5" in titles[2]
    for ax in fig.axes:  # every panel draws the hand and the object
        assert ax.collections and len(ax.collections[0].get_facecolors()) > 100


def test_grasps_file_from_another_gripper(groove: Gripper, cylinder_file: Path,
                                          tmp_path: Path) -> None:
    T, q = aligned_grasp(groove)
    doc = grasps_doc(groove, cylinder_file, [(T, q)])
    doc["gripper"]["name"] = "other"
    doc["grasps"][0]["joints"] = {"jaw": 0.01}
    path = tmp_path / "grasps.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(GraspFileError, match=r"planned for gripper 'other' with joints \['jaw'\]"):
        simulate_grasps(path, gripper=groove)


def test_missing_object_mesh(groove: Gripper, tmp_path: Path) -> None:
    T, q = aligned_grasp(groove)
    doc = grasps_doc(groove, tmp_path / "gone.stl", [(T, q)])
    with pytest.raises(ObjectFormatError, match="gone.stl.*does not exist"):
        simulate_grasps(doc, gripper=groove)
    with pytest.raises(ObjectFormatError, match="does not exist"):
        simulate_grasps(doc, gripper=groove, object_path=tmp_path / "also-gone.stl")


def test_bad_settings_raise() -> None:
    with pytest.raises(InputError, match="grip_force"):
        SimConfig(grip_force=-1.0).validate()
    with pytest.raises(InputError, match="timestep"):
        SimConfig(timestep=math.nan).validate()


def test_cli_simulate(groove: Gripper, cylinder_file: Path, cache: Path, tmp_path: Path,
                      monkeypatch: pytest.MonkeyPatch,
                      capsys: pytest.CaptureFixture[str]) -> None:
    from isfgrasp.cli import main

    monkeypatch.setenv("ISFGRASP_CACHE", str(cache.parent))
    T, q = crossed_grasp(groove)
    grasps = tmp_path / "grasps.json"
    grasps.write_text(json.dumps(grasps_doc(groove, cylinder_file, [(T, q)])))
    out, png = tmp_path / "report.json", tmp_path / "sim.png"
    assert main(["simulate", str(grasps), "--top", "1", "-o", str(out), "--image",
                 str(png)]) == 0
    report = json.loads(out.read_text())
    assert report["format"] == "isfgrasp.simreport/1" and report["grasps"][0]["success"]
    assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert "1 of 1 grasps hold" in capsys.readouterr().err
    missing = tmp_path / "nothing.json"
    assert main(["simulate", str(missing)]) == 2
