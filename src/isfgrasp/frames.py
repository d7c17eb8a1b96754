"""Frame and rotation helpers.

Conventions, used everywhere in isfgrasp:

- Poses are ``(4, 4)`` float64 homogeneous matrices acting on column vectors; the
  translation is ``T[:3, 3]``. A pose named ``A2B`` maps coordinates in frame A to
  coordinates in frame B, so ``A2C = B2C @ A2B``.
- Batches of poses are ``(k, 4, 4)``; points and normals are ``(n, 3)``.
- Rotation vectors (axis * angle, radians) map to rotations with the exponential map
  :func:`exp_so3`; small updates are applied on the left: ``R <- exp(r) @ R``.
- Quaternions appear only at I/O boundaries, in ``(x, y, z, w)`` order, the order of
  ROS and of ``scipy.spatial.transform.Rotation.as_quat()``; the sign is chosen with
  ``w >= 0``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "skew",
    "exp_so3",
    "axis_angle_rotations",
    "rotations_between",
    "make_pose",
    "invert_pose",
    "transform_points",
    "rotate_vectors",
    "quaternion_xyzw_from_matrix",
    "matrix_from_quaternion_xyzw",
    "random_rotations",
    "is_rotation",
]

Array = NDArray[np.float64]


def skew(v: ArrayLike) -> Array:
    """Skew-symmetric matrix ``[v]x`` with ``[v]x @ w == cross(v, w)``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp_so3(r: ArrayLike) -> Array:
    """Rotation matrix of the rotation vector ``r`` (radians), by Rodrigues' formula."""
    r = np.asarray(r, dtype=np.float64)
    theta = float(np.linalg.norm(r))
    K = skew(r)
    if theta < 1e-12:
        return np.eye(3) + K
    a = np.sin(theta) / theta
    b = (1.0 - np.cos(theta)) / theta**2
    return np.eye(3) + a * K + b * (K @ K)


def axis_angle_rotations(axes: Array, sin: Array, cos: Array) -> Array:
    """Rotations ``(n, 3, 3)`` about unit ``axes`` (n, 3) by the angles whose sines and
    cosines are given: :func:`exp_so3` of ``axes * angle`` for many at once."""
    k = np.asarray(axes, dtype=np.float64)
    K = np.zeros((len(k), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return np.asarray(np.eye(3) + np.asarray(sin)[:, None, None] * K
                      + (1.0 - np.asarray(cos))[:, None, None] * (K @ K))


def rotations_between(a: ArrayLike, b: ArrayLike) -> Array:
    """The least rotations ``(n, 3, 3)`` taking unit ``a`` (3,) to each unit row of ``b``
    (n, 3); a half turn about an axis across ``a`` where a row points the opposite way."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    v = np.cross(a, b)
    s = np.linalg.norm(v, axis=1)
    c = np.clip(b @ a, -1.0, 1.0)
    ok = s >= 1e-12
    out = np.empty((len(b), 3, 3))
    out[ok] = axis_angle_rotations(v[ok] / s[ok, None], s[ok], c[ok])
    if not ok.all():
        p = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(p) < 1e-6:
            p = np.cross(a, [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        out[~ok] = np.where((c[~ok] > 0)[:, None, None], np.eye(3),
                            2.0 * np.outer(p, p) - np.eye(3))
    return out


def make_pose(rotation: ArrayLike | None = None, translation: ArrayLike | None = None) -> Array:
    """``(4, 4)`` pose from a ``(3, 3)`` rotation and a ``(3,)`` translation."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = np.asarray(rotation, dtype=np.float64)
    if translation is not None:
        T[:3, 3] = np.asarray(translation, dtype=np.float64)
    return T


def invert_pose(T: ArrayLike) -> Array:
    """Inverse of a rigid pose (or a batch ``(k, 4, 4)``)."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: ArrayLike, points: ArrayLike) -> Array:
    """Apply pose ``T`` (4, 4) to points ``(n, 3)``."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def rotate_vectors(T: ArrayLike, vectors: ArrayLike) -> Array:
    """Apply the rotation part of ``T`` (4, 4) or ``R`` (3, 3) to vectors ``(n, 3)``."""
    M = np.asarray(T, dtype=np.float64)[:3, :3]
    return np.asarray(vectors, dtype=np.float64) @ M.T


def quaternion_xyzw_from_matrix(T: ArrayLike) -> Array:
    """Unit quaternion ``(x, y, z, w)``, ``w >= 0``, of the rotation part of ``T``."""
    from scipy.spatial.transform import Rotation

    M = np.asarray(T, dtype=np.float64)[:3, :3]
    q = Rotation.from_matrix(M).as_quat()
    return -q if q[3] < 0 else q


def matrix_from_quaternion_xyzw(q: ArrayLike) -> Array:
    """``(3, 3)`` rotation matrix of a quaternion in ``(x, y, z, w)`` order."""
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix())


def random_rotations(rng: np.random.Generator, n: int) -> Array:
    """``(n, 3, 3)`` rotations drawn uniformly from SO(3) (Shoemake's method)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    x = a * np.sin(2 * np.pi * u2)
    y = a * np.cos(2 * np.pi * u2)
    z = b * np.sin(2 * np.pi * u3)
    w = b * np.cos(2 * np.pi * u3)
    R = np.empty((n, 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - z * w)
    R[:, 0, 2] = 2 * (x * z + y * w)
    R[:, 1, 0] = 2 * (x * y + z * w)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - x * w)
    R[:, 2, 0] = 2 * (x * z - y * w)
    R[:, 2, 1] = 2 * (y * z + x * w)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def is_rotation(R: ArrayLike, tol: float = 1e-6) -> bool:
    """Whether ``R`` (3, 3) is a proper rotation: orthonormal with determinant +1."""
    R = np.asarray(R, dtype=np.float64)
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol
    )
