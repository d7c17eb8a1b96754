"""What the cameras saw: free space in front of each observed surface, unknown behind it.

Each view is turned into a range image about its viewpoint (:class:`ViewDepth`): the points
are projected perspectively on the plane perpendicular to the view's mean direction, binned
into square pixels of about the points' angular spacing, and each pixel keeps the least
range (distance from the viewpoint) that fell into it. Holes one pixel wide are filled from
their neighbours, and every pixel then takes the least range of its 3 x 3 neighbourhood,
so free space ends at the nearer side of every depth edge.

For a point ``p`` the *excess* of a view is ``|p - viewpoint|`` minus the range of the
pixel it projects to: negative in front of what the camera saw (free), positive behind it
(hidden), ``+inf`` outside the image or in a pixel that saw nothing (unknown).
:class:`SeenSpace` fuses views: a point is as visible as in the view that saw it best (the
least excess).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from pykdtree.kdtree import KDTree
from scipy.ndimage import minimum_filter

__all__ = ["ViewDepth", "SeenSpace"]

Array = NDArray[np.float64]


class ViewDepth:
    """Range image of one view (see the module docstring).

    Parameters
    ----------
    points : (n, 3) float
        Every valid point of the view (the table and the background included), world frame.
    viewpoint : (3,) float
        The camera centre, world frame.
    """

    def __init__(self, points: ArrayLike, viewpoint: ArrayLike) -> None:
        pts = np.asarray(points, dtype=np.float64)
        c = np.asarray(viewpoint, dtype=np.float64)
        d = pts - c
        r = np.linalg.norm(d, axis=1)
        ok = r > 1e-9
        d, r = d[ok], r[ok]
        z = (d / r[:, None]).mean(axis=0)
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        self.viewpoint = c
        self.axes = np.stack([x, y, z])
        loc = d @ self.axes.T
        front = loc[:, 2] > 1e-9
        loc, r = loc[front], r[front]
        uv = loc[:, :2] / loc[:, 2:3]
        rng = np.random.default_rng(0)
        probe = uv[rng.choice(len(uv), size=min(len(uv), 4000), replace=False)]
        dist, _ = KDTree(np.ascontiguousarray(uv)).query(np.ascontiguousarray(probe), k=2)
        nn = np.asarray(dist)[:, 1]
        nn = nn[nn > 0]
        self.pitch = float(1.25 * np.median(nn)) if len(nn) else 1e-3
        self.lo = uv.min(axis=0) - self.pitch
        shape = np.ceil((uv.max(axis=0) + self.pitch - self.lo) / self.pitch).astype(np.int64) + 1
        if shape.prod() > 4e7:  # sparse outliers far apart: cap the image size
            self.pitch *= float(np.sqrt(shape.prod() / 4e7))
            shape = np.ceil((uv.max(axis=0) + self.pitch - self.lo) / self.pitch).astype(
                np.int64) + 1
        self.shape = (int(shape[0]), int(shape[1]))
        ij = np.floor((uv - self.lo) / self.pitch).astype(np.int64)
        flat = ij[:, 0] * self.shape[1] + ij[:, 1]
        order = np.argsort(flat, kind="stable")
        flat_s, r_s = flat[order], r[order]
        first = np.flatnonzero(np.r_[True, flat_s[1:] != flat_s[:-1]])
        img = np.full(self.shape[0] * self.shape[1], np.inf)
        img[flat_s[first]] = np.minimum.reduceat(r_s, first)
        img = img.reshape(self.shape)
        filled = np.where(np.isinf(img), minimum_filter(img, size=3, mode="constant",
                                                        cval=np.inf), img)
        self.range = minimum_filter(filled, size=3, mode="constant", cval=np.inf)

    def excess(self, points: ArrayLike) -> Array:
        """Per point: its range minus the range seen along its pixel (see the module
        docstring); ``+inf`` where unknown."""
        p = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        out = np.empty(len(p))
        _excess(p, self.viewpoint, self.axes, self.lo, self.pitch, self.range, out)
        return out


    def shows(self, points: ArrayLike) -> NDArray[np.bool_]:
        """Per point: whether it projects into a pixel that saw a surface (inside the
        image, finite range). A point of the part projects inside its outline, so where the
        view shows the whole part (a segmented cloud) a point outside it is not the part's."""
        return np.isfinite(self.excess(points))


@numba.njit(cache=True)
def _excess(p, c, axes, lo, pitch, img, out):  # type: ignore[no-untyped-def]
    h, w = img.shape
    for i in range(len(p)):
        dx, dy, dz = p[i, 0] - c[0], p[i, 1] - c[1], p[i, 2] - c[2]
        lz = axes[2, 0] * dx + axes[2, 1] * dy + axes[2, 2] * dz
        out[i] = np.inf
        if lz <= 1e-9:
            continue
        u = (axes[0, 0] * dx + axes[0, 1] * dy + axes[0, 2] * dz) / lz
        v = (axes[1, 0] * dx + axes[1, 1] * dy + axes[1, 2] * dz) / lz
        a = int(np.floor((u - lo[0]) / pitch))
        b = int(np.floor((v - lo[1]) / pitch))
        if a < 0 or a >= h or b < 0 or b >= w:
            continue
        seen = img[a, b]
        if np.isfinite(seen):
            out[i] = np.sqrt(dx * dx + dy * dy + dz * dz) - seen


class SeenSpace:
    """Free space seen by any of several views (see the module docstring)."""

    def __init__(self, views: Sequence[ViewDepth]) -> None:
        self.views = list(views)

    def excess(self, points: ArrayLike) -> Array:
        """Least excess over the views (``+inf`` with no view, or unknown in all)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not self.views:
            return np.full(len(p), np.inf)
        return np.min(np.stack([v.excess(p) for v in self.views]), axis=0)

    def free(self, points: ArrayLike, *, tolerance: float) -> NDArray[np.bool_]:
        """Points more than ``tolerance`` in front of a seen surface in some view."""
        return self.excess(points) < -tolerance

    def hidden(self, points: ArrayLike, *, tolerance: float) -> NDArray[np.bool_]:
        """Points no view saw free space at: more than ``tolerance`` behind every view's
        surface, or unknown."""
        return self.excess(points) > tolerance
