"""EKF-SLAM: Jacobians against finite differences, the update against filterpy's, augmentation, NEES/NIS."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter

from trustnav_core.checks import CheckResult, sample_moments
from trustnav_core.checks.slam import jacobian_check, nees_check, nis_check, run_consistency, chi2_band
from trustnav_core.slam import EKFSLAM
from trustnav_core.slam.models import (
    inverse_observe,
    inverse_observe_jacobians,
    motion,
    motion_jacobians,
    observe,
    observe_jacobians,
    observe_stacked,
)

POSE = np.array([1.2, -0.7, 2.9])  # near ±π on purpose: wrapping must not leak into Jacobians
DELTA = np.array([0.04, 0.003, 0.15])
LANDMARKS = np.array([[2.0, 0.5], [-0.3, -1.9], [1.0, 1.1]])
R = np.diag([0.02**2, 0.01**2])


def _jacobian_checks(motion_fn=motion_jacobians, observe_fn=observe_jacobians, inverse_fn=inverse_observe_jacobians):
    F, G = motion_fn(POSE, DELTA)
    yield jacobian_check("motion dF/dx", lambda x: motion(x, DELTA), POSE, F)
    yield jacobian_check("motion dF/ddelta", lambda d: motion(POSE, d), DELTA, G)
    for m in LANDMARKS:
        Hx, Hm = observe_fn(POSE, m[None])
        yield jacobian_check("observe dh/dx", lambda x: observe(x, m[None])[0], POSE, Hx[0])
        yield jacobian_check("observe dh/dm", lambda mm: observe(POSE, mm[None])[0], m, Hm[0])
        z = observe(POSE, m[None])[0]
        Gx, Gz = inverse_fn(POSE, z[None])
        yield jacobian_check("inverse dg/dx", lambda x: inverse_observe(x, z[None])[0], POSE, Gx[0])
        yield jacobian_check("inverse dg/dz", lambda zz: inverse_observe(POSE, zz[None])[0], z, Gz[0])


def test_motion_observation_and_inverse_jacobians_match_finite_differences():
    results = list(_jacobian_checks())
    assert len(results) == 14
    for result in results:
        assert result.passed, result.summary()


def test_jacobian_check_fails_for_a_wrong_jacobian():
    def wrong_motion(pose, delta):
        F, G = motion_jacobians(pose, delta)
        F = F.copy()
        F[0, 2] = -F[0, 2]  # the classic sign slip in ∂x'/∂θ
        return F, G

    def wrong_observe(pose, m):
        Hx, Hm = observe_jacobians(pose, m)
        return Hx, Hm.transpose(0, 2, 1)  # the landmark block transposed (it is not symmetric)

    results = list(_jacobian_checks(motion_fn=wrong_motion, observe_fn=wrong_observe))
    assert not results[0].passed
    assert not results[3].passed


def test_stacked_jacobian_over_the_whole_state_matches_finite_differences(rng):
    state = np.concatenate([POSE, rng.uniform(-2, 2, size=10)])
    slots = np.array([9, 3, 11])
    hx, H = observe_stacked(state, slots)
    check = jacobian_check("stacked dh/ds", lambda s: observe_stacked(s, slots)[0], state, H)
    assert check.passed, check.summary()
    lm = np.stack([state[slots], state[slots + 1]], axis=1)
    np.testing.assert_allclose(np.angle(np.exp(1j * hx[1::2])), observe(POSE, lm)[:, 1], atol=1e-12)


def _filter_with_landmarks():
    f = EKFSLAM(POSE, np.diag([1e-4, 2e-4, 1e-4]), R)
    f.add_landmarks(np.array([4, 7, 1]), observe(POSE, LANDMARKS))
    f.predict(DELTA, np.diag([1e-5, 1e-6, 4e-6]))
    return f


def _filterpy_reference(f, ids, z):
    """filterpy's own EKF update, through its documented callables, on a copy of ``f``'s state."""
    slots = f.slots(ids)
    k = len(slots)
    kf = ExtendedKalmanFilter(dim_x=f.dim_x, dim_z=2 * k)
    kf.x, kf.P = f.x.copy(), f.P.copy()

    def residual(a, b):
        y = a - b
        y[1::2] = (y[1::2] + np.pi) % (2 * np.pi) - np.pi
        return y

    kf.update(
        z.reshape(2 * k, 1),
        HJacobian=lambda s: observe_stacked(s[:, 0], slots)[1],
        Hx=lambda s: observe_stacked(s[:, 0], slots)[0][:, None],
        R=np.kron(np.eye(k), R),
        residual=residual,
    )
    y = kf.y[:, 0]
    return kf.x, kf.P, float(y @ kf.SI @ y)


@pytest.mark.parametrize("sparse_update", [True, False])
def test_update_equals_filterpys_extended_kalman_filter_update(sparse_update, rng):
    f = EKFSLAM(POSE, np.diag([1e-4, 2e-4, 1e-4]), R, sparse_update=sparse_update)
    f.add_landmarks(np.array([4, 7, 1, 9]), observe(POSE, np.vstack([LANDMARKS, [[0.4, -2.2]]])))
    f.predict(DELTA, np.diag([1e-5, 1e-6, 4e-6]))
    ids = np.array([9, 7, 4])  # not in state order, one landmark left out
    z = observe(POSE, np.array([[0.4, -2.2], LANDMARKS[1], LANDMARKS[0]])) + rng.normal(0, [0.02, 0.01], (3, 2))
    x_ref, P_ref, nis_ref = _filterpy_reference(f, ids, z)
    f.update_landmarks(ids, z)
    np.testing.assert_allclose(f.x, x_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(f.P, P_ref, rtol=0, atol=1e-17)  # P ~ 1e-4: 1e-13 relative
    assert f.nis == pytest.approx(nis_ref, rel=1e-10) and f.nis_dof == 6
    np.testing.assert_allclose(f.P, f.P.T, rtol=0, atol=1e-18)
    assert np.all(np.linalg.eigvalsh(f.P) > 0)


def test_update_refuses_an_innovation_covariance_that_is_not_positive_definite():
    # A filter certain of everything, with noise-free readings: S = H P Hᵀ + R = 0. The update must
    # raise before it writes anything (the kernel checks every pivot before its first write).
    f = EKFSLAM(POSE, np.zeros((3, 3)), np.zeros((2, 2)))
    f.add_landmarks(np.array([4, 7]), observe(POSE, LANDMARKS[:2]))
    x, P = f.x.copy(), f.P.copy()
    with pytest.raises(np.linalg.LinAlgError, match="not positive definite"):
        f.update_landmarks(np.array([7, 4]), observe(POSE, LANDMARKS[1::-1]))
    assert np.array_equal(f.x, x) and np.array_equal(f.P, P)


def test_update_refuses_landmarks_that_are_not_mapped():
    f = _filter_with_landmarks()
    with pytest.raises(ValueError, match="not mapped"):
        f.update_landmarks(np.array([7, 3]), observe(POSE, LANDMARKS[:2]))


def test_block_predict_equals_filterpy_dense_predict():
    block = _filter_with_landmarks()
    dense = copy.deepcopy(block)
    dense.block_predict = False
    M = np.diag([2e-5, 1e-6, 5e-6])
    block.predict(DELTA, M)
    dense.predict(DELTA, M)
    np.testing.assert_allclose(block.P, dense.P, atol=1e-16)
    np.testing.assert_allclose(block.x, dense.x, atol=1e-15)


def test_state_augmentation_matches_monte_carlo(rng):
    """New landmark blocks (Σ_mm = G_x Σ_xx G_xᵀ + G_z R G_zᵀ, Σ_m· = G_x Σ_x·) against samples of
    (pose, old landmark, new landmark) in a small-noise regime where g is nearly linear."""
    f = EKFSLAM(POSE, np.diag([4e-4, 2e-4, 1e-4]), R)
    f.add_landmarks(np.array([0]), observe(POSE, LANDMARKS[:1]))
    z_new = observe(POSE, LANDMARKS[1:2])
    prior_mean, prior_cov = f.x[:, 0].copy(), f.P.copy()
    f.add_landmarks(np.array([5]), z_new)
    n = 400_000
    s = rng.multivariate_normal(prior_mean, prior_cov, size=n)
    zs = z_new + rng.multivariate_normal(np.zeros(2), R, size=n)
    a = s[:, 2] + zs[:, 1]
    new = np.stack([s[:, 0] + zs[:, 0] * np.cos(a), s[:, 1] + zs[:, 0] * np.sin(a)], axis=1)
    m = sample_moments(np.concatenate([s, new], axis=1))
    result = CheckResult("augmented covariance", f.P, m["cov"], m["cov_se"], n_samples=n)
    assert result.passed, result.summary()
    # Dropping the cross-covariances (a common bug) must fail the same check.
    wrong = f.P.copy()
    wrong[5:, :5] = 0.0
    wrong[:5, 5:] = 0.0
    assert not CheckResult("no cross-covariance", wrong, m["cov"], m["cov_se"]).passed


def test_augmentation_multiplies_det_by_the_reading_covariance():
    """det Σ' = det Σ · det(G_z R G_zᵀ) (the Schur complement of Σ in the augmented matrix), so the
    full-state f_D after mapping one landmark is exp((d log f_D + log det G_z R G_zᵀ) / (d + 2)) —
    book chapter 7c; using the new block Σ_mm itself in place of the complement is off by far more."""
    from trustnav_core.slam import d_optimality

    f = EKFSLAM(POSE, np.diag([4e-4, 2e-4, 1e-4]), R)
    f.add_landmarks(np.array([0, 1]), observe(POSE, LANDMARKS[:2]))
    f.predict(DELTA, np.diag([1e-4, 1e-5, 1e-4]))
    f.update_landmarks(np.array([0]), observe(motion(POSE, DELTA), LANDMARKS[:1]))
    d, fd = f.dim_x, d_optimality(f.P)
    z = observe(f.pose, LANDMARKS[2:3])
    Gx, Gz = inverse_observe_jacobians(f.pose, z)
    schur = Gz[0] @ R @ Gz[0].T
    block = Gx[0] @ f.P[:3, :3] @ Gx[0].T + schur
    f.add_landmarks(np.array([2]), z)
    after = np.log(d_optimality(f.P))
    assert after == pytest.approx((d * np.log(fd) + np.linalg.slogdet(schur)[1]) / (d + 2), abs=1e-10)
    assert abs(after - (d * np.log(fd) + np.linalg.slogdet(block)[1]) / (d + 2)) > 1e-3
    assert np.sqrt(np.linalg.det(schur)) > fd  # a one-reading landmark is less certain: f_D rises


def test_state_grows_with_ids_and_refuses_duplicates():
    f = _filter_with_landmarks()
    assert f.dim_x == 9 and f.landmark_ids == [4, 7, 1] and f.P.shape == (9, 9) and f.x.shape == (9, 1)
    assert f.slots(np.array([1, 4, 7, 2, 30])).tolist() == [7, 3, 5, -1, -1]
    ids, pos, cov = f.landmark_estimates()
    np.testing.assert_allclose(pos, LANDMARKS, atol=1e-9)
    assert cov.shape == (3, 2, 2) and np.all(np.linalg.eigvalsh(cov) > 0)
    with pytest.raises(ValueError, match="already"):
        f.add_landmarks(np.array([7]), observe(POSE, LANDMARKS[1:2]))
    with pytest.raises(ValueError, match="pose_cov"):
        EKFSLAM(POSE, np.eye(2), R)


@pytest.fixture(scope="module")
def honest_runs():
    return run_consistency(n_runs=60, n_steps=80, seed=100, map="room")


def test_pose_nees_and_nis_are_consistent(honest_runs):
    nees, nis = nees_check(honest_runs), nis_check(honest_runs)
    assert nees.passed, nees.summary()
    assert nis.passed, nis.summary()
    assert chi2_band(honest_runs, "nees")["coverage"] > 0.85


def test_nees_fails_for_a_filter_that_assumes_half_the_odometry_noise():
    runs = run_consistency(n_runs=60, n_steps=80, seed=100, map="room", filter_noise_scale=(0.5, 1.0))
    assert not nees_check(runs).passed


def test_nis_fails_for_a_filter_that_assumes_half_the_landmark_noise():
    runs = run_consistency(n_runs=30, n_steps=40, seed=100, map="room", filter_noise_scale=(1.0, 0.5))
    assert not nis_check(runs).passed


def test_state_accessors_read_the_filter_state():
    """covariance('pose' | 'full'), landmark_estimates and slots are views of x and P, entry for entry."""
    f = _filter_with_landmarks()
    assert f.covariance("full") is f.P
    np.testing.assert_array_equal(f.covariance("pose"), f.P[:3, :3])
    with pytest.raises(ValueError, match="'pose' or 'full'"):
        f.covariance("landmarks")
    ids, pos, cov = f.landmark_estimates()
    assert ids.tolist() == [4, 7, 1]
    for j in range(3):
        s = 3 + 2 * j
        np.testing.assert_array_equal(pos[j], f.x[s:s + 2, 0])
        block = f.P[s:s + 2, s:s + 2].copy()
        block[1, 0] = block[0, 1]  # a symmetric block (P is symmetric only to round-off)
        np.testing.assert_array_equal(cov[j], block)
    assert f.slots(7).shape == (1,) and f.slots(7)[0] == 5  # a scalar id: one slot
    np.testing.assert_array_equal(f.slots(np.array([[1, 4]])), [7, 3])  # any shape: flattened
    np.testing.assert_array_equal(f.slots([9]), [-1])  # not mapped yet
