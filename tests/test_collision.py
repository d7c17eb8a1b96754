"""Tests of isfgrasp.collision against independent exact geometry: a separating-axis
triangle/box test, exact triangle/sphere distances, winding numbers and trimesh's signed
distance."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from conftest import GROOVE_AXIS_Q, cylinder_grasp_pose, finger_clearances, pose
from isfgrasp.collision import Collider
from isfgrasp.fitting import index_object
from isfgrasp.frames import random_rotations
from isfgrasp.objects import object_from_mesh, prepare_object
from isfgrasp.planner import dense_surface_samples

BOX_HALF = np.array([0.015, 0.010, 0.0125])
SPHERE_RADIUS = 0.012

# ----------------------------------------------------------------- exact geometry


def box_triangle_gap(tris: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Per triangle (n, 3, 3), the largest separation from the solid axis-aligned box
    ``|x| <= half`` over the 13 separating axes (box faces, triangle normal, edge
    crosses): > 0 separated (a lower bound of the distance), <= 0 intersecting (minus
    the penetration depth)."""
    e = tris[:, [1, 2, 0]] - tris
    axes = [np.broadcast_to(np.eye(3)[k], (len(tris), 3)) for k in range(3)]
    axes.append(np.cross(e[:, 0], e[:, 1]))
    axes += [np.cross(np.eye(3)[k], e[:, j]) for k in range(3) for j in range(3)]
    gap = np.full(len(tris), -np.inf)
    for a in axes:
        length = np.linalg.norm(a, axis=1)
        ok = length > 1e-12 * np.max(length, initial=1.0)
        u = a[ok] / length[ok, None]
        p = np.einsum("nvk,nk->nv", tris[ok], u)
        r = np.abs(u) @ half
        gap[ok] = np.maximum(gap[ok], np.maximum(p.min(axis=1) - r, -r - p.max(axis=1)))
    return gap


def sphere_triangle_distance(tris: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Exact distance from ``centre`` to each triangle."""
    c = np.broadcast_to(centre, (len(tris), 3))
    return np.linalg.norm(trimesh.triangles.closest_point(tris, c) - c, axis=1)


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number of closed ``mesh`` at ``points`` (1 inside, 0 outside),
    by the solid angle of every triangle (Van Oosterom and Strackee)."""
    out = np.zeros(len(points))
    tri = mesh.triangles
    for s in range(0, len(points), 256):
        d = tri[None] - points[s:s + 256, None, None, :]  # (p, f, 3, 3)
        n = np.linalg.norm(d, axis=-1)
        a, b, c = d[..., 0, :], d[..., 1, :], d[..., 2, :]
        det = np.einsum("pfk,pfk->pf", a, np.cross(b, c))
        den = (n[..., 0] * n[..., 1] * n[..., 2] + np.einsum("pfk,pfk->pf", a, b) * n[..., 2]
               + np.einsum("pfk,pfk->pf", b, c) * n[..., 0]
               + np.einsum("pfk,pfk->pf", c, a) * n[..., 1])
        out[s:s + 256] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


# ----------------------------------------------------------------- scenes


def make_object(kind: str):
    if kind == "box":
        mesh = trimesh.creation.box(extents=2 * BOX_HALF)
    else:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=SPHERE_RADIUS)
    prepared = prepare_object(object_from_mesh(mesh))
    index = index_object(prepared.points, prepared.normals, margin=0.04)
    return mesh, prepared, index


@pytest.fixture(scope="module", params=["box", "sphere"])
def scene(request, groove_y10):
    kind = request.param
    mesh, prepared, index = make_object(kind)
    cloud = dense_surface_samples(mesh, 0.0006)
    return kind, mesh, prepared, index, cloud


def random_poses(gripper, prepared, seed: int, n: int, *, lo: float, hi: float):
    """Random orientations and joints, the contact centre ``lo..hi`` off a random
    surface sample along its normal."""
    rng = np.random.default_rng(seed)
    rotations = random_rotations(rng, n)
    out = []
    for R in rotations:
        q = rng.uniform(gripper.lower, gripper.upper)
        j = rng.integers(len(prepared.points))
        target = prepared.points[j] + prepared.normals[j] * rng.uniform(lo, hi)
        out.append((pose(R, target - R @ gripper.contact_center(q)), q))
    return out


def exact_verdict(kind: str, mesh: trimesh.Trimesh, posed: dict[str, trimesh.Trimesh]):
    """(collides, clearance band): the exact intersection of the solid links with the
    solid object mesh, and how far the configuration is from touching (m)."""
    if kind == "box":
        gap = min(float(box_triangle_gap(m.triangles, BOX_HALF).min()) for m in posed.values())
        collides, band = gap <= 0.0, abs(gap)
    else:
        # the icosphere lies between the ball of its inscribed radius and the sphere
        inscribed = float(np.min(np.abs(np.einsum("ij,ij->i", mesh.triangles[:, 0],
                                                  mesh.face_normals))))
        dist = min(float(sphere_triangle_distance(m.triangles, np.zeros(3)).min())
                   for m in posed.values())
        if dist < inscribed:
            collides, band = True, inscribed - dist
        elif dist > SPHERE_RADIUS:
            collides, band = False, dist - SPHERE_RADIUS
        else:
            collides, band = dist < inscribed, 0.0  # undecidable without the mesh faces
    inside = any(winding_number(m, np.zeros((1, 3)))[0] > 0.5 for m in posed.values())
    return collides or inside, band


# ----------------------------------------------------------------- mesh objects


def test_mesh_collision_agrees_with_exact_test(groove_y10, scene) -> None:
    """fcl + guard verdict vs the exact solid/solid test on 100 random poses near the
    object: every disagreement must lie within 50 micrometres of touching."""
    kind, mesh, prepared, index, cloud = scene
    g = groove_y10
    collider = Collider(g, index, mesh=mesh, cloud=cloud)
    touching = 5e-5
    results = []
    for T, q in random_poses(g, prepared, seed=1, n=100, lo=0.0, hi=0.04):
        truth, band = exact_verdict(kind, mesh, g.posed_meshes(T, q))
        results.append((truth, collider.check(T, q).collision, band))
    truth, got, band = map(np.array, zip(*results, strict=True))
    assert 20 <= truth.sum() <= 80  # both outcomes are exercised
    wrong = truth != got
    assert np.all(band[wrong] <= touching), list(zip(truth[wrong], band[wrong], strict=True))
    assert wrong.sum() <= 3


# ----------------------------------------------------------------- point clouds


def exact_cloud_depth(posed: dict[str, trimesh.Trimesh], cloud: np.ndarray) -> float:
    """Deepest cloud point inside any link (m, 0 if none): winding numbers pick the
    points inside, trimesh's signed distance measures them."""
    depth = 0.0
    for m in posed.values():
        lo, hi = m.bounds
        cand = cloud[np.all((cloud > lo) & (cloud < hi), axis=1)]
        if len(cand) == 0:
            continue
        inside = cand[winding_number(m, cand) > 0.5]
        if len(inside):
            depth = max(depth, float(trimesh.proximity.signed_distance(m, inside).max()))
    return depth


def test_cloud_depth_matches_exact_signed_distance(groove_y10, scene) -> None:
    """Point-cloud mode (no mesh): the reported depth equals the exact deepest point
    within the link grids' resolution, and the verdict is ``depth > tolerance``."""
    kind, mesh, prepared, index, _ = scene
    g = groove_y10
    cloud = prepared.points
    collider = Collider(g, index, cloud=cloud)
    # trilinear interpolation of a 1-Lipschitz distance is off by at most the distance to
    # the nearest grid node: half a cell diagonal
    resolution = 0.5 * np.sqrt(3.0) * float(collider.geometry.sdf_pitch.max())
    rows = []
    for T, q in random_poses(g, prepared, seed=2, n=40, lo=0.012, hi=0.03):
        rep = collider.check(T, q)
        rows.append((exact_cloud_depth(g.posed_meshes(T, q), cloud), rep.depth, rep.collision))
    truth, depth, verdict = map(np.array, zip(*rows, strict=True))
    assert 10 <= np.sum(truth > 0) <= 35
    np.testing.assert_allclose(depth, truth, atol=resolution)
    np.testing.assert_array_equal(verdict, depth > collider.tolerance)
    clear = np.abs(truth - collider.tolerance) > resolution
    np.testing.assert_array_equal(verdict[clear], truth[clear] > collider.tolerance)


@pytest.mark.parametrize("mode", ["mesh", "cloud"])
def test_groove_fit_clear_of_cylinder_is_not_a_collision(groove_y10, cylinder_scene,
                                                         mode: str) -> None:
    """The groove fit on the r = 10 mm cylinder opened by 0.3 mm per finger: every finger
    link is more than 0.15 mm off the surface (exact trimesh distances) and the palm far
    away, so there is no collision and no penetration."""
    mesh, _, index = cylinder_scene
    g = groove_y10
    T, q = cylinder_grasp_pose(), np.array([GROOVE_AXIS_Q + 0.0003])
    assert np.all(finger_clearances(g, T, q, mesh) > 0.00015)
    cloud = dense_surface_samples(mesh, 0.0006)
    collider = Collider(g, index, mesh=mesh if mode == "mesh" else None, cloud=cloud)
    rep = collider.check(T, q)
    assert not rep.collision, rep
    assert rep.depth < float(collider.geometry.sdf_pitch.max()), rep


def test_palm_grid_sign_beside_an_edge(groove_y10) -> None:
    """Points in the plane of the palm box's +x face but 1 to 1.9 mm beyond its -y face
    are outside the palm, at exactly that distance from its edge."""
    g = groove_y10
    _, _, index = make_object("box")  # only the link grids are used
    collider = Collider(g, index, cloud=np.zeros((1, 3)))
    palm = collider.geometry.names.index("palm")
    lo, hi = g.link_meshes["palm"].bounds
    rng = np.random.default_rng(0)
    beyond = rng.uniform(0.001, 0.0019, 200)
    pts = np.column_stack([np.full(200, hi[0]), lo[1] - beyond, rng.uniform(lo[2], hi[2], 200)])
    read = np.array([collider.object_in_links(np.eye(4), g.initial, points=p[None])[0][palm]
                     for p in pts])
    inside = np.flatnonzero(read < 0)
    assert len(inside) == 0, (f"{len(inside)} of 200 read inside, e.g. {pts[inside[0]]} "
                              f"(truth {beyond[inside[0]]:.5f} m outside) reads "
                              f"{read[inside[0]]:.5f} m")


def test_surface_near_matches_the_kd_tree() -> None:
    """``SurfaceDistance.near`` (buckets) answers ``distance <= d`` as the k-d tree does,
    on points near the samples, far from them and outside their box."""
    from isfgrasp.quality import SurfaceDistance

    rng = np.random.default_rng(2)
    for _ in range(40):
        n = int(rng.integers(1, 2000))
        pts = rng.normal(size=(n, 3)) * 0.02
        surface = SurfaceDistance(pts)
        d = float(rng.uniform(2e-4, 5e-3))
        q = rng.normal(size=(1500, 3)) * 0.03
        q[:500] = pts[rng.integers(0, n, 500)] + rng.normal(size=(500, 3)) * d
        assert np.array_equal(surface.near(q, d), surface(q) <= d)
