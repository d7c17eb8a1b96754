"""A generalisation set: procedural parts and grippers written in other URDF conventions.

Nothing in the planner is tuned on this set; :mod:`benchmarks.bench_genset` reports on it
apart from the shared objects. Everything is regenerated from a seed.

Parts (:func:`parts`, metres, each at a random pose): primitives (box, cylinder, sphere,
capsule), revolved profiles (random smooth radius along the axis), extruded profiles
(random star-shaped outline), blends (smooth union of two or three ellipsoids) and noisy
single-view scans of some of them (ray-cast depth with Gaussian noise, see
:mod:`isfgrasp.camera`). Their thinnest side is drawn in ``thinnest`` (default 13-24 mm:
the middle of a 10-30 mm jaw).

Grippers (:data:`GRIPPERS`, :func:`write_variant`): the built-in generators' geometry
(:mod:`isfgrasp.builtin`) written in other conventions, each a :class:`Convention`:

- ``yaw_pi``: a finger link's frame turned by pi about its joint's ``z`` (joint origin
  ``rpy`` + pi, mesh and patch vertices and joint axis expressed in the turned frame);
- ``mimic_negative``: mimic joints with the axis reversed and multiplier ``-m``;
- ``primitive_palm``: the palm a URDF ``<box>`` instead of a mesh;
- ``visual_only``: links with ``<visual>`` and no ``<collision>``;
- ``package_paths``: a ROS package layout (``<name>_description/urdf``, ``/meshes``) with
  ``package://`` mesh paths;
- ``mesh_format``: STL, OBJ or PLY meshes.

Each variant describes the same gripper as the plain package: the same links, fingers
and contact patches in the base frame at the same joint values (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray

from . import _meshgen as mg
from .builtin import (
    FlatPad,
    GripperParams,
    GroovePad,
    ParallelJawParams,
    PivotJawParams,
    ThreeFingerParams,
    VGroovePad,
    _build_for,
    _f,
    _Joint,
    _vec,
)
from .frames import random_rotations

__all__ = ["Convention", "GenPart", "GRIPPERS", "parts", "write_variant", "thinnest_side",
           "PLAIN", "ThreeFingerParams"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Convention:
    """How a gripper package is written (see module docstring)."""

    yaw_pi: tuple[str, ...] = ()  # finger links whose frame is turned
    mimic_negative: bool = False
    primitive_palm: bool = False
    visual_only: bool = False
    package_paths: bool = False
    mesh_format: str = "stl"


PLAIN = Convention()

#: name -> (geometry, convention). Two-finger jaws first, then three-finger hands.
GRIPPERS: dict[str, tuple[GripperParams, Convention]] = {
    "gs-vee90": (ParallelJawParams("gs-vee90", VGroovePad(math.pi / 2, 0.004)),
                 Convention(yaw_pi=("finger_right",), mesh_format="obj")),
    "gs-groove8": (ParallelJawParams("gs-groove8", GroovePad(0.008, 0.003)),
                   Convention(mimic_negative=True, primitive_palm=True, mesh_format="ply")),
    "gs-flat": (ParallelJawParams("gs-flat", FlatPad(0.014)),
                Convention(visual_only=True, package_paths=True)),
    "gs-pivot-vee120": (PivotJawParams("gs-pivot-vee120", VGroovePad(2 * math.pi / 3, 0.003)),
                        Convention(yaw_pi=("finger_right",), mimic_negative=True,
                                   package_paths=True, mesh_format="obj")),
    "gs-groove12": (ParallelJawParams("gs-groove12", GroovePad(0.012, 0.004)),
                    Convention(primitive_palm=True, visual_only=True, package_paths=True,
                               mesh_format="ply")),
    "gs-hand-r8": (ThreeFingerParams("gs-hand-r8", groove_radius=0.008, finger_width=0.007),
                   Convention(yaw_pi=("finger_1",), package_paths=True, mesh_format="obj")),
    "gs-hand2j-r12": (ThreeFingerParams("gs-hand2j-r12", groove_radius=0.012,
                                        finger_width=0.009, distal_z=0.020),
                      Convention(mimic_negative=True, visual_only=True, primitive_palm=True,
                                 mesh_format="ply")),
}


# ------------------------------------------------------------------------------ grippers


def _rz_pi() -> Array:
    return np.diag([-1.0, -1.0, 1.0, 1.0])


def write_variant(params: GripperParams, convention: Convention, directory: Path) -> Path:
    """Write ``params``' gripper in ``convention`` under ``directory``; returns the toml.

    The URDF is written here (not by :func:`isfgrasp.builtin.write_gripper_package`), from
    the same links, joints and meshes.
    """
    build = _build_for(params)
    c = convention
    name = params.name
    root = Path(directory) / (f"{name}_description" if c.package_paths else name)
    urdf_dir = root / "urdf" if c.package_paths else root
    (root / "meshes").mkdir(parents=True, exist_ok=True)
    urdf_dir.mkdir(parents=True, exist_ok=True)
    turn = {link: _rz_pi() for link in c.yaw_pi}
    joints = {j.child: j for j in build.joints}
    for link in c.yaw_pi:
        if link not in joints or any(j.parent == link for j in build.joints):
            raise ValueError(f"yaw_pi needs a leaf finger link, got {link!r}")

    def mesh_ref(stem: str) -> tuple[str, str]:
        """(path for the URDF, path for the toml) of a mesh file."""
        file = f"meshes/{stem}.{c.mesh_format}"
        if c.package_paths:
            return f"package://{root.name}/{file}", file
        return file, file

    def export(mesh: trimesh.Trimesh, stem: str, link: str) -> None:
        m = mesh.copy()
        if link in turn:
            m.apply_transform(np.linalg.inv(turn[link]))
        m.export(root / "meshes" / f"{stem}.{c.mesh_format}")

    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">']
    for link in build.links:
        mesh = build.meshes[f"{link}.stl"]
        mass, com, inertia = mg.mass_properties(mesh, params.density)
        if link in turn:
            com = (np.linalg.inv(turn[link]) @ np.append(com, 1.0))[:3]
            R = turn[link][:3, :3]
            inertia = R.T @ inertia @ R
        if link == build.links[0] and c.primitive_palm:
            lx, ly, lz = params.palm_size
            geometry = (f'<origin xyz="0 0 {_f(-lz / 2)}" rpy="0 0 0"/><geometry><box '
                        f'size="{_f(lx)} {_f(ly)} {_f(lz)}"/></geometry>')
        else:
            export(mesh, link, link)
            geometry = f'<geometry><mesh filename="{mesh_ref(link)[0]}"/></geometry>'
        lines += [f'  <link name="{link}">', "    <inertial>",
                  f'      <origin xyz="{_vec(com)}" rpy="0 0 0"/>',
                  f'      <mass value="{_f(mass)}"/>',
                  f'      <inertia ixx="{_f(inertia[0, 0])}" ixy="{_f(inertia[0, 1])}" '
                  f'ixz="{_f(inertia[0, 2])}" iyy="{_f(inertia[1, 1])}" '
                  f'iyz="{_f(inertia[1, 2])}" izz="{_f(inertia[2, 2])}"/>', "    </inertial>",
                  f"    <visual>{geometry}</visual>"]
        if not c.visual_only:
            lines.append(f"    <collision>{geometry}</collision>")
        lines.append("  </link>")
    for j in build.joints:
        lines += _joint_lines(j, build.joints[0].name, build.links[0], j.child in turn,
                              c.mimic_negative)
    lines += ["</robot>", ""]
    urdf = urdf_dir / f"{name}.urdf"
    urdf.write_text("\n".join(lines), "utf-8")
    toml = [f'name = "{name}"', f'urdf = "{urdf.relative_to(root).as_posix()}"',
            f'base_link = "{build.links[0]}"', "approach = [0.0, 0.0, 1.0]", "", "[initial]"]
    toml += [f"{k} = {_f(v)}" for k, v in build.initial.items()]
    for link, contact in build.fingers:
        stem = contact.rsplit(".", 1)[0]
        export(build.meshes[contact], stem, link)
        toml += ["", "[[fingers]]", f'link = "{link}"', f'contact_mesh = "{mesh_ref(stem)[1]}"']
    path = root / f"{name}.gripper.toml"
    path.write_text("\n".join(toml) + "\n", "utf-8")
    return path


def _joint_lines(j: _Joint, first: str, palm: str, turned: bool, negate: bool) -> list[str]:
    axis = np.array(j.axis)
    rpy = list(j.rpy)
    if turned:  # origin' = origin Rz(pi): the joint frame turns with the link
        if rpy[0] != 0 or rpy[1] != 0:
            raise ValueError("yaw_pi supports joints with roll = pitch = 0")
        rpy[2] = math.remainder(rpy[2] + math.pi, 2 * math.pi)
        axis = axis * np.array([-1.0, -1.0, 1.0])
    mult = j.mimic
    if negate and mult is not None:
        axis, mult = -axis, -mult
    lo, hi = j.limit
    if mult is not None and mult < 0:
        lo, hi = mult * hi, mult * lo
    out = [f'  <joint name="{j.name}" type="{j.type}">',
           f'    <parent link="{j.parent or palm}"/>', f'    <child link="{j.child}"/>',
           f'    <origin xyz="{_vec(j.xyz)}" rpy="{_vec(tuple(rpy))}"/>',
           f'    <axis xyz="{_vec(tuple(axis))}"/>',
           f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="10" velocity="1"/>']
    if mult is not None:
        out.append(f'    <mimic joint="{j.mimic_of or first}" multiplier="{_f(mult)}" '
                   'offset="0"/>')
    return [*out, "  </joint>"]


# --------------------------------------------------------------------------------- parts


@dataclass(frozen=True, eq=False)
class GenPart:
    """One part: a mesh, or (a scan) a point cloud with its viewpoint; metres."""

    name: str
    kind: str
    mesh: trimesh.Trimesh | None
    points: Array | None = None
    viewpoint: Array | None = None
    thinnest: float = 0.0


def thinnest_side(points: Array, directions: int = 600) -> float:
    """Least width of ``points``, metres: over the face normals of their convex hull and
    ``directions`` spread directions."""
    from scipy.spatial import ConvexHull

    pts = np.asarray(points, dtype=np.float64)
    u = random_rotations(np.random.default_rng(0), directions)[:, :, 0]
    u = np.vstack([u, ConvexHull(pts).equations[:, :3]])
    proj = pts @ u.T
    return float((proj.max(axis=0) - proj.min(axis=0)).min())


def _smooth(rng: np.random.Generator, t: Array, terms: int = 3) -> Array:
    """Random smooth function of ``t`` in [0, 1] with values in [0, 1]."""
    f = np.zeros_like(t)
    for k in range(1, terms + 1):
        f += rng.normal() / k * np.sin(math.pi * k * t + rng.uniform(0, 2 * math.pi))
    return (f - f.min()) / max(float(np.ptp(f)), 1e-12)


def _revolved(rng: np.random.Generator, t: float) -> trimesh.Trimesh:
    h = rng.uniform(2.0, 3.5) * t
    z = np.linspace(0.0, h, 40)
    r = 0.5 * t * (1.0 + 0.45 * _smooth(rng, z / h))
    profile = np.column_stack([np.concatenate([[0.0], r, [0.0]]),
                               np.concatenate([[0.0], z, [h]])])
    return trimesh.creation.revolve(profile, sections=64)


def _extruded(rng: np.random.Generator, t: float) -> trimesh.Trimesh:
    n = 72
    theta = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    r = 0.5 * t * (1.0 + 0.5 * _smooth(rng, theta / (2 * math.pi), 4))
    r = 0.5 * (r + np.roll(r[::-1], 1))  # closes smoothly at theta = 0
    xy = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
    h = rng.uniform(1.5, 3.0) * t
    v = np.vstack([np.column_stack([xy, np.zeros(n)]), np.column_stack([xy, np.full(n, h)]),
                   [[0.0, 0.0, 0.0], [0.0, 0.0, h]]])
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.vstack([np.column_stack([i, j, j + n]), np.column_stack([i, j + n, i + n]),
                       np.column_stack([np.full(n, 2 * n), j, i]),
                       np.column_stack([np.full(n, 2 * n + 1), i + n, j + n])])
    mesh = trimesh.Trimesh(v, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _blend(rng: np.random.Generator, t: float) -> trimesh.Trimesh:
    """Smooth union (p-norm of radial functions) of ellipsoids containing the origin."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    u = np.asarray(sphere.vertices)
    radii = []
    for k in range(int(rng.integers(2, 4))):
        R = random_rotations(rng, 1)[0]
        axes = 0.5 * t * np.array([1.0, rng.uniform(1.0, 1.5), rng.uniform(1.5, 2.8)])
        centre = R[:, 2] * rng.uniform(0.0, 0.4) * axes[2] if k else np.zeros(3)
        A = (u @ R) / axes  # ray s u in the ellipsoid's unit frame: |s a - b| = 1
        b = (centre @ R) / axes
        aa = np.einsum("ij,ij->i", A, A)
        ab = A @ b
        s = (ab + np.sqrt(ab**2 - aa * (b @ b - 1.0))) / aa
        radii.append(s)
    r = np.power(np.sum(np.power(radii, 8.0), axis=0), 1.0 / 8.0)
    return trimesh.Trimesh(u * r[:, None], sphere.faces, process=False)


def _primitive(kind: str, rng: np.random.Generator, t: float) -> trimesh.Trimesh:
    if kind == "box":
        return trimesh.creation.box(extents=[t, rng.uniform(1.0, 1.6) * t,
                                             rng.uniform(1.5, 3.0) * t])
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=t / 2, height=rng.uniform(2.0, 4.0) * t,
                                         sections=64)
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=4, radius=t / 2)
    return trimesh.creation.capsule(height=rng.uniform(1.0, 3.0) * t, radius=t / 2,
                                    count=[32, 32])


def _scan(mesh: trimesh.Trimesh, rng: np.random.Generator, noise: float
          ) -> tuple[Array, Array]:
    from .camera import depth_to_points, orbit_camera, render_depth

    cam = orbit_camera(np.zeros(3), 0.25, float(rng.uniform(20, 60)),
                       float(rng.uniform(0, 360)), width=480, height=360, fov_y_deg=25.0)
    image = render_depth(mesh, cam, noise_std=noise, seed=int(rng.integers(1 << 30)))
    pts = depth_to_points(image.depth, cam).reshape(-1, 3)
    return np.ascontiguousarray(pts[np.all(np.isfinite(pts), axis=1)]), cam.position


def parts(seed: int = 0, *, thinnest: tuple[float, float] = (0.013, 0.024),
          scan_noise: float = 0.0003) -> list[GenPart]:
    """The generalisation parts, regenerated from ``seed`` (see module docstring)."""
    rng = np.random.default_rng(seed)
    out: list[GenPart] = []
    makers = ([(k, lambda r, t, k=k: _primitive(k, r, t))
               for k in ("box", "cylinder", "sphere", "capsule")]
              + [("revolved", _revolved)] * 2 + [("extruded", _extruded)] * 2
              + [("blend", _blend)] * 2)
    for i, (kind, make) in enumerate(makers):
        t = float(rng.uniform(*thinnest))
        mesh = make(rng, t)
        mesh.apply_translation(-mesh.bounding_box.centroid)
        T = np.eye(4)
        T[:3, :3] = random_rotations(rng, 1)[0]
        T[:3, 3] = rng.uniform(-0.02, 0.02, 3)
        mesh.apply_transform(T)
        out.append(GenPart(f"{i:02d}-{kind}", kind, mesh,
                           thinnest=thinnest_side(np.asarray(mesh.vertices))))
    for source in ("revolved", "extruded", "blend"):
        base = next(p for p in out if p.kind == source)
        assert base.mesh is not None
        centred = base.mesh.copy()
        shift = centred.bounding_box.centroid
        centred.apply_translation(-shift)
        pts, eye = _scan(centred, rng, scan_noise)
        out.append(GenPart(f"{len(out):02d}-scan-{source}", "scan", None, pts + shift,
                           eye + shift, base.thinnest))
    return out
