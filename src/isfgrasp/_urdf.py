"""URDF reading for :mod:`isfgrasp.gripper`: links, joints, geometry, kinematic table.

Also the low-level mesh helpers behind patch orientation (winding numbers, consistent
winding).

Our own small parser over :mod:`xml.etree.ElementTree`, so the conventions are ours to
state and test:

- ``<origin xyz rpy>``: pose of the child frame in the parent frame, translation ``xyz``
  and rotation ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (fixed-axis roll, pitch, yaw, as in
  URDF). Missing attributes are zeros.
- ``<axis xyz>``: default ``1 0 0``; normalised.
- ``<limit lower upper>``: required for actuated prismatic and revolute joints (the
  attributes default to 0, as in URDF); continuous joints are unbounded. A mimic joint's
  own limits are not used.
- ``<mimic joint multiplier offset>``: ``value = multiplier * master + offset`` (defaults
  1 and 0); chains of mimics are resolved to their actuated root.
- ``floating`` and ``planar`` joints are rejected.
- Geometry: ``<mesh filename scale>``, ``<box size>``, ``<cylinder radius length>`` (axis
  z, centred), ``<sphere radius>``, each placed by its ``<origin>`` in the link frame.
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

import numba
import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order

from isfgrasp._kinematics import JOINT_FIXED, JOINT_PRISMATIC, JOINT_REVOLUTE, KinematicTable
from isfgrasp._mesh_headers import check_mesh_header
from isfgrasp.errors import GripperFormatError
from isfgrasp.validate import MAX_GRIPPER_EXTENT_M, MAX_URDF_NUMBER, input_file, is_file

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

JOINT_TYPES = ("fixed", "prismatic", "revolute", "continuous")
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".dae", ".glb", ".gltf")


@dataclass(frozen=True, eq=False)
class GeometrySpec:
    """One ``<collision>`` or ``<visual>`` element, not yet loaded."""

    kind: str  # "mesh", "box", "cylinder", "sphere"
    origin: Array  # (4, 4) geometry frame in the link frame
    values: tuple[float, ...]  # box size / (radius, length) / (radius,) / mesh scale
    filename: str | None
    field: str  # where it is in the URDF, for error messages


@dataclass(frozen=True, eq=False)
class UrdfLink:
    name: str
    collisions: tuple[GeometrySpec, ...]
    visuals: tuple[GeometrySpec, ...]


@dataclass(frozen=True, eq=False)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    origin: Array  # (4, 4) joint frame in the parent link frame
    axis: Array  # (3,) unit
    limit: tuple[float, float] | None
    mimic: tuple[str, float, float] | None  # (master, multiplier, offset)


@dataclass(frozen=True, eq=False)
class UrdfModel:
    path: Path
    name: str
    links: dict[str, UrdfLink]
    joints: tuple[UrdfJoint, ...]

    def roots(self) -> list[str]:
        children = {j.child for j in self.joints}
        return [name for name in self.links if name not in children]


def rpy_matrix(rpy: Array) -> Array:
    """``(3, 3)`` rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` of URDF's ``rpy``."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


# ----------------------------------------------------------------------------- parsing


def _floats(text: str | None, n: tuple[int, ...], default: tuple[float, ...] | None,
            path: Path, field: str) -> tuple[float, ...]:
    """Parse whitespace-separated finite floats; ``n`` lists the accepted counts."""
    if text is None:
        if default is None:
            raise GripperFormatError("required attribute is missing.", path=path, field=field,
                                     fix="add it (metres / radians).")
        return default
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        raise GripperFormatError(f"expected numbers, got {text!r}.", path=path, field=field,
                                 fix="write plain decimal numbers separated by spaces.") from None
    if len(values) not in n:
        raise GripperFormatError(
            f"expected {' or '.join(map(str, n))} numbers, got {len(values)} ({text!r}).",
            path=path, field=field, fix="give the right number of values.")
    if not all(math.isfinite(v) for v in values):
        raise GripperFormatError(f"non-finite number in {text!r}.", path=path, field=field,
                                 fix="replace NaN/inf by a finite value.")
    if any(abs(v) > MAX_URDF_NUMBER for v in values):
        raise GripperFormatError(f"{text!r} holds a number beyond +-{MAX_URDF_NUMBER:g}, which "
                                 "no gripper needs (docs/limits.md).", path=path, field=field,
                                 fix="give the value in metres / radians.")
    return values


def _origin(elem: ET.Element | None, path: Path, field: str) -> Array:
    T = np.eye(4)
    if elem is None:
        return T
    T[:3, 3] = _floats(elem.get("xyz"), (3,), (0.0, 0.0, 0.0), path, f"{field} <origin xyz>")
    if np.abs(T[:3, 3]).max() > MAX_GRIPPER_EXTENT_M:
        raise GripperFormatError(f"origin xyz {elem.get('xyz')!r} lies over "
                                 f"{MAX_GRIPPER_EXTENT_M:g} m away, more than any gripper "
                                 "spans (docs/limits.md).", path=path,
                                 field=f"{field} <origin xyz>", fix="give the offset in metres.")
    rpy = _floats(elem.get("rpy"), (3,), (0.0, 0.0, 0.0), path, f"{field} <origin rpy>")
    T[:3, :3] = rpy_matrix(np.array(rpy))
    return T


def _name(elem: ET.Element, path: Path, what: str) -> str:
    name = elem.get("name")
    if not name:
        raise GripperFormatError(f"a <{what}> has no name attribute.", path=path,
                                 field=f"<{what}>", fix=f'give every <{what}> a name="...".')
    return name


def _geometry(parent: ET.Element, path: Path, field: str) -> GeometrySpec:
    origin = _origin(parent.find("origin"), path, field)
    geom = parent.find("geometry")
    shape = None if geom is None else next(iter(geom), None)
    if shape is None:
        raise GripperFormatError("no <geometry> child.", path=path, field=field,
                                 fix="add <geometry> with a <mesh>, <box>, <cylinder> or <sphere>.")
    f = f"{field} <{shape.tag}>"
    if shape.tag == "mesh":
        filename = shape.get("filename")
        if not filename:
            raise GripperFormatError("<mesh> has no filename.", path=path, field=f,
                                     fix='add filename="meshes/part.stl".')
        scale = _floats(shape.get("scale"), (1, 3), (1.0,), path, f"{f} scale")
        if 0.0 in scale:
            raise GripperFormatError(f"scale {scale} has a zero factor.", path=path,
                                     field=f"{f} scale", fix="give non-zero scale factors.")
        return GeometrySpec("mesh", origin, scale * 3 if len(scale) == 1 else scale, filename, f)
    if shape.tag == "box":
        size = _floats(shape.get("size"), (3,), None, path, f"{f} size")
        return GeometrySpec("box", origin, size, None, f)
    if shape.tag == "cylinder":
        rl = (_floats(shape.get("radius"), (1,), None, path, f"{f} radius")
              + _floats(shape.get("length"), (1,), None, path, f"{f} length"))
        return GeometrySpec("cylinder", origin, rl, None, f)
    if shape.tag == "sphere":
        return GeometrySpec("sphere", origin,
                            _floats(shape.get("radius"), (1,), None, path, f"{f} radius"), None, f)
    raise GripperFormatError(f"unsupported geometry <{shape.tag}>.", path=path, field=f,
                             fix="use <mesh>, <box>, <cylinder> or <sphere>.")


def _joint(elem: ET.Element, path: Path) -> UrdfJoint:
    name = _name(elem, path, "joint")
    field = f"joint '{name}'"
    jtype = elem.get("type", "")
    if jtype in ("floating", "planar"):
        raise GripperFormatError(f"joint type '{jtype}' is not supported.", path=path,
                                 field=field, fix="model the gripper with fixed, prismatic, "
                                 "revolute or continuous joints.")
    if jtype not in JOINT_TYPES:
        raise GripperFormatError(f"unknown joint type {jtype!r}.", path=path, field=field,
                                 fix=f"use one of {', '.join(JOINT_TYPES)}.")
    links = []
    for tag in ("parent", "child"):
        e = elem.find(tag)
        if e is None or not e.get("link"):
            raise GripperFormatError(f"missing <{tag} link=...>.", path=path, field=field,
                                     fix=f'add <{tag} link="..."/>.')
        links.append(str(e.get("link")))
    axis_elem = elem.find("axis")
    axis = np.array(_floats(None if axis_elem is None else axis_elem.get("xyz"), (3,),
                            (1.0, 0.0, 0.0), path, f"{field} <axis xyz>"))
    norm = float(np.linalg.norm(axis))
    if jtype != "fixed" and norm < 1e-12:
        raise GripperFormatError("the joint axis is zero.", path=path, field=f"{field} <axis>",
                                 fix="give a non-zero axis direction.")
    limit = None
    lim = elem.find("limit")
    if lim is not None and jtype in ("prismatic", "revolute"):
        lower = _floats(lim.get("lower"), (1,), (0.0,), path, f"{field} <limit lower>")[0]
        upper = _floats(lim.get("upper"), (1,), (0.0,), path, f"{field} <limit upper>")[0]
        limit = (lower, upper)
    mimic = None
    mim = elem.find("mimic")
    if mim is not None and jtype != "fixed":
        master = mim.get("joint")
        if not master:
            raise GripperFormatError("<mimic> has no joint attribute.", path=path, field=field,
                                     fix='add joint="master_joint_name".')
        m = _floats(mim.get("multiplier"), (1,), (1.0,), path, f"{field} <mimic multiplier>")[0]
        o = _floats(mim.get("offset"), (1,), (0.0,), path, f"{field} <mimic offset>")[0]
        mimic = (master, m, o)
    return UrdfJoint(name, jtype, links[0], links[1], _origin(elem.find("origin"), path, field),
                     axis / max(norm, 1e-300), limit, mimic)


def parse_urdf(path: Path) -> UrdfModel:
    """Read links and joints of the URDF at ``path`` (no mesh is loaded here)."""
    try:
        root = ET.parse(path).getroot()
    except (LookupError, RecursionError, ValueError) as exc:  # unknown encoding, nesting
        raise GripperFormatError(f"cannot parse the XML ({type(exc).__name__}: {exc}).",
                                 path=path, fix="save the URDF as plain UTF-8 XML.") from None
    except OSError as exc:
        raise GripperFormatError(f"cannot read the URDF ({exc.strerror or exc}).", path=path,
                                 fix="check the 'urdf' path (relative to the .gripper.toml)."
                                 ) from None
    except ET.ParseError as exc:
        raise GripperFormatError(f"malformed XML: {exc}.", path=path,
                                 fix="fix the XML syntax at that line and column.") from None
    if root.tag != "robot":
        raise GripperFormatError(f"root element is <{root.tag}>, not <robot>.", path=path,
                                 fix="give a URDF file (a <robot> document).")
    links: dict[str, UrdfLink] = {}
    for elem in root.findall("link"):
        name = _name(elem, path, "link")
        if name in links:
            raise GripperFormatError(f"link '{name}' is defined twice.", path=path,
                                     field=f"link '{name}'", fix="give links unique names.")
        links[name] = UrdfLink(
            name,
            tuple(_geometry(e, path, f"link '{name}' <collision> #{i}")
                  for i, e in enumerate(elem.findall("collision"))),
            tuple(_geometry(e, path, f"link '{name}' <visual> #{i}")
                  for i, e in enumerate(elem.findall("visual"))),
        )
    joints = tuple(_joint(e, path) for e in root.findall("joint"))
    seen: dict[str, str] = {}
    for j in joints:
        if j.name in seen:
            raise GripperFormatError(f"joint '{j.name}' is defined twice.", path=path,
                                     field=f"joint '{j.name}'", fix="give joints unique names.")
        for role, link in (("parent", j.parent), ("child", j.child)):
            if link not in links:
                raise GripperFormatError(f"{role} link '{link}' is not defined.", path=path,
                                         field=f"joint '{j.name}' <{role}>",
                                         fix=f"add <link name=\"{link}\"> or fix the name.")
        if j.child in seen.values():
            other = next(k for k, v in seen.items() if v == j.child)
            raise GripperFormatError(
                f"link '{j.child}' is the child of both '{other}' and '{j.name}'.", path=path,
                field=f"joint '{j.name}'", fix="a URDF is a tree: give each link one parent.")
        seen[j.name] = j.child
    return UrdfModel(path, root.get("name", ""), links, joints)


# ------------------------------------------------------------------------------- table


def build_table(model: UrdfModel, base_link: str) -> KinematicTable:
    """Chains from ``base_link`` to every link below it (URDF conventions above)."""
    path = model.path
    by_name = {j.name: j for j in model.joints}
    children: dict[str, list[UrdfJoint]] = {}
    for j in model.joints:
        children.setdefault(j.parent, []).append(j)
    # depth-first from the base, joints in document order; parents come before children
    link_names: list[str] = []
    chains: dict[str, list[UrdfJoint]] = {base_link: []}
    stack = [base_link]
    while stack:
        link = stack.pop()
        if link in link_names:
            raise GripperFormatError(f"the kinematic tree has a loop through link '{link}'.",
                                     path=path, fix="remove the joint that closes the loop.")
        link_names.append(link)
        for j in reversed(children.get(link, [])):
            chains[j.child] = chains[link] + [j]
            stack.append(j.child)
    below = {j.name: j for name in link_names[1:] for j in chains[name][-1:]}
    actuated = [j for j in model.joints
                if j.name in below and j.type != "fixed" and j.mimic is None]
    index = {j.name: i for i, j in enumerate(actuated)}
    lower, upper = np.empty(len(actuated)), np.empty(len(actuated))
    for i, j in enumerate(actuated):
        field = f"joint '{j.name}' <limit>"
        if j.type == "continuous":
            lower[i], upper[i] = -np.inf, np.inf
        elif j.limit is None:
            raise GripperFormatError(f"{j.type} joint '{j.name}' has no <limit>.", path=path,
                                     field=field, fix='add <limit lower="..." upper="..." '
                                     'effort="..." velocity="..."/> (metres or radians).')
        else:
            lower[i], upper[i] = j.limit
            if lower[i] > upper[i]:
                raise GripperFormatError(f"lower = {lower[i]} > upper = {upper[i]}.", path=path,
                                         field=field, fix="swap the values or fix their sign.")
            if lower[i] == upper[i]:
                logger.warning("%s: joint '%s' has lower == upper = %g: it cannot move",
                               path, j.name, lower[i])

    def resolve(j: UrdfJoint) -> tuple[int, float, float]:
        """(actuated index, multiplier, offset) of a mimic joint, following its masters."""
        m, o, visited = 1.0, 0.0, [j.name]
        while j.mimic is not None:
            master, mult, off = j.mimic
            field = f"joint '{j.name}' <mimic>"
            if master not in by_name:
                raise GripperFormatError(f"mimics unknown joint '{master}'.", path=path,
                                         field=field, fix="name an existing joint.")
            if master in visited:
                raise GripperFormatError(f"mimic cycle {' -> '.join(visited + [master])}.",
                                         path=path, field=field,
                                         fix="make one joint of the cycle actuated.")
            # value = m * (mult * master + off) + o
            m, o = m * mult, m * off + o
            j = by_name[master]
            visited.append(master)
            if j.type == "fixed":
                raise GripperFormatError(f"mimics fixed joint '{master}'.", path=path,
                                         field=field, fix="mimic a moving joint.")
        if j.name not in index:
            raise GripperFormatError(
                f"mimic root '{j.name}' is not below base link '{base_link}'.", path=path,
                field=f"joint '{visited[0]}' <mimic>", fix="mimic a joint of the gripper.")
        return index[j.name], m, o

    resolved = {name: resolve(j) for name, j in below.items() if j.type != "fixed"}
    entries = [j for name in link_names for j in chains[name]]
    n = len(entries)
    origins, axes = np.empty((n, 4, 4)), np.empty((n, 3))
    types, act = np.empty(n, dtype=np.int64), np.full(n, -1, dtype=np.int64)
    mult, off = np.ones(n), np.zeros(n)
    for e, j in enumerate(entries):
        origins[e], axes[e] = j.origin, j.axis
        types[e] = {"fixed": JOINT_FIXED, "prismatic": JOINT_PRISMATIC}.get(j.type, JOINT_REVOLUTE)
        if j.type != "fixed":
            act[e], mult[e], off[e] = resolved[j.name]
    chain_start = np.cumsum([0] + [len(chains[name]) for name in link_names]).astype(np.int64)
    return KinematicTable(tuple(link_names), tuple(j.name for j in actuated), lower, upper,
                          origins, axes, types, act, mult, off, chain_start,
                          tuple(j.name for j in entries))


# ------------------------------------------------------------------------------ meshes


def resolve_mesh_path(filename: str, urdf_path: Path) -> list[Path]:
    """Candidate files for a URDF mesh ``filename``, most likely first."""
    urdf_dir = urdf_path.parent
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, rel = rest.partition("/")
        candidates = [urdf_dir / rel, urdf_dir.parent / rel, urdf_dir / pkg / rel]
        candidates += [p / rel for p in urdf_dir.resolve().parents if p.name == pkg]
        candidates.append(urdf_dir / rest)
        return candidates
    if filename.startswith("file://"):
        return [Path(unquote(urlparse(filename).path))]
    p = Path(filename)
    return [p if p.is_absolute() else urdf_dir / p]


def load_mesh_file(path: Path, *, source: Path | None, field: str) -> trimesh.Trimesh:
    """Load a triangle mesh; errors name ``source`` (the file that refers to it)."""
    fix = "check the path (relative to the file that names it) and the file's format."
    if not is_file(path):
        raise GripperFormatError(f"mesh file not found: {path}.", path=source, field=field,
                                 fix=fix)
    input_file(path, error=GripperFormatError, fix=fix)
    check_mesh_header(path, error=GripperFormatError)
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # trimesh raises many types on bad files
        hint = " (DAE needs the 'pycollada' package)" if path.suffix.lower() == ".dae" else ""
        raise GripperFormatError(f"cannot read mesh {path}{hint}: {exc}.", path=source,
                                 field=field, fix=fix) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise GripperFormatError(f"mesh {path} has no triangles.", path=source, field=field,
                                 fix="export the surface as a triangle mesh (STL/OBJ/PLY).")
    return mesh


def check_link_extent(mesh: trimesh.Trimesh, path: Path | None, field: str, *,
                      fix: str = "check the mesh's units and its scale (URDF lengths are "
                                 "metres).") -> None:
    """Refuse link or patch geometry that is not finite or spans more than
    :data:`~isfgrasp.validate.MAX_GRIPPER_EXTENT_M` (its grids would not fit in memory)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise GripperFormatError("the geometry has non-finite vertices.", path=path,
                                 field=field, fix="repair the mesh.")
    size = float(np.ptp(v, axis=0).max()) if len(v) else 0.0
    if size > MAX_GRIPPER_EXTENT_M or (len(v) and np.abs(v).max() > MAX_GRIPPER_EXTENT_M):
        raise GripperFormatError(
            f"the geometry spans {size:.3g} m and reaches {np.abs(v).max():.3g} m from its "
            f"link's origin; the limit is {MAX_GRIPPER_EXTENT_M:g} m (docs/limits.md).",
            path=path, field=field, fix=fix)


def geometry_mesh(spec: GeometrySpec, urdf_path: Path,
                  cache: dict[Path, trimesh.Trimesh]) -> trimesh.Trimesh:
    """The mesh of one geometry element in its link's frame, closed volumes wound outward."""
    if spec.kind == "box":
        mesh = trimesh.creation.box(extents=spec.values)
    elif spec.kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=spec.values[0], height=spec.values[1],
                                         sections=32)
    elif spec.kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=spec.values[0])
    else:
        assert spec.filename is not None  # set by _geometry for meshes
        candidates = resolve_mesh_path(spec.filename, urdf_path)
        found = next((c for c in candidates if is_file(c)), None)
        if found is None:
            tried = ", ".join(dict.fromkeys(str(c) for c in candidates))  # once each, in order
            fix = ("put the package's folder (named as after package://) beside or above the "
                   "URDF, or give the path relative to the URDF's folder."
                   if spec.filename.startswith("package://")
                   else "fix the filename (relative to the URDF's folder).")
            raise GripperFormatError(f"mesh file {spec.filename!r} not found (tried {tried}).",
                                     path=urdf_path, field=spec.field, fix=fix)
        if found not in cache:
            cache[found] = load_mesh_file(found, source=urdf_path, field=spec.field)
        mesh = cache[found].copy()
        mesh.apply_transform(np.diag([*spec.values, 1.0]))
    mesh.apply_transform(spec.origin)
    check_link_extent(mesh, urdf_path, spec.field)
    if mesh.is_watertight and mesh.is_winding_consistent and mesh.volume < 0:
        mesh.invert()
    return mesh


# ------------------------------------------------------------------- patch geometry


def consistent_flips(patch: trimesh.Trimesh, labels: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Per face, whether to flip it so each component is wound consistently."""
    n = len(patch.faces)
    adj, edges = patch.face_adjacency, patch.face_adjacency_edges
    faces = patch.faces

    def forward(f: NDArray[np.int64]) -> NDArray[np.bool_]:
        a, b = faces[f], np.roll(faces[f], -1, axis=1)
        return np.any((a == edges[:, :1]) & (b == edges[:, 1:]), axis=1)

    mismatch = forward(adj[:, 0]) == forward(adj[:, 1])  # a shared edge run the same way
    adj, first = np.unique(np.sort(adj, axis=1), axis=0, return_index=True)
    graph = coo_matrix((mismatch[first] + 1.0, (adj[:, 0], adj[:, 1])), shape=(n, n)).tocsr()
    graph = graph + graph.T
    parent = np.arange(n)
    for root in np.unique(labels, return_index=True)[1]:
        order, pred = breadth_first_order(graph, int(root), directed=False)
        parent[order[1:]] = pred[order[1:]]
    parity = np.asarray(graph[np.arange(n), parent]).ravel() == 2.0
    while np.any(parent != parent[parent]):  # pointer jumping: parity to the root
        parity, parent = parity ^ parity[parent], parent[parent]
    return parity


@numba.njit(cache=True, parallel=True)
def winding_numbers(tris, pts):  # type: ignore[no-untyped-def]
    """Generalised winding number of the triangles ``tris`` (F, 3, 3) at ``pts`` (n, 3)."""
    out = np.zeros(pts.shape[0])
    for i in numba.prange(pts.shape[0]):
        total = 0.0
        px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
        for f in range(tris.shape[0]):
            ax, ay, az = tris[f, 0, 0] - px, tris[f, 0, 1] - py, tris[f, 0, 2] - pz
            bx, by, bz = tris[f, 1, 0] - px, tris[f, 1, 1] - py, tris[f, 1, 2] - pz
            cx, cy, cz = tris[f, 2, 0] - px, tris[f, 2, 1] - py, tris[f, 2, 2] - pz
            la = np.sqrt(ax * ax + ay * ay + az * az)
            lb = np.sqrt(bx * bx + by * by + bz * bz)
            lc = np.sqrt(cx * cx + cy * cy + cz * cz)
            det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
            div = (la * lb * lc + (ax * bx + ay * by + az * bz) * lc
                   + (bx * cx + by * cy + bz * cz) * la + (cx * ax + cy * ay + cz * az) * lb)
            total += 2.0 * np.arctan2(det, div)
        out[i] = total / (4.0 * np.pi)
    return out
