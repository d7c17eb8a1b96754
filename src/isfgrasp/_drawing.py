"""Drawing helpers of :mod:`isfgrasp.render`: mesh decimation, the camera, one panel's
triangles and the per-grasp geometry in the gripper frame.

matplotlib's 3-D axes sort whole polygons by the depth of their centres (painter's
algorithm), per collection. So each panel draws all its triangles as one collection;
long thin triangles (CAD slivers, patch strips) are split before decimation so their
centres say where they are; the opaque object's back faces are culled; and contact faces,
which lie a fraction of a millimetre off the surface, are moved towards the camera by
two object triangle sizes, which an orthographic picture does not show but which makes
them sort in front of the surface they touch.

Everything here works in millimetres (the pictures' unit); poses keep their translation
in metres, so :func:`apply_mm` scales it. matplotlib is imported inside the functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError

if TYPE_CHECKING:
    import trimesh

    from .gripper import Gripper
    from .planner import Grasp, Scene

Array = NDArray[np.float64]

OBJECT_RGB = (0.42, 0.58, 0.80)
CLOUD_RGB = (0.20, 0.36, 0.62)
COMPLETED_RGB = (0.66, 0.72, 0.80)  # a cloud's completed hidden side: not seen
GHOST_ALPHA = 0.22
PALM_RGBA = (0.35, 0.36, 0.38, 0.55)
FINGER_RGBA = (0.80, 0.84, 0.88, 0.45)
TOUCH_RGB = (0.78, 0.0, 0.0)
PATCH_RGBA = (1.0, 0.6, 0.6, 0.9)
CENTRE_RGB = (0.05, 0.05, 0.05)
COLLIDE_RGBA = (0.55, 0.1, 0.1, 0.35)


def decimate(mesh: trimesh.Trimesh, max_faces: int = 3000, *,
             split_long_edges: bool = True) -> tuple[Array, NDArray[np.int64]]:
    """Vertices ``(n, 3)`` and faces ``(m, 3)`` of ``mesh`` for drawing, ``m <= max_faces``.

    With ``split_long_edges``, if some edge is longer than three times the typical size
    ``h = sqrt(2 area / max_faces)`` (CAD slivers, box sides), triangles are first split
    until no edge exceeds ``2 h`` (at most 400 000 triangles), because matplotlib
    depth-sorts whole triangles by their centres and long ones end up in front of what
    hides them. Then, if there are too many faces: quadric decimation
    when trimesh's backend (``fast_simplification``) is installed, else vertex clustering
    on a cubic grid, its cell grown until few enough faces remain. Winding is kept, so
    face normals keep their side. Small meshes of even triangles come back unchanged.
    """
    import trimesh

    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not len(f):
        return v, f
    tri = v[f]
    area = float(np.sum(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                       axis=1))) / 2.0
    h = math.sqrt(2.0 * area / max_faces) if area > 0 else 0.0
    if split_long_edges and h > 0:
        longest = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
        edge = 2.0 * h  # split down to twice the typical size
        if longest.max() > 1.5 * edge:
            while True:  # each split quarters a triangle: bound the count first
                k = np.ceil(np.log2(np.maximum(longest / edge, 1.0)))
                if float(np.sum(4.0 ** k)) < 400_000:
                    break
                edge *= 1.5
            v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=edge, max_iter=12)
            v, f = np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
    if len(f) <= max_faces:
        return v, f
    try:
        s = trimesh.Trimesh(v, f, process=False).simplify_quadric_decimation(
            face_count=max_faces)
        if 0 < len(s.faces) <= max_faces:
            return np.asarray(s.vertices, dtype=np.float64), np.asarray(s.faces, dtype=np.int64)
    except Exception:  # noqa: BLE001 - optional backend missing or failing: fall back
        pass
    cell = h or float(np.max(np.ptp(v, axis=0))) / 50.0
    vv, ff = v, f
    for _ in range(16):
        vv, ff = cluster_vertices(v, f, cell)
        if len(ff) <= max_faces:
            break
        cell *= 1.02 * math.sqrt(len(ff) / max_faces)
    return vv, ff


def apply_mm(T: Array, p_mm: Array) -> Array:
    """Pose ``T`` (translation in metres) applied to points in millimetres."""
    return np.asarray(p_mm @ T[:3, :3].T + 1e3 * T[:3, 3])


@dataclass
class View:
    """Camera: ``eye`` unit vector from the scene towards the viewer and ``up`` the
    screen's up, in the frame drawn; matplotlib's (elev, azim, roll) degrees, roll
    ``None`` until :func:`set_box` works it out from ``up``."""

    eye: Array
    up: Array
    elev: float
    azim: float
    roll: float | None

    @classmethod
    def from_angles(cls, elev: float, azim: float, roll: float = 0.0) -> View:
        e, a = math.radians(elev), math.radians(azim)
        eye = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        up = np.array([0.0, 0.0, 1.0]) - eye[2] * eye
        return cls(eye, up / (np.linalg.norm(up) or 1.0), elev, azim, roll)

    @classmethod
    def looking(cls, eye: Array, up: Array) -> View:
        eye = eye / np.linalg.norm(eye)
        up = up - (up @ eye) * eye
        up = up / np.linalg.norm(up)
        elev = math.degrees(math.asin(float(np.clip(eye[2], -1.0, 1.0))))
        azim = math.degrees(math.atan2(eye[1], eye[0]))
        return cls(eye, up, elev, azim, None)

    @property
    def light(self) -> Array:
        """Headlight from above-left of the camera."""
        right = np.cross(self.up, self.eye)
        d = self.eye + 0.5 * self.up - 0.4 * right
        return np.asarray(d / np.linalg.norm(d))


@dataclass
class Drawable:
    """Triangles for one panel: vertices (mm), faces, colour (or one colour per face);
    ``cull`` drops back faces (only for closed, outward-wound meshes)."""

    vertices: Array
    faces: NDArray[np.int64]
    rgba: tuple[float, float, float, float]
    cull: bool
    face_rgba: Array | None = None


class ObjectCache:
    """The object's decimated mesh (or cloud) in mm, object frame, once per figure."""

    def __init__(self, scene: Scene, max_faces: int) -> None:
        self.scene = scene
        self.max_faces = max_faces
        mesh = scene.data.mesh
        self.mesh: Drawable | None = None
        if mesh is not None and len(mesh.faces):
            v, f = decimate(mesh, max_faces)
            closed = bool(mesh.is_watertight and mesh.is_winding_consistent)
            if closed and float(mesh.volume) < 0:
                f = f[:, ::-1]
            self.mesh = Drawable(v * 1e3, f, (*OBJECT_RGB, 1.0), cull=closed)
        # typical triangle (or sample) size drawn, mm
        self.face_size = (1e3 * math.sqrt(2.0 * float(mesh.area) / max(len(self.mesh.faces), 1))
                          if mesh is not None and self.mesh is not None else
                          1e3 * float(scene.prepared.spacing))
        self.points = np.asarray(scene.prepared.points) * 1e3  # surface samples, mm
        observed = getattr(scene.prepared, "observed", None)
        # which samples a camera saw (None: all); the others complete a hidden side
        self.observed: NDArray[np.bool_] | None = (None if observed is None
                                                   else np.asarray(observed, dtype=np.bool_))
        self._parts: dict[tuple[str, str], tuple[Array, NDArray[np.int64]]] = {}

    def part(self, key: tuple[str, str], mesh: trimesh.Trimesh) -> tuple[Array, NDArray[np.int64]]:
        """A gripper link or patch decimated in its own frame, once per figure. Only
        patches get their long edges split: links are translucent (a sorting slip hardly
        shows) and clustering would round their sharp edges."""
        if key not in self._parts:
            self._parts[key] = decimate(mesh, max(self.max_faces // 3, 100),
                                        split_long_edges=key[0] == "patch")
        return self._parts[key]

    def bounds(self) -> tuple[Array, Array]:
        p = self.mesh.vertices if self.mesh is not None else self.points
        return p.min(axis=0), p.max(axis=0)

    def drawable(self) -> Drawable:
        if self.mesh is None:
            return Drawable(np.zeros((0, 3)), np.zeros((0, 3), np.int64), (0, 0, 0, 0), False)
        return self.mesh

    def cloud(self) -> Array | None:
        return self.points if self.mesh is None else None


class GraspGeometry:
    """One grasp in the gripper (base) frame, mm: links, patches with their touching
    faces, the object, the camera, the section plane and the box to show."""

    def __init__(self, cache: ObjectCache, gripper: Gripper, grasp: Grasp,
                 coverage_distance: float) -> None:
        self.cache = cache
        self.coverage_distance = coverage_distance
        G = grasp.gripper2object
        self.gripper2object = G
        self.object2gripper: Array = np.asarray(np.linalg.inv(G), dtype=np.float64)
        q = grasp.joints
        poses = gripper.link_poses(q)
        mm = np.diag([1e3, 1e3, 1e3, 1.0])
        self.finger_links = {f.link for f in gripper.fingers}
        self.link_meshes_g: dict[str, trimesh.Trimesh] = {}
        self.links: list[Drawable] = []
        for name, mesh in gripper.link_meshes.items():
            m = mesh.copy()
            m.apply_transform(mm @ poses[name])
            self.link_meshes_g[name] = m
            v, f = cache.part(("link", name), mesh)
            v = apply_mm(poses[name], v * 1e3)
            rgba = FINGER_RGBA if name in self.finger_links else PALM_RGBA
            self.links.append(Drawable(v, f, rgba, cull=False))
        self.patch_meshes_g: list[trimesh.Trimesh] = []
        self.patches: list[Drawable] = []
        self.touch: list[NDArray[np.bool_]] = []  # per patch face: touching the object
        for finger in gripper.fingers:
            m = finger.patch.copy()
            m.apply_transform(mm @ poses[finger.link])
            self.patch_meshes_g.append(m)
            v, f = cache.part(("patch", finger.link), finger.patch)
            v = apply_mm(poses[finger.link], v * 1e3)
            touch = self.touching(v[f].mean(axis=1))
            self.touch.append(touch)
            face_rgba = np.where(touch[:, None], (*TOUCH_RGB, 1.0), PATCH_RGBA)
            self.patches.append(Drawable(v, f, PATCH_RGBA, cull=False, face_rgba=face_rgba))
        self.object_g = apply_mm(self.object2gripper, cache.points)
        self.centre_g = gripper.contact_center(q) * 1e3
        side, self.view3d = gripper_view(gripper, q, self.object_g)
        up = -np.asarray(gripper.approach, dtype=np.float64)
        up = up / np.linalg.norm(up)
        # two fingers: the plane of the closing axis and the approach, seen from ``side``;
        # three or more: the plane across the approach, seen from the palm, where every
        # finger meets it
        self.across_approach = len(gripper.fingers) >= 3
        if self.across_approach:
            self.section_normal = up
            self.section_axes = (side, np.cross(up, side))
        else:
            self.section_normal = side
            self.section_axes = (np.cross(up, side), up)
        lo_g = np.min([m.bounds[0] for m in self.link_meshes_g.values()], axis=0)
        hi_g = np.max([m.bounds[1] for m in self.link_meshes_g.values()], axis=0)
        self.box = view_box(lo_g, hi_g, self.object_g)

    def touching(self, points_mm: Array) -> NDArray[np.bool_]:
        """Which gripper-frame points (mm) lie within the coverage distance of the
        object surface, by the distance the planner's coverage uses (the scene's
        ``surface`` distance where it has one, else the surface index)."""
        world = np.ascontiguousarray(apply_mm(self.gripper2object, points_mm) / 1e3)
        surface = getattr(self.cache.scene, "surface", None)
        if callable(surface):
            d = np.abs(np.asarray(surface(world), dtype=np.float64))
        else:
            from .collision import object_signed_distance

            d = np.abs(object_signed_distance(self.cache.scene.index, world))
        return np.asarray(d <= self.coverage_distance)

    def object_drawable(self, lo: Array, hi: Array, eye: Array | None = None) -> Drawable:
        """The object mesh in the gripper frame, faces with centres outside the box cut;
        with ``eye``, faces wholly in front of the gripper (nearer the camera than any of
        its parts) drawn faint, so they cannot pass for touching it."""
        m = self.cache.mesh
        if m is None:
            return self.cache.drawable()
        v = apply_mm(self.object2gripper, m.vertices)
        c = v[m.faces].mean(axis=1)
        keep = np.all((c >= lo) & (c <= hi), axis=1)
        faces = m.faces[keep]
        if eye is None:
            return Drawable(v, faces, m.rgba, m.cull)
        front = max(float(np.max(d.vertices @ eye)) for d in self.links) + 1.0
        rgba = np.tile(np.asarray(m.rgba), (len(faces), 1))
        rgba[np.min(v[faces] @ eye, axis=1) > front, 3] = GHOST_ALPHA
        return Drawable(v, faces, m.rgba, m.cull, face_rgba=rgba)

    def cloud(self, lo: Array, hi: Array) -> tuple[Array | None, NDArray[np.bool_] | None]:
        """A cloud's points in the box, gripper frame, and which of them were seen
        (``(None, None)`` for a mesh; the mask None when all were)."""
        if self.cache.mesh is not None:
            return None, None
        p = self.object_g
        inside = np.all((p >= lo) & (p <= hi), axis=1)
        seen = self.cache.observed
        return p[inside], None if seen is None else seen[inside]


def section_segments(mesh: trimesh.Trimesh, normal: Array, origin: Array) -> Array:
    """``(n, 2, 3)`` segments where the plane cuts ``mesh`` (empty if it misses)."""
    import trimesh

    try:
        seg = trimesh.intersections.mesh_plane(mesh, normal, origin)
    except ValueError:
        return np.zeros((0, 2, 3))
    return np.asarray(seg, dtype=np.float64).reshape(-1, 2, 3)


def contact_centre(gripper: Gripper, grasp: Grasp) -> Array:
    """Mean patch centroid of a grasp in the object frame, metres."""
    c = gripper.contact_center(grasp.joints)
    G = grasp.gripper2object
    return np.asarray(G[:3, :3] @ c + G[:3, 3])


def draw_triangles(ax: Any, parts: list[Drawable], view: View, cloud: Array | None,
                   observed: NDArray[np.bool_] | None = None) -> bool:
    """All triangles as one depth-sorted collection, Lambert-shaded by the headlight, and
    the ``cloud`` (its points not ``observed`` paler: a completed hidden side); returns
    whether a cloud was drawn."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    polys, colors = [], []
    light = view.light
    for d in parts:
        if not len(d.faces):
            continue
        tri = d.vertices[d.faces]
        base = (np.broadcast_to(np.asarray(d.rgba), (len(tri), 4)) if d.face_rgba is None
                else np.asarray(d.face_rgba))
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1), 1e-12)[:, None]
        if d.cull:
            front = n @ view.eye > -0.05
            tri, n, base = tri[front], n[front], base[front]
            lam = np.clip(n @ light, 0.0, 1.0)
        else:
            lam = np.abs(n @ light)
        rgba = np.array(base, dtype=np.float64)
        rgba[:, :3] = np.clip(rgba[:, :3] * (0.38 + 0.62 * lam)[:, None], 0.0, 1.0)
        polys.append(tri)
        colors.append(rgba)
    if polys:
        fc = np.concatenate(colors)
        ec = fc.copy()
        ec[fc[:, 3] < 1.0, 3] = 0.0  # seams closed on opaque faces only
        pc = Poly3DCollection(np.concatenate(polys), facecolors=fc, edgecolors=ec,
                              linewidths=0.2, zorder=1)
        ax.add_collection3d(pc)
    if cloud is not None and len(cloud):
        step = max(1, len(cloud) // 6000)
        seen = (np.ones(len(cloud), dtype=np.bool_) if observed is None
                or len(observed) != len(cloud) else observed)
        for mask, rgb in ((~seen, COMPLETED_RGB), (seen, CLOUD_RGB)):
            c = cloud[mask][::step]
            if len(c):
                ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=1.5, color=rgb, alpha=0.8,
                           depthshade=False, linewidths=0, zorder=1)
        return True
    return False


def set_box(ax: Any, lo: Array, hi: Array, view: View) -> None:
    """Limits ``lo .. hi`` (mm) with equal scaling (box aspect = data ranges), an
    orthographic camera for ``view``, turned so ``view.up`` points up."""
    from mpl_toolkits.mplot3d import proj3d

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    span = np.maximum(hi - lo, 1e-2 * max(float(np.max(hi - lo)), 1e-9))
    mid = 0.5 * (lo + hi)
    lo, hi = mid - 0.51 * span, mid + 0.51 * span
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_proj_type("ortho")
    ax.set_box_aspect(tuple(hi - lo), zoom=1.0)
    roll = view.roll
    if roll is None:
        ax.view_init(elev=view.elev, azim=view.azim, roll=0.0)
        M = ax.get_proj()
        o = np.array(proj3d.proj_transform(*mid, M)[:2])
        u = np.array(proj3d.proj_transform(*(mid + 0.1 * span.max() * view.up), M)[:2]) - o
        roll = 90.0 - math.degrees(math.atan2(u[1], u[0]))
    ax.view_init(elev=view.elev, azim=view.azim, roll=roll)


def equal_limits(ax: Any, lo: Array, hi: Array) -> None:
    """2-D limits holding ``lo .. hi`` with equal scaling that fill the axes box."""
    fig = ax.get_figure()
    box = ax.get_position()
    ratio = (box.height * fig.get_figheight()) / (box.width * fig.get_figwidth())
    mid, span = 0.5 * (lo + hi), hi - lo
    if span[1] / span[0] < ratio:
        span[1] = span[0] * ratio
    else:
        span[0] = span[1] / ratio
    ax.set_xlim(mid[0] - span[0] / 2, mid[0] + span[0] / 2)
    ax.set_ylim(mid[1] - span[1] / 2, mid[1] + span[1] / 2)
    ax.set_aspect("equal", adjustable="box")


def style_axes(ax: Any, names: tuple[str, str, str], frame: str = "") -> None:
    from matplotlib.ticker import MaxNLocator

    tag = f" {frame}" if frame else ""
    for axis, name, setter in zip((ax.xaxis, ax.yaxis, ax.zaxis), names,
                                  (ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), strict=True):
        setter(f"{name}{tag} [mm]", fontsize=7, labelpad=-9)
        axis.set_pane_color((0.97, 0.97, 0.97, 1.0))
        axis._axinfo["grid"]["color"] = (0.88, 0.88, 0.88, 1.0)
        axis.set_major_locator(MaxNLocator(nbins=4))
    ax.tick_params(labelsize=6, pad=-4)


def short_name(link: str) -> str:
    for prefix in ("finger_", "finger"):
        if link.startswith(prefix) and len(link) > len(prefix):
            return link[len(prefix):]
    return link


def cluster_vertices(v: Array, f: NDArray[np.int64], h: float) -> tuple[Array, NDArray[np.int64]]:
    """Vertex clustering: merge the vertices of each cube of side ``h`` at their mean,
    drop the faces that collapse and the duplicates."""
    key = np.floor((v - v.min(axis=0)) / h).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    counts = np.bincount(inv).astype(np.float64)
    nv: Array = np.stack([np.bincount(inv, v[:, k]) for k in range(3)], axis=1) / counts[:, None]
    nf = inv[f]
    nf = nf[(nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])]
    if len(nf):
        _, first = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
        nf = nf[np.sort(first)]
    return nv, nf


def gripper_view(gripper: Gripper, q: Array, object_mm: Array) -> tuple[Array, View]:
    """``(side, view)`` of a grasp in the gripper frame (mm): ``side`` the unit axis across
    closing and approach, pointing to the side with less of ``object_mm`` in front of the
    contact centre; the view looks along it, 15 degrees round and 20 degrees from the
    fingertips, palm up."""
    a = np.asarray(gripper.approach, dtype=np.float64)
    try:
        c = gripper.closing_axis(q)
    except InputError:  # one finger: any axis across the approach
        c = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    side = np.cross(a, c)
    if np.linalg.norm(side) < 1e-9:
        side = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    side = side / np.linalg.norm(side)
    d = (object_mm - gripper.contact_center(q) * 1e3) @ side
    if np.sum(np.clip(d, 0, None)) > np.sum(np.clip(-d, 0, None)):
        side = -side  # look from the side with less object in front
    turn, tilt = math.radians(15.0), math.radians(20.0)
    eye = math.cos(turn) * side + math.sin(turn) * np.cross(a, side)
    eye = math.cos(tilt) * eye + math.sin(tilt) * a  # a little from the fingertip side
    return side, View.looking(eye, -a)


def view_box(lo_g: Array, hi_g: Array, object_mm: Array) -> tuple[Array, Array]:
    """The box drawn: the gripper's (``lo_g``, ``hi_g``), grown to take in the object as
    far as half the gripper's size around it."""
    pad = 0.5 * float(np.max(hi_g - lo_g))
    return (np.maximum(np.minimum(lo_g, object_mm.min(axis=0)), lo_g - pad),
            np.minimum(np.maximum(hi_g, object_mm.max(axis=0)), hi_g + pad))
