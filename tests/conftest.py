"""Shared test builders."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import trimesh

# --------------------------------------------------------------------------- gripper

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path | None:
    """The project's ``shared/`` folder: beside the clone (CI) or at /work/shared."""
    for candidate in (REPO.parent / "shared", Path("/work/shared")):
        if (candidate / "grippers").is_dir():
            return candidate
    return None


@pytest.fixture
def groove_y10_path() -> Path:
    """Path of the example gripper ``groove-y10.gripper.toml`` (skips when absent)."""
    shared = shared_dir()
    if shared is None:
        pytest.skip("shared/grippers is not available")
    return shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml"


def geometry_xml(kind: str, *, xyz: str = "0 0 0", rpy: str = "0 0 0", tag: str = "collision",
                 **attrs: str) -> str:
    """One ``<collision>``/``<visual>`` element, e.g. ``geometry_xml("box", size="1 1 1")``."""
    a = " ".join(f'{k}="{v}"' for k, v in attrs.items())
    return (f'<{tag}><origin xyz="{xyz}" rpy="{rpy}"/>'
            f"<geometry><{kind} {a}/></geometry></{tag}>")


def link_xml(name: str, *geometry: str) -> str:
    return f'<link name="{name}">{"".join(geometry)}</link>'


def joint_xml(name: str, jtype: str, parent: str, child: str, *, xyz: str = "0 0 0",
              rpy: str = "0 0 0", axis: str | None = "1 0 0",
              limit: tuple[float, float] | None = (-1.0, 1.0),
              mimic: tuple[str, float, float] | None = None) -> str:
    parts = [f'<joint name="{name}" type="{jtype}">', f'<parent link="{parent}"/>',
             f'<child link="{child}"/>', f'<origin xyz="{xyz}" rpy="{rpy}"/>']
    if axis is not None:
        parts.append(f'<axis xyz="{axis}"/>')
    if limit is not None:
        parts.append(f'<limit lower="{limit[0]}" upper="{limit[1]}" effort="1" velocity="1"/>')
    if mimic is not None:
        parts.append(f'<mimic joint="{mimic[0]}" multiplier="{mimic[1]}" offset="{mimic[2]}"/>')
    parts.append("</joint>")
    return "".join(parts)


def write_urdf(path: Path, links: Sequence[str], joints: Sequence[str], name: str = "test") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(links)
                    + "\n" + "\n".join(joints) + "\n</robot>\n")
    return path


def write_toml(path: Path, fingers: Sequence[dict[str, object]], **top: object) -> Path:
    """A ``*.gripper.toml``; values are written with ``repr``-like TOML formatting."""

    def val(v: object) -> str:
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float) and math.isnan(v):
            return "nan"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    top = {k: v for k, v in top.items() if v is not None}  # None: leave the key out
    lines = [f"{k} = {val(v)}" for k, v in top.items() if not isinstance(v, dict)]
    for k, v in top.items():
        if isinstance(v, dict):
            lines += [f"[{k}]"] + [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    for f in fingers:
        lines += ["[[fingers]]"] + [f"{k} = {val(v)}" for k, v in f.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def pose(rotation: np.ndarray | None = None,
         translation: Sequence[float] = (0, 0, 0)) -> np.ndarray:
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = translation
    return T


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def parallel_gripper(directory: Path, *, fmt: str = "obj", scale_mm: bool = False,
                     contact: str = "faces", inward_patch: bool = False) -> Path:
    """A parallel-jaw gripper written with non-default conventions; returns its TOML.

    Base frame: palm box ``x in [-0.03, 0.03], y in [-0.015, 0.015], z in [-0.02, 0]``
    (a ``<box>`` with an offset origin). Finger joint frames are rotated (``rpy``) so each
    finger moves along its *local z*: ``finger_a`` is driven by ``q`` towards ``+x``,
    ``finger_b`` by a mimic with multiplier ``-1`` towards ``-x``. At ``q = 0`` the fingers
    are the boxes ``x in [0.008, 0.012]`` and ``x in [-0.012, -0.008]`` (``y in [-0.005,
    0.005]``, ``z in [0.02, 0.04]``); the contact faces are the inner ones, so
    ``width(q) = 0.016 + 2 q``. Finger meshes are written in format ``fmt`` in each link
    frame (optionally in millimetres with a URDF ``scale``); finger_b's mesh is referenced
    with ``package://``. A ``camera`` link has only a ``<visual>`` sphere and ``tcp`` no
    geometry.

    ``contact`` is ``"faces"`` (``contact_faces``) or ``"mesh"`` (a patch file per finger,
    wound inward when ``inward_patch``).
    """
    pkg = directory / "mygripper"
    (pkg / "meshes").mkdir(parents=True, exist_ok=True)
    origin_a = pose(rot_y(math.pi / 2), (0.0, 0.0, 0.0))  # local z = base +x
    origin_b = pose(rot_y(-math.pi / 2), (0.0, 0.0, 0.0))  # local z = base -x
    boxes = {"a": (0.010, origin_a), "b": (-0.010, origin_b)}
    factor = 1000.0 if scale_mm else 1.0
    fingers = []
    for key, (x, origin) in boxes.items():
        box = trimesh.creation.box(extents=(0.004, 0.010, 0.020))
        box.apply_translation((x, 0.0, 0.030))
        box.apply_transform(np.linalg.inv(origin))
        box.apply_scale(factor)
        box.export(pkg / "meshes" / f"finger_{key}.{fmt}")
        entry: dict[str, object] = {"link": f"finger_{key}"}
        if contact == "faces":
            entry["contact_faces"] = {"normal": [0.0, 0.0, -1.0], "max_angle_deg": 10.0}
        else:
            face = np.array([[0.008, -0.005, 0.02], [0.008, 0.005, 0.02],
                             [0.008, 0.005, 0.04], [0.008, -0.005, 0.04]])
            face[:, 0] *= np.sign(x)
            tri = np.array([[0, 1, 2], [0, 2, 3]])
            patch = trimesh.Trimesh(face, tri, process=False)
            inward = (patch.face_normals[0] @ [np.sign(x), 0, 0]) > 0
            if inward != inward_patch:
                patch.invert()
            patch.apply_transform(np.linalg.inv(origin))
            patch.export(directory / f"contact_{key}.stl")
            entry["contact_mesh"] = f"contact_{key}.stl"
        fingers.append(entry)
    scale = {"scale": "0.001 0.001 0.001"} if scale_mm else {}
    links = [
        link_xml("palm", geometry_xml("box", xyz="0 0 -0.01", size="0.06 0.03 0.02")),
        link_xml("finger_a", geometry_xml("mesh", filename=f"../meshes/finger_a.{fmt}", **scale)),
        link_xml("finger_b", geometry_xml(
            "mesh", filename=f"package://mygripper/meshes/finger_b.{fmt}", **scale)),
        link_xml("camera", geometry_xml("sphere", xyz="0 0.02 0", tag="visual", radius="0.005")),
        link_xml("tcp"),
    ]
    joints = [
        joint_xml("finger_joint", "prismatic", "palm", "finger_a", rpy=f"0 {math.pi / 2} 0",
                  axis="0 0 1", limit=(0.0, 0.01)),
        joint_xml("finger_b_joint", "prismatic", "palm", "finger_b", rpy=f"0 {-math.pi / 2} 0",
                  axis="0 0 -2", limit=(-0.01, 0.0), mimic=("finger_joint", -1.0, 0.0)),
        joint_xml("camera_joint", "fixed", "palm", "camera", axis=None, limit=None),
        joint_xml("tcp_joint", "fixed", "palm", "tcp", xyz="0 0 0.03", axis=None, limit=None),
    ]
    urdf = write_urdf(pkg / "urdf" / "mygripper.urdf", links, joints, name="mygripper")
    return write_toml(directory / "mygripper.gripper.toml", fingers,
                      urdf=str(urdf.relative_to(directory)), base_link="palm")


def three_finger_urdf(directory: Path) -> Path:
    """A revolute 3-finger hand with mimic chains; see ``test_gripper.py``.

    Finger ``k`` (yaw ``120 k`` degrees about base z) has a proximal link on a revolute
    joint at radius 0.03 m (axis local y) and a distal link 0.04 m further up on a second
    revolute joint. Actuated: ``close`` (finger 0 proximal, limits [-0.5, 1.0]) and
    ``spread`` (continuous, base z, moves finger 1's base). Mimics: proximal 1 and 2 follow
    ``close`` (multiplier 1, offset 0.2); every distal follows its proximal (multiplier
    -0.5, offset 0.3), so distal 1 and 2 are mimics of mimics. Each distal link carries a
    ``<box>`` pad whose inner face (local ``-x``, towards the axis) is the contact.
    """
    links = [link_xml("palm", geometry_xml("cylinder", xyz="0 0 -0.01", radius="0.05",
                                           length="0.02")),
             link_xml("spreader")]
    joints = [joint_xml("spread", "continuous", "palm", "spreader", axis="0 0 1", limit=None)]
    for k in range(3):
        yaw = 2 * math.pi * k / 3
        prox = "close" if k == 0 else f"proximal_{k}_joint"
        links += [link_xml(f"proximal_{k}", geometry_xml("box", xyz="0 0 0.02",
                                                          size="0.01 0.01 0.04")),
                  link_xml(f"distal_{k}", geometry_xml("box", xyz="0.005 0 0.015",
                                                        size="0.01 0.012 0.03"))]
        joints += [
            joint_xml(prox, "revolute", "spreader" if k == 1 else "palm", f"proximal_{k}",
                      xyz=f"{0.03 * math.cos(yaw)} {0.03 * math.sin(yaw)} 0",
                      rpy=f"0 0 {yaw}", axis="0 -1 0", limit=(-0.5, 1.0) if k == 0 else None,
                      mimic=None if k == 0 else ("close", 1.0, 0.2)),
            joint_xml(f"distal_{k}_joint", "revolute", f"proximal_{k}", f"distal_{k}",
                      xyz="0 0 0.04", axis="0 -1 0", limit=(-2.0, 2.0),
                      mimic=(prox, -0.5, 0.3)),
        ]
    return write_urdf(directory / "three.urdf", links, joints, name="three")


# --------------------------------------------------------------------------- objects


def benchmark_objects_dir() -> Path | None:
    """``shared/objects`` (benchmark meshes and ``objects.json``), or ``None`` if absent."""
    for candidate in (REPO.parent / "shared", Path("/work/shared")):
        if (candidate / "objects" / "objects.json").is_file():
            return candidate / "objects"
    return None


# ------------------------------------------------------- fitting/collision scenes

GROOVE_AXIS_Q = 0.008623
"""``finger_joint`` of groove-y10 at which both groove axes lie on the line x = 0,
z = 0.03 of the base frame (each groove axis is at x = -0.008623 in its finger frame)."""

GROOVE_RADIUS = 0.010


def groove_y10_file() -> Path | None:
    shared = shared_dir()
    if shared is None:
        return None
    return shared / "grippers" / "groove-y10" / "groove-y10.gripper.toml"


@pytest.fixture(scope="session")
def groove_y10():
    """The example gripper groove-y10, loaded once per session (skips when absent)."""
    from isfgrasp.gripper import load_gripper

    path = groove_y10_file()
    if path is None:
        pytest.skip("shared/grippers is not available")
    return load_gripper(path)


@pytest.fixture(scope="session")
def three_finger_builtin(tmp_path_factory: pytest.TempPathFactory):
    """The built-in revolute gripper ``three-finger`` (one actuated joint, mimics)."""
    from isfgrasp.builtin import builtin_gripper_path
    from isfgrasp.gripper import load_gripper

    return load_gripper(builtin_gripper_path("three-finger",
                                             cache_dir=tmp_path_factory.mktemp("builtin")))


@pytest.fixture(scope="session")
def three_finger_two_joints(tmp_path_factory: pytest.TempPathFactory):
    """:func:`three_finger_urdf` (actuated ``spread`` continuous and ``close`` bounded)."""
    from isfgrasp.gripper import gripper_from_urdf

    fingers = [{"link": f"distal_{k}",
                "contact_faces": {"normal": [-1.0, 0.0, 0.0], "max_angle_deg": 10.0}}
               for k in range(3)]
    return gripper_from_urdf(three_finger_urdf(tmp_path_factory.mktemp("three")), fingers)


def corner_gripper_urdf(directory: Path) -> Path:
    """A parallel jaw whose contact patches make the fit well posed in all 7 unknowns.

    ``finger_left`` (prismatic ``finger_joint`` along base ``+x``, limits [0.004, 0.015])
    is the box ``x in [q, q + 0.004], y in [-0.005, 0.005], z in [0.02, 0.04]``;
    ``finger_right`` (mimic, multiplier -1) its mirror image in ``x = 0``. Each finger's
    patch is three faces of its box meeting at a corner: the inner face (normal ``-+x``),
    ``+y`` and ``+z``, so point-to-plane residuals pin translation, rotation and the joint
    (the groove grippers leave sliding along the groove axis free).
    """
    links = [link_xml("palm", geometry_xml("box", xyz="0 0 -0.01", size="0.06 0.03 0.02")),
             link_xml("finger_left", geometry_xml("box", xyz="0.002 0 0.03",
                                                  size="0.004 0.01 0.02")),
             link_xml("finger_right", geometry_xml("box", xyz="-0.002 0 0.03",
                                                   size="0.004 0.01 0.02"))]
    joints = [joint_xml("finger_joint", "prismatic", "palm", "finger_left", axis="1 0 0",
                        limit=(0.004, 0.015)),
              joint_xml("finger_right_joint", "prismatic", "palm", "finger_right",
                        axis="1 0 0", limit=(-0.015, -0.004), mimic=("finger_joint", -1.0, 0.0))]
    return write_urdf(directory / "corner.urdf", links, joints, name="corner")


@pytest.fixture(scope="session")
def corner_gripper(tmp_path_factory: pytest.TempPathFactory):
    """The gripper of :func:`corner_gripper_urdf` (patch samples about 1 mm apart)."""
    from isfgrasp.gripper import gripper_from_urdf

    urdf = corner_gripper_urdf(tmp_path_factory.mktemp("corner"))
    third = 1.0 / math.sqrt(3.0)
    return gripper_from_urdf(urdf, [
        {"link": "finger_left", "contact_faces": {"normal": [-third, third, third],
                                                  "max_angle_deg": 60.0}},
        {"link": "finger_right", "contact_faces": {"normal": [third, third, third],
                                                   "max_angle_deg": 60.0}},
    ])


def cylinder_grasp_pose() -> np.ndarray:
    """gripper2object putting groove-y10's groove axis (base line x = 0, z = 0.03, along
    base y) on the object z axis, the axis of :func:`cylinder_mesh`."""
    R = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    return pose(R, -R @ np.array([0.0, 0.0, 0.03]))


def cylinder_mesh(radius: float = GROOVE_RADIUS, height: float = 0.06) -> trimesh.Trimesh:
    """A closed cylinder about the z axis, centred at the origin (256 sections: the
    polygon is within 1 micrometre of the circle)."""
    return trimesh.creation.cylinder(radius=radius, height=height, sections=256)


@pytest.fixture(scope="session")
def cylinder_scene():
    """The cylinder r = 10 mm prepared for fitting: ``(mesh, prepared, index)``."""
    from isfgrasp.fitting import index_object
    from isfgrasp.objects import object_from_mesh, prepare_object

    mesh = cylinder_mesh()
    prepared = prepare_object(object_from_mesh(mesh))
    index = index_object(prepared.points, prepared.normals)
    return mesh, prepared, index


def finger_clearances(gripper, gripper2object: np.ndarray, q: np.ndarray,
                      mesh: trimesh.Trimesh, *, spacing: float = 0.0004,
                      candidates: int = 150) -> np.ndarray:
    """Per finger, the least signed distance (m, negative inside) of its whole link
    surface to :func:`cylinder_mesh` ``mesh``: dense link samples; the ``candidates``
    nearest by the analytic cylinder (which the 256-gon follows within 1 micrometre) are
    measured exactly with trimesh's signed distance."""
    out = []
    posed = gripper.posed_meshes(gripper2object, q)
    half_height = 0.5 * float(np.ptp(mesh.vertices[:, 2]))
    radius = float(np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]).max())
    for f in gripper.fingers:
        link = posed[f.link]
        pts, _ = trimesh.sample.sample_surface(link, int(link.area / spacing**2), seed=1)
        close = pts[np.argsort(np.hypot(pts[:, 0], pts[:, 1]))[:candidates]]
        assert np.all(np.abs(close[:, 2]) < half_height - 0.005)  # away from the caps
        exact = -trimesh.proximity.signed_distance(mesh, close)  # trimesh: positive inside
        np.testing.assert_allclose(exact, np.hypot(close[:, 0], close[:, 1]) - radius,
                                   atol=1e-5)
        out.append(float(exact.min()))
    return np.array(out)
