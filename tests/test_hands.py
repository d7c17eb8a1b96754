"""Hands beyond a parallel jaw, against geometry computed here.

- A three-finger hand with revolute fingers on a sphere: every finger in contact, the
  sphere's centre on the hand's axis at the height the hand's geometry gives for the
  reported joint (closed form below), each finger's exact gap the clearance.
- A pivoting jaw on a cylinder: the pose and joints *in the written file* put every finger
  within 0.2 mm of the configured clearance (0.05 mm) off the cylinder (closed-form signed
  distance) and none inside it deeper than the collision tolerance.
- Grippers written in other URDF conventions (isfgrasp.genset) load to the same fingers as
  the plain package: same contact points in the base frame.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from isfgrasp import genset
from isfgrasp.builtin import BUILTIN_GRIPPERS, builtin_gripper_path, write_gripper_package
from isfgrasp.gripper import load_gripper
from isfgrasp.io import grasps_document, read_grasps, write_grasps
from isfgrasp.objects import object_from_mesh
from isfgrasp.planner import PlanConfig, Planner

CLEARANCE = 0.00005  # settle the fingers 0.05 mm off the surface


def urdf_joint_origin(toml: Path, joint: str) -> np.ndarray:
    urdf = ET.parse(toml.parent / f"{toml.name.split('.')[0]}.urdf").getroot()
    elem = urdf.find(f"joint[@name='{joint}']/origin")
    assert elem is not None
    return np.array([float(v) for v in elem.get("xyz", "").split()])


def test_three_finger_sphere_pose_from_the_hand_geometry(tmp_path: Path) -> None:
    """Finger i's groove is a cylinder of radius R about a line parallel to its link z at
    link x = -h (h the hinge radius), the hinge tilting it by q about the tangent. A
    point of the hand's axis at height z is, in the finger's link frame, at
    x = -h cos q - z sin q, so it lies delta = h (1 - cos q) - z sin q from the groove axis
    towards the groove's bottom, and a sphere of radius r centred there is
    gap = R - r - delta from the groove. Hence the centre's height for the reported q and
    the clearance c: z = (h (1 - cos q) - (R - r - c)) / sin q."""
    toml = builtin_gripper_path("three-finger", cache_dir=tmp_path)
    g = load_gripper(toml)
    R = BUILTIN_GRIPPERS["three-finger"].groove_radius  # type: ignore[union-attr]
    h = float(np.linalg.norm(urdf_joint_origin(toml, "finger_joint")[:2]))
    r = 0.008
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=r)
    planner = Planner(g, PlanConfig(samples=24, seed=0, clearance=CLEARANCE))
    result = planner.plan(planner.prepare(object_from_mesh(sphere)))
    assert result.grasps, "no executable grasp of the sphere"
    best = result.grasps[0]
    assert np.all(best.coverage >= 0.15), best.coverage  # all three fingers in contact
    centre = (np.linalg.inv(best.gripper2object) @ [0.0, 0.0, 0.0, 1.0])[:3]
    assert math.hypot(centre[0], centre[1]) < 2e-4  # on the hand's axis
    q = float(best.joints[0])
    assert q < 0  # closed past mid-range: the sphere is smaller than the grooves
    expected_z = (h * (1 - math.cos(q)) - (R - r - CLEARANCE)) / math.sin(q)
    # 0.1 mm of gap moves the height by 0.1 mm / |sin q|
    assert abs(centre[2] - expected_z) * abs(math.sin(q)) < 1e-4, (centre[2], expected_z)
    for name, mesh in g.posed_meshes(np.eye(4), best.joints).items():
        if name.startswith("finger"):
            gap = trimesh.proximity.closest_point(mesh, centre[None])[1][0] - r
            assert -1e-5 < gap < CLEARANCE + 1e-4, (name, gap)


def capped_cylinder_sd(p: np.ndarray, radius: float, half_length: float) -> np.ndarray:
    """Signed distance to a solid cylinder about z, centred at the origin (> 0 outside)."""
    d = np.column_stack([np.hypot(p[:, 0], p[:, 1]) - radius, np.abs(p[:, 2]) - half_length])
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
    return outside + np.minimum(d.max(axis=1), 0.0)


def test_pivot_jaw_file_joints_put_fingers_on_the_cylinder(tmp_path: Path) -> None:
    g = load_gripper(builtin_gripper_path("pivot-jaw", cache_dir=tmp_path))
    radius, length = 0.009, 0.06
    cylinder = trimesh.creation.cylinder(radius=radius, height=length, sections=128)
    cfg = PlanConfig(samples=24, seed=0, clearance=CLEARANCE)
    planner = Planner(g, cfg)
    result = planner.plan(planner.prepare(object_from_mesh(cylinder)))
    assert result.grasps
    path = write_grasps(tmp_path / "g.json", grasps_document(result, g, object_path=None,
                                                             scale=1.0))
    doc = read_grasps(path)
    assert doc["format"] == "isfgrasp.grasps/2"
    for entry in doc["grasps"][:3]:
        T = np.array(entry["pose"])
        q = np.array([entry["joints"][n] for n in g.joint_names])
        assert entry["width"] == pytest.approx(g.width(q))  # two opposed fingers
        per = {f["link"]: f for f in entry["fingers"]}
        assert per["finger_right"]["joints"] == {"right_finger_joint": pytest.approx(q[0])}
        for link, mesh in g.posed_meshes(T, q).items():
            if link == "palm":
                continue
            pts = np.vstack([mesh.vertices, trimesh.sample.sample_surface(mesh, 40000,
                                                                         seed=1)[0]])
            gap = float(capped_cylinder_sd(pts, radius, length / 2).min())
            # Settled to the clearance within 0.2 mm (the link distance grids' precision at
            # the finger's edges and corners: measured 0.02-0.22 mm at 0.05 mm clearance;
            # 0.1 mm is not reached there), none deeper than the collision tolerance.
            assert -cfg.collision_tolerance <= gap <= CLEARANCE + 2e-4, (link, gap)
            c = np.array(per[link]["contact_centroid"])
            n = np.array(per[link]["contact_normal"])
            assert abs(math.hypot(c[0], c[1]) - radius) < 1.5e-3
            outward = np.array([c[0], c[1], 0.0]) / math.hypot(c[0], c[1])
            assert n @ outward < -0.5  # the pad pushes into the part


def test_three_finger_file_has_no_width(tmp_path: Path) -> None:
    g = load_gripper(builtin_gripper_path("three-finger-2j", cache_dir=tmp_path))
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.009)
    planner = Planner(g, PlanConfig(samples=8, seed=0))
    result = planner.plan(planner.prepare(object_from_mesh(sphere)))
    doc = grasps_document(result, g, object_path=None, scale=1.0, include_colliding=True)
    assert doc["grasps"]
    entry = doc["grasps"][0]
    assert entry["width"] is None
    q = np.array([entry["joints"][n] for n in g.joint_names])
    centroids = g.contact_centroids(q)
    spread = np.linalg.norm(centroids - centroids.mean(axis=0), axis=1).mean()
    assert entry["aperture"] == pytest.approx(2 * spread)
    f2 = entry["fingers"][2]["joints"]  # finger 2: axes reversed, multipliers -1
    assert f2 == {"finger_2_joint": pytest.approx(-q[0]),
                  "finger_2_distal_joint": pytest.approx(-q[1])}


@pytest.mark.parametrize("name", sorted(genset.GRIPPERS))
def test_convention_variants_match_the_plain_package(tmp_path: Path, name: str) -> None:
    params, convention = genset.GRIPPERS[name]
    variant_toml = genset.write_variant(params, convention, tmp_path / "variant")
    plain = load_gripper(write_gripper_package(params, tmp_path / "plain"))
    variant = load_gripper(variant_toml)
    urdf = next(variant_toml.parent.rglob("*.urdf")).read_text()
    if convention.package_paths:
        assert "package://" in urdf and variant_toml.parent.name.endswith("_description")
    if convention.visual_only:
        assert "<collision>" not in urdf
    if convention.primitive_palm:
        assert "<box" in urdf
    if convention.mimic_negative:
        assert 'multiplier="-1.0"' in urdf
    assert f'.{convention.mesh_format}"' in urdf
    assert variant.joint_names == plain.joint_names
    rng = np.random.default_rng(3)
    for _ in range(4):
        q = plain.lower + rng.uniform(size=len(plain.lower)) * (plain.upper - plain.lower)
        np.testing.assert_allclose(variant.contact_centroids(q), plain.contact_centroids(q),
                                   atol=1e-8)
        for f, (pv, nv) in zip(plain.fingers, variant.finger_points(q), strict=True):
            patch = f.patch.copy()  # the plain patch in the base frame
            patch.apply_transform(plain.link_pose(f.link, q))
            _, d, tri = trimesh.proximity.closest_point(patch, pv)
            assert d.max() < 1e-6  # the variant's contact points lie on the plain patch
            assert np.all(np.einsum("ij,ij->i", nv, patch.face_normals[tri]) > 0.999)
            near, _ = cKDTree(pv).query(patch.triangles_center)
            assert near.max() < 3e-3  # and cover all of it
        posed_v = variant.posed_meshes(np.eye(4), q)
        for link, mesh in plain.posed_meshes(np.eye(4), q).items():
            np.testing.assert_allclose(posed_v[link].bounds, mesh.bounds, atol=1e-8)


def test_genset_parts_regenerate_from_the_seed() -> None:
    a, b = genset.parts(0), genset.parts(0)
    assert [p.name for p in a] == [p.name for p in b]
    kinds = {p.kind for p in a}
    assert {"box", "cylinder", "sphere", "capsule", "revolved", "extruded", "blend",
            "scan"} <= kinds
    for p, q in zip(a, b, strict=True):
        if p.mesh is None:
            assert p.points is not None and q.points is not None and len(p.points) > 1000
            np.testing.assert_array_equal(p.points, q.points)
            continue
        assert q.mesh is not None
        np.testing.assert_array_equal(p.mesh.vertices, q.mesh.vertices)
        assert p.mesh.is_watertight and p.mesh.volume > 0
        v = np.asarray(p.mesh.vertices)
        if p.kind == "sphere":  # the diameter
            r = np.linalg.norm(v - v.mean(axis=0), axis=1).max()
            assert p.thinnest == pytest.approx(2 * r, rel=3e-3)  # facets
        if p.kind == "box":  # the shortest of the three edges at a corner
            edges = np.sort(np.linalg.norm(v[1:] - v[0], axis=1))[:3]
            assert p.thinnest == pytest.approx(edges.min(), rel=1e-9)
