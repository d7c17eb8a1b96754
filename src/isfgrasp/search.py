"""Where the planner spends its ISF starts beyond the paper's uniform random orientation.

Three kinds of start, all inside the cluster that Alg. 3's regret (learning from the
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
- **Matched starts** (:func:`matched_starts`). The fingers turned about a candidate axis
  of the part near the cluster (its local principal axes, and the direction along which
  its normals vary least) to where their contact normals meet the part's normals head on
  most: the histograms of both normals' angles about the axis overlap most. This is the
  turn that sets a box's edge into a V, which a random orientation rarely draws.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .frames import exp_so3

if TYPE_CHECKING:
    from .gripper import Gripper

__all__ = ["patch_axis", "local_axes", "aligned_rotations", "perturbed_start",
           "finger_normal_angles", "matched_starts", "matched_rotation"]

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
    return _principal_axes(points[_near(points, centre, radius)])


def _principal_axes(points: Array) -> Array:
    """``(3, 3)`` principal axes (columns, major first) of ``points``."""
    x = points - points.mean(axis=0)
    _, v = np.linalg.eigh(x.T @ x)
    return np.asarray(v[:, ::-1])


def _near(points: Array, centre: Array, radius: float) -> NDArray[np.int64]:
    """Indices of the samples within ``radius`` of ``centre`` (at least the 20 nearest)."""
    d = np.sqrt(np.einsum("ij,ij->i", points - centre, points - centre))
    near = np.flatnonzero(d <= radius)
    return near if len(near) >= 20 else np.argsort(d)[:20]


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


def finger_normal_angles(gripper: Gripper, q: Array, closing: Array, patch: Array
                         ) -> tuple[Array, Array]:
    """Every finger's contact normals in the base frame as angles about ``patch``, measured
    from ``closing`` towards ``patch x closing``, with weights ``1 - (n . patch)^2`` (how
    much of each normal lies across the patch axis)."""
    third = np.cross(patch, closing)
    poses = gripper.table.link_poses(q)
    ang, wt = [], []
    for f in gripper.fingers:
        n = np.asarray(f.normals) @ poses[f.link_index][:3, :3].T
        ang.append(np.arctan2(n @ third, n @ closing))
        wt.append(np.clip(1.0 - (n @ patch) ** 2, 0.0, 1.0))
    return np.concatenate(ang), np.concatenate(wt)


def _angle_histogram(angles: Array, weights: Array, bins: int) -> Array:
    idx = np.floor(np.mod(angles, 2 * np.pi) / (2 * np.pi) * bins).astype(np.int64) % bins
    h = np.bincount(idx, weights=weights, minlength=bins)
    return np.asarray(h / max(float(weights.sum()), 1e-12))


def _smooth(h: Array) -> Array:
    return np.asarray(0.5 * h + 0.25 * (np.roll(h, 1) + np.roll(h, -1)))


def matched_starts(points: Array, normals: Array, centre: Array, radius: float,
                   finger_angles: Array, finger_weights: Array, *, bins: int = 72
                   ) -> list[tuple[float, Array, Array, Array]]:
    """Orientations that set the fingers' normals against the part's near ``centre``.

    For each candidate axis (the three principal axes of the samples within ``radius``
    and the direction along which their normals vary least, both signs), the samples in
    the slab across that axis through ``centre`` (half-width ``radius / 2``, within
    ``2 radius`` of the axis line) give a histogram of their normals' angles about it;
    it is compared with the histogram of the fingers' normal angles (turned by pi: a finger
    normal meets the surface normal head on) at every turn about the axis by their
    intersection (the share of the fingers' normals that find surface normals in their
    bin; a uniform spread, as on a cylinder along its axis, matches a groove's arc, two
    spikes, as across it, do not). Returned: ``(score, axis, closing direction, middle)``
    per axis, the closing direction at the peak and the slab's centroid
    moved along the axis to ``centre``, best first; ``score`` is that intersection at the
    peak (both histograms smoothed over neighbouring bins), 0 to 1."""
    near = _near(points, centre, radius)
    v = _principal_axes(points[near])  # as local_axes, with the neighbours used below
    nn = normals[near]
    _, vn = np.linalg.eigh(nn.T @ nn)
    axes = [v[:, 0], v[:, 1], v[:, 2], vn[:, 0]]
    hf = _smooth(_angle_histogram(finger_angles + np.pi, finger_weights, bins))
    turns = (np.arange(bins)[:, None] + np.arange(bins)[None, :]) % bins  # [k, j] = j + k
    rel = points - centre
    rel2 = np.einsum("ij,ij->i", rel, rel)
    out: list[tuple[float, Array, Array, Array]] = []
    for a0 in axes:
        for s in (1.0, -1.0):
            a = s * a0 / np.linalg.norm(a0)
            along = rel @ a
            slab = (np.abs(along) <= 0.5 * radius) & (rel2 - along**2 <= 4 * radius**2)
            if slab.sum() < 20:
                continue
            u = np.cross(a, [1.0, 0.0, 0.0])
            if np.linalg.norm(u) < 0.3:
                u = np.cross(a, [0.0, 1.0, 0.0])
            u /= np.linalg.norm(u)
            w_ = np.cross(a, u)
            n = normals[slab]
            th = np.arctan2(n @ w_, n @ u)
            hs = _smooth(_angle_histogram(th, np.clip(1.0 - (n @ a) ** 2, 0.0, 1.0), bins))
            # overlap[k]: histogram intersection of the fingers turned by k bins
            overlap = np.minimum(hf[None, :], hs[turns]).sum(axis=1)
            k = int(np.argmax(overlap))
            phi = 2 * np.pi * k / bins
            closing_dir = np.cos(phi) * u + np.sin(phi) * w_
            middle = points[slab].mean(axis=0)
            middle = middle + a * ((centre - middle) @ a)
            out.append((float(overlap[k]), a, closing_dir, middle))
    out.sort(key=lambda t: -t[0])
    return out


def matched_rotation(axis: Array, closing_dir: Array, closing: Array, patch: Array) -> Array:
    """``(3, 3)`` base-to-object rotation taking ``patch`` onto ``axis`` and ``closing``
    onto ``closing_dir`` (both unit, perpendicular)."""
    base = np.stack([patch, closing, np.cross(patch, closing)], axis=1)
    tgt = np.stack([axis, closing_dir, np.cross(axis, closing_dir)], axis=1)
    return np.asarray(tgt @ base.T)
