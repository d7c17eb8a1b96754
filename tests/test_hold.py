"""The hold prediction against closed forms and against an independent LP solver."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog

from isfgrasp._simplex import simplex
from isfgrasp.hold import (
    Contacts,
    _edge_wrenches,
    _unit_grip_highs,
    gravity_directions,
    mass_properties,
    required_grip_force,
)

MU = 0.5


def jaw(points: list[np.ndarray], normals: list[np.ndarray], coupled: bool = True) -> Contacts:
    """Contacts of a parallel jaw closing along x: finger 0 on +x moves -x, finger 1 on -x
    moves +x; one coupled joint (drive 2: two centroids at unit speed) or one joint each."""
    vel = []
    for i, p in enumerate(points):
        v = np.zeros((len(p), 3, 1 if coupled else 2))
        v[:, 0, 0 if coupled else i] = -1.0 if i == 0 else 1.0
        vel.append(v)
    drive = np.array([2.0]) if coupled else np.array([1.0, 1.0])
    return Contacts(points, normals, vel, drive)


def pads(half_width: float = 0.01, size: float = 0.01, n: int = 5, coupled: bool = True
         ) -> Contacts:
    """Two flat square pads facing each other across x = +-half_width."""
    g = np.linspace(-size / 2, size / 2, n)
    yy, zz = np.meshgrid(g, g)
    pad = np.c_[np.zeros(n * n), yy.ravel(), zz.ravel()]
    out = np.tile([1.0, 0.0, 0.0], (n * n, 1))
    return jaw([pad + [half_width, 0, 0], pad - [half_width, 0, 0]], [out, -out], coupled)


def test_load_across_the_jaw_needs_weight_over_two_mu() -> None:
    # Closed form: friction of both pads, mu (N1 + N2) = W with N1 = N2 = F.
    for d in ([0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.6, 0.8]):
        F = required_grip_force(pads(), np.zeros(3), 2.0, friction=MU, edges=64,
                                directions=np.array([d]))
        lo = 2.0 / (2 * MU)
        assert lo * (1 - 1e-9) <= F <= lo / np.cos(np.pi / 64) * (1 + 1e-9)


def test_load_with_a_component_along_the_jaw() -> None:
    # Coupled fingers: N1 + N2 = 2F (the drive), N1 - N2 = W_ax (the mechanism), and
    # friction mu (N1 + N2) = W_perp: the axial part costs nothing.
    d = np.array([[0.6, 0.8, 0.0]])
    F = required_grip_force(pads(), np.zeros(3), 1.0, friction=MU, edges=64, directions=d)
    lo = 0.8 / (2 * MU)
    assert lo * (1 - 1e-9) <= F <= lo / np.cos(np.pi / 64) * (1 + 1e-9)
    # Two independently force-limited fingers both press with exactly F: nothing takes an
    # axial load, the part drifts along the jaw.
    assert np.isinf(required_grip_force(pads(coupled=False), np.zeros(3), 1.0, directions=d))
    # Across the jaw they hold as the coupled pair does.
    across = np.array([[0.0, 0.0, 1.0]])
    assert required_grip_force(pads(coupled=False), np.zeros(3), 1.0, directions=across) == \
        pytest.approx(required_grip_force(pads(), np.zeros(3), 1.0, directions=across))


@pytest.mark.parametrize("angle, holds", [(15.0, True), (35.0, False)])
def test_a_wedge_steeper_than_the_cone_is_squeezed_out(angle: float, holds: bool) -> None:
    # Two point contacts whose normals lean the same way by ``angle`` from the jaw axis: the
    # squeeze balances only inside the friction cone, atan(0.5) = 26.6 deg (23.4 deg for
    # the inscribed 6-edge pyramid), whatever the weight.
    t = np.radians(angle)
    n0 = np.array([[np.cos(t), np.sin(t), 0.0]])
    n1 = np.array([[-np.cos(t), np.sin(t), 0.0]])
    c = jaw([np.array([[0.01, 0.0, 0.0]]), np.array([[-0.01, 0.0, 0.0]])], [n0, n1])
    down = np.array([[0.0, -1.0, 0.0]])  # the weight pulls toward where the wedge opens
    F = required_grip_force(c, np.zeros(3), 1e-6, friction=MU, directions=down)
    assert np.isfinite(F) == holds


def test_point_contacts_cannot_hold_a_weight_off_their_line() -> None:
    pts = jaw([np.array([[0.01, 0, 0]]), np.array([[-0.01, 0, 0]])],
              [np.array([[1.0, 0, 0]]), np.array([[-1.0, 0, 0]])])
    assert np.isinf(required_grip_force(pts, np.array([0.0, 0.02, 0.0]), 1.0))
    # On the line, nothing turns the part: friction alone, every direction.
    F = required_grip_force(pts, np.zeros(3), 1.0, friction=MU)
    assert np.isfinite(F) and F >= 1.0 / (2 * MU)


def test_torque_needs_more_force_the_farther_the_weight() -> None:
    near = required_grip_force(pads(), np.array([0.0, 0.0, 0.005]), 1.0)
    far = required_grip_force(pads(), np.array([0.0, 0.0, 0.05]), 1.0)
    assert far > 3 * near


def test_a_finger_without_contact_cannot_hold() -> None:
    c = pads()
    one = Contacts([c.points[0], c.points[1][:0]], [c.normals[0], c.normals[1][:0]],
                   [c.velocity[0], c.velocity[1][:0]], c.drive)
    assert np.isinf(required_grip_force(one, np.zeros(3), 1.0))


def test_simplex_matches_highs_on_random_programmes() -> None:
    rng = np.random.default_rng(3)
    seen = {0: 0, 1: 0}
    for _ in range(60):
        m, n = int(rng.integers(2, 9)), int(rng.integers(5, 80))
        A = rng.normal(size=(m, n))
        if rng.random() < 0.7:
            b = A @ rng.random(n)  # feasible
        else:  # infeasible: a row of positive coefficients asked for a negative sum
            A[0] = np.abs(A[0])
            b = A @ rng.random(n)
            b[0] = -1.0
        c = rng.random(n) + 0.1  # bounded below
        status, x = simplex(A, b, c)
        ref = linprog(c, A_eq=A, b_eq=b, bounds=(0, None), method="highs")
        assert status == (0 if ref.status == 0 else 1)
        seen[status] += 1
        if status == 0:
            assert c @ x == pytest.approx(ref.fun, rel=1e-7, abs=1e-10)
            np.testing.assert_allclose(A @ x, b, atol=1e-8)
            assert x.min() >= -1e-12
    assert seen[0] > 10 and seen[1] > 3


def test_grip_kernel_matches_highs_on_random_contacts() -> None:
    rng = np.random.default_rng(5)
    dirs = gravity_directions()
    finite = 0
    for _ in range(30):
        c = []
        for s in (1.0, -1.0):
            p = rng.normal(scale=0.004, size=(int(rng.integers(1, 20)), 3)) + [s * 0.01, 0, 0]
            n = rng.normal(scale=0.3, size=p.shape) + [s, 0, 0]
            c.append((p, n / np.linalg.norm(n, axis=1, keepdims=True)))
        con = jaw([c[0][0], c[1][0]], [c[0][1], c[1][1]], coupled=bool(rng.random() < 0.5))
        com = rng.normal(scale=0.005, size=3)
        block = _edge_wrenches(con, com, MU, 6, 12)
        assert block is not None
        ref = _unit_grip_highs(*block, 2, 2.0, dirs)
        got = required_grip_force(con, com, 1.0, friction=MU)
        if np.isinf(ref):
            assert np.isinf(got)
        else:
            finite += 1
            assert got == pytest.approx(ref, rel=1e-7)
    assert finite >= 5


def test_mass_properties_of_a_box() -> None:
    box = trimesh.creation.box(extents=(0.02, 0.03, 0.04))
    box.apply_translation([0.1, 0.0, 0.0])
    m, com, inertia = mass_properties(box, 1000.0)
    assert m == pytest.approx(0.02 * 0.03 * 0.04 * 1000.0)
    np.testing.assert_allclose(com, [0.1, 0.0, 0.0], atol=1e-12)
    assert inertia[0, 0] == pytest.approx(m * (0.03**2 + 0.04**2) / 12)
    inside_out = box.copy()
    inside_out.invert()
    assert mass_properties(inside_out, 1000.0)[0] == pytest.approx(m)
    assert mass_properties(box, 1000.0, mass=0.5)[0] == 0.5


def test_thin_and_cross_match_the_loop_and_numpy() -> None:
    """``_thin`` (its own row norms) picks the points of the loop with
    ``np.linalg.norm``; ``_cross`` gives ``np.cross``'s bits."""
    from isfgrasp.hold import _cross, _thin

    def loop(points: np.ndarray, k: int) -> np.ndarray:
        if len(points) <= k:
            return np.arange(len(points))
        chosen = [int(np.argmin(np.linalg.norm(points - points.mean(axis=0), axis=1)))]
        d = np.linalg.norm(points - points[chosen[0]], axis=1)
        for _ in range(k - 1):
            j = int(np.argmax(d))
            chosen.append(j)
            d = np.minimum(d, np.linalg.norm(points - points[j], axis=1))
        return np.array(chosen)

    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(1, 120))
        pts = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 0)
        k = int(rng.integers(1, 15))
        assert np.array_equal(_thin(pts, k), loop(pts, k))
        e = rng.normal(size=(n, 6, 3))
        assert np.array_equal(_cross(pts[:, None, :], e), np.cross(pts[:, None, :], e))


def test_flat_mesh_is_weighed_as_1_g_with_one_warning_and_no_numpy_noise(caplog):
    import warnings

    from isfgrasp.objects import object_from_mesh
    from isfgrasp.planner import object_mass

    sheet = trimesh.Trimesh([[0, 0, 0], [0.04, 0, 0], [0.04, 0.03, 0], [0, 0.03, 0]],
                            [[0, 1, 2], [0, 2, 3]], process=False)
    with warnings.catch_warnings(record=True) as noise:  # printed on the command line
        warnings.simplefilter("always")
        mass, _ = object_mass(object_from_mesh(sheet, path="sheet.stl"), density=1000.0)
    assert not [str(w.message) for w in noise]
    assert mass == 1e-3
    assert "encloses no volume" in caplog.text
