"""Built-in grippers, generated from parameters as ordinary gripper packages.

Each built-in is a frozen parameter dataclass. :func:`write_gripper_package` turns one
into a folder with a URDF, STL meshes and a ``*.gripper.toml`` annotation (see
``spec/gripper-format.md``), which :func:`isfgrasp.gripper.load_gripper` reads like any
user's gripper; :func:`builtin_gripper_path` does so once per parameter set into a cache.

Conventions shared by every built-in (SI units, link frames as in the URDF):

- The palm is a box below the fingers (``z <= 0``); fingers extend along ``+z``, the
  approach direction ``[0, 0, 1]``.
- In its link frame a finger's pad faces ``-x`` (towards the workpiece) and the finger
  body lies on the ``+x`` side; the contact patch is a separate open mesh in that frame
  lying on the finger's collision mesh, its normals pointing out of the finger.
- The patch's area-weighted centroid has link ``x = 0``.
- Increasing the actuated joint opens the gripper. Parallel jaws: ``finger_joint = q``
  moves the left finger to ``x = +q`` and, through a mimic with axis ``-x``, the right
  finger to ``x = -q``, so the jaw width is ``2 q``.
- Pivoting jaws (:class:`PivotJawParams`) hinge each finger about ``y`` at its base;
  positive ``finger_joint`` tilts the tips outward (opens), the right finger a mirror
  image with axis ``-y`` and mimic multiplier 1.
- Three-finger hands have one revolute hinge per finger at the palm, or (``distal_length``
  set) a second hinge part way up each finger, driven by its own coupled joint.
- Finger masses use the solid's volume and ``density`` (aluminium by default).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from isfgrasp import _meshgen as mg
from isfgrasp.errors import InputError

__all__ = [
    "GroovePad",
    "FlatPad",
    "VGroovePad",
    "ParallelJawParams",
    "PivotJawParams",
    "ThreeFingerParams",
    "GripperParams",
    "BUILTIN_GRIPPERS",
    "builtin_names",
    "builtin_gripper_path",
    "gripper_package_path",
    "write_gripper_package",
    "params_digest",
    "default_cache_dir",
]

logger = logging.getLogger(__name__)

#: Bump when the generated files change for the same parameters (invalidates caches).
GENERATOR_VERSION = 2
ALUMINIUM = 2700.0  # kg / m^3


def _check_name(name: object) -> None:
    if not (isinstance(name, str) and re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", name)):
        raise InputError(f"gripper name must be a plain file stem, got {name!r}.",
                         fix="use letters, digits, '.', '_' and '-' only.")


def _check_positive(owner: object, *names: str) -> None:
    for name in names:
        value = getattr(owner, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise InputError(f"{type(owner).__name__}.{name} must be a positive finite number "
                             f"(metres / radians), got {value!r}.")


@dataclass(frozen=True)
class GroovePad:
    """Concave cylindrical groove, axis along the finger's width (link ``y``).

    Attributes
    ----------
    radius : float, metres
    depth : float, metres
        Sagitta of the groove below the finger's flat face; the groove's height along
        ``z`` (the chord) is ``2 sqrt(radius**2 - (radius - depth)**2)``.
    """

    radius: float = 0.010
    depth: float = 0.004

    def __post_init__(self) -> None:
        _check_positive(self, "radius", "depth")
        if self.depth > self.radius:
            raise InputError(f"GroovePad.depth {self.depth!r} exceeds the radius "
                             f"{self.radius!r}.", fix="use depth <= radius (a half cylinder).")

    def profile(self, max_segment: float) -> tuple[np.ndarray, np.ndarray]:
        half = math.sqrt(self.radius**2 - (self.radius - self.depth) ** 2)
        return mg.groove_profile(self.radius, half, max_segment)


@dataclass(frozen=True)
class FlatPad:
    """Flat rectangular pad on the finger's inner face; ``height`` along ``z`` (metres)."""

    height: float = 0.016

    def __post_init__(self) -> None:
        _check_positive(self, "height")

    def profile(self, max_segment: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([-0.5 * self.height, 0.5 * self.height]), np.zeros(2)


@dataclass(frozen=True)
class VGroovePad:
    """V groove along the finger's width; the patch is the two flanks only.

    Attributes
    ----------
    included_angle : float, radians
        Angle between the flanks (``pi / 2``: a 90 degree V-block).
    depth : float, metres
        Depth of the apex below the flat face; the V is ``2 depth tan(angle / 2)`` tall.
    """

    included_angle: float = math.pi / 2
    depth: float = 0.004

    def __post_init__(self) -> None:
        _check_positive(self, "included_angle", "depth")
        if self.included_angle >= math.pi:
            raise InputError(f"VGroovePad.included_angle must be below pi, got "
                             f"{self.included_angle!r}.", fix="give the angle in radians.")

    def profile(self, max_segment: float) -> tuple[np.ndarray, np.ndarray]:
        return mg.vgroove_profile(self.included_angle, self.depth)


Pad = GroovePad | FlatPad | VGroovePad


@dataclass(frozen=True)
class ParallelJawParams:
    """A two-finger parallel jaw in the style of the SMC LEHF20 of the paper.

    Attributes
    ----------
    name : str
        Gripper name, also the stem of the generated file names.
    pad : GroovePad | FlatPad | VGroovePad
        Profile cut into each finger's inner face.
    width_range : (float, float), metres
        Jaw width limits; ``finger_joint`` spans half of them.
    pad_center_z : float, metres
        Height of the pad centre above the palm.
    finger_height, finger_width, finger_thickness : float, metres
        Finger extent along ``z``, along ``y`` (also the pad's width) and along ``x``
        (from the flat inner face to the outer face).
    palm_size : (float, float, float), metres
        Palm box extents; its top face is ``z = 0``.
    density : float, kg / m^3
    resolution : float, metres
        Longest edge of the contact patch grid and of the groove arc.
    """

    name: str
    pad: Pad = field(default_factory=GroovePad)
    width_range: tuple[float, float] = (0.010, 0.030)
    pad_center_z: float = 0.030
    finger_height: float = 0.040
    finger_width: float = 0.016
    finger_thickness: float = 0.010
    palm_size: tuple[float, float, float] = (0.060, 0.030, 0.020)
    density: float = ALUMINIUM
    resolution: float = 0.0008

    def __post_init__(self) -> None:
        _check_name(self.name)
        _check_positive(self, "pad_center_z", "finger_height", "finger_width",
                        "finger_thickness", "density", "resolution")
        lo, hi = self.width_range
        if not 0 < lo < hi:
            raise InputError(f"width_range must satisfy 0 < min < max, got {self.width_range!r}.")


@dataclass(frozen=True)
class PivotJawParams:
    """A two-finger jaw whose fingers pivot on revolute hinges at their base.

    Each finger is the finger of :class:`ParallelJawParams` (same pad, link frame and
    patch centroid at link ``(0, 0, pad_center_z)``), hinged about its link ``y`` axis at
    the link origin. The hinges sit at ``x = +-hinge_x``, ``hinge_x`` half the mid-range
    width, so at ``finger_joint = 0`` the pads are parallel; the width between the patch
    centroids is ``2 (hinge_x + pad_center_z sin(finger_joint))``.

    Attributes
    ----------
    name, pad, pad_center_z, finger_height, finger_width, finger_thickness, palm_size,
    density, resolution : see :class:`ParallelJawParams`.
    width_range : (float, float), metres
        Centroid distance at the joint limits.
    """

    name: str
    pad: Pad = field(default_factory=GroovePad)
    width_range: tuple[float, float] = (0.010, 0.030)
    pad_center_z: float = 0.030
    finger_height: float = 0.040
    finger_width: float = 0.016
    finger_thickness: float = 0.010
    palm_size: tuple[float, float, float] = (0.060, 0.030, 0.020)
    density: float = ALUMINIUM
    resolution: float = 0.0008

    def __post_init__(self) -> None:
        _check_name(self.name)
        _check_positive(self, "pad_center_z", "finger_height", "finger_width",
                        "finger_thickness", "density", "resolution")
        lo, hi = self.width_range
        if not 0 < lo < hi or 0.5 * (hi - lo) >= 2 * self.pad_center_z:
            raise InputError(f"width_range must satisfy 0 < min < max with max - min below "
                             f"4 pad_center_z, got {self.width_range!r}.")


@dataclass(frozen=True)
class ThreeFingerParams:
    """Three fingers at 120 degrees on revolute hinges, concave pads facing the centre.

    Each finger's groove has its axis along the finger (link ``z``) and its arc across
    the finger's width. The hinges sit on the palm top at the radius that puts every
    groove axis on the centre line at ``q = 0`` (mid-range): there the three pads lie on
    one cylinder of radius ``groove_radius`` around the approach axis.

    Attributes
    ----------
    name : str
    groove_radius : float, metres
    finger_width : float, metres
        Tangential width of the finger, also the chord of its groove.
    finger_thickness : float, metres
        Radial thickness from the groove's rims to the outer face.
    finger_base, finger_length : float, metres
        The finger body spans link ``z`` in ``[finger_base, finger_base + finger_length]``
        above its hinge axis.
    pad_center_z, pad_length : float, metres
        Centre height above the hinge and length along the finger of the contact patch.
    pad_travel : float, metres
        Radial travel of the patch centroid each way from mid-range; sets the joint limits
        ``+-asin(pad_travel / pad_center_z)``.
    first_finger_angle : float, radians
        Azimuth of finger 0 about the approach axis; the others follow at +-120 degrees.
    distal_z : float or None, metres
        With a value, each finger has a second hinge (parallel to the first) at this
        height above the first: the part below is the proximal link ``finger_i_proximal``,
        the part above (with the pad) is ``finger_i``, driven by a second actuated joint
        ``distal_joint`` (positive tilts the tip outward) within ``+-distal_range``. The
        pad is unchanged at ``distal_joint = finger_joint = 0``.
    distal_range : float, radians
    palm_size : (float, float, float), metres
    density, resolution : see :class:`ParallelJawParams`.
    """

    name: str
    groove_radius: float = 0.010
    finger_width: float = 0.008
    finger_thickness: float = 0.008
    finger_base: float = 0.002
    finger_length: float = 0.041
    pad_center_z: float = 0.035
    pad_length: float = 0.012
    pad_travel: float = 0.005
    first_finger_angle: float = math.pi / 2
    distal_z: float | None = None
    distal_range: float = 0.12
    palm_size: tuple[float, float, float] = (0.040, 0.040, 0.020)
    density: float = ALUMINIUM
    resolution: float = 0.0008

    def __post_init__(self) -> None:
        _check_name(self.name)
        _check_positive(self, "groove_radius", "finger_width", "finger_thickness",
                        "finger_base", "finger_length", "pad_center_z", "pad_length",
                        "pad_travel", "density", "resolution")
        if self.finger_width > 2 * self.groove_radius or self.pad_travel >= self.pad_center_z:
            raise InputError("ThreeFingerParams needs finger_width <= 2 * groove_radius and "
                             f"pad_travel < pad_center_z, got {self!r}.")
        if self.distal_z is not None and not (
                self.finger_base < self.distal_z < self.pad_center_z - 0.5 * self.pad_length
                and 0 < self.distal_range < 0.5 * math.pi):
            raise InputError(f"ThreeFingerParams.distal_z {self.distal_z!r} must lie between "
                             "finger_base and the pad's lower end, distal_range in (0, pi/2).")


GripperParams = ParallelJawParams | PivotJawParams | ThreeFingerParams

BUILTIN_GRIPPERS: dict[str, GripperParams] = {
    "groove-r10": ParallelJawParams("groove-r10", GroovePad(radius=0.010, depth=0.004)),
    "flat": ParallelJawParams("flat", FlatPad(height=0.016)),
    "vblock": ParallelJawParams("vblock", VGroovePad(included_angle=math.pi / 2, depth=0.004)),
    "three-finger": ThreeFingerParams("three-finger"),
    "pivot-jaw": PivotJawParams("pivot-jaw", GroovePad(radius=0.010, depth=0.004)),
    "three-finger-2j": ThreeFingerParams("three-finger-2j", distal_z=0.020),
}


def builtin_names() -> list[str]:
    """Names of the built-in grippers, sorted."""
    return sorted(BUILTIN_GRIPPERS)


def builtin_gripper_path(name: str, *, cache_dir: Path | None = None) -> Path:
    """Path of a built-in gripper's ``*.gripper.toml``, generating the package once.

    Parameters
    ----------
    name : str
        One of :func:`builtin_names`.
    cache_dir : Path, optional
        See :func:`gripper_package_path`.

    Raises
    ------
    InputError
        If ``name`` is not a built-in; the message lists the known names.
    """
    params = BUILTIN_GRIPPERS.get(name)
    if params is None:
        raise InputError(f"unknown built-in gripper {name!r}; known: "
                         f"{', '.join(builtin_names())}.",
                         fix="use one of those names or pass the path of a *.gripper.toml.")
    return gripper_package_path(params, cache_dir=cache_dir)


def params_digest(params: GripperParams) -> str:
    """Short hash of the parameters (and of :data:`GENERATOR_VERSION`)."""
    def describe(obj: object) -> object:
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            return {"type": type(obj).__name__,
                    **{f.name: describe(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
        return list(obj) if isinstance(obj, tuple) else obj

    text = json.dumps({"generator": GENERATOR_VERSION, "params": describe(params)},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def default_cache_dir() -> Path:
    """``$ISFGRASP_CACHE/grippers`` if that variable is set, else ``~/.cache/isfgrasp/grippers``."""
    root = os.environ.get("ISFGRASP_CACHE")
    base = Path(root).expanduser() if root else Path.home() / ".cache" / "isfgrasp"
    return base / "grippers"


def gripper_package_path(params: GripperParams, *, cache_dir: Path | None = None) -> Path:
    """Generate the package for ``params`` into the cache once; return its toml path.

    The package goes to ``cache_dir / f"{params.name}-{params_digest(params)}"``
    (``cache_dir`` defaults to :func:`default_cache_dir`). It is written to a temporary
    folder next to it and renamed into place, so a package that exists is complete and
    is reused as is; concurrent writers are safe.

    Raises
    ------
    InputError
        If the parameters describe a gripper that cannot be built (see
        :func:`write_gripper_package`).
    OSError
        If the cache folder cannot be written.
    """
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    final = root / f"{params.name}-{params_digest(params)}"
    toml_path = final / f"{params.name}.gripper.toml"
    if toml_path.is_file():
        return toml_path
    root.mkdir(parents=True, exist_ok=True)
    if final.exists() and not toml_path.is_file():  # damaged: we only rename complete ones
        logger.warning("replacing incomplete gripper cache %s", final)
        shutil.rmtree(final, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=root))
    try:
        write_gripper_package(params, tmp)
        try:
            tmp.rename(final)
        except OSError:
            if not toml_path.is_file():  # a concurrent writer did not win either
                raise
        logger.info("wrote gripper package %s", final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return toml_path


def write_gripper_package(params: GripperParams, directory: Path) -> Path:
    """Write URDF, meshes and ``*.gripper.toml`` for ``params`` into ``directory``.

    Parameters
    ----------
    params : ParallelJawParams | ThreeFingerParams
    directory : Path
        Created if missing; existing files of the same names are overwritten.

    Returns
    -------
    Path
        The ``<name>.gripper.toml`` written.

    Raises
    ------
    InputError
        If the pad does not fit on the finger or the fingers would overlap at the
        smallest opening.
    """
    directory = Path(directory)
    build = _build_for(params)
    (directory / "meshes").mkdir(parents=True, exist_ok=True)
    for filename, mesh in build.meshes.items():
        mesh.export(directory / "meshes" / filename)
    name = params.name
    (directory / f"{name}.urdf").write_text(_urdf(name, build, params.density), "utf-8")
    toml_path = directory / f"{name}.gripper.toml"
    toml_path.write_text(_toml(name, build), "utf-8")
    return toml_path


# ------------------------------------------------------------------------- generators


def _build_for(params: GripperParams) -> _Build:
    """Meshes, links and joints of a built-in (also used by :mod:`isfgrasp.genset`)."""
    if isinstance(params, ParallelJawParams):
        return _parallel_jaw(params)
    if isinstance(params, PivotJawParams):
        return _pivot_jaw(params)
    if isinstance(params, ThreeFingerParams):
        return _three_finger(params)
    raise InputError("expected ParallelJawParams, PivotJawParams or ThreeFingerParams, "
                     f"got {params!r}.")


@dataclass
class _Joint:
    name: str
    child: str
    type: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    limit: tuple[float, float]
    mimic: float | None = None  # multiplier of the actuated joint ``mimic_of``
    mimic_of: str | None = None  # None: the first joint
    parent: str | None = None  # None: the palm


@dataclass
class _Build:
    meshes: dict[str, trimesh.Trimesh]  # file name (under meshes/) -> mesh
    links: list[str]  # palm first; link i uses meshes[f"{link}.stl"]
    joints: list[_Joint]
    fingers: list[tuple[str, str]]  # (link, contact mesh file)
    initial: dict[str, float]  # actuated joint -> start value
    header: list[str]


def _jaw_finger(p: ParallelJawParams | PivotJawParams
                ) -> tuple[trimesh.Trimesh, trimesh.Trimesh, float, float]:
    """Left finger solid and patch of a two-finger jaw, patch centroid at link ``x = 0``;
    also the finger's least link ``x`` and the shift applied to centre the patch."""
    s_pad, depth = p.pad.profile(p.resolution)
    s_pad = s_pad + p.pad_center_z
    if s_pad[0] < 0 or s_pad[-1] > p.finger_height or depth.max() >= p.finger_thickness:
        raise InputError(f"the pad of {p.name!r} does not fit on its finger "
                         f"(pad spans z {s_pad[0]:.4g}..{s_pad[-1]:.4g} m, finger 0.."
                         f"{p.finger_height:.4g} m, pad depth {depth.max():.4g} m).")
    s = np.concatenate([[0.0] if s_pad[0] > 0 else [], s_pad,
                        [p.finger_height] if s_pad[-1] < p.finger_height else []])
    x = np.interp(s, s_pad, depth, left=0.0, right=0.0)
    half_w = 0.5 * p.finger_width
    contact = mg.patch(*mg.subdivide(s_pad, depth, p.resolution), -half_w, half_w,
                       p.resolution, "z")
    shift = mg.area_centroid(contact)[0]  # put the patch centroid at link x = 0
    contact.vertices -= [shift, 0.0, 0.0]
    finger = mg.slab(s, x - shift, p.finger_thickness - shift, -half_w, half_w, "z")
    return finger, contact, float((x - shift).min()), float(shift)


def _parallel_jaw(p: ParallelJawParams) -> _Build:
    finger, contact, x_min, shift = _jaw_finger(p)
    half_w = 0.5 * p.finger_width
    q_lo, q_hi = 0.5 * p.width_range[0], 0.5 * p.width_range[1]
    if q_lo + x_min <= 0:
        raise InputError(f"the fingers of {p.name!r} overlap at the smallest width "
                         f"{p.width_range[0]!r} m.", fix="raise width_range[0].")
    lx, ly, lz = p.palm_size
    palm = mg.box(np.array([-lx / 2, -ly / 2, -lz]), np.array([lx / 2, ly / 2, 0.0]))
    header = [
        f"{p.name}: parallel jaw after the SMC LEHF20; {_describe_pad(p.pad)} on each inner "
        "face, generated by isfgrasp.builtin; metres, radians.",
        f"Jaw width (patch centroid distance along x) = 2 * finger_joint, range "
        f"{p.width_range[0]:g} .. {p.width_range[1]:g} m; finger_joint opens the jaw.",
        "Left finger at x = +finger_joint (axis +x); right finger = its mirror image, mimic "
        "multiplier 1 on axis -x.",
        f"Patch centroid in the left finger's link frame: (0, 0, {p.pad_center_z:g}) m; "
        "normals point to -x (right finger: +x), towards the centre plane x = 0.",
        f"Finger: x {x_min:.6f} .. {p.finger_thickness - shift:.6f} m "
        f"(left), y +-{half_w:g} m, z 0 .. {p.finger_height:g} m; palm box "
        f"{lx:g} x {ly:g} x {lz:g} m below z = 0.",
    ]
    if isinstance(p.pad, GroovePad):
        header.append(f"Groove axis // y at x = {p.pad.depth - p.pad.radius - shift:.6f} m, "
                      f"z = {p.pad_center_z:g} m in the left finger's frame (workpiece side).")
    zero = (0.0, 0.0, 0.0)
    return _Build(
        meshes={"palm.stl": palm, "finger_left.stl": finger,
                "finger_right.stl": mg.mirror_x(finger), "left_contact.stl": contact,
                "right_contact.stl": mg.mirror_x(contact)},
        links=["palm", "finger_left", "finger_right"],
        joints=[_Joint("finger_joint", "finger_left", "prismatic", zero, zero, (1.0, 0.0, 0.0),
                       (q_lo, q_hi)),
                _Joint("right_finger_joint", "finger_right", "prismatic", zero, zero,
                       (-1.0, 0.0, 0.0), (q_lo, q_hi), mimic=1.0)],
        fingers=[("finger_left", "left_contact.stl"), ("finger_right", "right_contact.stl")],
        initial={"finger_joint": 0.5 * (q_lo + q_hi)}, header=header)


def _pivot_jaw(p: PivotJawParams) -> _Build:
    finger, contact, x_min, shift = _jaw_finger(p)
    w_lo, w_hi = p.width_range
    hinge_x = 0.25 * (w_lo + w_hi)
    q_lo = math.asin((0.5 * w_lo - hinge_x) / p.pad_center_z)
    q_hi = math.asin((0.5 * w_hi - hinge_x) / p.pad_center_z)
    c, s_ = math.cos(q_lo), math.sin(q_lo)  # left finger closed: rotation q_lo about +y
    closed_x = hinge_x + finger.vertices[:, 0] * c + finger.vertices[:, 2] * s_
    if float(closed_x.min()) <= 0:
        raise InputError(f"the fingers of {p.name!r} overlap at the smallest width "
                         f"{w_lo!r} m.", fix="raise width_range[0].")
    lx, ly, lz = p.palm_size
    palm = mg.box(np.array([-lx / 2, -ly / 2, -lz]), np.array([lx / 2, ly / 2, 0.0]))
    header = [
        f"{p.name}: pivoting two-finger jaw; {_describe_pad(p.pad)} on each inner face, "
        "generated by isfgrasp.builtin; metres, radians.",
        f"Left finger hinged about +y at (+{hinge_x:.6f}, 0, 0), right finger its mirror "
        "image at x = -hinge, axis -y, mimic multiplier 1; finger_joint > 0 tilts the tips "
        "outward (opens).",
        f"Patch centroid in the left finger's link frame: (0, 0, {p.pad_center_z:g}) m; "
        f"centroid distance = 2 * ({hinge_x:.6f} + {p.pad_center_z:g} * sin(finger_joint)), "
        f"{w_lo:g} .. {w_hi:g} m for finger_joint {q_lo:.6f} .. {q_hi:.6f} rad.",
        f"Finger (link frame): x {x_min:.6f} .. {p.finger_thickness - shift:.6f} m, y "
        f"+-{0.5 * p.finger_width:g} m, z 0 .. {p.finger_height:g} m; palm box "
        f"{lx:g} x {ly:g} x {lz:g} m below z = 0.",
    ]
    zero = (0.0, 0.0, 0.0)
    return _Build(
        meshes={"palm.stl": palm, "finger_left.stl": finger,
                "finger_right.stl": mg.mirror_x(finger), "left_contact.stl": contact,
                "right_contact.stl": mg.mirror_x(contact)},
        links=["palm", "finger_left", "finger_right"],
        joints=[_Joint("finger_joint", "finger_left", "revolute", (hinge_x, 0.0, 0.0), zero,
                       (0.0, 1.0, 0.0), (q_lo, q_hi)),
                _Joint("right_finger_joint", "finger_right", "revolute", (-hinge_x, 0.0, 0.0),
                       zero, (0.0, -1.0, 0.0), (q_lo, q_hi), mimic=1.0)],
        fingers=[("finger_left", "left_contact.stl"), ("finger_right", "right_contact.stl")],
        initial={"finger_joint": 0.0}, header=header)


def _describe_pad(pad: Pad) -> str:
    if isinstance(pad, GroovePad):
        return (f"concave cylindrical groove R = {pad.radius:g} m, depth {pad.depth:g} m, "
                "axis // y")
    if isinstance(pad, VGroovePad):
        return (f"V groove, {math.degrees(pad.included_angle):g} deg included, depth "
                f"{pad.depth:g} m, apex line // y (patch: the two flanks)")
    return f"flat pad {pad.height:g} m tall (z)"


def _three_finger(p: ThreeFingerParams) -> _Build:
    half = 0.5 * p.finger_width
    s, depth = mg.groove_profile(p.groove_radius, half, p.resolution)
    z_lo, z_hi = p.finger_base, p.finger_base + p.finger_length
    pad_lo, pad_hi = p.pad_center_z - 0.5 * p.pad_length, p.pad_center_z + 0.5 * p.pad_length
    if pad_lo < z_lo or pad_hi > z_hi or depth.max() >= p.finger_thickness:
        raise InputError(f"the pad of {p.name!r} does not fit on its finger.",
                         fix="keep the pad inside finger_base .. finger_base + finger_length.")
    dz = 0.0 if p.distal_z is None else p.distal_z  # the pad link's frame is this high
    contact = mg.patch(s, depth, pad_lo - dz, pad_hi - dz, p.resolution, "y")
    shift = mg.area_centroid(contact)[0]
    contact.vertices -= [shift, 0.0, 0.0]
    if p.distal_z is None:
        finger = mg.slab(s, depth - shift, p.finger_thickness - shift, z_lo, z_hi, "y")
        proximal = None
    else:
        finger = mg.slab(s, depth - shift, p.finger_thickness - shift, 0.0, z_hi - dz, "y")
        proximal = mg.slab(s, depth - shift, p.finger_thickness - shift, z_lo, dz - 2e-4, "y")
    sagitta = p.groove_radius - math.sqrt(p.groove_radius**2 - half**2)
    hinge_radius = p.groove_radius - sagitta + shift  # groove axis on the centre line at q=0
    q_max = math.asin(p.pad_travel / p.pad_center_z)
    lx, ly, lz = p.palm_size
    palm = mg.box(np.array([-lx / 2, -ly / 2, -lz]), np.array([lx / 2, ly / 2, 0.0]))
    meshes: dict[str, trimesh.Trimesh] = {"palm.stl": palm}
    joints, fingers, angles, links = [], [], [], ["palm"]
    for i in range(3):
        theta = math.remainder(p.first_finger_angle + 2 * math.pi * i / 3, 2 * math.pi)
        angles.append(math.degrees(theta))
        link = f"finger_{i}"
        meshes[f"{link}.stl"], meshes[f"{link}_contact.stl"] = finger, contact
        sign = -1.0 if i == 2 else 1.0  # finger 2: flipped axes and multipliers -1
        hinge = (hinge_radius * math.cos(theta), hinge_radius * math.sin(theta), 0.0)
        if proximal is None:
            joints.append(_Joint(
                "finger_joint" if i == 0 else f"{link}_joint", link, "revolute", hinge,
                (0.0, 0.0, theta), (0.0, sign, 0.0), (-q_max, q_max),
                None if i == 0 else sign))
        else:
            base = f"{link}_proximal"
            meshes[f"{base}.stl"] = proximal
            links.append(base)
            joints.append(_Joint(
                "finger_joint" if i == 0 else f"{link}_joint", base, "revolute", hinge,
                (0.0, 0.0, theta), (0.0, sign, 0.0), (-q_max, q_max),
                None if i == 0 else sign))
            joints.append(_Joint(
                "distal_joint" if i == 0 else f"{link}_distal_joint", link, "revolute",
                (0.0, 0.0, dz), (0.0, 0.0, 0.0), (0.0, sign, 0.0),
                (-p.distal_range, p.distal_range), None if i == 0 else sign,
                mimic_of="distal_joint", parent=base))
        links.append(link)
        fingers.append((link, f"{link}_contact.stl"))
    r_lo, r_hi = hinge_radius - p.pad_travel, hinge_radius + p.pad_travel
    kind = ("one revolute hinge per finger" if proximal is None else
            "two revolute hinges per finger (proximal, distal)")
    header = [
        f"{p.name}: three fingers at 120 deg, {kind}, concave cylindrical pads "
        "facing the centre; generated by isfgrasp.builtin; metres, radians.",
        f"Finger i: hinge on the palm top (z = 0) at radius {hinge_radius:.6f} m, azimuth "
        f"{', '.join(f'{a:g}' for a in angles)} deg; joint origin rpy = (0, 0, azimuth), so "
        "the link x axis points radially outward, y along the hinge (tangent), z up.",
        "finger_joint (finger 0, axis +y) is actuated; finger_1_joint mimics it (multiplier "
        "1, axis +y); finger_2_joint has axis -y and multiplier -1: the same motion.",
        f"Positive finger_joint tilts the tips outward (opens); range +-{q_max:.6f} rad.",
    ]
    if proximal is None:
        header.append(
            f"Patch centroid in each finger's link frame: (0, 0, {p.pad_center_z:g}) m; its "
            f"distance to the centre line is {hinge_radius:.6f} + {p.pad_center_z:g} "
            f"* sin(finger_joint), {r_lo:.6f} .. {r_hi:.6f} m.")
    else:
        header += [
            f"Distal hinge of finger i at z = {dz:g} m in finger_i_proximal, same axis "
            "convention; distal_joint (finger 0) is actuated, the others mimic it (finger 2: "
            f"axis -y, multiplier -1); positive tilts the tip outward; range "
            f"+-{p.distal_range:g} rad.",
            f"Patch centroid in each finger_i frame: (0, 0, {p.pad_center_z - dz:g}) m; its "
            f"distance to the centre line is {hinge_radius:.6f} + {dz:g} sin(finger_joint) + "
            f"{p.pad_center_z - dz:g} sin(finger_joint + distal_joint).",
        ]
    header += [
        f"Groove R = {p.groove_radius:g} m, chord {p.finger_width:g} m (the finger width), "
        f"depth {sagitta:.6f} m, axis // link z at x = {-hinge_radius:.6f} m: at "
        "zero joints all three groove axes lie on the centre line.",
        f"Pad: z {pad_lo:g} .. {pad_hi:g} m above the palm; finger body: z {z_lo:g} .. "
        f"{z_hi:g} m, radial thickness {p.finger_thickness:g} m; palm box "
        f"{lx:g} x {ly:g} x {lz:g} m.",
    ]
    initial = {"finger_joint": 0.0} | ({} if proximal is None else {"distal_joint": 0.0})
    return _Build(meshes=meshes, links=links, joints=joints, fingers=fingers, initial=initial,
                  header=header)


# ------------------------------------------------------------------------------ files


def _f(v: float) -> str:
    v = float(v)
    return repr(0.0 if abs(v) < 1e-15 else v)  # no -0.0 or 1e-19 round-off in the files


def _vec(values: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_f(v) for v in values)


def _urdf(name: str, build: _Build, density: float) -> str:
    lines = ['<?xml version="1.0"?>',
             f"<!-- {' '.join(build.header[:1])} -->",
             f'<robot name="{name}">',
             '  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>',
             '  <material name="alu"><color rgba="0.8 0.8 0.85 1"/></material>']
    for link in build.links:
        mesh_file = f"meshes/{link}.stl"
        mass, com, inertia = mg.mass_properties(build.meshes[f"{link}.stl"], density)
        inertia = np.where(np.abs(inertia) < 1e-9 * np.trace(inertia), 0.0, inertia)
        ixx, ixy, ixz, iyy, iyz, izz = (inertia[0, 0], inertia[0, 1], inertia[0, 2],
                                        inertia[1, 1], inertia[1, 2], inertia[2, 2])
        geometry = f'<geometry><mesh filename="{mesh_file}"/></geometry>'
        lines += [
            f'  <link name="{link}">',
            "    <inertial>",
            f'      <origin xyz="{_vec(com)}" rpy="0 0 0"/>',
            f'      <mass value="{_f(mass)}"/>',
            f'      <inertia ixx="{_f(ixx)}" ixy="{_f(ixy)}" ixz="{_f(ixz)}" iyy="{_f(iyy)}" '
            f'iyz="{_f(iyz)}" izz="{_f(izz)}"/>',
            "    </inertial>",
            f'    <visual>{geometry}<material name="{"grey" if link == "palm" else "alu"}"/>'
            "</visual>",
            f"    <collision>{geometry}</collision>",
            "  </link>",
        ]
    effort, velocity = ("40.0", "0.05") if build.joints[0].type == "prismatic" else ("1.0", "1.0")
    for j in build.joints:
        lines += [
            f'  <joint name="{j.name}" type="{j.type}">',
            f'    <parent link="{j.parent or build.links[0]}"/>',
            f'    <child link="{j.child}"/>',
            f'    <origin xyz="{_vec(j.xyz)}" rpy="{_vec(j.rpy)}"/>',
            f'    <axis xyz="{_vec(j.axis)}"/>',
        ]
        lo, hi = j.limit
        if j.mimic is not None and j.mimic < 0:
            lo, hi = j.mimic * hi, j.mimic * lo
        lines.append(f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{effort}" '
                     f'velocity="{velocity}"/>')
        if j.mimic is not None:
            master = j.mimic_of or build.joints[0].name
            lines.append(f'    <mimic joint="{master}" multiplier="{_f(j.mimic)}" '
                         'offset="0.0"/>')
        lines.append("  </joint>")
    lines += ["  <!-- for MuJoCo: keep the meshes/ folder in mesh paths -->",
              '  <mujoco><compiler strippath="false" discardvisual="false"/></mujoco>',
              "</robot>", ""]
    return "\n".join(lines)


def _toml(name: str, build: _Build) -> str:
    lines = [f"# {line}" for line in build.header]
    lines += ["", f'name = "{name}"', f'urdf = "{name}.urdf"', f'base_link = "{build.links[0]}"',
              "approach = [0.0, 0.0, 1.0]", "", "[initial]"]
    lines += [f"{joint} = {_f(value)}" for joint, value in build.initial.items()]
    for link, contact in build.fingers:
        lines += ["", "[[fingers]]", f'link = "{link}"', f'contact_mesh = "meshes/{contact}"']
    return "\n".join(lines) + "\n"
