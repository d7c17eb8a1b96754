"""Tests of :mod:`isfgrasp.gripper` and the URDF reader behind it."""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from conftest import (
    geometry_xml,
    joint_xml,
    link_xml,
    parallel_gripper,
    pose,
    rot_y,
    rot_z,
    three_finger_urdf,
    write_toml,
    write_urdf,
)
from isfgrasp import _urdf
from isfgrasp.errors import GripperFormatError, InputError
from isfgrasp.gripper import Finger, Gripper, gripper_from_urdf, load_gripper, sample_patch

# ------------------------------------------------------------------------- groove-y10


@pytest.fixture
def groove(groove_y10_path: Path) -> Gripper:
    return load_gripper(groove_y10_path)


def test_groove_basics(groove: Gripper, groove_y10_path: Path) -> None:
    assert groove.name == "groove-y10"
    assert groove.path == groove_y10_path
    assert groove.base_link == "palm"
    assert groove.joint_names == ("finger_joint",)
    np.testing.assert_allclose(groove.initial, [0.01])  # middle of [0.005, 0.015]
    np.testing.assert_allclose(groove.lower, [0.005])
    np.testing.assert_allclose(groove.upper, [0.015])
    np.testing.assert_allclose(groove.approach, [0, 0, 1])
    assert [f.link for f in groove.fingers] == ["finger_left", "finger_right"]
    assert set(groove.link_meshes) == {"palm", "finger_left", "finger_right"}
    np.testing.assert_allclose(groove.link_meshes["palm"].bounds,
                               [[-0.03, -0.015, -0.02], [0.03, 0.015, 0.0]], atol=1e-7)


@pytest.mark.parametrize("q", [0.005, 0.0075, 0.01, 0.0125, 0.015])
def test_groove_width_is_twice_the_joint(groove: Gripper, q: float) -> None:
    assert groove.width([q]) == pytest.approx(2 * q, abs=1e-6)
    np.testing.assert_allclose(groove.closing_axis([q]), [-1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(groove.contact_center([q]), [0, 0, 0.03], atol=1e-6)


def test_groove_patch_centroid_and_normals(groove: Gripper) -> None:
    axis_x = {"finger_left": -0.008623, "finger_right": 0.008623}  # groove axes, TOML comment
    for f in groove.fingers:
        np.testing.assert_allclose(f.centroid, [0, 0, 0.03], atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(f.normals, axis=1), 1.0)
        # concave groove: every normal points at the groove axis (x = axis_x, z = 0.03)
        to_axis = np.array([axis_x[f.link], 0.0, 0.03]) - f.points
        to_axis[:, 1] = 0.0
        assert np.all(np.einsum("ij,ij->i", to_axis, f.normals) > 0)
    (pl, nl), (pr, nr) = groove.finger_points(groove.initial)
    assert np.all(pl[:, 0] > 0) and np.all(nl[:, 0] < 0)  # left jaw at +x faces -x
    assert np.all(pr[:, 0] < 0) and np.all(nr[:, 0] > 0)


def test_groove_samples(groove: Gripper, groove_y10_path: Path) -> None:
    for f in groove.fingers:
        dist = np.asarray(f.patch.nearest.on_surface(f.points)[1])
        assert dist.max() < 1e-7  # samples lie on the patch
        nn = cKDTree(f.points).query(f.points, k=2)[0][:, 1]
        assert 0.4e-3 < np.median(nn) < 1.2e-3  # about patch_spacing apart
        assert not f.points.flags.writeable
    again = load_gripper(groove_y10_path)
    for a, b in zip(groove.fingers, again.fingers, strict=True):
        np.testing.assert_array_equal(a.points, b.points)  # deterministic
        np.testing.assert_array_equal(a.normals, b.normals)
    coarse = load_gripper(groove_y10_path, patch_spacing=0.002)
    assert len(coarse.fingers[0].points) < 0.4 * len(groove.fingers[0].points)


def test_groove_inverted_patch_is_reoriented(groove: Gripper, groove_y10_path: Path,
                                             tmp_path: Path) -> None:
    copy = tmp_path / "groove"
    shutil.copytree(groove_y10_path.parent, copy)
    for side in ("left", "right"):
        stl = copy / "meshes" / f"{side}_contact.stl"
        stl.chmod(0o644)
        mesh = trimesh.load(stl, force="mesh")
        assert isinstance(mesh, trimesh.Trimesh)
        mesh.invert()
        mesh.export(stl)
    flipped = load_gripper(copy / groove_y10_path.name)
    for a, b in zip(groove.fingers, flipped.fingers, strict=True):
        np.testing.assert_allclose(a.normals.mean(axis=0), b.normals.mean(axis=0), atol=1e-6)
        np.testing.assert_allclose(a.patch.face_normals.sum(axis=0),
                                   b.patch.face_normals.sum(axis=0), atol=1e-6)


# ------------------------------------------------------------------ parallel, rotated


@pytest.mark.parametrize(("fmt", "scale_mm", "contact", "inward"), [
    ("obj", False, "faces", False),
    ("ply", True, "faces", False),
    ("off", False, "mesh", False),
    ("glb", True, "mesh", True),
    ("stl", False, "mesh", True),
])
def test_parallel_rotated_frames(tmp_path: Path, fmt: str, scale_mm: bool, contact: str,
                                 inward: bool) -> None:
    g = load_gripper(parallel_gripper(tmp_path, fmt=fmt, scale_mm=scale_mm, contact=contact,
                                      inward_patch=inward))
    assert g.joint_names == ("finger_joint",)
    np.testing.assert_allclose(g.initial, [0.005])
    for q in (0.0, 0.003, 0.01):
        assert g.width([q]) == pytest.approx(0.016 + 2 * q, abs=1e-9)
        np.testing.assert_allclose(g.contact_centroids([q]),
                                   [[0.008 + q, 0, 0.03], [-0.008 - q, 0, 0.03]], atol=1e-9)
    (pa, na), (pb, nb) = g.finger_points([0.002])
    np.testing.assert_allclose(na, np.tile([-1.0, 0, 0], (len(na), 1)), atol=1e-9)
    np.testing.assert_allclose(nb, np.tile([1.0, 0, 0], (len(nb), 1)), atol=1e-9)
    np.testing.assert_allclose(pa[:, 0], 0.010, atol=1e-9)
    assert 150 <= len(pa) <= 260  # a 10 mm x 20 mm face at 1 mm spacing
    # link meshes: <box> with origin, scaled and package:// meshes, visual-only link
    np.testing.assert_allclose(g.link_meshes["palm"].bounds,
                               [[-0.03, -0.015, -0.02], [0.03, 0.015, 0.0]], atol=1e-9)
    posed = g.posed_meshes(np.eye(4), [0.0])
    np.testing.assert_allclose(posed["finger_a"].bounds,
                               [[0.008, -0.005, 0.02], [0.012, 0.005, 0.04]], atol=1e-7)
    np.testing.assert_allclose(posed["finger_b"].bounds,
                               [[-0.012, -0.005, 0.02], [-0.008, 0.005, 0.04]], atol=1e-7)
    np.testing.assert_allclose(g.link_meshes["camera"].bounds,
                               [[-0.005, 0.015, -0.005], [0.005, 0.025, 0.005]], atol=1e-9)
    assert "tcp" not in g.link_meshes


def test_parallel_forward_kinematics_by_hand(tmp_path: Path) -> None:
    g = load_gripper(parallel_gripper(tmp_path))
    q = 0.004
    poses = g.link_poses([q])
    assert list(poses) == list(g.table.link_names) and poses["palm"] == pytest.approx(np.eye(4))
    np.testing.assert_allclose(poses["finger_a"], pose(rot_y(math.pi / 2), (q, 0, 0)),
                               atol=1e-12)
    # axis "0 0 -2" normalised, mimic multiplier -1: moves -x
    np.testing.assert_allclose(poses["finger_b"], pose(rot_y(-math.pi / 2), (-q, 0, 0)),
                               atol=1e-12)
    np.testing.assert_allclose(poses["tcp"], pose(None, (0, 0, 0.03)))
    np.testing.assert_allclose(g.link_pose("finger_b", [q]), poses["finger_b"])
    J = g.table.point_jacobian(g.table.link_index("finger_b"), np.array([q]),
                               np.array([[0.01, 0.02, 0.03], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(J[:, :, 0], [[-1, 0, 0], [-1, 0, 0]], atol=1e-12)


def test_posed_meshes_apply_grasp_pose(tmp_path: Path) -> None:
    g = load_gripper(parallel_gripper(tmp_path))
    gripper2object = pose(rot_z(0.3) @ rot_y(0.2), (0.1, -0.2, 0.3))
    q = [0.007]
    posed = g.posed_meshes(gripper2object, q)
    assert set(posed) == set(g.link_meshes)
    for name, mesh in g.link_meshes.items():
        T = gripper2object @ g.link_pose(name, q)
        np.testing.assert_allclose(posed[name].vertices,
                                   mesh.vertices @ T[:3, :3].T + T[:3, 3], atol=1e-12)
        assert posed[name] is not mesh


# ----------------------------------------------------------------------- three finger


@pytest.fixture
def three(tmp_path: Path) -> Gripper:
    fingers = [{"link": f"distal_{k}",
                "contact_faces": {"normal": [-1.0, 0.0, 0.0], "max_angle_deg": 10.0}}
               for k in range(3)]
    return gripper_from_urdf(three_finger_urdf(tmp_path), fingers)


def test_three_finger_table(three: Gripper) -> None:
    t = three.table
    assert three.joint_names == ("spread", "close")  # URDF document order
    np.testing.assert_allclose(three.lower, [-np.inf, -0.5])
    np.testing.assert_allclose(three.upper, [np.inf, 1.0])
    np.testing.assert_allclose(three.initial, [0.0, 0.25])  # continuous -> 0
    assert t.link_names[0] == "palm" and len(t.link_names) == 8
    chain = slice(t.chain_start[t.link_index("distal_1")],
                  t.chain_start[t.link_index("distal_1") + 1])
    # palm -spread-> spreader -proximal_1 (close + 0.2)-> -distal_1 (-0.5 prox + 0.3)->
    np.testing.assert_array_equal(t.actuated[chain], [0, 1, 1])
    np.testing.assert_allclose(t.multiplier[chain], [1.0, 1.0, -0.5])
    np.testing.assert_allclose(t.offset[chain], [0.0, 0.2, 0.2])


def test_three_finger_forward_kinematics_by_hand(three: Gripper) -> None:
    s, c = 0.3, 0.6
    poses = three.link_poses([s, c])
    yaw = 2 * math.pi / 3
    prox1 = (pose(rot_z(s)) @ pose(rot_z(yaw), (0.03 * math.cos(yaw), 0.03 * math.sin(yaw), 0))
             @ pose(rot_y(-(c + 0.2))))  # axis 0 -1 0: angle a about -y is rot_y(-a)
    np.testing.assert_allclose(poses["proximal_1"], prox1, atol=1e-12)
    distal1 = prox1 @ pose(None, (0, 0, 0.04)) @ pose(rot_y(-(-0.5 * (c + 0.2) + 0.3)))
    np.testing.assert_allclose(poses["distal_1"], distal1, atol=1e-12)
    distal0 = (pose(None, (0.03, 0, 0)) @ pose(rot_y(-c)) @ pose(None, (0, 0, 0.04))
               @ pose(rot_y(-(-0.5 * c + 0.3))))
    np.testing.assert_allclose(poses["distal_0"], distal0, atol=1e-12)


def test_three_finger_geometry(three: Gripper) -> None:
    q = np.array([0.0, -0.2])
    c = three.contact_centroids(q)
    # at spread 0, fingers 1 and 2 mirror each other in y
    np.testing.assert_allclose(c[1] * [1, -1, 1], c[2], atol=1e-12)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    assert three.width(q) == pytest.approx(d.max())
    np.testing.assert_allclose(three.contact_center(q), c.mean(axis=0))
    ax = three.closing_axis(q)
    np.testing.assert_allclose(ax, (c[1] - c[0]) / np.linalg.norm(c[1] - c[0]))
    for p, n in three.finger_points(q):  # pads face the hand's axis (base z)
        assert np.all(np.einsum("ij,ij->i", -p[:, :2], n[:, :2]) > 0)


@pytest.mark.parametrize("seed", range(5))
def test_jacobian_matches_finite_differences(three: Gripper, tmp_path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    parallel = load_gripper(parallel_gripper(tmp_path))
    for g in (three, parallel):
        t = g.table
        lo = np.where(np.isfinite(t.lower), t.lower, -3.0)
        hi = np.where(np.isfinite(t.upper), t.upper, 3.0)
        q = rng.uniform(lo, hi)
        pts = rng.normal(scale=0.02, size=(4, 3))
        h = 1e-6
        for link in range(len(t.link_names)):
            J = t.point_jacobian(link, q, pts)
            for k in range(t.n_actuated):
                dq = np.zeros_like(q)
                dq[k] = h
                Tp, Tm = g.link_pose(link, q + dq), g.link_pose(link, q - dq)
                fd = ((pts @ Tp[:3, :3].T + Tp[:3, 3]) - (pts @ Tm[:3, :3].T + Tm[:3, 3])) / (2 * h)
                np.testing.assert_allclose(J[:, :, k], fd, atol=1e-7)


def test_kernel_matmul_is_blas_matmul() -> None:
    """The kernels' ``matmul`` (fused multiply-adds over ``k`` in order) gives what ``@``
    gives; bit for bit where the BLAS accumulates that way (OpenBLAS' FMA kernels: the
    probe tells), so that plans match those computed with ``@``."""
    from isfgrasp._kinematics import matmul

    probe_a = np.array([[-1.0, 1.0 + 2.0**-27]])
    probe_b = np.array([[1.0], [1.0 - 2.0**-27]])
    fused = float((probe_a @ probe_b)[0, 0]) == -(2.0**-54)  # plain arithmetic gives 0
    assert float(matmul(probe_a, probe_b)[0, 0]) == -(2.0**-54)
    rng = np.random.default_rng(0)
    for n in range(1, 7):
        for _ in range(300):
            A = rng.standard_normal((n, n))
            B = rng.standard_normal((n, n))
            if fused:
                assert np.array_equal(matmul(A, B), A @ B)
            else:
                np.testing.assert_allclose(matmul(A, B), A @ B, rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------------ conventions


@settings(max_examples=50, deadline=None, derandomize=True)
@given(st.tuples(*[st.floats(-math.pi, math.pi)] * 3))
def test_rpy_is_fixed_axis_roll_pitch_yaw(rpy: tuple[float, float, float]) -> None:
    expected = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, then y, then z
    np.testing.assert_allclose(_urdf.rpy_matrix(np.array(rpy)), expected, atol=1e-12)
    r, p, y = rpy
    Rx = Rotation.from_rotvec([r, 0, 0]).as_matrix()
    np.testing.assert_allclose(_urdf.rpy_matrix(np.array(rpy)),
                               rot_z(y) @ rot_y(p) @ Rx, atol=1e-12)


def test_joint_origin_rpy_and_revolute_motion(tmp_path: Path) -> None:
    links = [link_xml("palm"), link_xml("mid"),
             link_xml("finger", geometry_xml("box", xyz="0 0 0.01", size="0.01 0.01 0.02"))]
    joints = [
        joint_xml("fix", "fixed", "palm", "mid", xyz="0.1 0.2 0.3", rpy="0.1 0.2 0.3",
                  axis=None, limit=None),
        joint_xml("rev", "revolute", "mid", "finger", xyz="0 0 0.05", rpy="0 0 0.5",
                  axis="1 1 0", limit=(-1, 1)),
    ]
    urdf = write_urdf(tmp_path / "r.urdf", links, joints)
    g = gripper_from_urdf(urdf, [{"link": "finger", "contact_faces": {
        "normal": [0, 0, 1], "max_angle_deg": 5}}])
    a = 0.7
    mid = pose(Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix(), (0.1, 0.2, 0.3))
    rev = pose(rot_z(0.5), (0, 0, 0.05)) @ pose(
        Rotation.from_rotvec(a * np.array([1, 1, 0]) / math.sqrt(2)).as_matrix())
    np.testing.assert_allclose(g.link_pose("finger", [a]), mid @ rev, atol=1e-12)
    normals = g.fingers[0].normals
    np.testing.assert_allclose(normals, np.tile([0, 0, 1.0], (len(normals), 1)))


def test_public_types_are_frozen(tmp_path: Path) -> None:
    g = load_gripper(parallel_gripper(tmp_path))
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.name = "other"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.fingers[0].link = "other"  # type: ignore[misc]
    assert isinstance(g.fingers[0], Finger)
    assert g.fingers[0].link_index == g.table.link_index("finger_a")
    with pytest.raises(ValueError):
        g.fingers[0].normals[0, 0] = 1.0
    with pytest.raises(InputError, match="shape"):
        g.width([0.0, 0.0])


def test_package_path_candidates() -> None:
    cands = _urdf.resolve_mesh_path("package://pkg/meshes/a.stl", Path("/x/pkg/urdf/r.urdf"))
    assert Path("/x/pkg/meshes/a.stl") in cands
    assert cands[0] == Path("/x/pkg/urdf/meshes/a.stl")
    assert _urdf.resolve_mesh_path("m/a.stl", Path("/x/r.urdf")) == [Path("/x/m/a.stl")]


# ------------------------------------------------------------------ normal orientation


def _plate_gripper(tmp_path: Path, thickness: float, patch: trimesh.Trimesh,
                   collision: str | None = None) -> Path:
    """One finger: a plate ``x in [0, thickness]``; ``patch`` goes in contact.stl."""
    patch.export(tmp_path / "contact.stl")
    links = [link_xml("palm"), link_xml("finger", collision or geometry_xml(
        "box", xyz=f"{thickness / 2} 0 0.01", size=f"{thickness} 0.01 0.02"))]
    joints = [joint_xml("j", "prismatic", "palm", "finger", limit=(0, 0.01))]
    write_urdf(tmp_path / "p.urdf", links, joints)
    return write_toml(tmp_path / "p.gripper.toml",
                      [{"link": "finger", "contact_mesh": "contact.stl"}], urdf="p.urdf")


def _grid_patch(x: float, n: int = 8) -> trimesh.Trimesh:
    """A square grid of triangles on the plane ``x``, wound towards ``+x``."""
    y, z = np.meshgrid(np.linspace(-0.004, 0.004, n + 1), np.linspace(0.002, 0.018, n + 1))
    v = np.column_stack([np.full(y.size, x), y.ravel(), z.ravel()])
    i = np.arange(n * (n + 1)).reshape(n, n + 1)[:, :n].ravel()
    f = np.concatenate([np.column_stack([i, i + 1, i + n + 2]),
                        np.column_stack([i, i + n + 2, i + n + 1])])
    mesh = trimesh.Trimesh(v, f, process=False)
    if mesh.face_normals[0, 0] < 0:
        mesh.invert()
    return mesh


@pytest.mark.parametrize("thickness", [0.005, 0.0005])
def test_inconsistent_inward_patch_is_oriented_outward(tmp_path: Path, thickness: float) -> None:
    patch = _grid_patch(0.0)  # on the plate's -x face, wound towards +x: inward
    faces = patch.faces.copy()
    flip = np.random.default_rng(0).random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    g = load_gripper(_plate_gripper(tmp_path, thickness, trimesh.Trimesh(patch.vertices, faces)))
    np.testing.assert_allclose(g.fingers[0].normals[:, 0], -1.0)
    np.testing.assert_allclose(g.fingers[0].patch.face_normals[:, 0], -1.0)
    assert g.fingers[0].patch.is_winding_consistent


def test_open_link_mesh_keeps_file_winding(tmp_path: Path,
                                           caplog: pytest.LogCaptureFixture) -> None:
    sheet = _grid_patch(0.0)
    sheet.export(tmp_path / "sheet.stl")
    toml = _plate_gripper(tmp_path, 0.005, _grid_patch(0.0),
                          collision=geometry_xml("mesh", filename="sheet.stl"))
    with caplog.at_level(logging.WARNING, logger="isfgrasp.gripper"):
        g = load_gripper(toml)
    np.testing.assert_allclose(g.fingers[0].normals[:, 0], 1.0)  # as wound in the file
    assert "kept the file's winding" in caplog.text


def test_sample_patch_flat_square() -> None:
    v = np.array([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0], [0, 0.01, 0]]) + 0.0003
    square = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]])
    p1, n1 = sample_patch(square, 0.001)
    p2, n2 = sample_patch(square, 0.001)
    np.testing.assert_array_equal(p1, p2)
    assert 90 <= len(p1) <= 130
    np.testing.assert_allclose(p1[:, 2], 0.0003)
    np.testing.assert_allclose(n1, np.tile([0, 0, 1.0], (len(n1), 1)))
    nn = cKDTree(p1).query(p1, k=2)[0][:, 1]
    assert 0.5e-3 < np.median(nn) < 1.3e-3
    assert len(sample_patch(square, 0.001, seed=1)[0]) == pytest.approx(len(p1), rel=0.1)


# ----------------------------------------------------------------------------- errors


def _simple(tmp_path: Path, *, links: list[str] | None = None, joints: list[str] | None = None,
            fingers: list[dict[str, object]] | None = None, **top: object) -> Path:
    """A one-finger gripper package; arguments replace its parts."""
    links = links if links is not None else [
        link_xml("palm", geometry_xml("box", size="0.06 0.03 0.02")),
        link_xml("finger", geometry_xml("box", xyz="0.01 0 0.03", size="0.004 0.01 0.02")),
    ]
    joints = joints if joints is not None else [
        joint_xml("j", "prismatic", "palm", "finger", limit=(0.0, 0.01))]
    write_urdf(tmp_path / "g.urdf", links, joints)
    if fingers is None:
        fingers = [{"link": "finger",
                    "contact_faces": {"normal": [-1.0, 0.0, 0.0], "max_angle_deg": 10.0}}]
    top.setdefault("urdf", "g.urdf")
    return write_toml(tmp_path / "g.gripper.toml", fingers, **top)


def test_simple_package_loads(tmp_path: Path) -> None:
    g = load_gripper(_simple(tmp_path))
    assert g.name == "test" and g.joint_names == ("j",)
    np.testing.assert_allclose(g.fingers[0].centroid, [0.008, 0, 0.03], atol=1e-12)


BOX = geometry_xml("box", size="0.01 0.01 0.01")
PALM, FINGER = link_xml("palm", BOX), link_xml("finger", BOX)
FACES = {"normal": [1.0, 0.0, 0.0], "max_angle_deg": 10.0}

ERROR_CASES = {
    "unknown finger key": ({"fingers": [{"link": "finger", "contact_faces": FACES,
                                         "colour": "red"}]}, r"fingers\[0\].*unknown keys"),
    "both patches": ({"fingers": [{"link": "finger", "contact_faces": FACES,
                                   "contact_mesh": "a.stl"}]}, "exactly one of"),
    "no patch": ({"fingers": [{"link": "finger"}]}, "exactly one of"),
    "unknown link": ({"fingers": [{"link": "nope", "contact_faces": FACES}]},
                     r"fingers\[0\]\.link: link 'nope' is not in the URDF"),
    "missing contact mesh": ({"fingers": [{"link": "finger", "contact_mesh": "nope.stl"}]},
                             r"contact_mesh: mesh file not found: .*nope\.stl"),
    "faces select none": ({"fingers": [{"link": "finger", "contact_faces": {
        "normal": [1.0, 1.0, 0.0], "max_angle_deg": 10.0}}]},
        r"contact_faces: no face .* closest is 45\.0 degrees"),
    "faces keys": ({"fingers": [{"link": "finger", "contact_faces": {"normal": [1, 0, 0]}}]},
                   "max_angle_deg"),
    "no fingers": ({"fingers": []}, "'fingers' is missing"),
    "no urdf key": ({"urdf": None}, "'urdf' is missing"),
    "urdf missing": ({"urdf": "nope.urdf"}, r"toml: urdf: URDF file not found: .*nope\.urdf"),
    "unknown base": ({"base_link": "nope"}, "base_link: unknown base_link 'nope'"),
    "initial unknown": ({"initial": {"nope": 0.0}}, r"initial\.nope: 'nope' is not an actuated"),
    "initial outside": ({"initial": {"j": 0.5}}, r"initial\.j: 0\.5 is outside the limits"),
    "initial nan": ({"initial": {"j": math.nan}}, r"initial\.j: expected a finite number"),
    "approach nan": ({"approach": [math.nan, 0.0, 1.0]}, "approach: expected three finite"),
    "approach zero": ({"approach": [0, 0, 0]}, "approach: expected three finite"),
    "name type": ({"name": 3}, "name: expected a string"),
    "lower > upper": ({"joints": [joint_xml("j", "prismatic", "palm", "finger",
                                            limit=(0.02, 0.01))]},
                      r"joint 'j' <limit>: lower = 0\.02 > upper = 0\.01"),
    "no actuated": ({"joints": [joint_xml("j", "fixed", "palm", "finger", axis=None,
                                          limit=None)]}, "no actuated joint"),
    "nan in urdf": ({"joints": [joint_xml("j", "prismatic", "palm", "finger", xyz="nan 0 0")]},
                    r"joint 'j' <origin xyz>: non-finite"),
    "floating": ({"joints": [joint_xml("j", "floating", "palm", "finger")]},
                 "'floating' is not supported"),
    "planar": ({"joints": [joint_xml("j", "planar", "palm", "finger")]},
               "'planar' is not supported"),
    "bad type": ({"joints": [joint_xml("j", "ball", "palm", "finger")]}, "unknown joint type"),
    "no limit": ({"joints": [joint_xml("j", "revolute", "palm", "finger", limit=None)]},
                 "revolute joint 'j' has no <limit>"),
    "zero axis": ({"joints": [joint_xml("j", "revolute", "palm", "finger", axis="0 0 0")]},
                  "axis is zero"),
    "mimic unknown": ({"joints": [joint_xml("j", "prismatic", "palm", "finger",
                                            mimic=("ghost", 1.0, 0.0))]},
                      "<mimic>: mimics unknown joint 'ghost'"),
    "mimic cycle": ({"links": [PALM, FINGER, link_xml("f2")], "joints": [
        joint_xml("j", "prismatic", "palm", "finger", mimic=("k", 1.0, 0.0)),
        joint_xml("k", "prismatic", "palm", "f2", mimic=("j", 1.0, 0.0))]}, "mimic cycle"),
    "mesh missing in urdf": ({"links": [PALM, link_xml("finger", geometry_xml(
        "mesh", filename="meshes/gone.stl"))]},
        r"link 'finger' <collision> #0 <mesh>: mesh file 'meshes/gone.stl' not found \(tried "),
    "unknown parent": ({"joints": [joint_xml("j", "prismatic", "base", "finger")]},
                       "parent link 'base' is not defined"),
    "two parents": ({"links": [PALM, FINGER, link_xml("x")], "joints": [
        joint_xml("j", "prismatic", "palm", "finger"),
        joint_xml("k", "prismatic", "x", "finger")]}, "child of both"),
    "two roots": ({"links": [PALM, FINGER, link_xml("x")]}, r"root links \['palm', 'x'\]"),
    "duplicate link": ({"links": [PALM, FINGER, FINGER]}, "defined twice"),
    "bad geometry": ({"links": [PALM, link_xml("finger", geometry_xml("capsule",
                                                                       radius="1"))]},
                     "unsupported geometry <capsule>"),
    "box size": ({"links": [PALM, link_xml("finger", geometry_xml("box", size="1 2"))]},
                 r"<box> size: expected 3 numbers, got 2"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_errors_name_file_field_and_fix(tmp_path: Path, case: str) -> None:
    kwargs, match = ERROR_CASES[case]
    toml = _simple(tmp_path, **kwargs)  # type: ignore[arg-type]
    with pytest.raises(GripperFormatError, match=match) as info:
        load_gripper(toml)
    err = info.value
    assert err.path is not None and err.fix
    assert err.path in {str(toml), str(tmp_path / "g.urdf")}


def test_error_file_level(tmp_path: Path) -> None:
    with pytest.raises(GripperFormatError, match="cannot read the gripper file"):
        load_gripper(tmp_path / "missing.gripper.toml")
    bad = tmp_path / "bad.gripper.toml"
    bad.write_text("urdf = \n")
    with pytest.raises(GripperFormatError, match="malformed TOML"):
        load_gripper(bad)
    toml = _simple(tmp_path)
    (tmp_path / "g.urdf").write_text("<robot><link name='a'></robot>")
    with pytest.raises(GripperFormatError, match="malformed XML"):
        load_gripper(toml)
    (tmp_path / "g.urdf").write_text("<sdf/>")
    with pytest.raises(GripperFormatError, match="not <robot>"):
        load_gripper(toml)


def test_error_unreadable_and_empty_meshes(tmp_path: Path) -> None:
    (tmp_path / "bad.ply").write_text("garbage")
    (tmp_path / "empty.stl").write_text("")
    for name, match in (("bad.ply", "cannot read mesh"), ("empty.stl", "has no triangles")):
        toml = _simple(tmp_path, fingers=[{"link": "finger", "contact_mesh": name}])
        with pytest.raises(GripperFormatError, match=match):
            load_gripper(toml)
    degenerate = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]], process=False)
    degenerate.export(tmp_path / "flat.stl")
    toml = _simple(tmp_path, fingers=[{"link": "finger", "contact_mesh": "flat.stl"}])
    with pytest.raises(GripperFormatError, match="no triangle"):
        load_gripper(toml)


def test_error_link_above_base(tmp_path: Path) -> None:
    links = [link_xml("world"), PALM, FINGER]
    joints = [joint_xml("w", "fixed", "world", "palm", axis=None, limit=None),
              joint_xml("j", "prismatic", "palm", "finger")]
    toml = _simple(tmp_path, links=links, joints=joints, base_link="palm",
                   fingers=[{"link": "world", "contact_faces": FACES}])
    with pytest.raises(GripperFormatError, match="'world' is not below the base link"):
        load_gripper(toml)


def test_error_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="patch_spacing"):
        load_gripper(_simple(tmp_path), patch_spacing=0.0)
    urdf = tmp_path / "g.urdf"
    with pytest.raises(GripperFormatError, match="initial: expected 1 finite values"):
        gripper_from_urdf(urdf, [{"link": "finger", "contact_faces": FACES}], initial=[1, 2])


def test_mimic_joint_without_limit_is_accepted(tmp_path: Path) -> None:
    links = [PALM, FINGER, link_xml("f2", BOX)]
    joints = [joint_xml("j", "revolute", "palm", "finger", limit=(0, 1)),
              joint_xml("k", "revolute", "palm", "f2", limit=None, mimic=("j", -2.0, 0.1))]
    g = load_gripper(_simple(tmp_path, links=links, joints=joints, initial={"j": 0.2}))
    assert g.joint_names == ("j",)
    np.testing.assert_allclose(g.initial, [0.2])


def test_warnings(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    links = [PALM, FINGER, link_xml("fixed_jaw", BOX)]
    joints = [joint_xml("j", "prismatic", "palm", "finger"),
              joint_xml("f", "fixed", "palm", "fixed_jaw", xyz="0.05 0 0", axis=None, limit=None)]
    fingers: list[dict[str, object]] = [{"link": "fixed_jaw", "contact_faces": FACES}]
    with caplog.at_level(logging.WARNING, logger="isfgrasp"):
        load_gripper(_simple(tmp_path, links=links, joints=joints, fingers=fingers,
                             extra_key=1))
    assert "'fixed_jaw' is not moved by any actuated joint" in caplog.text
    assert "unknown keys ['extra_key']" in caplog.text


def test_approach(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    g = load_gripper(_simple(tmp_path, approach=[0, 0, 2]))
    np.testing.assert_allclose(g.approach, [0, 0, 1])
    # fingers reach along base +x, closing along y: +z is suspicious
    links = [PALM, link_xml("a", geometry_xml("box", xyz="0.05 0.01 0", size="0.02 0.004 0.01")),
             link_xml("b", geometry_xml("box", xyz="0.05 -0.01 0", size="0.02 0.004 0.01"))]
    joints = [joint_xml("j", "prismatic", "palm", "a", axis="0 1 0", limit=(0, 0.01)),
              joint_xml("k", "prismatic", "palm", "b", axis="0 -1 0", limit=(0, 0.01),
                        mimic=("j", 1.0, 0.0))]
    fingers: list[dict[str, object]] = [
        {"link": "a", "contact_faces": {"normal": [0, -1, 0], "max_angle_deg": 5}},
        {"link": "b", "contact_faces": {"normal": [0, 1, 0], "max_angle_deg": 5}}]
    with caplog.at_level(logging.WARNING, logger="isfgrasp.gripper"):
        g = load_gripper(_simple(tmp_path, links=links, joints=joints, fingers=fingers))
    np.testing.assert_allclose(g.approach, [0, 0, 1])
    assert "approach defaults to +z" in caplog.text
    assert g.width([0.0]) == pytest.approx(0.016)


def test_missing_package_mesh_names_each_path_once_and_the_package_fix(tmp_path: Path) -> None:
    toml = _simple(tmp_path, links=[PALM, link_xml("finger", geometry_xml(
        "mesh", filename="package://mygripper/meshes/gone.stl"))])
    with pytest.raises(GripperFormatError, match="not found") as info:
        load_gripper(toml)
    msg = str(info.value)
    tried = msg.split("(tried ", 1)[1].split(")", 1)[0].split(", ")
    assert len(tried) == len(set(tried)) >= 2, tried
    assert all(t.endswith("gone.stl") for t in tried)
    assert "package's folder" in (info.value.fix or "")


def test_contact_mesh_scale_reads_a_patch_in_millimetres(tmp_path: Path) -> None:
    # the same patch in metres and in millimetres: scaled, the fingers' samples agree
    patch_m = trimesh.creation.box(extents=(0.002, 0.01, 0.02))  # on the finger's inner side
    patch_m.apply_translation((0.009, 0.0, 0.03))
    patch_m.export(tmp_path / "patch_m.stl")
    patch_mm = patch_m.copy()
    patch_mm.apply_scale(1000.0)
    patch_mm.export(tmp_path / "patch_mm.stl")
    ref = load_gripper(_simple(tmp_path, fingers=[{"link": "finger",
                                                   "contact_mesh": "patch_m.stl"}]))
    got = load_gripper(_simple(tmp_path, fingers=[{"link": "finger",
                                                   "contact_mesh": "patch_mm.stl",
                                                   "contact_mesh_scale": 0.001}]))
    assert np.isclose(got.fingers[0].patch.area, ref.fingers[0].patch.area, rtol=1e-9)
    assert np.allclose(np.unique(np.round(got.fingers[0].patch.vertices, 9), axis=0),
                       np.unique(np.round(ref.fingers[0].patch.vertices, 9), axis=0), atol=1e-9)
    assert np.allclose(got.fingers[0].centroid, ref.fingers[0].centroid, atol=2e-4)
    # unscaled, the millimetre patch is refused with the fix that names the key
    with pytest.raises(GripperFormatError, match="limit is 2 m") as info:
        load_gripper(_simple(tmp_path, fingers=[{"link": "finger",
                                                 "contact_mesh": "patch_mm.stl"}]))
    assert "contact_mesh_scale = 0.001" in (info.value.fix or "")
    for bad in (0, [1.0, 2.0], "0.001", [0.001, 0.0, 0.001], True):
        with pytest.raises(GripperFormatError, match="contact_mesh_scale|one number"):
            load_gripper(_simple(tmp_path, fingers=[{"link": "finger",
                                                     "contact_mesh": "patch_mm.stl",
                                                     "contact_mesh_scale": bad}]))


def test_contact_mesh_off_its_finger_is_refused(tmp_path: Path) -> None:
    """A patch exported in the wrong frame (here 20 mm in front of the finger's inner face
    x = 0.008) is not a surface the finger can touch with: refused, naming the field;
    the same patch moved onto the face loads."""
    face = np.array([[0.008, -0.005, 0.02], [0.008, 0.005, 0.02], [0.008, 0.005, 0.04],
                     [0.008, -0.005, 0.04]])
    tri = np.array([[0, 2, 1], [0, 3, 2]])  # normal -x, towards the workpiece
    trimesh.Trimesh(face, tri).export(tmp_path / "on.stl")
    trimesh.Trimesh(face - [0.020, 0, 0], tri).export(tmp_path / "off.stl")
    g = load_gripper(_simple(tmp_path, fingers=[{"link": "finger", "contact_mesh": "on.stl"}]))
    np.testing.assert_allclose(g.fingers[0].centroid, [0.008, 0, 0.03], atol=1e-12)
    with pytest.raises(GripperFormatError, match=r"fingers\[0\]\.contact_mesh: the contact "
                       r"patch lies 20\.0 mm \(median\) from the geometry of link 'finger'"):
        load_gripper(_simple(tmp_path, fingers=[{"link": "finger", "contact_mesh": "off.stl"}]))
