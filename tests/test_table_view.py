"""The support plane in the pictures, against hand-computed traces."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from isfgrasp._table_view import draw_table_trace, table_patch, trace_coefficients


def _pose(R: np.ndarray, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_trace_of_a_table_under_the_hand() -> None:
    right, up = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    # the table z = -5 mm, gripper frame = object frame: u = -5 on the section
    a, b, k = trace_coefficients([0.0, 0.0, 2.0, 0.010], np.eye(4), np.zeros(3), right, up)
    assert (a, b) == (0.0, 1.0) and np.isclose(k, -5.0)
    # the hand turned palm down (180 degrees about x) 30 mm above the table z = 0: in the
    # gripper frame the table is z_g = +30 mm ... seen along up = +z_g it is 30 mm above
    Rx = np.diag([1.0, -1.0, -1.0])
    object2gripper = np.linalg.inv(_pose(Rx, (0.0, 0.0, 0.030)))
    a, b, k = trace_coefficients([0.0, 0.0, 1.0, 0.0], object2gripper, np.zeros(3), right,
                                 up)
    assert np.isclose(a, 0.0) and np.isclose(b, -1.0) and np.isclose(k / b, 30.0)
    # a table tilted 45 degrees about y: its trace on the x-z section has slope -1
    n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    a, b, k = trace_coefficients([*n, 0.0], np.eye(4), np.array([0.0, 0.0, 10.0]), right, up)
    assert np.isclose(a / b, 1.0) and np.isclose(k / b, -10.0)


def test_table_patch_lies_on_the_plane_under_the_box() -> None:
    plane = np.array([0.0, 0.0, 1.0, 0.002])  # z = -2 mm
    lo, hi = np.array([-10.0, 0.0, 5.0]), np.array([30.0, 20.0, 15.0])
    d = table_patch(plane, lo, hi, cells=4)
    assert np.allclose(d.vertices[:, 2], -2.0)
    assert np.allclose(d.vertices[:, :2].mean(axis=0), [10.0, 10.0])
    assert np.isclose(np.ptp(d.vertices[:, 0]), 40.0) and len(d.faces) == 2 * 16


def test_section_draws_the_trace_where_it_is() -> None:
    ax = Figure().add_subplot()
    ax.set_xlim(-20, 20)
    ax.set_ylim(-15, 15)
    right, up = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
    assert draw_table_trace(ax, *trace_coefficients([0.0, 0.0, 1.0, 0.011], np.eye(4),
                                                    np.zeros(3), right, up))
    (line,) = [ln for ln in ax.lines if ln.get_linestyle() == "--"]
    assert np.allclose(line.get_ydata(), -11.0) and np.allclose(sorted(line.get_xdata()),
                                                                [-20.0, 20.0])
    assert ax.get_ylim() == (-15.0, 15.0)
    # a table below the axes' view: nothing drawn
    ax2 = Figure().add_subplot()
    ax2.set_xlim(-20, 20)
    ax2.set_ylim(-15, 15)
    assert not draw_table_trace(ax2, *trace_coefficients([0.0, 0.0, 1.0, 0.050], np.eye(4),
                                                         np.zeros(3), right, up))
