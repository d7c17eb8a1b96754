"""Grippers: a URDF plus contact patches, as described in ``gripper-format.md``.

A :class:`Gripper` holds the kinematics (a :class:`~isfgrasp._kinematics.KinematicTable`
with the chain from the base link to every link), each link's collision mesh and one
:class:`Finger` per contact patch. Frames follow :mod:`isfgrasp.frames`: ``link2base``
maps link coordinates to base (palm) coordinates; a grasp pose is ``gripper2object``,
the pose of the base link in the object frame. URDF conventions are listed in
:mod:`isfgrasp._urdf`.

Contact patches
---------------
A finger's patch is either the ``contact_mesh`` file (link frame) or the faces of the
link's collision mesh selected by ``contact_faces``. It is sampled deterministically:
dense area-weighted samples (fixed seed), then one sample per cubic voxel of side
``patch_spacing``, the one nearest the voxel's mean; each sample gets the normal of the
triangle it lies on.

Normal direction
----------------
Patch normals point **out of the finger, towards the workpiece**. STL files carry no
normals we can trust, so the direction is decided geometrically, per connected
component of the patch:

1. Faces are first wound consistently within the component (the orientation that
   agrees with the file's winding on most of the area is kept).
2. For up to 64 faces per component (1024 in all), the points ``c + eps * n`` and
   ``c - eps * n`` (``c`` the face centre, ``n`` its normal, ``eps`` = 1 mm, then 0.1 mm
   for thin parts) are tested against the closed (watertight) parts of the finger link's own
   collision mesh with the generalised winding number. A face votes "outward" when the
   point behind it is inside the link and the point in front is outside, "inward" for
   the reverse, and not at all otherwise. The component is flipped when the
   area-weighted vote is inward.
3. Without a watertight link mesh, or with no decided vote, the file's winding is kept
   (counter-clockwise seen from outside, right-hand rule), and a warning is logged.

Approach direction
------------------
``approach`` defaults to ``+z`` of the base frame (the usual ROS gripper convention); a
warning is logged when the fingers' contact centre lies far from that direction.
"""

from __future__ import annotations

import logging
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, cast

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray

from isfgrasp import _urdf
from isfgrasp._kinematics import KinematicTable, chain_pose
from isfgrasp._progress import announce_compile
from isfgrasp.errors import GripperFormatError, InputError
from isfgrasp.validate import MAX_PATCH_SAMPLES, MAX_TOML_BYTES, input_file, is_file

__all__ = ["Finger", "Gripper", "load_gripper", "gripper_from_urdf", "sample_patch"]

logger = logging.getLogger(__name__)

Array = NDArray[np.float64]

FINGER_KEYS = ("link", "contact_mesh", "contact_mesh_scale", "contact_faces")
TOML_KEYS = ("name", "urdf", "base_link", "approach", "initial", "fingers")


@dataclass(frozen=True, eq=False)
class Finger:
    """One contact patch and its samples.

    Attributes
    ----------
    link : str
        Link that carries the patch.
    link_index : int
        Index of ``link`` in ``gripper.table.link_names``.
    points : (n, 3) float, metres
        Patch samples in the link frame (read-only array).
    normals : (n, 3) float
        Unit normals at ``points``, link frame, pointing out of the finger towards the
        workpiece (read-only array).
    patch : trimesh.Trimesh
        The patch triangles in the link frame, wound so face normals point outward.
    """

    link: str
    link_index: int
    points: Array
    normals: Array
    patch: trimesh.Trimesh

    @cached_property
    def centroid(self) -> Array:
        """``(3,)`` area-weighted centroid of the patch, link frame, metres."""
        area = self.patch.area_faces
        return np.asarray(area @ self.patch.triangles_center / area.sum())


@dataclass(frozen=True, eq=False)
class Gripper:
    """A gripper: kinematics, link meshes and contact patches.

    Attributes
    ----------
    name : str
    path : Path or None
        The ``*.gripper.toml`` it was loaded from.
    urdf_path : Path
    base_link : str
        The palm; a grasp pose is this link's pose.
    approach : (3,) float
        Unit approach direction in the base frame.
    table : KinematicTable
        Chains from ``base_link`` to every link below it.
    initial : (k,) float
        Start joint values, in ``joint_names`` order.
    fingers : tuple of Finger
    link_meshes : dict of str to trimesh.Trimesh
        Collision geometry of each link in its own frame (``<visual>`` where a link has no
        ``<collision>``; links without geometry are absent).
    """

    name: str
    path: Path | None
    urdf_path: Path
    base_link: str
    approach: Array
    table: KinematicTable
    initial: Array
    fingers: tuple[Finger, ...]
    link_meshes: dict[str, trimesh.Trimesh]

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Actuated joints, the order of joint vectors ``q``."""
        return self.table.actuated_names

    @property
    def lower(self) -> Array:
        """``(k,)`` lower joint limits (metres or radians; ``-inf`` for continuous)."""
        return self.table.lower

    @property
    def upper(self) -> Array:
        """``(k,)`` upper joint limits (metres or radians; ``inf`` for continuous)."""
        return self.table.upper

    def _q(self, q: ArrayLike) -> Array:
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (self.table.n_actuated,):
            raise InputError(f"joint vector has shape {qa.shape}, expected "
                             f"({self.table.n_actuated},).", field="q",
                             fix=f"pass one value per joint of {self.joint_names}.")
        return qa

    def link_pose(self, link: str | int, q: ArrayLike) -> Array:
        """``(4, 4)`` pose link2base of one link (name or table index) at ``q``."""
        t = self.table
        i = t.link_index(link) if isinstance(link, str) else int(link)
        return np.asarray(chain_pose(t.origins, t.axes, t.types, t.actuated, t.multiplier,
                                     t.offset, t.chain_start[i], t.chain_start[i + 1],
                                     self._q(q)))

    def link_poses(self, q: ArrayLike) -> dict[str, Array]:
        """Pose link2base ``(4, 4)`` of every link at joint values ``q`` (k,)."""
        poses = self.table.link_poses(self._q(q))
        return dict(zip(self.table.link_names, poses, strict=True))

    def finger_points(self, q: ArrayLike) -> list[tuple[Array, Array]]:
        """Per finger, ``(points (n, 3), normals (n, 3))`` in the base frame at ``q``."""
        out = []
        for f in self.fingers:
            T = self.link_pose(f.link_index, q)
            out.append((f.points @ T[:3, :3].T + T[:3, 3], f.normals @ T[:3, :3].T))
        return out

    def contact_centroids(self, q: ArrayLike) -> Array:
        """``(n_fingers, 3)`` area-weighted patch centroids in the base frame, metres."""
        rows = []
        for f in self.fingers:
            T = self.link_pose(f.link_index, q)
            rows.append(T[:3, :3] @ f.centroid + T[:3, 3])
        return np.array(rows)

    def width(self, q: ArrayLike) -> float:
        """Jaw width, metres: the largest distance between two patch centroids.

        With two fingers this is the distance between their centroids along the closing
        direction; with one finger it is 0.
        """
        c = self.contact_centroids(q)
        d = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
        return float(d.max())

    def joint_path_ends(self) -> tuple[Array, Array]:
        """``(lo, hi)``, each ``(k,)``: the ends of the straight joint-space path along which
        the hand is opened and closed: the joint limits, a joint without finite limits
        (continuous) held at its initial value."""
        init = np.asarray(self.initial, dtype=np.float64)
        return (np.where(np.isfinite(self.lower), self.lower, init),
                np.where(np.isfinite(self.upper), self.upper, init))

    def width_range(self, samples: int = 33) -> tuple[float, float]:
        """``(least, greatest)`` :meth:`width`, metres, over ``samples`` evenly spaced points
        of the joint path :meth:`joint_path_ends` (its ends included): a hand whose fingers
        pass each other before a limit is narrowest inside the range, not at a limit."""
        lo, hi = self.joint_path_ends()
        inner = [lo + s * (hi - lo) for s in np.linspace(0.0, 1.0, samples)[1:-1]]
        w = [self.width(q) for q in (lo, *inner, hi)]
        return min(w), max(w)

    @property
    def has_width(self) -> bool:
        """True for two fingers, whose centroid distance is a jaw width."""
        return len(self.fingers) == 2

    def aperture(self, q: ArrayLike) -> float:
        """Twice the mean distance of the patch centroids from their mean, metres: the
        diameter of the circle through them for fingers spaced evenly around it; for two
        fingers the jaw width."""
        c = self.contact_centroids(q)
        return float(2.0 * np.linalg.norm(c - c.mean(axis=0), axis=1).mean())

    def finger_joint_values(self, q: ArrayLike) -> list[dict[str, float]]:
        """Per finger, the URDF value of every moving joint from the base to its link
        (``multiplier * q + offset`` for mimics), by joint name (``joint_<i>`` when the
        table has no names), base first."""
        qa = self._q(q)
        t = self.table
        out = []
        for f in self.fingers:
            values: dict[str, float] = {}
            for e in range(t.chain_start[f.link_index], t.chain_start[f.link_index + 1]):
                if t.actuated[e] < 0:
                    continue
                name = t.entry_names[e] if t.entry_names else f"joint_{e}"
                values[name] = float(t.multiplier[e] * qa[t.actuated[e]] + t.offset[e])
            out.append(values)
        return out

    def closing_axis(self, q: ArrayLike) -> Array:
        """``(3,)`` unit vector, base frame, from finger 0's centroid to finger 1's.

        Raises
        ------
        InputError
            With fewer than two fingers, or when the two centroids coincide.
        """
        if len(self.fingers) < 2:
            raise InputError(f"gripper '{self.name}' has {len(self.fingers)} finger(s); a "
                             "closing axis needs two.", path=self.path, field="fingers")
        c = self.contact_centroids(q)
        v = c[1] - c[0]
        n = float(np.linalg.norm(v))
        if n < 1e-12:
            raise InputError(f"the centroids of fingers 0 and 1 coincide at q = {np.asarray(q)!r}.",
                             path=self.path, field="q", fix="open the jaw.")
        return np.asarray(v / n)

    def contact_center(self, q: ArrayLike) -> Array:
        """``(3,)`` mean of the fingers' patch centroids, base frame, metres."""
        return np.asarray(self.contact_centroids(q).mean(axis=0))

    def posed_meshes(self, gripper2object: ArrayLike, q: ArrayLike) -> dict[str, trimesh.Trimesh]:
        """Copies of the link meshes placed in the object frame at ``gripper2object``, ``q``."""
        G = np.asarray(gripper2object, dtype=np.float64)
        poses = self.link_poses(q)
        out = {}
        for name, mesh in self.link_meshes.items():
            m = mesh.copy()
            m.apply_transform(G @ poses[name])
            out[name] = m
        return out


def load_gripper(path: str | Path, *, patch_spacing: float = 0.001) -> Gripper:
    """Load a ``*.gripper.toml`` and the URDF and meshes it names.

    Parameters
    ----------
    path : str or Path
        The annotation file; its ``urdf`` and ``contact_mesh`` paths are relative to it.
    patch_spacing : float, metres
        Approximate distance between patch samples.

    Returns
    -------
    Gripper

    Raises
    ------
    GripperFormatError
        Naming the file, the key and the fix, for any problem in the description.
    """
    announce_compile()
    try:
        path = input_file(path, error=GripperFormatError, max_bytes=MAX_TOML_BYTES,
                          fix="pass the path of a *.gripper.toml.")
    except GripperFormatError as exc:
        raise GripperFormatError(f"cannot read the gripper file: {exc.message}",
                                 path=exc.path, fix=exc.fix) from None
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except RecursionError:
        raise GripperFormatError("the TOML is nested too deeply to be a gripper file.",
                                 path=path, fix="write the flat layout of gripper-format.md."
                                 ) from None
    except OSError as exc:
        raise GripperFormatError(f"cannot read the gripper file ({exc.strerror or exc}).",
                                 path=path, fix="pass the path of a *.gripper.toml.") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GripperFormatError(f"malformed TOML: {exc}.", path=path,
                                 fix="fix the TOML syntax there.") from None
    unknown = sorted(set(data) - set(TOML_KEYS))
    if unknown:
        logger.warning("%s: ignoring unknown keys %s (known: %s)", path, unknown, TOML_KEYS)
    for key in ("urdf", "fingers"):
        if key not in data:
            raise GripperFormatError(f"the required key '{key}' is missing.", path=path,
                                     field=key, fix=f"add '{key}' (see gripper-format.md).")
    for key in ("name", "urdf", "base_link"):
        if key in data and not isinstance(data[key], str):
            raise GripperFormatError(f"expected a string, got {data[key]!r}.", path=path,
                                     field=key, fix=f'write {key} = "...".')
    return _build(path.parent / data["urdf"], data["fingers"], name=data.get("name"),
                  base_link=data.get("base_link"), approach=data.get("approach"),
                  initial=data.get("initial"), patch_spacing=patch_spacing, source=path)


def gripper_from_urdf(
    urdf_path: str | Path,
    fingers: list[dict[str, Any]],
    *,
    name: str | None = None,
    base_link: str | None = None,
    approach: ArrayLike | None = None,
    initial: Mapping[str, float] | ArrayLike | None = None,
    patch_spacing: float = 0.001,
) -> Gripper:
    """Build a gripper from a URDF and finger entries like the TOML's ``[[fingers]]``.

    Parameters
    ----------
    urdf_path : str or Path
    fingers : list of dict
        Entries with ``link`` and one of ``contact_mesh`` (a path, relative paths are
        relative to the URDF's folder) or ``contact_faces`` (``{"normal": [x, y, z],
        "max_angle_deg": a}``, link frame).
    name : str, optional
        Default: the URDF's robot name.
    base_link : str, optional
        Default: the URDF's root link (which must be unique).
    approach : (3,) float, optional
        Approach direction in the base frame; default ``+z``.
    initial : mapping of str to float, or (k,) float, optional
        Start values of the actuated joints; default: middle of the limits (0 for
        continuous joints).
    patch_spacing : float, metres
        Approximate distance between patch samples.

    Returns
    -------
    Gripper

    Raises
    ------
    GripperFormatError
        For any problem in the URDF, the meshes or the finger entries.
    """
    return _build(Path(urdf_path), fingers, name=name, base_link=base_link, approach=approach,
                  initial=initial, patch_spacing=patch_spacing, source=None)


# ------------------------------------------------------------------------ construction


def _build(urdf_path: Path, fingers: Any, *, name: str | None, base_link: str | None,
           approach: Any, initial: Any, patch_spacing: float, source: Path | None) -> Gripper:
    if not (isinstance(patch_spacing, int | float) and math.isfinite(patch_spacing)
            and patch_spacing > 0):
        raise InputError(f"patch_spacing must be a positive number of metres, got "
                         f"{patch_spacing!r}.", field="patch_spacing", fix="e.g. 0.001.")
    if not is_file(urdf_path):
        raise GripperFormatError(f"URDF file not found: {urdf_path}.", path=source, field="urdf",
                                 fix="give the URDF's path relative to this file.")
    input_file(urdf_path, error=GripperFormatError, max_bytes=MAX_TOML_BYTES,
               fix="give the URDF's path relative to this file.")
    model = _urdf.parse_urdf(urdf_path)
    if base_link is None:
        roots = model.roots()
        if len(roots) != 1:
            raise GripperFormatError(f"the URDF has root links {roots}, need exactly one.",
                                     path=source or urdf_path, field="base_link",
                                     fix="set base_link to the palm link.")
        base_link = roots[0]
    elif base_link not in model.links:
        raise GripperFormatError(f"unknown base_link '{base_link}'.", path=source or urdf_path,
                                 field="base_link",
                                 fix=f"use one of the URDF's links {list(model.links)}.")
    table = _urdf.build_table(model, base_link)
    if table.n_actuated == 0:
        raise GripperFormatError(
            f"no actuated joint below '{base_link}', so no finger link can move.",
            path=urdf_path, fix="make the finger joints prismatic/revolute (not fixed, not "
            "all <mimic>), or choose another base_link.")
    cache: dict[Path, trimesh.Trimesh] = {}
    parts: dict[str, list[trimesh.Trimesh]] = {}
    for link in table.link_names:
        specs = model.links[link].collisions or model.links[link].visuals
        if specs:
            parts[link] = [_urdf.geometry_mesh(s, urdf_path, cache) for s in specs]
    link_meshes: dict[str, trimesh.Trimesh] = {
        k: v[0] if len(v) == 1 else cast(trimesh.Trimesh, trimesh.util.concatenate(v))
        for k, v in parts.items()
    }
    if not isinstance(fingers, list) or not fingers:
        raise GripperFormatError(f"expected a non-empty list of finger tables, got "
                                 f"{fingers!r}.", path=source, field="fingers",
                                 fix="add one [[fingers]] table per contact patch.")
    base_dir = (source or urdf_path).parent
    built = tuple(
        _finger(i, entry, table=table, model=model, link_meshes=link_meshes, parts=parts,
                source=source, base_dir=base_dir, spacing=float(patch_spacing))
        for i, entry in enumerate(fingers)
    )
    q0 = _initial(table, initial, source)
    for f in built:
        chain = slice(table.chain_start[f.link_index], table.chain_start[f.link_index + 1])
        if not np.any((table.actuated[chain] >= 0) & (table.multiplier[chain] != 0)):
            logger.warning("%s: finger link '%s' is not moved by any actuated joint",
                           source or urdf_path, f.link)
    gripper = Gripper(
        name=name or model.name or (source or urdf_path).name.split(".")[0],
        path=source, urdf_path=urdf_path, base_link=base_link,
        approach=_vector([0.0, 0.0, 1.0] if approach is None else approach, "approach", source),
        table=table, initial=q0, fingers=built, link_meshes=link_meshes,
    )
    _sanity_warnings(gripper, approach_given=approach is not None)
    return gripper


def _vector(value: Any, field: str, source: Path | None) -> Array:
    """Finite non-zero ``(3,)`` vector from TOML/user input, normalised."""
    ok = (isinstance(value, Sequence | np.ndarray) and len(value) == 3
          and all(isinstance(v, int | float | np.number) and not isinstance(v, bool)
                  for v in value))
    v = np.asarray(value, dtype=np.float64) if ok else np.zeros(0)
    if not ok or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-12:
        raise GripperFormatError(f"expected three finite numbers, not all zero, got "
                                 f"{value!r}.", path=source, field=field,
                                 fix=f"write {field} = [x, y, z].")
    return np.asarray(v / np.linalg.norm(v))


def _finger(i: int, entry: Any, *, table: KinematicTable, model: _urdf.UrdfModel,
            link_meshes: dict[str, trimesh.Trimesh], parts: dict[str, list[trimesh.Trimesh]],
            source: Path | None, base_dir: Path, spacing: float) -> Finger:
    field = f"fingers[{i}]"
    if not isinstance(entry, Mapping):
        raise GripperFormatError(f"expected a table, got {entry!r}.", path=source, field=field,
                                 fix='write [[fingers]] with link = "...".')
    unknown = sorted(set(entry) - set(FINGER_KEYS))
    if unknown:
        raise GripperFormatError(f"unknown keys {unknown}.", path=source, field=field,
                                 fix=f"use only {', '.join(FINGER_KEYS)}.")
    link = entry.get("link")
    if not isinstance(link, str):
        raise GripperFormatError(f"'link' must name a URDF link, got {link!r}.", path=source,
                                 field=f"{field}.link", fix='add link = "finger_left".')
    if link not in table.link_names:
        why = "is not below the base link" if link in model.links else "is not in the URDF"
        raise GripperFormatError(f"link '{link}' {why}.", path=source, field=f"{field}.link",
                                 fix=f"use one of {list(table.link_names)}.")
    if link not in link_meshes:
        raise GripperFormatError(f"finger link '{link}' has no <collision> or <visual> "
                                 "geometry; the collision test and the settling need it.",
                                 path=source, field=f"{field}.link",
                                 fix="give the link its finger's geometry in the URDF.")
    if ("contact_mesh" in entry) == ("contact_faces" in entry):
        raise GripperFormatError("give exactly one of 'contact_mesh' and 'contact_faces'.",
                                 path=source, field=field,
                                 fix="keep the patch file or the face selection, not both.")
    if "contact_mesh" in entry:
        rel = entry["contact_mesh"]
        if not isinstance(rel, str):
            raise GripperFormatError(f"expected a path string, got {rel!r}.", path=source,
                                     field=f"{field}.contact_mesh", fix='write "meshes/x.stl".')
        patch = _urdf.load_mesh_file(base_dir / rel, source=source,
                                     field=f"{field}.contact_mesh")
        if "contact_mesh_scale" in entry:
            patch = _scaled(patch, entry["contact_mesh_scale"], source=source,
                            field=f"{field}.contact_mesh_scale")
    elif "contact_mesh_scale" in entry:
        raise GripperFormatError("contact_mesh_scale scales a contact_mesh, and this finger "
                                 "selects contact_faces.", path=source,
                                 field=f"{field}.contact_mesh_scale",
                                 fix="remove it (the URDF's <mesh scale> scales the faces).")
    else:
        patch = _select_faces(entry["contact_faces"], link_meshes.get(link),
                              source=source, field=f"{field}.contact_faces")
    mm_fix = ("a patch file in millimetres takes contact_mesh_scale = 0.001 (the planner's "
              "lengths are metres)" if "contact_mesh" in entry else
              "the faces come from the link's URDF mesh, whose <mesh scale> sets them")
    _urdf.check_link_extent(patch, source, field, fix=mm_fix + ".")
    if not patch.area > 0:
        raise GripperFormatError("the contact patch has no triangle with positive area.",
                                 path=source, field=field, fix="give a non-degenerate patch.")
    if patch.area / spacing**2 > MAX_PATCH_SAMPLES:
        raise GripperFormatError(
            f"the contact patch is {patch.area:.3g} m^2, which at {spacing:g} m spacing needs "
            f"over {MAX_PATCH_SAMPLES} samples (docs/limits.md).", path=source, field=field,
            fix=f"check the patch's units: {mm_fix}; or pass a larger patch_spacing.")
    if "contact_mesh" in entry:
        _check_on_link(patch, link_meshes[link], link=link, source=source,
                       field=f"{field}.contact_mesh")
    patch = _orient_patch(patch, parts.get(link, []), where=f"{source or model.path}: {field}")
    points, normals = sample_patch(patch, spacing)
    points.flags.writeable = normals.flags.writeable = False
    return Finger(link, table.link_index(link), points, normals, patch)


PATCH_OFF_LINK_M = 0.002
"""Largest median distance of a ``contact_mesh``'s samples from its link's geometry."""


def _check_on_link(patch: trimesh.Trimesh, mesh: trimesh.Trimesh, *, link: str,
                   source: Path | None, field: str) -> None:
    """Refuse a contact patch that does not lie on its finger: the median distance of 256
    area-weighted samples of it from the link's collision geometry is over
    :data:`PATCH_OFF_LINK_M` (a patch exported in another frame or unit, or named for the
    wrong link)."""
    sub, _ = trimesh.sample.sample_surface(patch, 256, seed=0)
    _, dist, _ = trimesh.proximity.closest_point(mesh, sub)
    off = float(np.median(dist))
    if off > PATCH_OFF_LINK_M:
        raise GripperFormatError(
            f"the contact patch lies {off * 1e3:.1f} mm (median) from the geometry of link "
            f"'{link}'; a patch is the part of its finger's surface that touches the "
            "workpiece.", path=source, field=field,
            fix="export the patch in that link's frame (the URDF joint origin of the link), "
                "in metres or with contact_mesh_scale, or name the link that carries it.")


def _scaled(patch: trimesh.Trimesh, scale: Any, *, source: Path | None,
            field: str) -> trimesh.Trimesh:
    """``patch`` scaled by ``scale``: one positive number, or three (x, y, z) as a URDF
    ``<mesh scale>`` (a patch file in millimetres takes 0.001). A mirroring scale turns
    the faces so that they keep their winding."""
    values = [scale] if isinstance(scale, (int, float)) and not isinstance(scale, bool) else scale
    if (not isinstance(values, list) or len(values) not in (1, 3)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
            or not all(math.isfinite(v) and v != 0 for v in values)):
        raise GripperFormatError(f"expected one number or three (x, y, z), none zero, got "
                                 f"{scale!r}.", path=source, field=field,
                                 fix="write contact_mesh_scale = 0.001 for a patch in mm.")
    factors = np.array(values * 3 if len(values) == 1 else values, dtype=np.float64)
    out = patch.copy()
    out.apply_transform(np.diag([*factors, 1.0]))  # trimesh re-winds a mirroring transform
    return out


def _select_faces(spec: Any, mesh: trimesh.Trimesh | None, *, source: Path | None,
                  field: str) -> trimesh.Trimesh:
    """Faces of ``mesh`` whose normal lies within ``max_angle_deg`` of ``normal``."""
    if not isinstance(spec, Mapping) or set(spec) != {"normal", "max_angle_deg"}:
        raise GripperFormatError(f"expected {{normal = [x, y, z], max_angle_deg = a}}, got "
                                 f"{spec!r}.", path=source, field=field,
                                 fix="give exactly the keys normal and max_angle_deg.")
    normal = _vector(spec["normal"], f"{field}.normal", source)
    angle = spec["max_angle_deg"]
    if not (isinstance(angle, int | float) and not isinstance(angle, bool)
            and 0 <= angle <= 180):
        raise GripperFormatError(f"max_angle_deg must be a number in [0, 180], got {angle!r}.",
                                 path=source, field=f"{field}.max_angle_deg", fix="e.g. 25.0.")
    if mesh is None:
        raise GripperFormatError("the link has no <collision> or <visual> geometry to select "
                                 "faces from.", path=source, field=field,
                                 fix="add geometry to the link or use contact_mesh.")
    cosines = mesh.face_normals @ normal
    keep = cosines >= math.cos(math.radians(angle)) - 1e-12
    if not keep.any():
        best = math.degrees(math.acos(float(np.clip(cosines.max(), -1, 1))))
        raise GripperFormatError(
            f"no face of the link's mesh has its normal within {angle} degrees of {normal}; "
            f"the closest is {best:.1f} degrees off.", path=source, field=field,
            fix="check the normal (link frame, pointing out of the finger) or widen the angle.")
    patch = trimesh.Trimesh(mesh.vertices, mesh.faces[keep], process=False)
    patch.remove_unreferenced_vertices()
    return patch


def _initial(table: KinematicTable, initial: Any, source: Path | None) -> Array:
    lo, hi = table.lower, table.upper
    bounded = np.isfinite(lo) & np.isfinite(hi)
    q = np.clip(0.0, lo, hi)  # unbounded (continuous) joints start at 0
    q[bounded] = 0.5 * (lo[bounded] + hi[bounded])
    names = table.actuated_names
    if initial is None:
        pass
    elif isinstance(initial, Mapping):
        for joint, value in initial.items():
            field = f"initial.{joint}"
            if joint not in names:
                raise GripperFormatError(f"'{joint}' is not an actuated joint.", path=source,
                                         field=field, fix=f"use one of {list(names)} (mimic "
                                         "and fixed joints follow them).")
            if not (isinstance(value, int | float) and not isinstance(value, bool)
                    and math.isfinite(value)):
                raise GripperFormatError(f"expected a finite number, got {value!r}.",
                                         path=source, field=field, fix="e.g. 0.01.")
            q[names.index(joint)] = value
    else:
        ok = (isinstance(initial, Sequence | np.ndarray) and len(initial) == len(q)
              and all(isinstance(v, int | float | np.number) and not isinstance(v, bool)
                      for v in initial))
        arr = np.asarray(initial, dtype=np.float64) if ok else np.zeros(0)
        if arr.shape != q.shape or not np.all(np.isfinite(arr)):
            raise GripperFormatError(f"expected {len(q)} finite values, got {initial!r}.",
                                     path=source, field="initial", fix=f"order: {names}.")
        q = arr.copy()
    bad = np.flatnonzero((q < lo - 1e-12) | (q > hi + 1e-12))
    if bad.size:
        k = int(bad[0])
        raise GripperFormatError(f"{q[k]} is outside the limits [{lo[k]}, {hi[k]}].",
                                 path=source, field=f"initial.{names[k]}",
                                 fix="give a value within the joint's <limit>.")
    return np.asarray(q)


def _sanity_warnings(g: Gripper, *, approach_given: bool) -> None:
    """Log what looks wrong but is not an error: normals away from the grasp, approach."""
    if len(g.fingers) < 2:
        return
    centroids = g.contact_centroids(g.initial)
    center = centroids.mean(axis=0)
    for f, (_, normals), c in zip(g.fingers, g.finger_points(g.initial), centroids, strict=True):
        if normals.mean(axis=0) @ (center - c) < 0:
            logger.warning("%s: finger '%s': patch normals point away from the contact "
                           "centre (a gripper that opens to grasp?)", g.path or g.urdf_path,
                           f.link)
    v = center - (center @ g.closing_axis(g.initial)) * g.closing_axis(g.initial)
    if not approach_given and np.linalg.norm(v) > 1e-6 and v @ g.approach < 0.5 * np.linalg.norm(v):
        logger.warning("%s: approach defaults to +z of '%s', but the fingers lie towards %s; "
                       "set 'approach' if +z is wrong", g.path or g.urdf_path, g.base_link,
                       np.round(v / np.linalg.norm(v), 3))


# --------------------------------------------------------------------- patch geometry


def sample_patch(patch: trimesh.Trimesh, spacing: float, *, seed: int = 0,
                 density: float = 16.0) -> tuple[Array, Array]:
    """Deterministic samples of a triangle patch about ``spacing`` apart.

    Parameters
    ----------
    patch : trimesh.Trimesh
        The patch; sample normals are its face normals, so its winding sets their sign.
    spacing : float, metres
        Side of the voxels that keep one sample each.
    seed : int
        Seed of the dense sampling.
    density : float
        Dense samples per ``spacing**2`` of area.

    Returns
    -------
    points, normals : (n, 3) float
    """
    wanted = int(np.ceil(density * patch.area / spacing**2))
    n_dense = int(np.clip(wanted, 256, 2_000_000))
    if n_dense < wanted:
        logger.warning("patch of %.3g m^2 at spacing %g m: dense sampling capped at %d points, "
                       "some voxels may stay empty", patch.area, spacing, n_dense)
    points, face = trimesh.sample.sample_surface(patch, n_dense, seed=seed)
    points = np.asarray(points, dtype=np.float64)
    keys = np.floor(points / spacing).astype(np.int64)
    _, voxel = np.unique(keys, axis=0, return_inverse=True)
    voxel = voxel.ravel()
    counts = np.bincount(voxel).astype(np.float64)
    sums: Array = np.stack([np.bincount(voxel, points[:, k]) for k in range(3)], axis=1)
    means = sums / counts[:, None]
    dist = np.linalg.norm(points - means[voxel], axis=1)
    order = np.lexsort((dist, voxel))
    first = order[np.r_[True, voxel[order][1:] != voxel[order][:-1]]]
    normals = np.asarray(patch.face_normals, dtype=np.float64)[face[first]]
    return np.ascontiguousarray(points[first]), np.ascontiguousarray(normals)


def _flip_faces(faces: NDArray[np.int64], flip: NDArray[np.bool_]) -> None:
    faces[flip] = faces[flip][:, ::-1]


def _orient_patch(patch: trimesh.Trimesh, link_parts: list[trimesh.Trimesh], *,
                  where: str, per_component: int = 64) -> trimesh.Trimesh:
    """The patch re-wound so face normals point out of the link (module docstring)."""
    n = len(patch.faces)
    faces = np.array(patch.faces, dtype=np.int64)
    area = np.asarray(patch.area_faces)
    labels = trimesh.graph.connected_component_labels(patch.face_adjacency, node_count=n)
    n_comp = int(labels.max()) + 1
    if not patch.is_winding_consistent:
        flip = _urdf.consistent_flips(patch, labels)
        keep_file = np.bincount(labels, np.where(flip, -area, area), minlength=n_comp) >= 0
        flip ^= ~keep_file[labels]
        _flip_faces(faces, flip)
        logger.info("%s: patch winding made consistent (%d faces flipped)", where, flip.sum())
    solids = [m for m in link_parts if m.is_watertight]
    score: Array = np.zeros(n_comp)
    if solids:
        rng = np.random.default_rng(0)
        order = np.lexsort((rng.random(n) + (area <= 0), labels))
        rank = np.arange(n) - np.searchsorted(labels[order], labels[order])
        test = order[rank < per_component]
        if len(test) > 16 * per_component:  # many small components: vote on a subset
            test = np.sort(rng.choice(test, 16 * per_component, replace=False))
        oriented = trimesh.Trimesh(patch.vertices, faces, process=False)
        c, nrm = oriented.triangles_center[test], oriented.face_normals[test]
        tris = np.ascontiguousarray(np.concatenate([m.triangles for m in solids]))
        votes = np.zeros(len(test))
        for eps in (1e-3, 1e-4):  # a thin finger may only decide at the smaller offset
            w = _urdf.winding_numbers(tris, np.concatenate([c + eps * nrm, c - eps * nrm]))
            d = w[len(test):] - w[:len(test)]  # inside behind minus inside in front
            votes = np.where(votes == 0, np.where(d > 0.5, 1.0, np.where(d < -0.5, -1.0, 0.0)),
                             votes)
        score = np.bincount(labels[test], votes * area[test], minlength=n_comp).astype(float)
        _flip_faces(faces, (score < 0)[labels])
    if not np.all(score != 0):
        logger.warning("%s: could not tell inside from outside of the link for %d of %d "
                       "patch components; kept the file's winding (counter-clockwise seen "
                       "from outside)", where, int(np.sum(score == 0)), n_comp)
    return trimesh.Trimesh(patch.vertices, faces, process=False)
