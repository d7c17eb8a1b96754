"""Where the planner spends its ISF starts beyond the paper's uniform random orientation.

Two kinds of start, both inside the cluster that Alg. 3's regret (learning from the
contact score) picks:

- **Axis-aligned orientations.** A shaped finger mates where the part's local shape runs
  the way the patch does: a groove along a rod, a V-block across an edge. The patch axis
  of a two-finger gripper is the direction in which its contact normals vary least (the
  axis of a groove or V), or, for a flat pad, its longest extent, both across the closing
  axis. Around a cluster centre the part's local principal axes come from the covariance
  of the surface samples within a radius. The candidates turn the patch axis onto the
  major local axis and the closing axis onto one of the two others, with both signs
  (8 rotations), each turned about the closing axis by a small random angle.
- **Local starts around the best grasps.** Once a cluster has produced a grasp that
  touches with every finger, later starts in that cluster begin from that grasp's pose
  moved a little (a rotation about the closing axis and the approach axis, a shift along
  the patch axis), the jaw reopened: ISF is local, and the good fits are narrow.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .frames import exp_so3

if TYPE_CHECKING:
    from .gripper import Gripper

__all__ = ["patch_axis", "local_axes", "aligned_rotations", "perturbed_start"]

Array = NDArray[np.float64]


def patch_axis(gripper: Gripper, q: Array) -> Array | None:
    """``(3,)`` unit axis of finger 0's patch in the base frame, across the closing axis
    (module docstring); None for grippers without two fingers."""
    if len(gripper.fingers) != 2:
        return None
    c = gripper.closing_axis(q)
    f = gripper.fingers[0]
    R = gripper.table.link_poses(q)[f.link_index][:3, :3]
    n = np.asarray(f.normals) @ R.T
    p = np.asarray(f.points) @ R.T
    P = np.eye(3) - np.outer(c, c)
    w, v = np.linalg.eigh(P @ (n.T @ n) @ P + 1e-12 * np.outer(c, c))
    # the two eigen directions across c: w sorted ascending; c itself has ~0 weight
    across = [v[:, i] for i in range(3) if abs(v[:, i] @ c) < 0.5]
    lam = [float(w[i]) for i in range(3) if abs(v[:, i] @ c) < 0.5]
    if len(across) == 2 and lam[0] < 0.5 * lam[1]:
        axis = across[0]
    else:
        d = (p - p.mean(axis=0)) @ P
        wp, vp = np.linalg.eigh(d.T @ d)
        axis = vp[:, -1]
    axis = P @ axis
    return np.asarray(axis / np.linalg.norm(axis))


def local_axes(points: Array, centre: Array, radius: float) -> Array:
    """``(3, 3)`` principal axes (columns, major first) of the samples within ``radius``
    of ``centre`` (at least the 20 nearest)."""
    d = np.linalg.norm(points - centre, axis=1)
    near = d <= radius
    if near.sum() < 20:
        near = np.argsort(d)[:20]
    x = points[near] - points[near].mean(axis=0)
    w, v = np.linalg.eigh(x.T @ x)
    return np.asarray(v[:, ::-1])


def aligned_rotations(axes: Array, closing: Array, patch: Array, rng: np.random.Generator,
                      *, jitter_deg: float = 10.0) -> Array:
    """``(8, 3, 3)`` base-to-object rotations taking ``patch`` onto +-the major axis and
    ``closing`` onto +-the second or third axis, each turned about the closing axis by a
    random angle of up to ``jitter_deg``."""
    third = np.cross(patch, closing)
    base = np.stack([patch, closing, third], axis=1)  # columns in the base frame
    out = []
    for j in (1, 2):
        for s1 in (1.0, -1.0):
            for s2 in (1.0, -1.0):
                e1 = s1 * axes[:, 0]
                e2 = s2 * axes[:, j]
                tgt = np.stack([e1, e2, np.cross(e1, e2)], axis=1)  # right-handed
                R = tgt @ base.T
                ang = np.radians(jitter_deg) * (2.0 * rng.random() - 1.0)
                out.append(exp_so3(e2 * ang) @ R)
    return np.array(out)


def perturbed_start(gripper2object: Array, closing: Array, patch: Array, centre: Array,
                    rng: np.random.Generator, *, angle_deg: float = 15.0,
                    shift: float = 0.003) -> Array:
    """The pose ``gripper2object`` turned about its closing axis and its approach axis
    through its contact centre ``centre`` (object frame) by normal random angles of
    ``angle_deg`` and ``angle_deg / 2`` and shifted along its patch axis by a normal
    random distance of ``shift`` (metres)."""
    T = np.array(gripper2object, dtype=np.float64)
    R = T[:3, :3]
    c, a = R @ closing, R @ patch
    b = np.cross(c, a)
    M = (exp_so3(c * np.radians(angle_deg) * rng.standard_normal())
         @ exp_so3(b * np.radians(angle_deg / 2) * rng.standard_normal()))
    out = np.eye(4)
    out[:3, :3] = M @ R
    out[:3, 3] = M @ (T[:3, 3] - centre) + centre + a * shift * rng.standard_normal()
    return out
