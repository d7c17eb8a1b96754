"""The closing push (isfgrasp.closing) against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from isfgrasp.closing import push_lean, pushes_sideways
from isfgrasp.hold import Contacts


def _finger(closing: np.ndarray, inward: np.ndarray, n: int = 5) -> tuple:
    """``n`` contacts whose inward normal is ``inward`` on a finger closing along
    ``closing`` (one joint)."""
    pts = np.random.default_rng(0).normal(scale=0.002, size=(n, 3))
    nrm = np.tile(-inward / np.linalg.norm(inward), (n, 1))
    vel = np.tile(closing[None, :, None], (n, 1, 1))
    return pts, nrm, vel


def _contacts(*fingers) -> Contacts:
    return Contacts([f[0] for f in fingers], [f[1] for f in fingers],
                    [f[2] for f in fingers], np.ones(1))


@pytest.mark.parametrize("lean_deg, tilt_deg", [(0.0, 0.0), (15.0, 0.0), (35.0, 0.0),
                                                (35.0, 50.0), (120.0, -20.0)])
def test_the_lean_is_the_angle_in_the_tables_plane(lean_deg, tilt_deg) -> None:
    """Closing along +y on a table z = 0: an inward normal turned by ``lean`` about z and
    tilted by ``tilt`` out of the table's plane leans by ``lean`` (the tilt presses the
    part into the table or lifts it; it does not push it sideways)."""
    a, t = math.radians(lean_deg), math.radians(tilt_deg)
    inward = np.array([math.sin(a) * math.cos(t), math.cos(a) * math.cos(t), math.sin(t)])
    straight = _finger(np.array([0.0, -1.0, 0.0]), np.array([0.0, -1.0, 0.0]))
    leaning = _finger(np.array([0.0, 1.0, 0.0]), inward)
    c = _contacts(straight, leaning)
    lean = np.degrees(push_lean(c, np.array([0.0, 0.0, 1.0])))
    assert lean == pytest.approx([0.0, lean_deg], abs=1e-6)
    # the friction angle of mu = 0.5 is 26.57 degrees
    assert pushes_sideways(c, np.array([0.0, 0.0, 1.0]), 0.5) == (lean_deg > 26.57)
    if lean_deg < 90.0:  # a friction cone just wider than the lean pushes it straight
        assert not pushes_sideways(c, np.array([0.0, 0.0, 1.0]), 1.01 * math.tan(a) + 1e-9)


def test_a_finger_closing_along_the_tables_normal_or_without_contacts_leans_zero() -> None:
    down = _finger(np.array([0.0, 0.0, -1.0]), np.array([0.3, 0.0, -1.0]))
    empty = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 1)))
    assert push_lean(_contacts(down, empty), np.array([0.0, 0.0, 2.0])).tolist() == [0.0, 0.0]
