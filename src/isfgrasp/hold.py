"""Will a grasp hold? Grasp wrench analysis of the settled contacts, with friction cones
and the fingers' drives.

After :func:`isfgrasp.quality.settle` every finger sits just off the surface. The samples
of a finger link within ``contact_distance`` of the surface are the contacts a closing
finger makes. Contact ``j`` pushes on the object along the inward surface normal with a
Coulomb friction cone of coefficient ``mu``, linearised to ``edges`` edge vectors ``e_jk``
inscribed in the cone (conservative).

The drives close the fingers with a grip force ``F`` per finger: the generalised force of
actuated joint ``d`` on the contacts is fixed, ``sum_jk lambda_jk e_jk . v_jd = s_d F``,
with ``v_jd`` the velocity of contact ``j`` per unit closing motion of joint ``d`` and
``s_d`` the summed speed of the patch centroids it drives (for a parallel jaw with one
coupled joint: each finger presses with ``F``; the mechanism takes the difference). Forces
across the drive are taken by the rigid fingers and palm, but only as far as the drive
loads them: a finger's contacts carry at most ``KAPPA F`` of normal force in total
(``KAPPA = 2`` lets a wedge as steep as 30 degrees amplify the drive; without a bound a
rigid groove could pinch the part with any force it liked). The grasp holds its weight
``W`` pulling in direction ``g`` (at the centre of mass) when, for some ``lambda >= 0``,

    sum_jk lambda_jk [e_jk; (c_j - com) x e_jk] = -W [g; 0],  the drive rows hold, and
    sum_{j in finger i, k} lambda_jk <= KAPPA F  for every finger i.

:func:`grip_forces` solves two kinds of linear programme per grasp: the least ``F`` for
each direction of a set covering the sphere (the 6 axes and 8 diagonals of the object
frame), whose maximum is the force the grasp needs (what the simulation's force margin
measures), and whether the squeeze alone is in equilibrium (``W = 0``, ``F = 1``). If it
is, any larger force holds too (the programme is linear); if not, closing harder pushes
the part out of the hand (the contacts are not antipodal), so the grasp cannot hold at the
operating force whatever its weight, and the needed force is reported as inf.

Checked against closed forms (tests): opposed flat pads under a load across the jaw need
``W / (2 mu)``; point contacts on a line that misses the centre of mass never hold; a
wedge steeper than the friction cone is squeezed out.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._simplex import unit_grip
from .frames import transform_points

if TYPE_CHECKING:
    import trimesh

    from .collision import Collider

__all__ = ["Contacts", "gravity_directions", "required_grip_force", "required_grip_forces",
           "finger_contacts", "mass_properties"]

logger = logging.getLogger(__name__)
Array = NDArray[np.float64]
GRAVITY = 9.81
KAPPA = 2.0  # a finger's contacts carry at most this many times the grip force in total
MIN_APPROACH = 0.4


def gravity_directions() -> Array:
    """``(14, 3)`` unit vectors: the 6 axes and the 8 cube diagonals."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)],
                    dtype=np.float64) / np.sqrt(3.0)
    return np.vstack([axes, diag])


@dataclass(frozen=True, eq=False)
class Contacts:
    """Contact points of each finger (object frame): ``points[i]`` (m_i, 3), the object's
    outward unit normals there ``normals[i]``, the velocity of each point per unit closing
    motion of each actuated joint ``velocity[i]`` (m_i, 3, k), and ``drive`` (k,) the
    summed speed of the patch centroids each joint moves (0: the joint moves no finger).
    """

    points: list[Array]
    normals: list[Array]
    velocity: list[Array]
    drive: Array


def _cross(a: Array, b: Array) -> Array:
    """``np.cross(a, b)`` of broadcasting ``(..., 3)`` arrays, component by component with
    the same products and differences (so the same bits), without its axis handling."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _tangents(n: Array) -> tuple[Array, Array]:
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = _cross(n, a)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, _cross(n, t1)


def _thin(points: Array, k: int) -> NDArray[np.int64]:
    """Indices of at most ``k`` of the points, spread out (farthest-point order from the
    one nearest the centroid), so that a patch keeps its extent."""
    if len(points) <= k:
        return np.arange(len(points))
    chosen = [int(np.argmin(_row_norms(points - points.mean(axis=0))))]
    d = _row_norms(points - points[chosen[0]])
    for _ in range(k - 1):
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, _row_norms(points - points[j]))
    return np.array(chosen)


def _row_norms(v: Array) -> Array:
    """``np.linalg.norm(v, axis=1)`` of a real ``(n, 3)`` array, computed as it does
    (square root of the summed squares) without its argument handling."""
    return np.sqrt(np.add.reduce(v * v, axis=1))


def _edge_wrenches(contacts: Contacts, com: Array, friction: float, edges: int,
                   max_contacts: int) -> tuple[Array, Array, Array, NDArray[np.int64]] | None:
    """``(W (6, m * edges), G (r, m * edges), s (r,), finger (m * edges,))``: unit-normal
    edge wrenches about ``com`` (torques divided by the contacts' largest distance from
    it), the drive rows of the ``r`` joints that move a finger, their right-hand sides per
    unit grip force, and the finger of each column; None when a finger has no contact."""
    pts, nrm, vel, owner = [], [], [], []
    for i, (p, n, v) in enumerate(zip(contacts.points, contacts.normals, contacts.velocity,
                                      strict=True)):
        if len(p) == 0:
            return None
        keep = _thin(np.asarray(p, np.float64), max_contacts)
        pts.append(np.asarray(p, np.float64)[keep])
        nrm.append(np.asarray(n, np.float64)[keep])
        vel.append(np.asarray(v, np.float64)[keep])
        owner.append(np.full(len(keep), i))
    P = np.concatenate(pts) - np.asarray(com, np.float64)
    inward = -np.concatenate(nrm)
    inward /= np.linalg.norm(inward, axis=1, keepdims=True)
    V = np.concatenate(vel)  # (m, 3, k)
    t1, t2 = _tangents(inward)
    ang = 2.0 * np.pi * np.arange(edges) / edges
    e = (inward[:, None, :] + friction * (np.cos(ang)[None, :, None] * t1[:, None, :]
                                          + np.sin(ang)[None, :, None] * t2[:, None, :]))
    length = max(float(np.max(np.linalg.norm(P, axis=1))), 1e-3)
    torque = _cross(P[:, None, :], e) / length
    W = np.concatenate([e, torque], axis=2).reshape(-1, 6).T
    rows = np.flatnonzero(np.asarray(contacts.drive) > 0)
    G = np.einsum("mex,mxk->kme", e, V).reshape(V.shape[2], -1)[rows]
    return (W, np.ascontiguousarray(G), np.asarray(contacts.drive, np.float64)[rows],
            np.repeat(np.concatenate(owner), edges))


def required_grip_forces(contacts: list[Contacts], com: Array, weight: float, *,
                         friction: float = 0.5, edges: int = 6, max_contacts: int = 12,
                         directions: Array | None = None) -> Array:
    """Grip force per finger (N) with which each grasp's ``contacts`` hold ``weight`` (N)
    at ``com`` against every direction in ``directions`` (default
    :func:`gravity_directions`); ``inf`` when a finger has no contact, no force suffices,
    or the squeeze alone pushes the part out. See the module docstring."""
    dirs = np.ascontiguousarray(gravity_directions() if directions is None else directions,
                                dtype=np.float64)
    out = np.full(len(contacts), np.inf)
    for g, c in enumerate(contacts):
        block = _edge_wrenches(c, com, friction, edges, max_contacts)
        if block is None:
            continue
        W, G, s, fing = block
        n_f = len(c.points)
        f = float(unit_grip(np.ascontiguousarray(W), G, s, fing, n_f, KAPPA, dirs))
        if np.isnan(f):  # the kernel ran out of pivots: ask a general solver
            f = _unit_grip_highs(W, G, s, fing, n_f, KAPPA, dirs)
        out[g] = f * weight if weight > 0 else (0.0 if np.isfinite(f) else np.inf)
    return out


def _unit_grip_highs(W: Array, G: Array, s: Array, fing: NDArray[np.int64], n_f: int,
                     kappa: float, dirs: Array) -> float:
    """:func:`isfgrasp._simplex.unit_grip` with ``scipy.optimize.linprog`` (HiGHS)."""
    from scipy.optimize import linprog

    nv = W.shape[1]
    r = len(s)
    S = np.zeros((n_f, nv))
    S[fing, np.arange(nv)] = 1.0
    squeeze = linprog(np.zeros(nv), A_eq=np.vstack([W, G]), b_eq=np.concatenate([np.zeros(6), s]),
                      A_ub=S, b_ub=np.full(n_f, kappa), bounds=(0, None), method="highs")
    if squeeze.status != 0:
        return float("inf")
    A_eq = np.block([[W, np.zeros((6, 1))], [G, -s[:, None]]])
    A_ub = np.hstack([S, np.full((n_f, 1), -kappa)])
    c = np.zeros(nv + 1)
    c[nv] = 1.0
    worst = 0.0
    for d in dirs:
        res = linprog(c, A_eq=A_eq, b_eq=np.concatenate([-d, np.zeros(3), np.zeros(r)]),
                      A_ub=A_ub, b_ub=np.zeros(n_f), bounds=(0, None), method="highs")
        if res.status != 0:
            return float("inf")
        worst = max(worst, float(res.x[nv]))
    return worst


def required_grip_force(contacts: Contacts, com: Array, weight: float, *, friction: float = 0.5,
                        edges: int = 6, max_contacts: int = 12,
                        directions: Array | None = None) -> float:
    """:func:`required_grip_forces` of one grasp."""
    return float(required_grip_forces([contacts], com, weight, friction=friction, edges=edges,
                                      max_contacts=max_contacts, directions=directions)[0])


def finger_contacts(collider: Collider, gripper2object: Array, q: Array, *,
                    distance: float) -> Contacts:
    """Per finger, the samples of the finger's link surface (the collision samples, so
    rims count as well as the patch) that the closing finger brings onto the object:
    those whose gap is at most ``distance`` times how directly they approach the surface
    as the finger closes (1 face-on; at least ``MIN_APPROACH``, so a wall the finger slides
    along counts only when it already touches; points that recede do not count).
    Projected onto the surface, with the object's outward normal there and their closing
    velocities (see :class:`Contacts`)."""
    from .collision import NEAR

    g = collider.gripper
    geo = collider.geometry
    index = collider.index
    q = np.asarray(q, np.float64)
    poses = g.table.link_poses(q)
    T = np.asarray(gripper2object, np.float64)
    R = T[:3, :3]
    k = g.table.n_actuated
    # Closing sense of each joint: the one that moves the patch centroids inward (toward
    # their mean; a single finger: along its patch normal), summed over the fingers.
    centres = g.contact_centroids(q)
    inward_motion = np.zeros(k)
    drive = np.zeros(k)
    centroid_jac = []  # (3, k) per finger, base frame
    for fi, f in enumerate(g.fingers):
        Jc = g.table.point_jacobian(f.link_index, q, f.centroid[None, :])[0]
        centroid_jac.append(Jc)
        if len(g.fingers) > 1:
            inward = centres.mean(axis=0) - centres[fi]
        else:
            inward = poses[f.link_index][:3, :3] @ f.normals.mean(axis=0)
        inward_motion += inward @ Jc
        drive += np.linalg.norm(Jc, axis=0)
    sign = np.where(inward_motion >= 0, 1.0, -1.0)
    within = min(NEAR, distance + index.surfel_radius)
    pts, nrm, vel = [], [], []
    for f, Jc in zip(g.fingers, centroid_jac, strict=True):
        slot = int(np.flatnonzero(geo.links == f.link_index)[0])
        lo, hi = np.searchsorted(geo.sample_link, [slot, slot + 1])  # samples are by link
        rows = slice(int(lo), int(hi))
        # samples farther than ``within`` from the object fail the test below (their
        # signed distance exceeds it less the surfel radius), so they may be skipped
        sd, d, nn = collider.link_sample_distances(T, q, rows=rows, within=within)
        near = np.flatnonzero((np.abs(sd) <= distance) & (d < NEAR))
        n = index.normals[nn[near]]
        local = geo.samples[rows][near]
        J = np.einsum("ij,mjk->mik", R,
                      g.table.point_jacobian(f.link_index, q, local)) * sign[None, None, :]
        # How fast each point approaches the surface as the finger closes, relative to the
        # patch centroid's speed: 1 face-on, 0 for a wall along the motion, < 0 behind.
        approach = -np.einsum("mi,mi->m", n, J.sum(axis=2)) / max(
            float(np.linalg.norm(Jc @ sign)), 1e-12)
        on = sd[near] <= distance * np.maximum(approach, MIN_APPROACH)
        world = transform_points(T @ poses[f.link_index], local[on])
        pts.append(np.ascontiguousarray(world - sd[near[on], None] * n[on]))
        nrm.append(np.ascontiguousarray(n[on]))
        vel.append(np.ascontiguousarray(J[on]))
    return Contacts(pts, nrm, vel, drive)


def mass_properties(mesh: trimesh.Trimesh | None, density: float,
                    mass: float | None = None, *, where: object = None,
                    quiet: bool = False) -> tuple[float, Array, Array]:
    """``(mass kg, com (3,), inertia (3, 3) about the com)`` of a solid mesh.

    A mesh that is not watertight is weighed as its convex hull, and a mesh without volume
    (flat, degenerate) or no mesh as a 1 g point-like body; both log a warning (naming
    ``where``, e.g. the file) unless ``mass`` is given or ``quiet`` (gripper links, whose
    mass the simulation's servos make immaterial). ``mass`` overrides the density.
    """
    name = "the object" if where is None else str(where)
    if mesh is None or len(mesh.faces) == 0:
        if mass is None and not quiet:
            logger.warning("%s: no mesh to weigh; assuming a mass of 1 g (pass --mass)", name)
        m = 1e-3 if mass is None else mass
        return m, np.zeros(3), np.eye(3) * 1e-9
    solid = mesh
    if solid.is_watertight and solid.volume < 0:
        solid = solid.copy()
        solid.invert()
    if not (solid.is_watertight and solid.volume > 0):
        try:
            with np.errstate(divide="ignore", invalid="ignore"):  # a flat hull: 0 / 0
                hull = mesh.convex_hull
                ok = bool(hull.volume > 0)
        except Exception:  # qhull refuses flat or degenerate point sets  # noqa: BLE001
            ok = False
        if ok:
            solid = hull
            if mass is None and not quiet:
                logger.warning("%s: the mesh is not closed, so it is weighed as its convex "
                               "hull (%.3g cm^3, %.3g g at %g kg/m^3); pass --mass if that is "
                               "wrong", name, hull.volume * 1e6, hull.volume * density * 1e3,
                               density)
        else:
            if mass is None and not quiet:
                logger.warning("%s: the mesh encloses no volume (flat or degenerate); "
                               "assuming a mass of 1 g (pass --mass)", name)
            m = 1e-3 if mass is None else mass
            return m, np.asarray(mesh.centroid, dtype=np.float64), np.eye(3) * 1e-9
    volume = float(solid.volume)
    m = density * volume if mass is None else float(mass)
    com = np.asarray(solid.center_mass, dtype=np.float64)
    inertia = np.asarray(solid.moment_inertia, dtype=np.float64) * (m / volume)  # unit density
    w = np.linalg.eigvalsh(inertia)
    if w.min() < 1e-12:
        inertia = inertia + np.eye(3) * (1e-12 - min(w.min(), 0.0))
    return m, com, inertia
