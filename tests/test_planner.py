"""The whole planner on parts and grippers it has never seen, checked independently.

The independent check uses only trimesh on the meshes (exact signed distances and
containment), not the planner's own lookup structures.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import benchmark_objects_dir
from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.frames import is_rotation, transform_points
from isfgrasp.gripper import Gripper, load_gripper
from isfgrasp.objects import load_object, object_from_mesh
from isfgrasp.planner import Grasp, PlanConfig, Planner


def independent_check(gripper: Gripper, mesh: trimesh.Trimesh, grasp: Grasp) -> dict[str, float]:
    """Exact measures of a grasp: deepest penetration (m) either way, per-finger coverage,
    opposition of the contact normals. (Every shared object is covered by the benchmark
    script; the test takes a sample: closed, inside-out and open meshes.)"""
    T, q = grasp.gripper2object, grasp.joints
    assert is_rotation(T[:3, :3])
    assert np.all(q >= gripper.lower - 1e-12) and np.all(q <= gripper.upper + 1e-12)
    mesh = mesh.copy()
    if mesh.is_watertight and mesh.volume < 0:  # some files are wound inside out
        mesh.invert()
    pq = trimesh.proximity.ProximityQuery(mesh)
    obj_pts, _ = trimesh.sample.sample_surface(mesh, 10000, seed=5)
    depth = 0.0
    for name, link_mesh in gripper.posed_meshes(T, q).items():
        if mesh.is_watertight:  # link surface inside the object (needs a closed object)
            pts, _ = trimesh.sample.sample_surface(link_mesh, 800, seed=6)
            depth = max(depth, float(pq.signed_distance(pts).max()))  # trimesh: >0 inside
        near = obj_pts[np.all((obj_pts > link_mesh.bounds[0] - 1e-3)
                              & (obj_pts < link_mesh.bounds[1] + 1e-3), axis=1)]
        if len(near) and link_mesh.is_watertight:
            inside = near[link_mesh.contains(near)]
            if len(inside):
                d = trimesh.proximity.ProximityQuery(link_mesh).signed_distance(inside)
                depth = max(depth, float(d.max()))
        del name
    cov, normals = [], []
    for pts, nrm in gripper.finger_points(q):
        w = transform_points(T, pts)
        sd = pq.signed_distance(w)
        on = np.abs(sd) <= 0.0015
        cov.append(float(on.mean()))
        n = (nrm @ T[:3, :3].T)[on].mean(axis=0) if on.any() else np.zeros(3)
        normals.append(n / (np.linalg.norm(n) + 1e-12))
    normals_a = np.array(normals)
    opposition = float(np.linalg.norm(normals_a.sum(axis=0)) / len(normals_a))
    return {"depth": depth, "min_coverage": min(cov), "opposition": opposition}


def remounted_groove(tmp_path: Path) -> Path:
    """groove-r10 under a new root link rotated 90 degrees about x and shifted: the grasp
    frame no longer has +z as approach, as in URDFs written in other conventions."""
    src = builtin_gripper_path("groove-r10", cache_dir=tmp_path / "cache")
    folder = src.parent
    urdf = next(folder.glob("*.urdf"))
    text = urdf.read_text()
    text = text.replace(
        "</robot>",
        '<link name="mount"/><joint name="mount_fixed" type="fixed"><parent link="mount"/>'
        '<child link="palm"/><origin xyz="0.01 0.02 0.05" rpy="1.5707963 0 0.3"/></joint>'
        "</robot>")
    out = folder / "remounted.urdf"
    out.write_text(text)
    toml = folder / "remounted.gripper.toml"
    body = src.read_text().replace(f'urdf = "{urdf.name}"', 'urdf = "remounted.urdf"')
    body = "\n".join(line for line in body.splitlines()
                     if not line.startswith(("base_link", "approach")))
    toml.write_text(body + "\n")
    return toml


PARTS = {
    "capsule": lambda: trimesh.creation.capsule(height=0.03, radius=0.009, count=[24, 24]),
    "rounded_box": lambda: trimesh.creation.box((0.02, 0.03, 0.045)),
    "ellipsoid": lambda: trimesh.creation.icosphere(3, 1.0).apply_scale((0.011, 0.014, 0.02)),
}


@pytest.mark.parametrize(("gripper_name", "part"), [
    ("groove-r10", "capsule"), ("flat", "rounded_box"), ("flat", "ellipsoid"),
    ("vblock", "capsule"), ("remounted", "capsule"),
])
def test_top_grasps_hold_up_under_an_independent_check(tmp_path: Path, gripper_name: str,
                                                       part: str) -> None:
    path = (remounted_groove(tmp_path) if gripper_name == "remounted"
            else builtin_gripper_path(gripper_name, cache_dir=tmp_path / "cache"))
    gripper = load_gripper(path)
    mesh = PARTS[part]()
    cfg = PlanConfig(samples=40, seed=1, min_coverage=0.15)
    result = Planner(gripper, cfg).plan(object_from_mesh(mesh))
    assert result.grasps, "no executable grasp found"
    for grasp in result.grasps[:3]:
        assert grasp.hold_force <= cfg.grip_force / cfg.hold_safety
        c = independent_check(gripper, mesh, grasp)
        assert c["depth"] <= 0.001, c
        assert c["min_coverage"] >= 0.15, c
        assert c["opposition"] <= 0.7072, c  # contact normals oppose (> 90 degrees apart)
        assert grasp.fit_error <= 0.0015


def test_hold_prediction_of_an_aligned_cylinder_grasp_matches_friction() -> None:
    """groove-r10 along a cylinder of its radius: the weight across the jaw is carried by
    friction on both fingers, F >= W / (2 mu), and no direction needs much more (the
    groove's walls can wedge, each finger's normal force is at most 2 F)."""
    gripper = load_gripper(builtin_gripper_path("groove-r10"))
    mesh = trimesh.creation.cylinder(radius=0.01, height=0.06, sections=64)
    cfg = PlanConfig(samples=30, seed=0)
    result = Planner(gripper, cfg).plan(object_from_mesh(mesh))
    best = result.grasps[0]
    assert best.coverage.min() > 0.9
    weight = 1000.0 * mesh.volume * 9.81
    assert result.scene.mass == pytest.approx(1000.0 * mesh.volume)
    assert weight / (2 * cfg.friction) / cfg_kappa() <= best.hold_force <= \
        weight / (2 * cfg.friction) * 1.6
    # Ranked by predicted holding force on request.
    by_hold = Planner(gripper, PlanConfig(samples=30, seed=0, rank_by="hold")).plan(
        object_from_mesh(mesh))
    forces = [g.hold_force for g in by_hold.grasps]
    assert forces == sorted(forces)


def cfg_kappa() -> float:
    from isfgrasp.hold import KAPPA

    return KAPPA


def test_ranking_is_by_contact_score_and_duplicates_are_merged() -> None:
    gripper = load_gripper(builtin_gripper_path("groove-r10"))
    mesh = trimesh.creation.cylinder(radius=0.01, height=0.06, sections=64)
    cfg = PlanConfig(samples=30, seed=0)
    result = Planner(gripper, cfg).plan(object_from_mesh(mesh))
    # fingers covering the preferred fraction first, then the rest; by contact score in each
    keys = [(not bool(np.all(g.coverage >= cfg.preferred_coverage)), g.contact_score)
            for g in result.grasps]
    assert keys == sorted(keys)
    assert not keys[0][0]
    for i, a in enumerate(result.grasps):
        for b in result.grasps[i + 1:]:
            close = np.linalg.norm(a.gripper2object[:3, 3] - b.gripper2object[:3, 3])
            ang = np.degrees(np.arccos(np.clip(
                (np.trace(a.gripper2object[:3, :3].T @ b.gripper2object[:3, :3]) - 1) / 2,
                -1, 1)))
            assert close >= cfg.merge_distance or ang >= cfg.merge_angle_deg
    # a cylinder of the groove's radius: the best grasp fits it almost exactly, its fingers
    # settled the clearance off the surface
    assert result.grasps[0].contact_score < 1e-4
    assert abs(result.grasps[0].fit_error - cfg.clearance) < 1e-4
    assert result.grasps[0].coverage.min() > 0.9


def test_same_seed_same_plan_and_other_seed_differs() -> None:
    gripper = load_gripper(builtin_gripper_path("flat"))
    obj = object_from_mesh(PARTS["capsule"]())
    a = Planner(gripper, PlanConfig(samples=12, seed=3)).plan(obj)
    b = Planner(gripper, PlanConfig(samples=12, seed=3)).plan(obj)
    c = Planner(gripper, PlanConfig(samples=12, seed=4)).plan(obj)
    pa = np.array([s.gripper2object for s in a.samples])
    assert np.array_equal(pa, np.array([s.gripper2object for s in b.samples]))
    assert not np.allclose(pa, np.array([s.gripper2object for s in c.samples]))


def test_point_cloud_part_plans_and_grasps_are_on_the_surface() -> None:
    gripper = load_gripper(builtin_gripper_path("groove-r10"))
    mesh = trimesh.creation.cylinder(radius=0.01, height=0.05, sections=64)
    rng = np.random.default_rng(0)
    pts, fi = trimesh.sample.sample_surface(mesh, 6000, seed=2)
    pts = pts + rng.normal(0.0, 0.0002, pts.shape)  # 0.2 mm sensor noise
    from isfgrasp.objects import object_from_points

    result = Planner(gripper, PlanConfig(samples=30, seed=0, min_coverage=0.15)).plan(
        object_from_points(pts))
    assert result.grasps
    c = independent_check(gripper, mesh, result.grasps[0])
    assert c["depth"] <= 0.001 and c["min_coverage"] >= 0.15


def _benchmark_objects() -> list[dict[str, object]]:
    objects = benchmark_objects_dir()
    if objects is None:
        return []
    return list(json.loads((objects / "objects.json").read_text())["objects"])


@pytest.mark.parametrize("spec", [o for o in _benchmark_objects() if o["name"] in
                                  ("bunny", "dwarf", "toy_car", "phillips_screwdriver")],
                         ids=lambda o: str(o["name"]))
def test_benchmark_objects_have_a_collision_free_grasp_under_1_5_mm(
        spec: dict[str, object], groove_y10: Gripper) -> None:
    objects = benchmark_objects_dir()
    assert objects is not None
    obj = load_object(objects / str(spec["file"]), scale=float(spec["scale"]))
    gripper = groove_y10
    result = Planner(gripper, PlanConfig()).plan(obj)
    free = sorted((s for s in result.samples if s.collision_free), key=lambda s: s.fit_error)
    assert free and free[0].fit_error <= 0.0015
    c = independent_check(gripper, obj.mesh, free[0])
    assert c["depth"] <= 0.001, c
    # the ranked output holds only executable grasps, each really touching with every finger
    # (by default coverage is not required: the hold prediction asks for contacts that hold)
    assert result.grasps
    for grasp in result.grasps[:1]:
        c = independent_check(gripper, obj.mesh, grasp)
        assert c["depth"] <= 0.001 and c["min_coverage"] > 0.0, c
        assert np.isfinite(grasp.hold_force)


def test_cluttered_unsegmented_cloud_gives_grasps_clear_of_every_object() -> None:
    """Three parts side by side, seen as one unsegmented cloud: grasps are found and none
    collides with the neighbours of the part it grasps."""
    gripper = load_gripper(builtin_gripper_path("groove-r10"))
    parts = [trimesh.creation.cylinder(radius=0.01, height=0.05, sections=48),
             trimesh.creation.box((0.02, 0.03, 0.04)),
             trimesh.creation.capsule(height=0.03, radius=0.009, count=[16, 16])]
    for m, x in zip(parts, (-0.045, 0.0, 0.045), strict=True):
        m.apply_translation((x, 0.0, 0.0))
    scene_mesh = trimesh.util.concatenate(parts)
    pts, _ = trimesh.sample.sample_surface(scene_mesh, 15000, seed=3)
    from isfgrasp.objects import object_from_points

    result = Planner(gripper, PlanConfig(samples=40, seed=0)).plan(object_from_points(pts))
    assert result.grasps
    for grasp in result.grasps[:3]:
        depths = [independent_check(gripper, m, grasp)["depth"] for m in parts]
        assert max(depths) <= 0.001, depths


def test_start_picker_keeps_the_palm_farthest_outside() -> None:
    # Four orientations about a sphere's centre: the picker must keep the start whose
    # palm (the links without a patch) lies farthest outside, judged here by the exact
    # distance to the sphere of the posed palm mesh's vertices, not by the planner's own
    # lookup
    from isfgrasp.frames import random_rotations
    from isfgrasp.sampling import start_pose

    gripper = load_gripper(builtin_gripper_path("groove-r10"))
    radius = 0.012
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    planner = Planner(gripper, PlanConfig(samples=2))
    scene = planner.prepare(object_from_mesh(sphere))
    q0 = np.array(gripper.initial, dtype=np.float64)
    centre0 = gripper.contact_center(q0)
    finger_links = {f.link for f in gripper.fingers}
    rng = np.random.default_rng(3)
    decided = 0
    for _ in range(8):
        target = rng.normal(size=3) * 0.004
        rotations = random_rotations(rng, 4)
        picked = planner._pick_start(scene, target, rotations, centre0, q0)
        clearance = []
        for R in rotations:
            T = start_pose(target, R, centre0)
            palm = [m for name, m in gripper.posed_meshes(T, q0).items()
                    if name not in finger_links]
            dense = np.vstack([trimesh.sample.sample_surface(m, 4000, seed=0)[0] for m in palm])
            clearance.append(float(np.linalg.norm(dense, axis=1).min()) - radius)
        best = int(np.argmax(clearance))
        order = np.sort(clearance)
        if order[-1] - order[-2] > 0.002:  # a clear winner: the picker must find it
            decided += 1
            assert np.allclose(picked, start_pose(target, rotations[best], centre0)), clearance
    assert decided >= 4


def _jaw_urdf(directory: Path, *, jtype: str, limit: tuple[float, float] | None) -> Path:
    """Two box fingers whose inner faces lie at ``x = +-s(q)``: prismatic joints along x
    (``s = q``) or hinges about y at ``x = +-0.01`` (``s = 0.01 - 0.025 sin q`` at the pad
    centre); the right finger mimics the left (multiplier -1 / axis reversed)."""
    from conftest import geometry_xml, joint_xml, link_xml, write_toml, write_urdf

    prismatic = jtype == "prismatic"
    links = [link_xml("palm", geometry_xml("box", xyz="0 0 -0.01", size="0.08 0.02 0.02")),
             link_xml("left", geometry_xml("box", xyz="0.003 0 0.03", size="0.006 0.01 0.04")),
             link_xml("right", geometry_xml("box", xyz="-0.003 0 0.03",
                                            size="0.006 0.01 0.04"))]
    hinge = "0" if prismatic else "0.01"
    joints = [joint_xml("jaw", jtype, "palm", "left", xyz=f"{hinge} 0 0",
                        axis="1 0 0" if prismatic else "0 1 0", limit=limit),
              joint_xml("jaw_mirror", jtype, "palm", "right", xyz=f"-{hinge} 0 0",
                        axis="-1 0 0" if prismatic else "0 -1 0", limit=None,
                        mimic=("jaw", 1.0, 0.0))]
    urdf = write_urdf(directory / "jaw.urdf", links, joints)
    fingers = [{"link": "left", "contact_faces": {"normal": [-1.0, 0.0, 0.0],
                                                  "max_angle_deg": 5.0}},
               {"link": "right", "contact_faces": {"normal": [1.0, 0.0, 0.0],
                                                   "max_angle_deg": 5.0}}]
    return write_toml(directory / "jaw.gripper.toml", fingers, urdf=urdf.name)


def test_jaw_range_is_measured_along_the_joint_path_not_at_the_limits(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Fingers that pass each other inside the joint range (width 2 |q|, q in [-0.012,
    0.02]) close to 0 there, not to the 24 mm of the lower limit: a 20 mm part fits, and
    the size check must not say the jaw opens 24-40 mm."""
    g = load_gripper(_jaw_urdf(tmp_path, jtype="prismatic", limit=(-0.012, 0.02)))
    lo, hi = g.width_range()
    qs = np.linspace(-0.012, 0.02, 3201)
    truth = 2 * np.abs(qs)  # the inner faces' centroids at x = +-q
    assert lo == pytest.approx(truth.min(), abs=1e-3) and hi == pytest.approx(truth.max())
    box = object_from_mesh(trimesh.creation.box(extents=[0.02, 0.02, 0.02]))
    with caplog.at_level("WARNING"):
        Planner(g, PlanConfig(samples=1)).prepare(box)
    assert "jaw opens" not in caplog.text


def test_continuous_finger_joint_plans_and_warns_it_is_held(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A hinge jaw whose actuated joint is continuous (as CAD exporters write unlimited
    revolute joints) plans instead of failing on an infinite jaw range, and says what the
    planner assumes about the joint."""
    g = load_gripper(_jaw_urdf(tmp_path, jtype="continuous", limit=None))
    assert np.isinf(g.lower).all() and np.isinf(g.upper).all()
    part = object_from_mesh(trimesh.creation.cylinder(radius=0.008, height=0.05, sections=48))
    with caplog.at_level("WARNING"):
        planner = Planner(g, PlanConfig(samples=4, seed=0))
        result = planner.plan(planner.prepare(part))
    assert "'jaw' has no finite limits" in caplog.text
    assert len(result.grasps) and all(np.isfinite(gr.joints).all() for gr in result.grasps)
