"""Forward kinematics of a gripper as flat arrays, shared by Python and compiled code.

A :class:`KinematicTable` stores, for every link, the serial chain of joints from the base
link to that link. URDF semantics: the pose of a child link in its parent's frame is
``origin @ motion(axis, value)``, where ``motion`` translates by ``value * axis``
(prismatic) or rotates by ``value`` radians about ``axis`` (revolute/continuous), both in
the joint frame. A mimic joint's value is ``multiplier * q[actuated] + offset``; chains of
mimics are resolved to their actuated root when the table is built, and an actuated joint
itself has multiplier 1 and offset 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from llvmlite import ir
from numba import types as nbtypes
from numba.extending import intrinsic
from numpy.typing import NDArray

JOINT_FIXED = 0
JOINT_PRISMATIC = 1
JOINT_REVOLUTE = 2

Array = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class KinematicTable:
    """Flattened serial chains from the base link to every link.

    Attributes
    ----------
    link_names : tuple of str
        Every link, the base link first.
    actuated_names : tuple of str
        Actuated (non-fixed, non-mimic) joints, the order of joint vectors ``q``.
    lower, upper : (k,) float
        Limits of the actuated joints (metres or radians).
    origins : (J, 4, 4) float
        Joint origin (parent link frame -> joint frame at zero motion) of each chain entry.
    axes : (J, 3) float
        Unit joint axis in the joint frame.
    types : (J,) int
        ``JOINT_FIXED``, ``JOINT_PRISMATIC`` or ``JOINT_REVOLUTE``.
    actuated : (J,) int
        Index into ``q`` of the joint driving this entry, ``-1`` for fixed joints.
    multiplier, offset : (J,) float
        Joint value is ``multiplier * q[actuated] + offset``.
    chain_start : (n_links + 1,) int
        Link ``i`` has the chain ``chain_start[i]:chain_start[i + 1]`` (base to link).
    entry_names : tuple of str
        URDF name of the joint of each chain entry (empty when not known).
    """

    link_names: tuple[str, ...]
    actuated_names: tuple[str, ...]
    lower: Array
    upper: Array
    origins: Array
    axes: Array
    types: IntArray
    actuated: IntArray
    multiplier: Array
    offset: Array
    chain_start: IntArray
    entry_names: tuple[str, ...] = ()

    def link_index(self, name: str) -> int:
        return self.link_names.index(name)

    @property
    def n_actuated(self) -> int:
        return len(self.actuated_names)

    def link_poses(self, q: NDArray[np.float64]) -> Array:
        """``(n_links, 4, 4)`` poses link2base at joint values ``q`` (k,)."""
        q = np.asarray(q, dtype=np.float64)
        out = np.empty((len(self.link_names), 4, 4))
        for i in range(len(self.link_names)):
            out[i] = chain_pose(
                self.origins, self.axes, self.types, self.actuated, self.multiplier,
                self.offset, self.chain_start[i], self.chain_start[i + 1], q,
            )
        return out

    def point_jacobian(self, link: int, q: NDArray[np.float64], points_link: Array) -> Array:
        """``(n, 3, k)`` derivative of base-frame positions of link points w.r.t. ``q``."""
        q = np.asarray(q, dtype=np.float64)
        pts = np.ascontiguousarray(points_link, dtype=np.float64)
        J = np.zeros((len(pts), 3, self.n_actuated))
        chain_jacobian(
            self.origins, self.axes, self.types, self.actuated, self.multiplier, self.offset,
            self.chain_start[link], self.chain_start[link + 1], q, pts, J,
        )
        return J


@intrinsic
def _fma(typingctx, a, b, c):  # type: ignore[no-untyped-def]
    """``a * b + c`` rounded once (LLVM's ``fma``)."""
    sig = nbtypes.float64(nbtypes.float64, nbtypes.float64, nbtypes.float64)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()] * 3)
        fn = builder.module.declare_intrinsic("llvm.fma", [ir.DoubleType()], fnty)
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True)
def matmul(A, B):  # type: ignore[no-untyped-def]
    """``A @ B`` for the small matrices of the kernels, without a BLAS call (whose cost
    dominates at 4 x 4). Each entry accumulates ``A[i, k] * B[k, j]`` over ``k`` in order
    with fused multiply-adds from 0, as OpenBLAS' gemm kernels do, so the results are
    those of ``@`` bit for bit (checked on random matrices of 1 to 6 rows in the tests)."""
    n = A.shape[0]
    m = B.shape[1]
    C = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(A.shape[1]):
                s = _fma(A[i, k], B[k, j], s)
            C[i, j] = s
    return C


@numba.njit(cache=True)
def _motion(axis: Array, jtype: int, value: float) -> Array:
    M = np.eye(4)
    if jtype == JOINT_PRISMATIC:
        M[0, 3] = axis[0] * value
        M[1, 3] = axis[1] * value
        M[2, 3] = axis[2] * value
    elif jtype == JOINT_REVOLUTE:
        x, y, z = axis[0], axis[1], axis[2]
        c = np.cos(value)
        s = np.sin(value)
        C = 1.0 - c
        M[0, 0] = c + x * x * C
        M[0, 1] = x * y * C - z * s
        M[0, 2] = x * z * C + y * s
        M[1, 0] = y * x * C + z * s
        M[1, 1] = c + y * y * C
        M[1, 2] = y * z * C - x * s
        M[2, 0] = z * x * C - y * s
        M[2, 1] = z * y * C + x * s
        M[2, 2] = c + z * z * C
    return M


@numba.njit(cache=True)
def chain_pose(  # type: ignore[no-untyped-def]
    origins, axes, types, actuated, multiplier, offset, start, end, q
):
    """Pose link2base of the chain ``start:end`` at joint values ``q``."""
    T = np.eye(4)
    for j in range(start, end):
        value = 0.0
        if actuated[j] >= 0:
            value = multiplier[j] * q[actuated[j]] + offset[j]
        T = matmul(matmul(T, origins[j]), _motion(axes[j], types[j], value))
    return T


@numba.njit(cache=True)
def chain_jacobian(  # type: ignore[no-untyped-def]
    origins, axes, types, actuated, multiplier, offset, start, end, q, pts, out
):
    """Accumulate into ``out`` (n, 3, k) the Jacobian of link points ``pts`` (n, 3)."""
    T = np.eye(4)
    link_pose = chain_pose(origins, axes, types, actuated, multiplier, offset, start, end, q)
    n = pts.shape[0]
    world = np.empty((n, 3))
    for i in range(n):
        for r in range(3):
            world[i, r] = (
                link_pose[r, 0] * pts[i, 0] + link_pose[r, 1] * pts[i, 1]
                + link_pose[r, 2] * pts[i, 2] + link_pose[r, 3]
            )
    for j in range(start, end):
        value = 0.0
        if actuated[j] >= 0:
            value = multiplier[j] * q[actuated[j]] + offset[j]
        Tj = matmul(T, origins[j])  # joint frame in base, before its own motion
        a = np.empty(3)  # Tj[:3, :3] @ axes[j], written out: a strided view
        for r in range(3):
            a[r] = Tj[r, 0] * axes[j, 0] + Tj[r, 1] * axes[j, 1] + Tj[r, 2] * axes[j, 2]
        k = actuated[j]
        if k >= 0 and types[j] != JOINT_FIXED:
            m = multiplier[j]
            for i in range(n):
                if types[j] == JOINT_PRISMATIC:
                    d0, d1, d2 = a[0], a[1], a[2]
                else:
                    rx = world[i, 0] - Tj[0, 3]
                    ry = world[i, 1] - Tj[1, 3]
                    rz = world[i, 2] - Tj[2, 3]
                    d0 = a[1] * rz - a[2] * ry
                    d1 = a[2] * rx - a[0] * rz
                    d2 = a[0] * ry - a[1] * rx
                out[i, 0, k] += m * d0
                out[i, 1, k] += m * d1
                out[i, 2, k] += m * d2
        T = matmul(Tj, _motion(axes[j], types[j], value))
    return out
