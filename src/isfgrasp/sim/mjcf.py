"""MuJoCo model of a gripper and an object, generated from :class:`~isfgrasp.gripper.Gripper`.

The model (MJCF text, meshes inline, so it can be written out and inspected):

- ``isf_target``: a mocap body, the commanded pose of the hand.
- ``isf_gripper``: the base link on a free joint, welded to ``isf_target`` (a stiff weld
  equality), with gravity compensation on every link. A probe found that fingers under a
  teleported mocap body transmit almost no friction; the weld makes the hand a dynamic
  body that follows its target.
- One body per link below the base, rebuilt from the kinematic table's chains (each link's
  parent is the link whose chain is its chain minus the last joint). URDF semantics map
  one to one: body pose = joint origin, then a ``slide`` (prismatic) or ``hinge``
  (revolute) joint at the body origin with the URDF axis. Joint values in MuJoCo are the
  URDF joint values.
- Mimic joints: one MuJoCo joint per URDF joint; per actuated DOF the first joint is the
  master and every other joint driven by the same DOF is tied to it by a joint equality
  with ``polycoef = (offset, multiplier)`` relative to the master.
- One force-limited position servo per hand joint (masters and mimics, so that a
  symmetric grip puts no load on the equalities); limits and gains are set per trial
  (see :mod:`isfgrasp.sim.lift`).
- Collision geometry: the convex parts of every link mesh and of the object
  (:mod:`isfgrasp.sim.decomposition`). Hand geoms collide with the object and the table,
  never with each other; hand geoms have contact priority, so the hand's friction
  applies. Contacts: condim 4 (sliding + torsional friction), elliptic cones, impratio
  10, Newton solver, ``implicitfast``, noslip post-processing (``SimConfig.noslip_iterations``).
- The object's shape near the planned grasps is kept to its triangles (a shell of
  prisms over them, see :func:`isfgrasp.sim.decomposition.decompose`), so a fitted
  finger meets the surface the planner fitted, not a convex part bridging its bumps.
- ``isf_object``: the object on a free joint; its frame is the object frame, and its
  mass and inertia come from the original (watertight) mesh and a density, not from the
  overlapping convex parts.
- Optional ``isf_table``: a plane at the object's lowest point (file orientation).
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from .._kinematics import JOINT_FIXED, JOINT_PRISMATIC, KinematicTable
from ..errors import GripperFormatError, InputError
from ..frames import quaternion_xyzw_from_matrix
from ..hold import mass_properties
from ._deps import require_mujoco
from .config import SimConfig
from .decomposition import ConvexDecomposition, decompose

if TYPE_CHECKING:
    from ..gripper import Gripper

__all__ = ["HandModel", "SimModel", "build_model", "link_parents", "mass_properties",
           "hand_decompositions", "model_root", "add_hand", "hand_indices", "GEOM_CLASSES"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]

# SimConfig fields compiled into the model
_BAKED = ("friction", "torsional_friction", "density", "object_mass", "link_density",
          "timestep", "noslip_iterations", "solref", "solimp", "max_fill", "max_fill_other")

ARENA_MB = 256
"""MuJoCo arena per simulation (MB): contacts and constraints."""

# collision bits: hand, object, table
_HAND, _OBJECT, _TABLE = 1, 2, 4


@dataclass(frozen=True, eq=False)
class HandModel:
    """A compiled MuJoCo model with the gripper in it, and the hand's indices.

    Attributes
    ----------
    model : mujoco.MjModel
    xml : str
        The MJCF it was compiled from.
    gripper : Gripper
    base_body, mocap : int
        Body id of the hand base; mocap index of its target.
    base_qpos, base_dof : int
        qpos / dof address of the hand's free joint (7 values: position then quat wxyz).
    joint_qpos : (n,) int
        qpos address of every hinge/slide joint of the hand.
    joint_dof : (n,) int
    joint_actuated, joint_multiplier, joint_offset : (n,) arrays
        Joint value = multiplier * q[actuated] + offset.
    actuator : (n,) int
        Actuator id of the servo of every hand joint.
    link_body : dict of str to int
        Body id of every link.
    finger_bodies : tuple of int
        Body id of each finger's link, in ``gripper.fingers`` order.
    hand_geom_mask : (ngeom,) bool
    decompositions : dict of str to ConvexDecomposition
        Per link name (and per object).
    config : SimConfig
        The settings it was built with (friction, contact, step, masses are baked in).
    """

    model: Any
    xml: str
    gripper: Gripper
    base_body: int
    mocap: int
    base_qpos: int
    base_dof: int
    joint_qpos: IntArray
    joint_dof: IntArray
    joint_actuated: IntArray
    joint_multiplier: Array
    joint_offset: Array
    actuator: IntArray
    link_body: dict[str, int]
    finger_bodies: tuple[int, ...]
    hand_geom_mask: NDArray[np.bool_]
    decompositions: dict[str, ConvexDecomposition]
    config: SimConfig

    def check_config(self, config: SimConfig) -> None:
        """Raise InputError if ``config`` differs from the build settings in a field that
        is baked into the model."""
        for name in _BAKED:
            if getattr(config, name) != getattr(self.config, name):
                raise InputError(
                    f"the model was built with {name} = {getattr(self.config, name)!r}, the "
                    f"config asks for {getattr(config, name)!r}.",
                    fix="build the model with the same SimConfig (build_model(config=...)).")

    def joint_values(self, q: ArrayLike) -> Array:
        """``(n,)`` value of every hand joint at actuated values ``q`` (k,)."""
        qa = np.asarray(q, dtype=np.float64)
        return np.where(self.joint_actuated >= 0,
                        self.joint_multiplier * qa[np.maximum(self.joint_actuated, 0)]
                        + self.joint_offset, 0.0)

    def actuated_values(self, joint_values: ArrayLike) -> Array:
        """``(k,)`` actuated values from the value of every hand joint (n,), read off each
        DOF's master joint (the first it drives with multiplier 1 and offset 0, else the
        first it drives); the inverse of :meth:`joint_values` when the mimics hold."""
        v = np.asarray(joint_values, dtype=np.float64)
        q = np.zeros(self.gripper.table.n_actuated)
        for a in range(len(q)):
            driven = np.flatnonzero((self.joint_actuated == a) & (self.joint_multiplier != 0))
            if not len(driven):
                continue
            plain = [j for j in driven
                     if self.joint_multiplier[j] == 1.0 and self.joint_offset[j] == 0.0]
            m = plain[0] if plain else int(driven[0])
            q[a] = (v[m] - self.joint_offset[m]) / self.joint_multiplier[m]
        return q


@dataclass(frozen=True, eq=False)
class SimModel(HandModel):
    """A compiled MuJoCo model of a gripper and one object (see :class:`HandModel`).

    Attributes
    ----------
    object_mesh : trimesh.Trimesh
        The object in metres, object frame.
    object_mass : float, kg
    object_com : (3,) float, metres, object frame
    table_z : float or None
        Height of the table plane (object frame, file orientation), None without table.
    object_body : int
        Body id of the object.
    object_qpos, object_dof : int
        qpos / dof addresses of the object's free joint.
    object_geom_mask : (ngeom,) bool
    """

    object_mesh: trimesh.Trimesh
    object_mass: float
    object_com: Array
    table_z: float | None
    object_body: int
    object_qpos: int
    object_dof: int
    object_geom_mask: NDArray[np.bool_]


def link_parents(table: KinematicTable) -> list[int]:
    """Parent link index of every link (``-1`` for the base), from the chains.

    Raises
    ------
    GripperFormatError
        If a link's chain minus its last joint is not the chain of another link.
    """
    starts = table.chain_start
    parents: list[int] = []
    for i in range(len(table.link_names)):
        n = int(starts[i + 1] - starts[i])
        if n == 0:
            parents.append(-1)
            continue
        found = -1
        for p in range(len(table.link_names)):
            if p == i or int(starts[p + 1] - starts[p]) != n - 1:
                continue
            if all(_same_entry(table, int(starts[i]) + e, int(starts[p]) + e)
                   for e in range(n - 1)):
                found = p
                break
        if found < 0:
            raise GripperFormatError(
                f"cannot find the parent link of '{table.link_names[i]}' in the kinematic "
                "table.", fix="check the URDF's tree below the base link.")
        parents.append(found)
    if parents.count(-1) != 1 or parents[0] != -1:
        raise GripperFormatError("the kinematic table must hold exactly one base link, first.")
    return parents


def _same_entry(t: KinematicTable, a: int, b: int) -> bool:
    return bool(np.array_equal(t.origins[a], t.origins[b]) and np.array_equal(t.axes[a], t.axes[b])
                and t.types[a] == t.types[b] and t.actuated[a] == t.actuated[b]
                and t.multiplier[a] == t.multiplier[b] and t.offset[a] == t.offset[b])


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh with outward normals (a closed mesh wound inside out is flipped)."""
    if mesh.is_watertight and mesh.volume < 0:
        mesh = mesh.copy()
        mesh.invert()
    return mesh


def _f(values: Iterable[float] | float) -> str:
    if isinstance(values, float | int | np.floating):
        return repr(float(values))
    return " ".join(repr(float(v)) for v in values)


def _quat_wxyz(T: Array) -> list[float]:
    x, y, z, w = quaternion_xyzw_from_matrix(T)
    return [float(w), float(x), float(y), float(z)]


def _inertial(parent: ET.Element, mass: float, com: Array, inertia: Array) -> None:
    I = inertia
    ET.SubElement(parent, "inertial", pos=_f(com), mass=_f(mass),
                  fullinertia=_f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))


def _add_meshes(asset: ET.Element, body: ET.Element, prefix: str, dec: ConvexDecomposition,
                geom_class: str) -> None:
    for k, (v, f) in enumerate(dec.parts):
        name = f"{prefix}_{k}"
        ET.SubElement(asset, "mesh", name=name, vertex=_f(v.ravel()),
                      face=" ".join(str(int(i)) for i in f.ravel()))
        ET.SubElement(body, "geom", {"name": name, "type": "mesh", "mesh": name,
                                     "class": geom_class})


def hand_decompositions(gripper: Gripper, cfg: SimConfig, *, seed: int = 0,
                        cache: bool | str = True) -> dict[str, ConvexDecomposition]:
    """Convex parts of every link mesh (finger links checked over their contact patch)."""
    decs: dict[str, ConvexDecomposition] = {}
    for name, link_mesh in gripper.link_meshes.items():
        mesh = _outward(link_mesh)
        patches = [f.patch.vertices for f in gripper.fingers if f.link == name]
        region = np.vstack(patches) if patches else None
        decs[name] = decompose(mesh, region_points=region, seed=seed, cache=cache,
                               max_fill=cfg.max_fill if patches else cfg.max_fill_other)
    return decs


GEOM_CLASSES = ("hand", "object")


def model_root(gripper: Gripper, cfg: SimConfig) -> tuple[ET.Element, dict[str, ET.Element],
                                                          dict[str, str]]:
    """The MJCF root with compiler, memory, options and the ``hand`` / ``object`` geom
    classes; returns ``(root, sections, common contact attributes)``, sections holding
    ``asset``, ``worldbody``, ``equality`` and ``actuator``."""
    root = ET.Element("mujoco", model=f"isfgrasp-{gripper.name}")
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    # room for the contacts of a shell of many prisms (MuJoCo drops constraints beyond
    # its arena, and the fingers then sink into the part); reserved, used as needed
    ET.SubElement(root, "size", memory=f"{ARENA_MB}M")
    ET.SubElement(root, "option", timestep=_f(cfg.timestep), integrator="implicitfast",
                  solver="Newton", cone="elliptic", impratio="10", gravity="0 0 -9.81",
                  noslip_iterations=str(cfg.noslip_iterations))
    default = ET.SubElement(root, "default")
    common = {"condim": "4", "solref": _f(cfg.solref), "solimp": _f(cfg.solimp),
              "friction": _f([cfg.friction, cfg.torsional_friction, 1e-4])}
    d_hand = ET.SubElement(default, "default", {"class": "hand"})
    ET.SubElement(d_hand, "geom", {"contype": str(_HAND), "conaffinity": "0", "priority": "1",
                                   "rgba": "0.6 0.6 0.65 1", **common})
    d_obj = ET.SubElement(default, "default", {"class": "object"})
    ET.SubElement(d_obj, "geom", {"contype": str(_OBJECT),
                                  "conaffinity": str(_HAND | _TABLE | _OBJECT),
                                  "rgba": "0.9 0.5 0.2 1", **common})
    sections = {"asset": ET.SubElement(root, "asset"),
                "worldbody": ET.SubElement(root, "worldbody")}
    sections["equality"] = ET.SubElement(root, "equality")
    sections["actuator"] = ET.SubElement(root, "actuator")
    return root, sections, common


def add_table(world: ET.Element, common: dict[str, str], z: float) -> None:
    """A table plane ``isf_table`` at height ``z``, normal ``+z``."""
    ET.SubElement(world, "geom", {"name": "isf_table", "type": "plane", "size": "0 0 1",
                                  "pos": _f([0.0, 0.0, z]), "contype": str(_TABLE),
                                  "conaffinity": str(_HAND | _OBJECT),
                                  "rgba": "0.8 0.8 0.8 1", **common})


def add_mesh_geoms(asset: ET.Element, body: ET.Element, prefix: str,
                   dec: ConvexDecomposition | None, mesh: trimesh.Trimesh | None,
                   geom_class: str) -> None:
    """The convex parts ``dec`` of a body, or (``dec`` None) ``mesh`` whole as MuJoCo's
    native mesh SDF."""
    if dec is not None:
        _add_meshes(asset, body, prefix, dec, geom_class)
    elif mesh is not None:
        ET.SubElement(asset, "mesh", name=prefix, vertex=_f(np.asarray(mesh.vertices).ravel()),
                      face=" ".join(str(int(i)) for i in np.asarray(mesh.faces).ravel()))
        ET.SubElement(body, "geom", {"name": prefix, "type": "sdf", "mesh": prefix,
                                     "class": geom_class})


def add_free_body(world: ET.Element, name: str, mass: float, com: Array, inertia: Array,
                  pos: ArrayLike | None = None) -> ET.Element:
    """A body on a free joint ``{name}_free`` with the given mass properties."""
    attrs = {"name": name} if pos is None else {"name": name, "pos": _f(np.asarray(pos, float))}
    body = ET.SubElement(world, "body", attrs)
    ET.SubElement(body, "freejoint", name=f"{name}_free")
    _inertial(body, mass, com, inertia)
    return body


def add_hand(sections: dict[str, ET.Element], gripper: Gripper, cfg: SimConfig,
             decs: dict[str, ConvexDecomposition] | None) -> _HandXml:
    """The mocap target, the hand's bodies, joints, mimic equalities and servos
    (``decs`` None: every link mesh whole as a native SDF)."""
    t = gripper.table
    parents = link_parents(t)
    world, asset = sections["worldbody"], sections["asset"]
    equality, actuator = sections["equality"], sections["actuator"]
    ET.SubElement(world, "body", name="isf_target", mocap="true")
    bodies: list[ET.Element] = []
    joint_names: list[str] = []
    joint_elems: list[ET.Element] = []
    joint_entry: list[int] = []
    for i, link in enumerate(t.link_names):
        if parents[i] < 0:
            body = ET.SubElement(world, "body", name="isf_gripper", gravcomp="1")
            ET.SubElement(body, "freejoint", name="isf_gripper_free")
        else:
            e = int(t.chain_start[i + 1]) - 1
            origin = t.origins[e]
            body = ET.SubElement(bodies[parents[i]], "body", name=f"link:{link}",
                                 pos=_f(origin[:3, 3]), quat=_f(_quat_wxyz(origin)),
                                 gravcomp="1")
            if t.types[e] != JOINT_FIXED:
                jname = f"joint:{link}"
                attrs = {"name": jname, "axis": _f(t.axes[e]), "pos": "0 0 0",
                         "type": "slide" if t.types[e] == JOINT_PRISMATIC else "hinge"}
                joint_elems.append(ET.SubElement(body, "joint", attrs))
                joint_names.append(jname)
                joint_entry.append(e)
        bodies.append(body)
        _inertial(body, *mass_properties(gripper.link_meshes.get(link), cfg.link_density,
                                         quiet=True))
        if decs is not None:
            if link in decs:
                add_mesh_geoms(asset, body, f"hand{i}", decs[link], None, "hand")
        elif link in gripper.link_meshes:
            add_mesh_geoms(asset, body, f"hand{i}", None, _outward(gripper.link_meshes[link]),
                           "hand")

    # actuated DOFs: master joint = first joint driven by the DOF
    entries = np.asarray(joint_entry, dtype=np.int64)
    j_act = t.actuated[entries] if len(entries) else np.zeros(0, np.int64)
    j_mult = t.multiplier[entries] if len(entries) else np.zeros(0)
    j_off = t.offset[entries] if len(entries) else np.zeros(0)
    ET.SubElement(equality, "weld", name="isf_hold", body1="isf_target", body2="isf_gripper",
                  relpose="0 0 0 1 0 0 0", solref="0.004 1")
    for a in range(t.n_actuated):
        driven = [j for j in range(len(joint_names)) if j_act[j] == a and j_mult[j] != 0]
        if not driven:
            raise GripperFormatError(f"actuated joint '{t.actuated_names[a]}' moves no link "
                                     "below the base.")
        plain = [j for j in driven if j_mult[j] == 1.0 and j_off[j] == 0.0]
        m = plain[0] if plain else driven[0]
        lo, hi = j_mult[m] * t.lower[a] + j_off[m], j_mult[m] * t.upper[a] + j_off[m]
        if np.isfinite(lo) and np.isfinite(hi):
            joint_elems[m].set("range", _f(sorted([lo, hi])))
            joint_elems[m].set("solreflimit", "0.002 1")
        for j in driven:
            if j == m:
                continue
            ratio = j_mult[j] / j_mult[m]
            ET.SubElement(equality, "joint", joint1=joint_names[j], joint2=joint_names[m],
                          polycoef=_f([j_off[j] - ratio * j_off[m], ratio, 0.0, 0.0, 0.0]),
                          solref="0.004 1")
    for jname in joint_names:  # gains and force limits are set per trial
        ET.SubElement(actuator, "position", name=f"servo:{jname}", joint=jname, kp="1",
                      forcelimited="true", forcerange="-1 1")
    return _HandXml(parents, joint_names, np.asarray(j_act, dtype=np.int64),
                    np.asarray(j_mult, dtype=np.float64), np.asarray(j_off, dtype=np.float64))


@dataclass(frozen=True)
class _HandXml:
    parents: list[int]
    joint_names: list[str]
    joint_actuated: IntArray
    joint_multiplier: Array
    joint_offset: Array


def compile_xml(root: ET.Element) -> tuple[Any, str]:
    """``(MjModel, xml)`` of an MJCF tree."""
    mujoco = require_mujoco()
    ET.indent(root)
    xml = ET.tostring(root, encoding="unicode")
    return mujoco.MjModel.from_xml_string(xml), xml


def body_id(model: Any, name: str) -> int:
    mujoco = require_mujoco()
    return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))


def joint_id(model: Any, name: str) -> int:
    mujoco = require_mujoco()
    return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name))


def hand_indices(model: Any, xml: str, gripper: Gripper, hand: _HandXml,
                 decs: dict[str, ConvexDecomposition], cfg: SimConfig) -> dict[str, Any]:
    """The :class:`HandModel` fields of a compiled model, as keyword arguments."""
    mujoco = require_mujoco()
    t = gripper.table
    base = body_id(model, "isf_gripper")
    link_body = {link: (base if hand.parents[i] < 0 else body_id(model, f"link:{link}"))
                 for i, link in enumerate(t.link_names)}
    geom_body = np.asarray(model.geom_bodyid)
    jids = [joint_id(model, n) for n in hand.joint_names]
    return dict(
        model=model, xml=xml, gripper=gripper, base_body=base,
        mocap=int(model.body_mocapid[body_id(model, "isf_target")]),
        base_qpos=int(model.jnt_qposadr[joint_id(model, "isf_gripper_free")]),
        base_dof=int(model.jnt_dofadr[joint_id(model, "isf_gripper_free")]),
        joint_qpos=np.array([model.jnt_qposadr[j] for j in jids], dtype=np.int64),
        joint_dof=np.array([model.jnt_dofadr[j] for j in jids], dtype=np.int64),
        joint_actuated=hand.joint_actuated, joint_multiplier=hand.joint_multiplier,
        joint_offset=hand.joint_offset,
        actuator=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                             f"servo:{n}") for n in hand.joint_names],
                          dtype=np.int64),
        link_body=link_body, finger_bodies=tuple(link_body[f.link] for f in gripper.fingers),
        hand_geom_mask=np.isin(geom_body, sorted(set(link_body.values()))),
        decompositions=decs, config=cfg,
    )


def build_model(
    gripper: Gripper,
    object_mesh: trimesh.Trimesh,
    *,
    config: SimConfig | None = None,
    table: bool = False,
    object_region: ArrayLike | None = None,
    object_free: ArrayLike | None = None,
    seed: int = 0,
    cache: bool | str = True,
    geometry: str = "convex",
) -> SimModel:
    """Decompose the meshes and compile the MuJoCo model of ``gripper`` and the object.

    Parameters
    ----------
    gripper : Gripper
    object_mesh : trimesh.Trimesh
        The object in metres, object frame.
    config : SimConfig, optional
    table : bool
        Add a table plane at the object's lowest point.
    object_region : (n, 3) float, metres, optional
        Where the object's decomposition must keep its shape (the planned contacts);
        default: the whole surface.
    object_free : (m, 3) float, metres, optional
        Points the object does not fill that its convex parts must leave free (the
        gripper at the planned grasps), see :func:`~isfgrasp.sim.decomposition.decompose`.
    seed : int
        CoACD's seed.
    cache : bool or path
        Decomposition cache, see :func:`isfgrasp.sim.decomposition.decompose`.
    geometry : {"convex", "sdf"}
        Collision geometry: convex parts (the default), or every mesh whole as MuJoCo's
        native signed distance field (``type="sdf"``, an octree of the mesh): any shape
        without decomposition, much slower; the cross-check of the convex parts
        (``benchmarks/bench_sdf.py``).

    Returns
    -------
    SimModel

    Raises
    ------
    MissingExtraError
        If mujoco or coacd is missing.
    GripperFormatError
        If the kinematic table cannot be turned into a tree.
    """
    cfg = (config or SimConfig()).validate()
    link_parents(gripper.table)  # a tree, or GripperFormatError before any decomposition
    if geometry not in ("convex", "sdf"):
        raise InputError(f"geometry must be 'convex' or 'sdf', got {geometry!r}")
    object_mesh = _outward(object_mesh)
    decs: dict[str, ConvexDecomposition] = {}
    if geometry == "convex":
        decs = hand_decompositions(gripper, cfg, seed=seed, cache=cache)
        decs["object"] = decompose(object_mesh, region_points=object_region, seed=seed,
                                   cache=cache, max_fill=cfg.max_fill,
                                   free_points=object_free)

    root, sections, common = model_root(gripper, cfg)
    world, asset = sections["worldbody"], sections["asset"]
    hand = add_hand(sections, gripper, cfg, decs if geometry == "convex" else None)
    obj_mass, obj_com, obj_inertia = mass_properties(object_mesh, cfg.density, cfg.object_mass)
    obj = add_free_body(world, "isf_object", obj_mass, obj_com, obj_inertia)
    add_mesh_geoms(asset, obj, "object", decs.get("object"), object_mesh, "object")
    table_z = None
    if table:
        table_z = float(np.asarray(object_mesh.vertices)[:, 2].min())
        add_table(world, common, table_z)
    model, xml = compile_xml(root)
    objb = body_id(model, "isf_object")
    geom_body = np.asarray(model.geom_bodyid)
    return SimModel(
        **hand_indices(model, xml, gripper, hand, decs, cfg),
        object_mesh=object_mesh, object_mass=obj_mass, object_com=obj_com, table_z=table_z,
        object_body=objb,
        object_qpos=int(model.jnt_qposadr[joint_id(model, "isf_object_free")]),
        object_dof=int(model.jnt_dofadr[joint_id(model, "isf_object_free")]),
        object_geom_mask=geom_body == objb,
    )
