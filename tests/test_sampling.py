"""Tests of isfgrasp.sampling: the regret rule of the paper's Alg. 3 replayed by hand,
and k-means centres checked as the means of their (nearest-centre) clusters."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from isfgrasp.errors import InputError
from isfgrasp.objects import object_from_mesh, prepare_object
from isfgrasp.sampling import RegretSampler, kmeans_centres, start_pose

# ------------------------------------------------------------------ regret rule


def test_regret_rule_scripted_by_hand() -> None:
    """Alg. 3 with gamma = 0.2 on three centres; every value computed by hand:
    regret <- (regret * trials + error) / (trials + 1), then * (1 + gamma * col)."""
    s = RegretSampler(np.zeros((3, 3)), gamma=0.2)
    script = [
        # (expected choice, error, collided, expected regrets after the update)
        (0, 0.004, False, [0.004, 0.0, 0.0]),  # all zero: lowest index
        (1, 0.002, True, [0.004, 0.0024, 0.0]),  # tie of 1 and 2: lowest; 0.002 * 1.2
        (2, 0.003, False, [0.004, 0.0024, 0.003]),
        (1, 0.001, False, [0.004, 0.0017, 0.003]),  # (0.0024 * 1 + 0.001) / 2
        (1, 0.005, True, [0.004, 0.00336, 0.003]),  # (0.0017 * 2 + 0.005) / 3 * 1.2
        (2, 0.003, False, [0.004, 0.00336, 0.003]),  # (0.003 * 1 + 0.003) / 2
        (2, 0.0066, False, [0.004, 0.00336, 0.0042]),  # (0.003 * 2 + 0.0066) / 3
        (1, 0.0, False, [0.004, 0.00252, 0.0042]),  # (0.00336 * 3 + 0) / 4
    ]
    trials = np.zeros(3, dtype=int)
    for choice, error, collided, regrets in script:
        assert s.choose() == choice
        s.update(choice, error, collided)
        trials[choice] += 1
        np.testing.assert_allclose(s.regret, regrets, rtol=1e-12, atol=1e-18)
        np.testing.assert_array_equal(s.trials, trials)
    assert s.choose() == 1


def test_regret_ties_go_to_the_lowest_index() -> None:
    s = RegretSampler(np.zeros((4, 3)), gamma=0.2)
    for k in (3, 1, 2, 0):  # same error everywhere, exactly representable
        s.update(k, 0.5, False)
    assert s.choose() == 0
    s.update(0, 0.75, False)  # regret 0: 0.625
    assert s.choose() == 1
    s.update(1, 0.25, True)  # (0.5 + 0.25) / 2 * 1.2 = 0.45
    assert s.choose() == 1
    s.update(1, 0.65, False)  # (0.45 * 2 + 0.65) / 3 = 0.51666...
    assert s.choose() == 2
    np.testing.assert_allclose(s.regret, [0.625, 1.55 / 3, 0.5, 0.5])


def test_collision_penalty_compounds_on_the_running_average() -> None:
    """The penalty multiplies the updated average, which then enters the next average."""
    s = RegretSampler(np.zeros((1, 3)), gamma=0.5)
    s.update(0, 0.002, True)
    assert s.regret[0] == pytest.approx(0.003)  # 0.002 * 1.5
    s.update(0, 0.002, True)
    assert s.regret[0] == pytest.approx((0.003 + 0.002) / 2 * 1.5)
    s.update(0, 0.002, False)
    assert s.regret[0] == pytest.approx((0.00375 * 2 + 0.002) / 3)


def test_gamma_zero_ignores_collisions() -> None:
    a, b = RegretSampler(np.zeros((2, 3)), gamma=0.0), RegretSampler(np.zeros((2, 3)), gamma=0.0)
    for k, e in [(0, 0.003), (1, 0.001), (1, 0.004)]:
        a.update(k, e, True)
        b.update(k, e, False)
    np.testing.assert_array_equal(a.regret, b.regret)


def test_start_pose_places_contact_centre_on_centre() -> None:
    rng = np.random.default_rng(2)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.linalg.det(R)
    centre, contact = np.array([0.1, -0.2, 0.05]), np.array([0.0, 0.01, 0.03])
    T = start_pose(centre, R, contact)
    np.testing.assert_allclose(T[:3, :3], R)
    np.testing.assert_allclose(T[:3, :3] @ contact + T[:3, 3], centre, atol=1e-15)


# ------------------------------------------------------------------ k-means


def blobs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    means = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.05]])
    return means, np.concatenate([m + rng.normal(scale=0.003, size=(200, 3)) for m in means])


def assert_means_of_clusters(points: np.ndarray, centres: np.ndarray, atol: float) -> None:
    """Every centre is the mean of the points nearest to it (a Lloyd fixed point)."""
    _, label = cKDTree(centres).query(points)
    for j, c in enumerate(centres):
        members = points[label == j]
        assert len(members), f"centre {j} has no points"
        np.testing.assert_allclose(c, members.mean(axis=0), atol=atol, err_msg=f"centre {j}")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kmeans_centres_are_deterministic_means_of_clusters(seed: int) -> None:
    means, points = blobs()
    a = kmeans_centres(points, 4, seed=seed)
    np.testing.assert_array_equal(a, kmeans_centres(points, 4, seed=seed))
    np.testing.assert_array_equal(a, kmeans_centres(points, 4,
                                                    seed=np.random.default_rng(seed)))
    assert a.shape == (4, 3)
    assert_means_of_clusters(points, a, atol=1e-12)
    # the four blobs are found
    d, _ = cKDTree(a).query(means)
    assert d.max() < 0.001


@pytest.mark.parametrize("seed", [0, 2])
def test_kmeans_centres_on_object_samples_are_means_of_clusters(seed: int) -> None:
    """The planner's use: 6 centres of a box's surface samples."""
    import trimesh

    prepared = prepare_object(object_from_mesh(trimesh.creation.box(extents=(0.03, 0.02,
                                                                             0.025))))
    centres = kmeans_centres(prepared.points, 6, seed=seed)
    assert_means_of_clusters(prepared.points, centres, atol=1e-9)


def test_kmeans_centres_rejects_bad_k() -> None:
    _, points = blobs()
    with pytest.raises(InputError, match="cannot make 0 clusters from 800 points"):
        kmeans_centres(points, 0)
    with pytest.raises(InputError, match="cannot make 801 clusters from 800 points"):
        kmeans_centres(points, 801)
