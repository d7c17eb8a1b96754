"""The synthetic depth camera against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from isfgrasp.camera import Camera, depth_to_points, look_at, orbit_camera, render_depth
from isfgrasp.errors import InputError, ObjectFormatError


def _plane(normal, offset, size=4.0) -> trimesh.Trimesh:
    """A large square of the plane ``normal . x + offset = 0``."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    a = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    c = -offset * n
    v = np.array([c + size * (sa * a + sb * b) for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)


def _pixel_rays_world(cam: Camera) -> np.ndarray:
    """Unit ray of every pixel in the world, from the intrinsics (independent of the
    module's ray code)."""
    v, u = np.mgrid[0:cam.height, 0:cam.width].astype(float)
    d = np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones_like(u)], axis=-1)
    d = d @ cam.camera2world[:3, :3].T
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_fronto_parallel_plane_depth_is_its_distance() -> None:
    cam = Camera.from_fov(64, 48, 60.0, look_at((0.1, -0.2, 0.7), (0.1, -0.2, 0.0), (0, 1, 0)))
    image = render_depth(_plane((0, 0, 1), 0.0), cam)
    assert np.isfinite(image.depth).all()
    np.testing.assert_allclose(image.depth, 0.7, atol=1e-12)
    assert (image.label == 0).all()


def test_tilted_plane_depth_matches_ray_plane_intersection() -> None:
    n, off = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0]), 0.05
    cam = orbit_camera((0.0, 0.0, -0.05), 0.5, 50.0, 30.0, width=80, height=60)
    image = render_depth(_plane(n, off), cam)
    rays = _pixel_rays_world(cam)
    o = cam.camera2world[:3, 3]
    t = -(n @ o + off) / (rays @ n)  # distance along the unit ray to the plane
    z = t * (rays @ cam.camera2world[:3, 2])  # its depth along the optical axis
    np.testing.assert_allclose(image.depth, z, rtol=1e-9, atol=1e-12)
    pts = depth_to_points(image.depth, cam)
    np.testing.assert_allclose(pts @ n + off, 0.0, atol=1e-12)


def test_sphere_depth_matches_closed_form_within_mesh_sagitta() -> None:
    R, c = 0.05, np.array([0.02, -0.01, 0.03])
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=R)
    sphere.apply_translation(c)
    sag = R - float(np.min(np.abs(np.einsum("ij,ij->i", sphere.triangles_center - c,
                                                 sphere.face_normals))))
    cam = Camera.from_fov(120, 90, 30.0, look_at(c + [0.2, 0.1, 0.15], c))
    image = render_depth(sphere, cam)
    rays = _pixel_rays_world(cam)
    o = cam.position
    b = rays @ (c - o)
    disc = b**2 - (o - c) @ (o - c) + R**2
    hit = disc > 0
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    hit_point = o + t[..., None] * rays
    normal = (hit_point - c) / R
    cos_inc = -np.einsum("hwk,hwk->hw", normal, rays)
    central = hit & (cos_inc > 0.5)  # incidence within 60 degrees
    z = t * (rays @ cam.camera2world[:3, 2])
    err = np.abs(image.depth - z)[central]
    assert central.sum() > 1000
    assert np.all(err <= sag / cos_inc[central] + 1e-9)
    # nothing is hit where the ray misses the sphere by more than the mesh can bulge
    assert np.isnan(image.depth[~hit]).all()
    assert (image.label[~hit] == -1).all()


def test_back_projected_pixels_lie_on_the_mesh() -> None:
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.03, sections=48)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.4, [1, 1, 0]))
    cam = orbit_camera((0, 0, 0), 0.35, 35.0, -60.0, width=160, height=120)
    for frame in ("world", "camera"):
        pts = depth_to_points(render_depth(mesh, cam).depth, cam, frame=frame)
        flat = pts.reshape(-1, 3)
        flat = flat[np.isfinite(flat).all(axis=1)]
        assert len(flat) > 500
        if frame == "camera":
            R, t = cam.camera2world[:3, :3], cam.camera2world[:3, 3]
            flat = flat @ R.T + t
        _, dist, _ = trimesh.proximity.closest_point(mesh, flat[::7])
        assert dist.max() < 1e-9


def test_labels_name_the_mesh_hit_and_the_nearer_one_wins() -> None:
    front = trimesh.creation.box((0.05, 0.05, 0.05))
    front.apply_translation((0.0, 0.0, 0.1))
    back = _plane((0, 0, 1), 0.0)
    cam = Camera.from_fov(64, 48, 60.0, look_at((0, 0, 0.5), (0, 0, 0), (0, 1, 0)))
    image = render_depth([back, front], cam)
    assert image.label[24, 32] == 1
    assert image.depth[24, 32] == pytest.approx(0.5 - 0.125, abs=1e-12)
    assert image.label[0, 0] == 0
    assert image.depth[0, 0] == pytest.approx(0.5, abs=1e-12)


def test_noise_is_gaussian_with_the_given_std_and_seeded() -> None:
    cam = Camera.from_fov(200, 150, 60.0, look_at((0, 0, 0.5), (0, 0, 0), (0, 1, 0)))
    plane = _plane((0, 0, 1), 0.0)
    a = render_depth(plane, cam, noise_std=0.001, seed=3).depth
    b = render_depth(plane, cam, noise_std=0.001, seed=3).depth
    c = render_depth(plane, cam, noise_std=0.001, seed=4).depth
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    err = a - 0.5
    assert abs(err.mean()) < 3 * 0.001 / math.sqrt(err.size)
    assert err.std() == pytest.approx(0.001, rel=0.02)


def test_look_at_and_orbit_camera_geometry() -> None:
    T = look_at((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], -np.array([1, 2, 3]) / math.sqrt(14), atol=1e-12)
    assert R[:, 0] @ [0, 0, 1] == pytest.approx(0.0, abs=1e-12)  # x stays horizontal
    assert R[:, 1] @ [0, 0, 1] < 0  # image y points down
    cam = orbit_camera((0.1, 0.2, 0.0), 0.4, 30.0, 90.0)
    np.testing.assert_allclose(cam.position, [0.1, 0.2 + 0.4 * math.cos(math.radians(30)),
                                              0.4 * math.sin(math.radians(30))], atol=1e-12)
    assert cam.fy == pytest.approx(240 / math.tan(math.radians(30)))
    # the target projects to the principal point
    p = np.linalg.inv(cam.camera2world) @ [0.1, 0.2, 0.0, 1.0]
    assert cam.fx * p[0] / p[2] + cam.cx == pytest.approx(cam.cx)
    assert cam.fy * p[1] / p[2] + cam.cy == pytest.approx(cam.cy)
    down = look_at((0, 0, 1.0), (0, 0, 0))  # parallel to up: a warning, still a rotation
    np.testing.assert_allclose(down[:3, 2], [0, 0, -1], atol=1e-12)


def test_bad_camera_input() -> None:
    with pytest.raises(ObjectFormatError, match="camera2world"):
        Camera(64, 48, 50.0, 50.0, 32.0, 24.0, np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(InputError, match="width"):
        Camera(0, 48, 50.0, 50.0, 32.0, 24.0, np.eye(4))
    with pytest.raises(InputError, match="fov"):
        Camera.from_fov(64, 48, 190.0, np.eye(4))
    with pytest.raises(InputError, match="noise_std"):
        render_depth(_plane((0, 0, 1), 0.0), orbit_camera((0, 0, 0), 0.5, 90, 0),
                     noise_std=-1.0)
