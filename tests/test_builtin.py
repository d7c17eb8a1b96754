"""Tests of the built-in gripper packages (isfgrasp.builtin).

Forward kinematics here is an independent ~20-line URDF reader (rpy = Rz Ry Rx, axes in
the joint frame, mimic = multiplier * master + offset), so these tests pin the URDF
conventions rather than trusting the loader under test elsewhere.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

import isfgrasp.builtin as builtin
from conftest import shared_dir
from isfgrasp.builtin import (
    BUILTIN_GRIPPERS,
    GroovePad,
    ParallelJawParams,
    ThreeFingerParams,
    builtin_gripper_path,
    builtin_names,
    gripper_package_path,
)
from isfgrasp.errors import InputError

PARALLEL = ["groove-r10", "flat", "vblock"]
ALL = ["flat", "groove-r10", "pivot-jaw", "three-finger", "three-finger-2j", "vblock"]
_SHARED = shared_dir()
GROOVE_Y10 = Path("/nonexistent") if _SHARED is None else (
    _SHARED / "grippers" / "groove-y10" / "groove-y10.gripper.toml")


@pytest.fixture(scope="module")
def packages(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("grippers")
    return {name: builtin_gripper_path(name, cache_dir=root) for name in builtin_names()}


class Package:
    """A written package: annotation, URDF joints and meshes, read back from disk."""

    def __init__(self, toml_path: Path) -> None:
        self.dir = toml_path.parent
        self.toml = tomllib.loads(toml_path.read_text())
        self.urdf = ET.parse(self.dir / self.toml["urdf"]).getroot()
        self.joints = {j.get("name"): j for j in self.urdf.iter("joint")}
        self.actuated = next(j for j in self.urdf.iter("joint") if j.find("mimic") is None)
        limit = self.actuated.find("limit")
        assert limit is not None
        self.lower, self.upper = float(limit.get("lower", 0)), float(limit.get("upper", 0))

    def link_mesh(self, link: str) -> trimesh.Trimesh:
        elem = self.urdf.find(f"link[@name='{link}']/collision/geometry/mesh")
        assert elem is not None
        return trimesh.load(self.dir / elem.get("filename", ""), force="mesh")

    def patches(self) -> list[tuple[str, trimesh.Trimesh]]:
        return [(f["link"], trimesh.load(self.dir / f["contact_mesh"], force="mesh"))
                for f in self.toml["fingers"]]

    def link_pose(self, link: str, q: float, others: float = 0.0) -> np.ndarray:
        """Pose at ``q`` of the first actuated joint, ``others`` for any other actuated
        joint (mimics follow their master), through the chain of parents."""
        joint = next(j for j in self.urdf.iter("joint") if j.find("child").get("link") == link)
        parent = joint.find("parent").get("link")
        above = (np.eye(4) if parent == self.toml["base_link"]
                 else self.link_pose(parent, q, others))
        return above @ self._joint_pose(joint, q, others)

    def _joint_pose(self, joint: ET.Element, q: float, others: float) -> np.ndarray:
        origin, axis = joint.find("origin"), joint.find("axis")
        T = np.eye(4)
        T[:3, 3] = [float(v) for v in origin.get("xyz").split()]
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in origin.get("rpy").split()]
                                        ).as_matrix()
        a = np.array([float(v) for v in axis.get("xyz").split()])
        mimic = joint.find("mimic")
        master = joint.get("name") if mimic is None else mimic.get("joint")
        base = q if master == self.actuated.get("name") else others
        value = base if mimic is None else (float(mimic.get("multiplier", 1)) * base
                                            + float(mimic.get("offset", 0)))
        M = np.eye(4)
        if joint.get("type") == "prismatic":
            M[:3, 3] = value * a
        else:
            M[:3, :3] = Rotation.from_rotvec(value * a).as_matrix()
        return T @ M

    @property
    def mid(self) -> float:
        return 0.5 * (self.lower + self.upper)


def posed(mesh: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    m = mesh.copy()
    m.apply_transform(T)
    return m


def centroid(mesh: trimesh.Trimesh) -> np.ndarray:
    return np.asarray(mesh.area_faces @ mesh.triangles_center / mesh.area)


def mean_normal(mesh: trimesh.Trimesh) -> np.ndarray:
    return np.asarray(mesh.area_faces @ mesh.face_normals / mesh.area)


# ------------------------------------------------------------------------------ API


def test_names_and_table() -> None:
    assert builtin_names() == ALL
    assert set(BUILTIN_GRIPPERS) == set(ALL)
    for name, params in BUILTIN_GRIPPERS.items():
        assert params.name == name
        assert dataclasses.is_dataclass(params)
        with pytest.raises(dataclasses.FrozenInstanceError):
            params.name = "x"  # type: ignore[misc]


def test_unknown_name_lists_known_names(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="known: flat, groove-r10, pivot-jaw, three-finger, "
                       "three-finger-2j, vblock"):
        builtin_gripper_path("groove-r11", cache_dir=tmp_path)


@pytest.mark.parametrize("make", [
    lambda: GroovePad(radius=0.004, depth=0.005),
    lambda: GroovePad(radius=-0.01),
    lambda: ParallelJawParams("x", width_range=(0.03, 0.01)),
    lambda: ThreeFingerParams("x", finger_width=0.03),
    lambda: ParallelJawParams("../escape"),
])
def test_bad_parameters_raise(make) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(InputError):
        make()


def test_pad_that_does_not_fit_raises(tmp_path: Path) -> None:
    params = ParallelJawParams("tall", GroovePad(radius=0.02, depth=0.015), finger_height=0.03)
    with pytest.raises(InputError, match="does not fit"):
        builtin.write_gripper_package(params, tmp_path)


# ---------------------------------------------------------------------------- cache


def test_cache_is_reused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    first = builtin_gripper_path("flat", cache_dir=tmp_path)
    stamp = {p: p.stat().st_mtime_ns for p in first.parent.rglob("*")}

    def fail(*args: object) -> Path:
        raise AssertionError("the cached package was rewritten")

    monkeypatch.setattr(builtin, "write_gripper_package", fail)
    second = builtin_gripper_path("flat", cache_dir=tmp_path)
    assert second == first
    assert {p: p.stat().st_mtime_ns for p in first.parent.rglob("*")} == stamp
    assert [p.name for p in tmp_path.iterdir()] == [first.parent.name]  # no temp dirs left
    assert first.parent.name.startswith("flat-")


def test_different_params_give_different_dirs(tmp_path: Path) -> None:
    base = BUILTIN_GRIPPERS["groove-r10"]
    assert isinstance(base, ParallelJawParams)
    other = dataclasses.replace(base, pad=GroovePad(radius=0.012, depth=0.004))
    a = gripper_package_path(base, cache_dir=tmp_path)
    b = gripper_package_path(other, cache_dir=tmp_path)
    assert a.parent != b.parent and a.name == b.name == "groove-r10.gripper.toml"
    assert gripper_package_path(dataclasses.replace(base), cache_dir=tmp_path) == a


def test_default_cache_dir_from_environment(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ISFGRASP_CACHE", str(tmp_path))
    path = builtin_gripper_path("vblock")
    assert path.parent.parent == tmp_path / "grippers"


# ------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("name", ALL)
def test_meshes_are_closed_outward_volumes(packages: dict[str, Path], name: str) -> None:
    pkg = Package(packages[name])
    for link in pkg.urdf.iter("link"):
        mesh = pkg.link_mesh(link.get("name", ""))
        assert mesh.is_watertight and mesh.is_winding_consistent
        assert mesh.volume > 0  # outward normals


@pytest.mark.parametrize("name", ALL)
def test_patch_lies_on_finger_and_points_out_of_it(packages: dict[str, Path],
                                                   name: str) -> None:
    pkg = Package(packages[name])
    for link, patch in pkg.patches():
        finger = pkg.link_mesh(link)
        assert len(patch.faces) > 0 and patch.is_winding_consistent
        _, distance, _ = trimesh.proximity.closest_point(finger, patch.vertices)
        assert distance.max() < 1e-6
        eps = 1e-4 * patch.face_normals
        assert not finger.contains(patch.triangles_center + eps).any()
        assert finger.contains(patch.triangles_center - eps).all()


@pytest.mark.parametrize("name", ALL)
def test_patch_normals_face_the_centre_line_at_mid_range(packages: dict[str, Path],
                                                         name: str) -> None:
    pkg = Package(packages[name])
    for link, patch in pkg.patches():
        m = posed(patch, pkg.link_pose(link, pkg.mid))
        to_axis = -m.triangles_center * [1.0, 1.0, 0.0]
        to_axis /= np.linalg.norm(to_axis, axis=1, keepdims=True)
        assert np.einsum("ij,ij->i", m.face_normals, to_axis).min() > 0.3
        c = centroid(m) * [1.0, 1.0, 0.0]
        assert mean_normal(m) @ (-c / np.linalg.norm(c)) > 0.7


def fit_circle(u: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle through 2-D points: centre (u, v) and radius."""
    A = np.column_stack([2 * u, 2 * v, np.ones_like(u)])
    (cu, cv, k), *_ = np.linalg.lstsq(A, u**2 + v**2, rcond=None)
    return float(cu), float(cv), float(math.sqrt(k + cu**2 + cv**2))


def test_groove_r10_radius_depth_and_centroid(packages: dict[str, Path]) -> None:
    pkg = Package(packages["groove-r10"])
    (_, left), (_, right) = pkg.patches()
    x, y, z = left.vertices.T
    cx, cz, radius = fit_circle(x, z)
    assert radius == pytest.approx(0.010, abs=1e-6)
    assert cz == pytest.approx(0.030, abs=1e-6) and cx < x.min()  # axis on the workpiece side
    assert x.max() - x.min() == pytest.approx(0.004, abs=1e-6)  # depth
    assert (z.max() - z.min(), y.max() - y.min()) == pytest.approx((0.016, 0.016), abs=1e-6)
    np.testing.assert_allclose(centroid(left), [0.0, 0.0, 0.030], atol=1e-7)
    np.testing.assert_allclose(right.vertices[:, 0].max(), -x.min(), atol=1e-9)  # mirrored
    assert (pkg.lower, pkg.upper) == (0.005, 0.015)


def test_flat_and_vblock_pads(packages: dict[str, Path]) -> None:
    (_, flat), _ = Package(packages["flat"]).patches()
    np.testing.assert_allclose(flat.face_normals, [[-1.0, 0.0, 0.0]] * len(flat.faces), atol=1e-6)
    assert flat.area == pytest.approx(0.016**2, rel=1e-5)
    (_, vee), _ = Package(packages["vblock"]).patches()
    n = vee.face_normals
    np.testing.assert_allclose(n[:, 0], -math.sqrt(0.5), atol=1e-5)  # 90 deg, float32 STL
    np.testing.assert_allclose(np.abs(n[:, 2]), math.sqrt(0.5), atol=1e-5)
    assert np.ptp(vee.vertices[:, 0]) == pytest.approx(0.004, abs=1e-6)


@pytest.mark.skipif(not GROOVE_Y10.is_file(), reason="reference package groove-y10 absent")
def test_groove_r10_matches_reference_groove_y10(packages: dict[str, Path]) -> None:
    ours, ref = Package(packages["groove-r10"]), Package(GROOVE_Y10)
    assert (ours.lower, ours.upper) == (ref.lower, ref.upper)
    for (link, a), (_, b) in zip(ours.patches(), ref.patches(), strict=True):
        np.testing.assert_allclose(centroid(a), centroid(b), atol=1e-6)
        np.testing.assert_allclose(mean_normal(a), mean_normal(b), atol=1e-4)
        assert a.area == pytest.approx(b.area, rel=1e-4)
        np.testing.assert_allclose(ours.link_mesh(link).bounds, ref.link_mesh(link).bounds,
                                   atol=1e-6)
    np.testing.assert_allclose(ours.link_mesh("palm").bounds, ref.link_mesh("palm").bounds)


@pytest.mark.parametrize("name", PARALLEL)
def test_parallel_jaw_width_is_twice_the_joint(packages: dict[str, Path], name: str) -> None:
    pkg = Package(packages[name])
    (left, lp), (right, rp) = pkg.patches()
    for q in np.linspace(pkg.lower, pkg.upper, 5):
        cl = centroid(posed(lp, pkg.link_pose(left, q)))
        cr = centroid(posed(rp, pkg.link_pose(right, q)))
        assert cl[0] - cr[0] == pytest.approx(2 * q, abs=1e-8)
        np.testing.assert_allclose((cl + cr)[1:], [0.0, 0.06], atol=1e-8)


def test_three_finger_geometry(packages: dict[str, Path]) -> None:
    pkg = Package(packages["three-finger"])
    assert pkg.mid == 0.0
    j2 = pkg.joints["finger_2_joint"]
    assert j2.find("axis").get("xyz") == "0.0 -1.0 0.0"
    assert float(j2.find("mimic").get("multiplier")) == -1.0
    patches = pkg.patches()
    radial = []
    for q in (pkg.lower, 0.0, pkg.upper):
        cs = [centroid(posed(p, pkg.link_pose(link, q))) for link, p in patches]
        r = [math.hypot(c[0], c[1]) for c in cs]
        assert max(r) - min(r) < 1e-9  # the mimics move like the master
        angles = sorted(math.degrees(math.atan2(c[1], c[0])) % 360 for c in cs)
        np.testing.assert_allclose(np.diff(angles), [120.0, 120.0], atol=1e-6)
        radial.append(r[0])
    assert radial[0] == pytest.approx(0.005, abs=5e-4)  # closed
    assert radial[2] == pytest.approx(0.015, abs=5e-4)  # open: positive q opens
    # at mid-range the three grooves lie on one cylinder R = 10 mm about the centre line
    pts = np.concatenate([posed(p, pkg.link_pose(link, 0.0)).vertices for link, p in patches])
    cx, cy, radius = fit_circle(pts[:, 0], pts[:, 1])
    assert (cx, cy, radius) == pytest.approx((0.0, 0.0, 0.010), abs=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_fingers_never_collide(packages: dict[str, Path], name: str) -> None:
    pkg = Package(packages[name])
    fingers = [link for link, _ in pkg.patches()]
    meshes = {link: pkg.link_mesh(link) for link in fingers}
    for q in np.linspace(pkg.lower, pkg.upper, 5):
        manager = trimesh.collision.CollisionManager()
        for link in fingers:
            manager.add_object(link, meshes[link], pkg.link_pose(link, q))
        assert manager.min_distance_internal() > 5e-4


@pytest.mark.parametrize("name", ALL)
def test_inertials_follow_the_meshes(packages: dict[str, Path], name: str) -> None:
    pkg = Package(packages[name])
    for link in pkg.urdf.iter("link"):
        mesh = pkg.link_mesh(link.get("name", ""))
        mass = float(link.find("inertial/mass").get("value"))
        assert mass == pytest.approx(2700.0 * mesh.volume, rel=1e-5)
        I = link.find("inertial/inertia")
        ixx, ixy, ixz, iyy, iyz, izz = (float(I.get(k)) for k in
                                        ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        assert np.linalg.eigvalsh(tensor).min() > 0


# ------------------------------------------------------------------- other readers


@pytest.mark.parametrize("name", ALL)
def test_loads_with_load_gripper(packages: dict[str, Path], name: str) -> None:
    gripper_module = pytest.importorskip("isfgrasp.gripper")
    if not hasattr(gripper_module, "load_gripper"):
        pytest.skip("isfgrasp.gripper.load_gripper does not exist yet")
    g = gripper_module.load_gripper(packages[name])
    assert g.name == name and len(g.fingers) == (3 if name.startswith("three-finger") else 2)
    if name in PARALLEL:
        for q in np.linspace(0.005, 0.015, 5):
            assert g.width([q]) == pytest.approx(2 * q, abs=1e-6)


@pytest.mark.parametrize("name", ALL)
def test_mujoco_compiles_the_urdf(packages: dict[str, Path], name: str) -> None:
    mujoco = pytest.importorskip("mujoco")
    pkg = Package(packages[name])
    model = mujoco.MjModel.from_xml_path(str(pkg.dir / pkg.toml["urdf"]))
    assert model.njnt == len(pkg.joints)
    assert (model.body_mass[1:] > 0).all()


def test_pivot_jaw_geometry(packages: dict[str, Path]) -> None:
    """Hinges at x = +-10 mm (half the mid width), pad centroid 30 mm up the finger: the
    centroid distance is 2 (0.010 + 0.030 sin q), 10 .. 30 mm over the joint range."""
    pkg = Package(packages["pivot-jaw"])
    assert pkg.actuated.get("type") == "revolute"
    assert pkg.upper == pytest.approx(math.asin(0.005 / 0.030))
    assert pkg.lower == pytest.approx(-pkg.upper)
    (left, lp), (right, rp) = pkg.patches()
    for q in np.linspace(pkg.lower, pkg.upper, 5):
        cl = centroid(posed(lp, pkg.link_pose(left, q)))
        cr = centroid(posed(rp, pkg.link_pose(right, q)))
        assert cl[0] - cr[0] == pytest.approx(2 * (0.010 + 0.030 * math.sin(q)), abs=1e-8)
        assert cl[2] == pytest.approx(0.030 * math.cos(q), abs=1e-8)  # tilts on its hinge
        # the pads tilt with the finger: normals -x rotated by q about +y (left)
        n = mean_normal(posed(lp, pkg.link_pose(left, q)))
        n /= np.linalg.norm(n)
        np.testing.assert_allclose(n, [-math.cos(q), 0.0, math.sin(q)], atol=1e-6)


def test_three_finger_two_joints_geometry(packages: dict[str, Path]) -> None:
    """Proximal hinge at the palm, distal hinge 20 mm up: the patch centroid (35 mm up at
    zero) lies at radius r0 + 0.020 sin q1 + 0.015 sin(q1 + q2) from the centre line."""
    pkg = Package(packages["three-finger-2j"])
    r0 = math.hypot(*[float(v) for v in pkg.joints["finger_joint"].find("origin")
                      .get("xyz").split()][:2])
    patches = pkg.patches()
    assert float(pkg.joints["finger_2_distal_joint"].find("mimic").get("multiplier")) == -1.0
    for q1, q2 in [(0.0, 0.0), (0.1, -0.1), (-0.12, 0.12), (0.14, 0.12)]:
        radius = [math.hypot(*centroid(posed(p, pkg.link_pose(link, q1, q2)))[:2])
                  for link, p in patches]
        expect = r0 - 0.0 + 0.020 * math.sin(q1) + 0.015 * math.sin(q1 + q2)
        np.testing.assert_allclose(radius, expect, atol=1e-8)
