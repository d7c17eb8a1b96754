"""Antipodal baseline: pair conditions, placement, determinism, errors, a real object."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import benchmark_objects_dir
from isfgrasp.baseline import (
    AntipodalConfig,
    AntipodalPair,
    antipodal_pairs,
    jaw_range,
    joints_for_width,
    place_gripper,
    plan_antipodal,
)
from isfgrasp.builtin import builtin_gripper_path
from isfgrasp.errors import InputError
from isfgrasp.gripper import Gripper, load_gripper
from isfgrasp.objects import PreparedObject, load_object, object_from_mesh, object_from_points
from isfgrasp.planner import Planner, Scene

BOX = np.array([0.020, 0.025, 0.050])  # x and y fit the 10-30 mm jaw, z does not
RADIUS, HEIGHT = 0.010, 0.050
MU = 0.5


@pytest.fixture(scope="module")
def groove(groove_y10: Gripper) -> Gripper:
    return groove_y10


@pytest.fixture(scope="module")
def box_scene(groove: Gripper) -> Scene:
    return Planner(groove).prepare(object_from_mesh(trimesh.creation.box(extents=BOX)))


@pytest.fixture(scope="module")
def cylinder_scene(groove: Gripper) -> Scene:
    mesh = trimesh.creation.cylinder(radius=RADIUS, height=HEIGHT, sections=64)
    return Planner(groove).prepare(object_from_mesh(mesh))


def box_normal(p: np.ndarray) -> np.ndarray:
    """Outward normal of the box face ``p`` lies on, from the geometry alone."""
    k = int(np.argmin(np.abs(np.abs(p) - BOX / 2)))
    assert abs(abs(p[k]) - BOX[k] / 2) < 1e-9, p
    n = np.zeros(3)
    n[k] = np.sign(p[k])
    return n


def cylinder_normal(p: np.ndarray) -> np.ndarray:
    """Outward normal of the (64-sided) cylinder at ``p``: cap or side."""
    if abs(abs(p[2]) - HEIGHT / 2) < 1e-9:
        return np.array([0.0, 0.0, np.sign(p[2])])
    r = math.hypot(p[0], p[1])
    assert RADIUS * math.cos(math.pi / 64) - 1e-9 <= r <= RADIUS + 1e-9, p
    return np.array([p[0] / r, p[1] / r, 0.0])


def check_pairs(pairs: list[AntipodalPair], normal_of: Callable[[np.ndarray], np.ndarray],
                jaw: tuple[float, float]) -> None:
    """Friction cone (angle test with arctan) and jaw range, from geometry only."""
    half_angle = math.atan(MU)
    for pr in pairs:
        seg = pr.p2 - pr.p1
        d = float(np.linalg.norm(seg))
        assert jaw[0] <= d <= jaw[1]
        assert d == pytest.approx(pr.width)
        n1, n2 = normal_of(pr.p1), normal_of(pr.p2)
        angle1 = math.acos(np.clip(seg @ -n1 / d, -1, 1))  # force on p1 pushes along seg
        angle2 = math.acos(np.clip(-seg @ -n2 / d, -1, 1))  # force on p2 pushes along -seg
        assert angle1 <= half_angle + 1e-9 and angle2 <= half_angle + 1e-9


@pytest.mark.parametrize("which", ["box", "cylinder"])
def test_mesh_pairs_lie_in_friction_cones_and_fit_the_jaw(
        which: str, box_scene: Scene, cylinder_scene: Scene, groove: Gripper) -> None:
    scene, normal_of = ((box_scene, box_normal) if which == "box"
                        else (cylinder_scene, cylinder_normal))
    w_min, w_max = jaw_range(groove)
    jaw = (w_min, w_max - 0.001)
    pairs, draws = antipodal_pairs(scene.prepared, np.random.default_rng(1), 40, jaw=jaw,
                                   friction=MU, max_draws=2000)
    assert len(pairs) == 40 and draws <= 2000
    check_pairs(pairs, normal_of, jaw)
    widths = np.array([p.width for p in pairs])
    if which == "box":  # across x (20 mm) or y (25 mm), never along z (50 mm)
        assert np.all(np.isclose(widths, BOX[0]) | np.isclose(widths, BOX[1]))
        assert np.isclose(widths, BOX[0]).any() and np.isclose(widths, BOX[1]).any()
    else:
        assert np.allclose(widths, 2 * RADIUS, atol=2e-4)


def test_cloud_pairs_lie_in_friction_cones_and_fit_the_jaw(groove: Gripper) -> None:
    rng = np.random.default_rng(5)
    n = 6000
    phi, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-HEIGHT / 2, HEIGHT / 2, n)
    normals = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
    points = RADIUS * normals + np.c_[np.zeros((n, 2)), z]
    prepared = PreparedObject(object_from_points(points, normals), points, normals, 0.0015)
    jaw = (jaw_range(groove)[0], jaw_range(groove)[1] - 0.001)
    pairs, _ = antipodal_pairs(prepared, np.random.default_rng(2), 20, jaw=jaw, friction=MU,
                               max_draws=400)
    assert len(pairs) == 20
    check_pairs(pairs, lambda p: np.array([p[0], p[1], 0.0]) / math.hypot(p[0], p[1]), jaw)


def test_friction_cone_rejects_oblique_pairs(groove: Gripper) -> None:
    """A prism whose side faces lean 15 degrees inwards: across them the segment is 30
    degrees off the far face's normal, outside the cone for mu = 0.5 (26.6 degrees),
    inside for mu = 0.7 (35 degrees)."""
    h, w, t = 0.020, 0.026, math.tan(math.radians(15))
    outline = [(-w / 2, 0), (w / 2, 0), (w / 2 - h * t, h), (-w / 2 + h * t, h)]
    corners = [(x, y, z) for x, y in outline for z in (-0.01, 0.01)]
    prism = trimesh.convex.convex_hull(np.array(corners))
    prepared = Planner(groove).prepare(object_from_mesh(prism)).prepared
    for mu, expect in [(0.5, False), (0.7, True)]:
        pairs, _ = antipodal_pairs(prepared, np.random.default_rng(0), 40, jaw=(0.010, 0.029),
                                   friction=mu, max_draws=4000)
        assert len(pairs) == 40
        sides = [p for p in pairs if abs(p.n1[0]) > 0.9 and abs(p.n1[1]) > 0.1]
        assert bool(sides) is expect


def test_joints_for_width_inverts_the_jaw(groove: Gripper) -> None:
    assert jaw_range(groove) == pytest.approx((0.010, 0.030), abs=1e-9)
    for d in (0.010, 0.0173, 0.029):
        q = joints_for_width(groove, d)
        assert groove.width(q) == pytest.approx(d, abs=1e-9)
        assert q[0] == pytest.approx(d / 2, abs=1e-9)  # groove-y10: width = 2 q
    assert groove.width(joints_for_width(groove, 0.5)) == pytest.approx(0.030, abs=1e-9)


@pytest.mark.parametrize("u", [np.array([1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0]),
                               np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])])
def test_placed_closing_axis_runs_from_p1_to_p2_centred(groove: Gripper, u: np.ndarray) -> None:
    p1 = np.array([0.01, -0.02, 0.005])
    p2 = p1 + 0.021 * u
    seen = []
    for roll in (0.0, 1.0, 4.0):
        pl = place_gripper(groove, p1, p2, roll)
        R, t = pl.gripper2object[:3, :3], pl.gripper2object[:3, 3]
        assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
        c = groove.contact_centroids(pl.joints) @ R.T + t  # object frame
        assert np.allclose(0.5 * (c[0] + c[1]), 0.5 * (p1 + p2), atol=1e-9)
        assert np.allclose((c[1] - c[0]) / np.linalg.norm(c[1] - c[0]), u, atol=1e-9)
        assert np.linalg.norm(c[1] - c[0]) == pytest.approx(0.021, abs=1e-9)
        seen.append(R @ groove.approach)
    # the roll turns the approach direction about the axis, keeping it perpendicular
    assert all(abs(a @ u - seen[0] @ u) < 1e-9 for a in seen)
    assert np.linalg.norm(seen[1] - seen[0]) > 0.1


def test_plan_on_box_keeps_axis_along_a_face_normal(box_scene: Scene, groove: Gripper) -> None:
    res = plan_antipodal(groove, box_scene, AntipodalConfig(samples=12, seed=4))
    assert len(res.samples) == 12
    for g in res.samples:
        for T, q in ((g.fit.gripper2object, g.fit.joints), (g.gripper2object, g.joints)):
            axis = T[:3, :3] @ groove.closing_axis(q)  # placed, then settled
            assert np.isclose(np.abs(axis).max(), 1.0, atol=1e-6)  # along x or y
            assert abs(axis[2]) < 1e-6
        assert g.fit.converged and g.fit.history.shape == (0, 4) and g.cluster == -1
        assert g.fit.error == g.fit_error
    # ranked as the planner ranks: fingers covering the preferred fraction first, then score
    keys = [(not bool(np.all(g.coverage >= res.config.preferred_coverage)), g.contact_score)
            for g in res.grasps]
    assert keys == sorted(keys)


def test_results_are_deterministic_for_a_seed(cylinder_scene: Scene, groove: Gripper) -> None:
    cfg = AntipodalConfig(samples=8, seed=11)
    a, b = (plan_antipodal(groove, cylinder_scene, cfg) for _ in range(2))
    c = plan_antipodal(groove, cylinder_scene, AntipodalConfig(samples=8, seed=12))
    assert len(a.samples) == len(b.samples) == 8
    for x, y in zip(a.samples, b.samples, strict=True):
        assert np.array_equal(x.gripper2object, y.gripper2object)
        assert np.array_equal(x.joints, y.joints)
        assert (x.collision_free, x.fit_error) == (y.collision_free, y.fit_error)
    assert not all(np.array_equal(x.gripper2object, z.gripper2object)
                   for x, z in zip(a.samples, c.samples, strict=True))


def test_three_finger_gripper_is_refused(tmp_path: Path, box_scene: Scene) -> None:
    three = load_gripper(builtin_gripper_path("three-finger", cache_dir=tmp_path))
    with pytest.raises(InputError, match="antipodal baseline supports two-finger grippers"):
        plan_antipodal(three, box_scene.data)
    with pytest.raises(InputError, match="has 3 fingers"):
        place_gripper(three, [0, 0, 0], [0.02, 0, 0], 0.0)


def test_bad_input_is_refused(box_scene: Scene, groove: Gripper) -> None:
    with pytest.raises(InputError, match="friction = 0"):
        plan_antipodal(groove, box_scene, AntipodalConfig(friction=0.0))
    with pytest.raises(InputError, match="max_pair_tries"):
        AntipodalConfig(max_pair_tries=0).validate()
    with pytest.raises(InputError, match="coincide"):
        place_gripper(groove, [0, 0, 0], [0, 0, 0], 0.0)
    with pytest.raises(InputError, match="finite"):
        place_gripper(groove, [0, 0, np.nan], [0, 0, 0.02], 0.0)
    other = load_gripper(groove.path)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="prepared for gripper"):
        plan_antipodal(other, box_scene)


def test_bunny_gives_collision_free_grasps(groove: Gripper) -> None:
    objects = benchmark_objects_dir()
    if objects is None:
        pytest.skip("shared/objects is not available")
    bunny = load_object(objects / "bunny.ply", scale=0.017679)
    res = plan_antipodal(groove, bunny)
    assert len(res.samples) == 60
    free = [g for g in res.samples if g.collision_free]
    assert len(free) >= 5
    for g in free[:5]:  # the verdict stands on a fresh check
        assert not res.scene.collider.check(g.gripper2object, g.joints).collision
    assert all(g.executable(res.config.min_coverage) for g in res.grasps)
