"""Tests of isfgrasp.fitting (ISF, IPFO, correspondences) and quality.settle against
independent truth: known poses, the paper's closed forms recomputed with numpy, scipy's
bounded least squares, hand-built correspondence cases and exact mesh distances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from conftest import GROOVE_AXIS_Q, cylinder_grasp_pose, finger_clearances, pose
from isfgrasp import _fitting_kernels, fitting
from isfgrasp.collision import Collider
from isfgrasp.planner import dense_surface_samples
from isfgrasp.quality import settle

# ------------------------------------------------------------------------- builders


def world_samples(gripper, fs: fitting.FingerSet, T: np.ndarray,
                  q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every row of ``fs`` posed at ``T``, ``q`` (forward kinematics): points, normals."""
    P, N = np.empty_like(fs.points), np.empty_like(fs.normals)
    for f, link in enumerate(fs.finger_links):
        M = T @ gripper.link_pose(int(link), q)
        m = fs.finger_of_row == f
        P[m] = fs.points[m] @ M[:3, :3].T + M[:3, 3]
        N[m] = fs.normals[m] @ M[:3, :3].T
    return P, N


def pairs_for(fs: fitting.FingerSet, rows: np.ndarray, targets: np.ndarray,
              target_normals: np.ndarray) -> fitting.Correspondences:
    rows = np.asarray(rows, dtype=np.int64)
    return fitting.Correspondences(rows, fs.finger_of_row[rows], np.arange(len(rows)),
                                   np.ascontiguousarray(targets, dtype=np.float64),
                                   np.ascontiguousarray(target_normals, dtype=np.float64))


def exact_pairs(gripper, fs: fitting.FingerSet, T: np.ndarray, q: np.ndarray):
    """Every finger sample matched to itself at the true pose, object normal = minus the
    finger normal: the true (T, q) has zero error."""
    P, N = world_samples(gripper, fs, T, q)
    return pairs_for(fs, np.arange(len(P)), P, -N)


def perturb(T: np.ndarray, rotvec, shift) -> np.ndarray:
    out = T.copy()
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix() @ T[:3, :3]
    out[:3, 3] += shift
    return out


def rotation_angle(A: np.ndarray, B: np.ndarray) -> float:
    return float(Rotation.from_matrix(A[:3, :3].T @ B[:3, :3]).magnitude())


TRUE_POSE = pose(Rotation.from_rotvec([0.3, -0.5, 0.8]).as_matrix(), (0.01, -0.02, 0.015))

# ------------------------------------------------------------------ IPFO, recovery


@pytest.mark.parametrize("q_true", [0.0072, 0.0121])
def test_ipfo_recovers_known_pose_and_joint(corner_gripper, q_true: float) -> None:
    g = corner_gripper
    fs = fitting.finger_set(g, 1)
    q = np.array([q_true])
    pairs = exact_pairs(g, fs, TRUE_POSE, q)
    start = perturb(TRUE_POSE, [0.06, -0.04, 0.05], [0.0015, -0.002, 0.001])
    cfg = fitting.FitConfig(delta_e=0.0, ipfo_max_iterations=60)
    res = fitting.ipfo(g, fs, start, q + 0.0015, pairs, cfg)
    assert rotation_angle(res.gripper2object, TRUE_POSE) < 1e-6
    np.testing.assert_allclose(res.gripper2object[:3, 3], TRUE_POSE[:3, 3], atol=1e-6)
    np.testing.assert_allclose(res.joints, q, atol=1e-6)
    assert res.rms_error < 1e-7


def test_ipfo_paper_threshold_stops_within_delta_e(corner_gripper) -> None:
    """With the paper's delta_e the run stops early but near the truth."""
    g = corner_gripper
    fs = fitting.finger_set(g, 1)
    q = np.array([0.01])
    pairs = exact_pairs(g, fs, TRUE_POSE, q)
    start = perturb(TRUE_POSE, [0.06, -0.04, 0.05], [0.0015, -0.002, 0.001])
    res = fitting.ipfo(g, fs, start, q - 0.001, pairs)
    assert res.rms_error < 1e-5
    np.testing.assert_allclose(res.gripper2object[:3, 3], TRUE_POSE[:3, 3], atol=1e-4)
    np.testing.assert_allclose(res.joints, q, atol=1e-4)


def test_palm_and_finger_steps_recover_known_pose(corner_gripper) -> None:
    """Alternating the public palm_step and finger_step by hand (paper Alg. 1)."""
    g = corner_gripper
    fs = fitting.finger_set(g, 1)
    q_true = np.array([0.0083])
    pairs = exact_pairs(g, fs, TRUE_POSE, q_true)
    T = perturb(TRUE_POSE, [-0.05, 0.07, 0.02], [-0.001, 0.002, 0.0015])
    q = np.array([0.0065])
    for _ in range(30):
        P, N = world_samples(g, fs, T, q)
        T = fitting.palm_step(P, N, pairs.q, pairs.nq) @ T
        q = fitting.finger_step(g, fs, T, q, pairs)
    assert rotation_angle(T, TRUE_POSE) < 1e-6
    np.testing.assert_allclose(T[:3, 3], TRUE_POSE[:3, 3], atol=1e-6)
    np.testing.assert_allclose(q, q_true, atol=1e-6)


def test_ipfo_groove_recovers_joint_and_surface_fit(groove_y10) -> None:
    """groove-y10 on exact pairs: the grooves leave sliding along their common axis free
    (all normals are normal to it), so check the observable part: the joint, the axis
    direction and the residuals."""
    g = groove_y10
    fs = fitting.finger_set(g, 1)
    q = np.array([GROOVE_AXIS_Q])
    pairs = exact_pairs(g, fs, TRUE_POSE, q)
    start = perturb(TRUE_POSE, TRUE_POSE[:3, :3] @ [0.05, 0.0, -0.04],
                    TRUE_POSE[:3, :3] @ [0.0015, 0.0, -0.001])
    res = fitting.ipfo(g, fs, start, q + 0.0012, pairs,
                       fitting.FitConfig(delta_e=0.0, ipfo_max_iterations=100))
    np.testing.assert_allclose(res.joints, q, atol=1e-6)
    axis = res.gripper2object[:3, 1]
    assert abs(axis @ TRUE_POSE[:3, 1]) > 1 - 1e-10
    P, _ = world_samples(g, fs, res.gripper2object, res.joints)
    r = np.einsum("ij,ij->i", P - pairs.q, pairs.nq)
    assert np.abs(r).max() < 1e-6


# ------------------------------------------------------------------ palm step


def test_palm_step_equals_paper_least_squares() -> None:
    """x = (A'A)^-1 A'b with the paper's rows a_i = [(p_i - c) x n_i, n_i],
    b_i = (q_i - p_i).n_i and the normal rows [alpha n_p x n_q, 0], -alpha (n_p.n_q + 1);
    the motion is p -> c + exp(r)(p - c) + t."""
    rng = np.random.default_rng(11)
    s = 40
    p = rng.normal(scale=0.01, size=(s, 3))
    nq = rng.normal(size=(s, 3))
    nq /= np.linalg.norm(nq, axis=1, keepdims=True)
    npn = -nq + 0.2 * rng.normal(size=(s, 3))
    npn /= np.linalg.norm(npn, axis=1, keepdims=True)
    q = p + rng.normal(scale=0.001, size=(s, 3))
    alpha = 0.01
    c = p.mean(axis=0)
    A = np.vstack([np.hstack([np.cross(p - c, nq), nq]),
                   np.hstack([alpha * np.cross(npn, nq), np.zeros((s, 3))])])
    b = np.concatenate([np.einsum("ij,ij->i", q - p, nq),
                        -alpha * (np.einsum("ij,ij->i", npn, nq) + 1.0)])
    x = np.linalg.lstsq(A, b, rcond=None)[0]
    R = Rotation.from_rotvec(x[:3]).as_matrix()
    expected = pose(R, c + x[3:] - R @ c)
    M = fitting.palm_step(p, npn, q, nq, alpha=alpha)
    np.testing.assert_allclose(M, expected, atol=1e-10)


# ------------------------------------------------------------------ finger step


def random_pairs(gripper, fs, T, q, rng, *, spread: float, n_rows: int = 60):
    """Random finger rows paired with object points near them and normals roughly facing."""
    P, N = world_samples(gripper, fs, T, q)
    rows = np.sort(rng.choice(len(P), size=min(n_rows, len(P)), replace=False))
    targets = P[rows] + rng.normal(scale=spread, size=(len(rows), 3))
    nq = -N[rows] + 0.3 * rng.normal(size=(len(rows), 3))
    nq /= np.linalg.norm(nq, axis=1, keepdims=True)
    return pairs_for(fs, rows, targets, nq)


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return pose(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(),
                rng.normal(scale=0.02, size=3))


@settings(derandomize=True, max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), q0=st.floats(0.005, 0.015),
       spread=st.sampled_from([0.0005, 0.003, 0.01]))
def test_finger_step_parallel_jaw_is_clamped_closed_form(groove_y10, seed: int, q0: float,
                                                         spread: float) -> None:
    """Paper eq. for the 1-DoF jaw: a_ij = 0.5 (-1)^(j-1) (Rv).n_q, b_ij = (Rp + t - q).n_q,
    dd = clip(sum ab / sum a^2, d_min - d0, d_max - d0); jaw width d = 2 finger_joint."""
    g = groove_y10
    fs = fitting.finger_set(g, 1)
    rng = np.random.default_rng(seed)
    T = random_pose(rng)
    q = np.array([q0])
    pairs = random_pairs(g, fs, T, q, rng, spread=spread)
    new = fitting.finger_step(g, fs, T, q, pairs)
    assert np.all(new >= g.lower) and np.all(new <= g.upper)

    c = g.contact_centroids(q)  # F1 = finger 0, F2 = finger 1
    v = (c[1] - c[0]) / np.linalg.norm(c[1] - c[0])
    P, _ = world_samples(g, fs, T, q)
    b = np.einsum("ij,ij->i", P[pairs.rows] - pairs.q, pairs.nq)
    sign = np.where(pairs.fingers == 0, 1.0, -1.0)  # (-1)^(j-1), j = 1, 2
    a = 0.5 * sign * (pairs.nq @ (T[:3, :3] @ v))
    d0 = 2.0 * q0
    dd = np.clip((a @ b) / (a @ a), 2.0 * g.lower[0] - d0, 2.0 * g.upper[0] - d0)
    np.testing.assert_allclose(new, [(d0 + dd) / 2.0], rtol=0, atol=1e-10)


def linearised_rows(gripper, fs, T, q, pairs, alpha: float, h: float = 1e-6):
    """Rows of the finger step's linear least squares, Jacobians by central differences:
    point rows n_q . R dp/dq dq = -(p - q).n_q, normal rows
    alpha n_q . R dn/dq dq = -alpha (n_p.n_q + 1)."""
    P, N = world_samples(gripper, fs, T, q)
    k = len(q)
    Jp = np.zeros((len(pairs.rows), 3, k))
    Jn = np.zeros((len(pairs.rows), 3, k))
    for j in range(k):
        e = np.zeros(k)
        e[j] = h
        Pp, Np = world_samples(gripper, fs, T, q + e)
        Pm, Nm = world_samples(gripper, fs, T, q - e)
        Jp[:, :, j] = ((Pp - Pm) / (2 * h))[pairs.rows]
        Jn[:, :, j] = ((Np - Nm) / (2 * h))[pairs.rows]
    A = np.vstack([np.einsum("ij,ijk->ik", pairs.nq, Jp),
                   alpha * np.einsum("ij,ijk->ik", pairs.nq, Jn)])
    b = np.concatenate([-np.einsum("ij,ij->i", P[pairs.rows] - pairs.q, pairs.nq),
                        -alpha * (np.einsum("ij,ij->i", N[pairs.rows], pairs.nq) + 1.0)])
    return A, b


def finger_step_case(gripper, seed: int, q0: np.ndarray, spread: float):
    fs = fitting.finger_set(gripper, 1)
    rng = np.random.default_rng(seed)
    T = random_pose(rng)
    pairs = random_pairs(gripper, fs, T, q0, rng, spread=spread)
    new = fitting.finger_step(gripper, fs, T, q0, pairs, alpha=0.01)
    A, b = linearised_rows(gripper, fs, T, q0, pairs, 0.01)
    return new, A, b


@settings(derandomize=True, max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), q0=st.floats(-0.143, 0.143),
       spread=st.sampled_from([0.0005, 0.003, 0.01]))
def test_finger_step_three_finger_is_bounded_least_squares(three_finger_builtin, seed: int,
                                                           q0: float, spread: float) -> None:
    """Revolute 3-finger (one actuated joint, mimics): the step solves the bounded linear
    least squares exactly (scipy lsq_linear, and a brute-force grid over the range)."""
    g = three_finger_builtin
    q = np.array([q0])
    new, A, b = finger_step_case(g, seed, q, spread)
    assert np.all(new >= g.lower) and np.all(new <= g.upper)
    ref = lsq_linear(A, b, bounds=(g.lower - q, g.upper - q), tol=1e-14).x
    np.testing.assert_allclose(new - q, ref, atol=1e-9)
    grid = np.linspace(g.lower[0] - q0, g.upper[0] - q0, 4001)
    cost = ((A[:, 0][None] * grid[:, None] - b[None]) ** 2).sum(axis=1)
    assert np.sum((A @ (new - q) - b) ** 2) <= cost.min() + 1e-15


@settings(derandomize=True, max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), close=st.floats(-0.5, 1.0),
       spread_joint=st.floats(-0.4, 0.4), spread=st.sampled_from([0.001, 0.01, 0.03]))
def test_finger_step_two_joints_is_bounded_least_squares(three_finger_two_joints, seed: int,
                                                         close: float, spread_joint: float,
                                                         spread: float) -> None:
    """Two actuated joints (a continuous 'spread' and a bounded 'close'): the box-QP
    optimum equals scipy's lsq_linear on the same rows."""
    g = three_finger_two_joints
    q = np.array([spread_joint, close])
    new, A, b = finger_step_case(g, seed, q, spread)
    assert np.all(new >= g.lower) and np.all(new <= g.upper)
    ref = lsq_linear(A, b, bounds=(g.lower - q, g.upper - q), tol=1e-14).x
    f_new = np.sum((A @ (new - q) - b) ** 2)
    f_ref = np.sum((A @ ref - b) ** 2)
    assert f_new <= f_ref * (1 + 1e-9) + 1e-18
    np.testing.assert_allclose(new - q, ref, atol=1e-7)


@settings(derandomize=True, max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 4), rank=st.sampled_from(["full", "low"]))
def test_box_qp_is_optimal(seed: int, k: int, rank: str) -> None:
    """The finger step's bounded solver (private kernel) on random box-constrained least
    squares, several bounds active at once: the optimum of scipy's lsq_linear."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k + 3 if rank == "full" else max(1, k - 1), k))
    b = rng.normal(size=len(A)) * 3
    lo = -rng.uniform(0.0, 1.0, k)
    hi = rng.uniform(0.0, 1.0, k)
    x = _fitting_kernels.box_qp(A.T @ A, A.T @ b, lo, hi)
    assert np.all(x >= lo) and np.all(x <= hi)
    ref = lsq_linear(A, b, bounds=(lo, hi), tol=1e-14).x
    f = np.sum((A @ x - b) ** 2)
    f_ref = np.sum((A @ ref - b) ** 2)
    assert f <= f_ref + 1e-9 * max(1.0, f_ref)
    if rank == "full":
        np.testing.assert_allclose(x, ref, atol=1e-7)


# ------------------------------------------------------------------ correspondences


def test_correspond_drops_outliers_duplicates_and_facing_normals(groove_y10) -> None:
    """Hand-built object samples around chosen finger rows, each case at its own site
    (sites >= 7 mm apart, so every row's nearest sample is the one built for it)."""
    g = groove_y10
    fs = fitting.finger_set(g, 1)
    q = np.array([0.009])
    T = pose(Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix(), (0.004, -0.003, 0.002))
    P, N = world_samples(g, fs, T, q)

    # sites: rows far apart on both patches
    sites: list[int] = []
    for r in np.random.default_rng(5).permutation(len(P)):
        if all(np.linalg.norm(P[r] - P[s]) >= 0.007 for s in sites):
            sites.append(int(r))
    assert len(sites) >= 9

    def neighbour(r: int, k: int) -> list[int]:
        """The ``k`` rows nearest to row ``r`` on its finger (r first)."""
        same = np.flatnonzero(fs.finger_of_row == fs.finger_of_row[r])
        order = same[np.argsort(np.linalg.norm(P[same] - P[r], axis=1))]
        return [int(x) for x in order[:k]]

    obj_p: list[np.ndarray] = []
    obj_n: list[np.ndarray] = []
    rows: list[int] = []
    expect: dict[int, int] = {}  # kept row -> object sample

    def add_sample(point, normal) -> int:
        obj_p.append(point)
        obj_n.append(normal / np.linalg.norm(normal))
        return len(obj_p) - 1

    def facing(r: int, cos: float) -> np.ndarray:
        """A unit normal making n_p . n_q == cos with the finger normal of row r."""
        t = np.cross(N[r], [0.3, 0.5, 0.8])
        t /= np.linalg.norm(t)
        return cos * N[r] + np.sqrt(1 - cos**2) * t

    it = iter(sites)
    # kept: 1 mm in front, facing
    r = next(it)
    expect[r] = add_sample(P[r] + 0.001 * N[r], -N[r])
    rows.append(r)
    # kept, just inside the outlier distance (1.9 mm), and one behind the finger (inside)
    r = next(it)
    expect[r] = add_sample(P[r] + 0.0019 * N[r], -N[r])
    rows.append(r)
    r = next(it)
    expect[r] = add_sample(P[r] - 0.0008 * N[r], -N[r])
    rows.append(r)
    # outliers: 2.1 mm and 4 mm away
    for dist in (0.0021, 0.004):
        r = next(it)
        add_sample(P[r] + dist * N[r], -N[r])
        rows.append(r)
    # normals that cannot face: n_p . n_q = +0.2 (dropped), -0.2 (kept)
    r_bad = next(it)
    add_sample(P[r_bad] + 0.001 * N[r_bad], facing(r_bad, 0.2))
    rows.append(r_bad)
    r_ok = next(it)
    expect[r_ok] = add_sample(P[r_ok] + 0.001 * N[r_ok], facing(r_ok, -0.2))
    rows.append(r_ok)
    # duplicates: two rows claim one sample; the closer is listed second
    near, far = neighbour(next(it), 2)
    expect[near] = add_sample(P[near] + 0.0004 * N[near], -N[near])
    rows += [far, near]
    # three rows claim one sample; the closest is listed in the middle
    a, b_, c = neighbour(next(it), 3)
    expect[a] = add_sample(P[a] + 0.0003 * N[a], -N[a])
    rows += [c, a, b_]

    obj_p_arr, obj_n_arr = np.array(obj_p), np.array(obj_n)
    # precondition: the nearest neighbours are the ones intended
    d, nn = cKDTree(obj_p_arr).query(P[rows])
    assert nn[rows.index(far)] == nn[rows.index(near)] == expect[near]
    assert len({nn[rows.index(x)] for x in (a, b_, c)}) == 1
    assert d[rows.index(near)] < d[rows.index(far)]

    index = fitting.index_object(obj_p_arr, obj_n_arr, margin=0.01, band=0.01)
    got = fitting.correspond(index, g, fs, T, q, rows=np.array(rows), max_distance=0.002)
    assert dict(zip(got.rows.tolist(), got.targets.tolist(), strict=True)) == expect
    np.testing.assert_array_equal(got.fingers, fs.finger_of_row[got.rows])
    np.testing.assert_array_equal(got.q, obj_p_arr[got.targets])
    np.testing.assert_array_equal(got.nq, obj_n_arr[got.targets])

    # a stricter normal test also drops the pair at n_p . n_q = -0.2
    strict = fitting.correspond(index, g, fs, T, q, rows=np.array(rows), max_distance=0.002,
                                normal_cos=-0.5)
    assert set(strict.rows.tolist()) == set(expect) - {r_ok}


# ------------------------------------------------------------------ ISF on the cylinder


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_isf_fits_groove_to_cylinder(groove_y10, cylinder_scene, seed: int) -> None:
    """From 10 degrees and 3 mm off (and an open jaw) ISF lands the grooves on the
    cylinder r = 10 mm: axis of the grooves on the cylinder axis, joint at the value that
    puts both groove axes on the centre line."""
    g = groove_y10
    _, _, index = cylinder_scene
    rng = np.random.default_rng(seed)
    r = rng.normal(size=3)
    dt = rng.normal(size=3)
    start = perturb(cylinder_grasp_pose(), np.radians(10) * r / np.linalg.norm(r),
                    0.003 * dt / np.linalg.norm(dt))
    fs = fitting.finger_set(g, 4)
    res = fitting.isf(index, g, fs, start, np.array([0.011]))
    assert res.converged
    assert res.error < 0.0002
    T = res.gripper2object
    assert abs(T[:3, 1] @ [0.0, 0.0, 1.0]) > np.cos(np.radians(1.0))  # gripper y // axis
    centre = T @ [0.0, 0.0, 0.03, 1.0]  # a point of the groove axis line
    assert np.hypot(centre[0], centre[1]) < 0.0001
    assert abs(res.joints[0] - GROOVE_AXIS_Q) < 5e-5
    # FitResult.error: mean point-to-plane distance of the finest-level pairs at the end
    pairs = fitting.correspond(index, g, fs, T, res.joints,
                               max_distance=fitting.FitConfig().outlier_distance)
    P, _ = world_samples(g, fs, T, res.joints)
    mean_r = np.abs(np.einsum("ij,ij->i", P[pairs.rows] - pairs.q, pairs.nq)).mean()
    assert abs(res.error - mean_r) < 2e-6
    h = res.history
    assert h.shape == (res.iterations, 4)
    assert np.all(np.diff(h[:, 0]) <= 0)  # coarsest level first, down to level 0
    assert h[0, 0] == fitting.FitConfig().levels - 1 and h[-1, 0] == 0
    assert h[-1, 1] < 0.2 * h[0, 1]
    assert h[-1, 1] <= 1.1 * h[:, 1].min()


def test_isf_rejects_mismatched_levels(groove_y10, cylinder_scene) -> None:
    _, _, index = cylinder_scene
    fs = fitting.finger_set(groove_y10, 2)
    with pytest.raises(ValueError, match="finger set has 2 levels, config asks for 4"):
        fitting.isf(index, groove_y10, fs, cylinder_grasp_pose(), np.array([0.01]))


# ------------------------------------------------------------------ settle


@pytest.mark.parametrize("offset", [-0.001, 0.001])
def test_settle_brings_fingers_to_surface(groove_y10, cylinder_scene, offset: float) -> None:
    """From the exact groove fit with each finger 1 mm into (or off) the cylinder, settle
    leaves every finger link between 0 and 0.5 mm from the surface (exact trimesh
    distances of the whole links), joints in limits."""
    g = groove_y10
    mesh, _, index = cylinder_scene
    collider = Collider(g, index, mesh=mesh, cloud=dense_surface_samples(mesh, 0.0006))
    T0 = cylinder_grasp_pose()
    q0 = np.array([GROOVE_AXIS_Q + offset])
    before = finger_clearances(g, T0, q0, mesh)
    if offset < 0:  # the start is what we think: the groove bottoms are 1 mm deep
        np.testing.assert_allclose(before, offset, atol=5e-5)
    else:  # the groove rims (at 53 degrees) are nearest, 1 mm * cos(53 deg) off
        np.testing.assert_allclose(before, 0.6 * offset, atol=5e-5)
    result = settle(collider, T0, q0)
    assert np.all(result.joints >= g.lower) and np.all(result.joints <= g.upper)
    after = finger_clearances(g, result.gripper2object, result.joints, mesh)
    assert np.all(after >= 0.0) and np.all(after <= 0.0005), after


def test_settle_gaps_describe_the_returned_pose(groove_y10, cylinder_scene) -> None:
    """``SettleResult.gaps`` ("the final closest signed distance of each finger link")
    against the library's own gap measure at the returned pose (``iterations=3`` runs
    out of rounds, the case where they used to be one step stale) and the exact one."""
    g = groove_y10
    mesh, _, index = cylinder_scene
    collider = Collider(g, index, mesh=mesh, cloud=dense_surface_samples(mesh, 0.0006))
    result = settle(collider, cylinder_grasp_pose(), np.array([GROOVE_AXIS_Q + 0.001]),
                    iterations=3)
    vals, _ = collider.object_in_links(result.gripper2object, result.joints)
    slots = [int(np.flatnonzero(collider.geometry.links == f.link_index)[0])
             for f in g.fingers]
    np.testing.assert_allclose(result.gaps, vals[slots], atol=1e-9)
    # and they are the true least distances: on this smooth contact the link grids are
    # accurate far below their pitch; 0.1 mm is a fifth of the settle window
    truth = finger_clearances(g, result.gripper2object, result.joints, mesh)
    np.testing.assert_allclose(result.gaps, truth, atol=1e-4)


def test_converged_means_converged_and_enough_pairs_is_separate(groove_y10,
                                                                cylinder_scene) -> None:
    """On the cylinder from near the fit: with the paper's iteration caps ISF stops on its
    tolerance (converged); capped at one iteration per level it cannot (eta needs two), yet
    it kept its pairs; started 10 cm away it finds none."""
    g = groove_y10
    _, _, index = cylinder_scene
    fs = fitting.finger_set(g, 4)
    start = perturb(cylinder_grasp_pose(), np.radians(5) * np.array([1.0, 0.0, 0.0]),
                    np.array([0.001, 0.0, 0.0]))
    q0 = np.array([0.011])
    full = fitting.isf(index, g, fs, start, q0)
    assert full.converged and full.enough_pairs
    capped = fitting.isf(index, g, fs, start, q0, fitting.FitConfig(max_iterations=1))
    assert capped.enough_pairs and not capped.converged
    far = fitting.isf(index, g, fs, perturb(start, np.zeros(3), np.array([0.1, 0.0, 0.0])), q0)
    assert not far.enough_pairs and not far.converged


def test_candidate_grid_is_exact_within_its_band() -> None:
    """The grid's nearest sample equals a k-d tree's for every query within ``band`` of
    the samples (the module's exactness claim), and stays close farther out."""
    from scipy.spatial import cKDTree

    from isfgrasp._nn import build_candidate_grid

    rng = np.random.default_rng(3)
    u = rng.normal(size=(1500, 3))
    samples = 0.02 * u / np.linalg.norm(u, axis=1, keepdims=True)  # a 2 cm sphere
    samples[:300] *= 0.5  # and an inner shell
    band = 0.003
    grid = build_candidate_grid(samples, margin=0.01, band=band)
    q = samples[rng.integers(len(samples), size=20000)] + rng.normal(size=(20000, 3)) * 0.002
    want, _ = cKDTree(samples).query(q)
    _, got = grid.query(q, samples)
    inside = want < band
    assert inside.sum() > 15000
    np.testing.assert_allclose(got[inside], want[inside], rtol=0, atol=1e-12)
    far = q[~inside]
    if len(far):
        _, got_far = grid.query(far, samples)
        assert np.all(got_far <= want[~inside] + 4 * grid.cell)
