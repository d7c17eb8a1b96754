"""Guided sampling of ISF starts (paper Alg. 3).

The object's surface samples are split into ``K`` clusters by k-means; each cluster centre
is a candidate start position. Every sample picks the centre of least average regret
(ties to the lowest index), a uniformly random orientation, runs ISF and a collision
check, and updates that centre's regret::

    regret[k] <- (regret[k] * trials[k] + error) / (trials[k] + 1)
    regret[k] <- (1 + gamma * collided) * regret[k]
    trials[k] <- trials[k] + 1
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.vq import kmeans2

from .errors import InputError

__all__ = ["kmeans_centres", "RegretSampler", "start_pose"]

Array = NDArray[np.float64]


def kmeans_centres(points: Array, k: int, *, seed: int | np.random.Generator = 0) -> Array:
    """``(k, 3)`` k-means centres of ``points`` (k-means++ start, seeded)."""
    p = np.asarray(points, dtype=np.float64)
    if not 1 <= k <= len(p):
        raise InputError(f"cannot make {k} clusters from {len(p)} points",
                         field="clusters", fix="use 1 <= clusters <= number of object points")
    rng = np.random.default_rng(seed)
    # iterate to the fixed point: each centre is the mean of its cluster
    centres, labels = kmeans2(p, k, iter=300, minit="++", seed=rng)
    # an empty cluster keeps its seed, which may lie off the surface: move it to a point
    for j in range(k):
        if not np.any(labels == j):
            centres[j] = p[np.argmin(np.linalg.norm(p - centres[j], axis=1))]
    return np.asarray(centres, dtype=np.float64)


@dataclass
class RegretSampler:
    """Average-regret choice among start centres (paper Alg. 3).

    Attributes
    ----------
    centres : (K, 3) float
        Candidate start positions, object frame.
    gamma : float
        Collision penalty factor (paper: 0.2).
    """

    centres: Array
    gamma: float = 0.2
    regret: Array = field(init=False)
    trials: NDArray[np.int64] = field(init=False)

    def __post_init__(self) -> None:
        self.centres = np.asarray(self.centres, dtype=np.float64)
        self.regret = np.zeros(len(self.centres))
        self.trials = np.zeros(len(self.centres), dtype=np.int64)

    def choose(self) -> int:
        """Index of the centre with the least average regret."""
        return int(np.argmin(self.regret))

    def update(self, k: int, error: float, collided: bool) -> None:
        """Fold one ISF result (error in metres, collision flag) into centre ``k``."""
        r = (self.regret[k] * self.trials[k] + error) / (self.trials[k] + 1)
        self.regret[k] = (1.0 + self.gamma * float(collided)) * r
        self.trials[k] += 1


def start_pose(centre: Array, rotation: Array, contact_centre: Array) -> Array:
    """gripper2object placing the gripper's contact centre (base frame) on ``centre``."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = np.asarray(centre) - rotation @ np.asarray(contact_centre)
    return T

