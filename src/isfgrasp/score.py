"""The contact score: how well the whole of every finger's patch mates with the part at the
grasp the file reports (the settled pose and joints).

Every finger sample ``p`` (ISF's finest level, outward normal ``n_p``) is matched to its
nearest object sample ``q`` (outward normal ``n_q``); its residual is the distance of ``p``
from where it should sit, ``clearance`` in front of the tangent plane at ``q``::

    r = min(| (p - q) . n_q - clearance |, truncation)

A sample with no object sample within ``truncation + surfel radius`` of it, or whose
normal cannot face the object's (``n_p . n_q > normal_cos``), counts at the truncation.
Nothing is filtered out, so a grasp cannot score well by keeping few pairs: a finger that
touches with a tenth of its patch scores nine tenths of the truncation. The score is the
mean of ``r`` over all samples of all fingers (metres); the per-finger means come with it.
Moving one finger clear of the part raises the score by the truncation times the share of
the samples it carries that were in contact.

The planner uses this one score for the regret of the guided sampling (paper Alg. 3),
for ranking, and writes it to the file as ``contact_score_mm``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import _fitting_kernels as _kernels

if TYPE_CHECKING:
    from .fitting import FingerSet, ObjectIndex
    from .gripper import Gripper

__all__ = ["ContactScore", "contact_score"]

Array = NDArray[np.float64]
K: Any = _kernels


@dataclass(frozen=True, eq=False)
class ContactScore:
    """``score`` (m): mean truncated residual over every finger sample; ``per_finger``
    (F,) the same per finger (m); ``in_contact`` (F,) the fraction of each finger's
    samples below the truncation."""

    score: float
    per_finger: Array
    in_contact: Array


def contact_score(index: ObjectIndex, gripper: Gripper, fingers: FingerSet,
                  gripper2object: Array, q: Array, *, truncation: float,
                  clearance: float = 0.0, normal_cos: float = 0.0) -> ContactScore:
    """The contact score of the gripper at ``gripper2object`` with joints ``q`` (module
    docstring). ``truncation`` and ``clearance`` in metres."""
    from .fitting import _kin

    n = len(fingers.points)
    sel = np.ascontiguousarray(np.stack([np.arange(n), fingers.finger_of_row], axis=1))
    pw = np.empty((n, 3))
    npw = np.empty((n, 3))
    K.pose_fingers(np.ascontiguousarray(gripper2object, np.float64),
                   np.ascontiguousarray(q, np.float64), *_kin(gripper), fingers.finger_links,
                   fingers.points, fingers.normals, sel, pw, npw)
    idx, dist = index.grid.query(pw, index.points)
    qn = index.normals[idx]
    r = np.abs(np.einsum("ij,ij->i", pw - index.points[idx], qn) - clearance)
    facing = np.einsum("ij,ij->i", npw, qn) <= normal_cos
    near = dist <= truncation + index.surfel_radius
    r = np.where(facing & near, np.minimum(r, truncation), truncation)
    F = len(fingers.finger_links)
    counts = np.bincount(fingers.finger_of_row, minlength=F).astype(np.float64)
    per = np.bincount(fingers.finger_of_row, weights=r, minlength=F) / np.maximum(counts, 1)
    inside = np.bincount(fingers.finger_of_row, weights=(r < truncation).astype(np.float64),
                         minlength=F) / np.maximum(counts, 1)
    return ContactScore(float(r.mean()), per, inside)
