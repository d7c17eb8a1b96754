"""Pins the frame and quaternion conventions of isfgrasp.frames (against scipy and by
hand) and the properties the rest of the package relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats
from scipy.spatial.transform import Rotation

from isfgrasp import _fitting_kernels
from isfgrasp.frames import (
    exp_so3,
    invert_pose,
    is_rotation,
    make_pose,
    matrix_from_quaternion_xyzw,
    quaternion_xyzw_from_matrix,
    random_rotations,
    rotate_vectors,
    skew,
    transform_points,
)

HALF = math.sqrt(0.5)
vectors = st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3).map(np.array)


def rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ------------------------------------------------------------------ quaternions


def test_quaternion_of_quarter_turn_about_z_is_xyzw() -> None:
    np.testing.assert_allclose(quaternion_xyzw_from_matrix(rz(math.pi / 2)),
                               [0.0, 0.0, HALF, HALF], atol=1e-15)
    np.testing.assert_allclose(quaternion_xyzw_from_matrix(make_pose(rz(math.pi / 2))),
                               [0.0, 0.0, HALF, HALF], atol=1e-15)  # (4, 4) accepted too


def test_quaternion_identity_and_half_turn() -> None:
    np.testing.assert_allclose(quaternion_xyzw_from_matrix(np.eye(3)), [0, 0, 0, 1])
    q = quaternion_xyzw_from_matrix(np.diag([1.0, -1.0, -1.0]))  # pi about x
    np.testing.assert_allclose(np.abs(q), [1, 0, 0, 0], atol=1e-15)


def test_quaternion_sign_has_nonnegative_w() -> None:
    """270 degrees about z is -90 degrees: (0, 0, -sqrt 1/2, sqrt 1/2), never w < 0."""
    np.testing.assert_allclose(quaternion_xyzw_from_matrix(rz(1.5 * math.pi)),
                               [0.0, 0.0, -HALF, HALF], atol=1e-15)
    R = random_rotations(np.random.default_rng(0), 200)
    assert all(quaternion_xyzw_from_matrix(r)[3] >= 0 for r in R)


@settings(derandomize=True, max_examples=100, deadline=None)
@given(r=vectors)
def test_quaternion_round_trip(r: np.ndarray) -> None:
    R = Rotation.from_rotvec(r).as_matrix()
    q = quaternion_xyzw_from_matrix(R)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    np.testing.assert_allclose(matrix_from_quaternion_xyzw(q), R, atol=1e-12)
    np.testing.assert_allclose(matrix_from_quaternion_xyzw(-q), R, atol=1e-12)


# ------------------------------------------------------------------ rotations


def test_skew_is_the_cross_product() -> None:
    v, w = np.array([0.3, -1.2, 2.0]), np.array([-0.7, 0.4, 1.1])
    np.testing.assert_allclose(skew(v) @ w, np.cross(v, w), atol=1e-15)


@settings(derandomize=True, max_examples=100, deadline=None)
@given(r=vectors)
def test_exp_so3_equals_scipy_rotvec(r: np.ndarray) -> None:
    expected = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(exp_so3(r), expected, atol=1e-12)
    np.testing.assert_allclose(_fitting_kernels.exp_so3(r), expected, atol=1e-12)


@pytest.mark.parametrize("r", [[0.0, 0.0, 0.0], [1e-13, -2e-13, 5e-14], [math.pi, 0.0, 0.0],
                               [0.0, 0.0, -math.pi / 2]])
def test_exp_so3_special_angles(r: list[float]) -> None:
    expected = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(exp_so3(r), expected, atol=1e-12)
    np.testing.assert_allclose(_fitting_kernels.exp_so3(np.array(r)), expected, atol=1e-12)


def test_exp_so3_quarter_turn_about_z_by_hand() -> None:
    np.testing.assert_allclose(exp_so3([0.0, 0.0, math.pi / 2]), rz(math.pi / 2), atol=1e-15)


def test_random_rotations_are_proper_and_uniform() -> None:
    R = random_rotations(np.random.default_rng(7), 20000)
    assert R.shape == (20000, 3, 3)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R),
                               np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert all(is_rotation(r) for r in R[:50])
    # each entry of a uniform rotation has mean 0 and variance 1/3: 6 sigma is 0.025
    assert np.abs(R.mean(axis=0)).max() < 0.025
    # the rotation angle of a uniform rotation has CDF (t - sin t) / pi on [0, pi]
    angle = Rotation.from_matrix(R).magnitude()
    assert stats.kstest(angle, lambda t: (t - np.sin(t)) / np.pi).pvalue > 1e-3
    # and the rotated axis is uniform on the sphere: z components uniform on [-1, 1]
    assert stats.kstest(R[:, 2, 2], stats.uniform(-1, 2).cdf).pvalue > 1e-3


def test_random_rotations_depend_only_on_the_generator() -> None:
    a = random_rotations(np.random.default_rng(3), 5)
    b = random_rotations(np.random.default_rng(3), 5)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, random_rotations(np.random.default_rng(4), 5))


def test_is_rotation_rejects_reflections_and_scaling() -> None:
    assert is_rotation(rz(0.3))
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))
    assert not is_rotation(1.01 * np.eye(3))


# ------------------------------------------------------------------ poses


def test_make_pose_layout() -> None:
    R, t = rz(0.4), np.array([0.1, -0.2, 0.3])
    T = make_pose(R, t)
    np.testing.assert_array_equal(T[:3, :3], R)
    np.testing.assert_array_equal(T[:3, 3], t)
    np.testing.assert_array_equal(T[3], [0, 0, 0, 1])
    np.testing.assert_array_equal(make_pose(), np.eye(4))
    # column vectors: T @ [p, 1] == R p + t
    p = np.array([0.5, 0.7, -0.1])
    np.testing.assert_allclose(transform_points(T, p[None])[0], (T @ np.append(p, 1))[:3])
    np.testing.assert_allclose(transform_points(T, p[None])[0], R @ p + t)
    np.testing.assert_allclose(rotate_vectors(T, p[None])[0], R @ p)
    np.testing.assert_allclose(rotate_vectors(R, p[None])[0], R @ p)


@settings(derandomize=True, max_examples=100, deadline=None)
@given(r1=vectors, t1=vectors, r2=vectors, t2=vectors)
def test_poses_round_trip_and_compose(r1, t1, r2, t2) -> None:
    A2B = make_pose(Rotation.from_rotvec(r1).as_matrix(), t1)
    B2C = make_pose(Rotation.from_rotvec(r2).as_matrix(), t2)
    p = np.random.default_rng(0).normal(size=(7, 3))
    np.testing.assert_allclose(invert_pose(A2B) @ A2B, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(invert_pose(A2B), np.linalg.inv(A2B), atol=1e-12)
    np.testing.assert_allclose(transform_points(invert_pose(A2B), transform_points(A2B, p)), p,
                               atol=1e-12)
    # A2C = B2C @ A2B
    np.testing.assert_allclose(transform_points(B2C @ A2B, p),
                               transform_points(B2C, transform_points(A2B, p)), atol=1e-12)
    batch = invert_pose(np.stack([A2B, B2C]))
    np.testing.assert_allclose(batch[0], invert_pose(A2B), atol=1e-15)
    np.testing.assert_allclose(batch[1], invert_pose(B2C), atol=1e-15)


def test_rotations_between_take_a_to_each_b_by_the_least_angle() -> None:
    """Each rotation maps ``a`` onto its row of ``b``, turns by the angle between them (the
    least rotation: trace = 1 + 2 cos) and is a proper rotation, also for a row equal and
    a row opposite to ``a``; the batch matches :func:`exp_so3` of axis * angle."""
    from isfgrasp.frames import axis_angle_rotations, exp_so3, rotations_between

    rng = np.random.default_rng(5)
    a = np.array([0.0, 0.6, 0.8])
    b = rng.normal(size=(200, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[0], b[1] = a, -a
    R = rotations_between(a, b)
    np.testing.assert_allclose(R @ a, b, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.trace(R, axis1=1, axis2=2), 1.0 + 2.0 * (b @ a), atol=1e-12)
    k = rng.normal(size=(50, 3))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    t = rng.uniform(0, 2 * np.pi, 50)
    want = np.stack([exp_so3(x * y) for x, y in zip(k, t, strict=True)])
    np.testing.assert_allclose(axis_angle_rotations(k, np.sin(t), np.cos(t)), want, atol=1e-12)
