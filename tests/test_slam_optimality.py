"""Eq. 1, the D-optimality criterion: value, properties, stability and refusals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import special_ortho_group

from trustnav_core.checks.slam import ellipsoid_volume_check
from trustnav_core.slam import d_optimality


def _spd(rng, d, cond=10.0, scale=1.0):
    q = special_ortho_group.rvs(d, random_state=rng)
    lam = scale * np.geomspace(1.0, cond, d)
    return (q * lam) @ q.T, lam


def test_eq01_equals_geometric_mean_of_eigenvalues_and_det_root(rng):
    for d in (1, 2, 3, 4, 7, 30):
        cov, lam = _spd(rng, d)
        expected = np.exp(np.mean(np.log(lam)))
        assert d_optimality(cov) == pytest.approx(expected, rel=1e-12)
        assert d_optimality(cov, method="eigh") == pytest.approx(expected, rel=1e-12)
        assert d_optimality(cov) == pytest.approx(np.linalg.det(cov) ** (1 / d), rel=1e-10)


def test_eq01_scale_and_rotation_invariance(rng):
    cov, _ = _spd(rng, 5, cond=1e3)
    q = special_ortho_group.rvs(5, random_state=rng)
    assert d_optimality(q @ cov @ q.T) == pytest.approx(d_optimality(cov), rel=1e-12)
    for c in (1e-6, 3.0, 1e8):
        assert d_optimality(c * cov) == pytest.approx(c * d_optimality(cov), rel=1e-12)


def test_eq01_stable_where_the_determinant_under_or_overflows(rng):
    cov, lam = _spd(rng, 300, cond=1e4, scale=1e-4)  # f_D = 1e-2, det = 1e-600 underflows to 0
    assert np.linalg.det(cov) == 0.0
    assert d_optimality(cov) == pytest.approx(np.exp(np.mean(np.log(lam))), rel=1e-9)
    big = 1e3 * np.eye(200)
    with np.errstate(over="ignore"):  # the naive form overflows: that is the point
        assert np.isinf(np.linalg.det(big))
    assert d_optimality(big) == pytest.approx(1e3)
    tiny = 1e-280 * np.diag([1.0, 2.0, 4.0])
    assert d_optimality(tiny) == pytest.approx(2e-280, rel=1e-12)
    assert d_optimality(tiny, method="eigh") == pytest.approx(2e-280, rel=1e-12)


def test_eq01_monotone_as_information_is_added(rng):
    cov, _ = _spd(rng, 4, cond=50)
    h = rng.normal(size=(2, 4))
    r = np.diag([0.1, 0.3])
    posterior = np.linalg.inv(np.linalg.inv(cov) + h.T @ np.linalg.inv(r) @ h)
    assert d_optimality(posterior) < d_optimality(cov)


def test_eq01_small_scalar_path_matches_numpy_path(rng):
    for d in (1, 2, 3, 4):
        for _ in range(20):
            cov, _ = _spd(rng, d, cond=rng.uniform(1, 1e6), scale=10 ** rng.uniform(-8, 3))
            assert d_optimality(cov) == pytest.approx(d_optimality(cov, method="eigh"), rel=1e-9)


def test_eq01_batches(rng):
    covs = np.stack([_spd(rng, 3)[0] for _ in range(4)])
    np.testing.assert_allclose(d_optimality(covs), [d_optimality(c) for c in covs], rtol=1e-12)


def test_eq01_singular_psd_gives_zero():
    assert d_optimality(np.diag([1.0, 0.0, 2.0])) == 0.0
    v = np.array([[1.0], [2.0], [3.0]])
    assert d_optimality(v @ v.T) < 1e-5  # rank one: zero up to round-off


@pytest.mark.parametrize(
    "bad, error, pattern",
    [
        (np.array([[1.0, 0.5], [0.0, 1.0]]), ValueError, "symmetric"),
        (np.array([[1.0, 2.0], [2.0, 1.0]]), ValueError, "positive semi-definite"),
        (-np.eye(3), ValueError, "positive semi-definite"),
        (np.array([[1.0, np.nan], [np.nan, 1.0]]), ValueError, "non-finite"),
        (np.array([[1.0, 0, 0], [0, 1.0, np.nan], [0, np.nan, 1.0]]), ValueError, "non-finite"),
        (np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, np.inf]]), ValueError, "non-finite"),
        (np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1e-3]]), ValueError, "positive semi-definite"),
        (np.ones((2, 3)), ValueError, "square"),
        (np.ones(3), ValueError, "square"),
        (np.zeros((0, 0)), ValueError, "square"),
        ([["a", "b"], ["c", "d"]], TypeError, "numeric"),
    ],
)
def test_eq01_refuses_bad_input(bad, error, pattern):
    with pytest.raises(error, match=pattern):
        d_optimality(bad)


def test_eq01_refuses_indefinite_large_matrix(rng):
    cov, _ = _spd(rng, 50)
    q = np.linalg.eigh(cov)[1][:, 0]
    with pytest.raises(ValueError, match="smallest eigenvalue"):
        d_optimality(cov - 2 * np.max(np.linalg.eigvalsh(cov)) * np.outer(q, q))
    with pytest.raises(ValueError, match="method"):
        d_optimality(cov, method="det")


def test_eq01_is_the_confidence_ellipsoid_volume(rng):
    cov = np.array([[0.04, 0.018, 0.004], [0.018, 0.025, -0.003], [0.004, -0.003, 0.01]])
    result = ellipsoid_volume_check(cov, rng)
    assert result.passed, result.summary()


def test_eq01_volume_check_fails_for_a_optimality(rng):
    cov = np.array([[0.04, 0.018, 0.004], [0.018, 0.025, -0.003], [0.004, -0.003, 0.01]])
    wrong = ellipsoid_volume_check(cov, rng, f_d=lambda c: np.trace(c) / len(c))
    assert not wrong.passed, wrong.summary()


def test_eq01_symmetry_is_checked_per_matrix_of_a_batch(rng):
    """A batch is refused when any one matrix is asymmetric relative to its *own* scale — also when
    another matrix of the batch is much larger — and the error says why."""
    big, _ = _spd(rng, 3, scale=1e6)
    small, _ = _spd(rng, 3, scale=1e-3)
    small[0, 1] += 1e-5  # 1 % of its scale: asymmetric; 1e-11 of the big one's
    with pytest.raises(ValueError, match="symmetric matrix"):
        d_optimality(np.stack([big, small]))
    with pytest.raises(ValueError, match="symmetric matrix"):
        d_optimality(small[None])
    # the message gives the worst matrix's own ratio max |Σ − Σᵀ| / max |Σ|; an all-zero matrix
    # (symmetric, scale 0) beside it is no 0/0
    ratio = np.abs(small - small.T).max() / np.abs(small).max()
    with pytest.raises(ValueError, match=rf"= {ratio:.3g} > "):
        d_optimality(np.stack([np.zeros((3, 3)), small, big]))


def test_eq01_batches_of_any_rank_and_batches_on_the_eigenvalue_path(rng):
    covs = np.stack([_spd(rng, 3)[0] for _ in range(4)]).reshape(2, 2, 3, 3)  # two batch axes
    out = d_optimality(covs)
    assert out.shape == (2, 2)
    np.testing.assert_allclose(out, [[d_optimality(c) for c in row] for row in covs], rtol=1e-12)
    singular = np.stack([np.diag([1.0, 0.0, 2.0]), np.diag([2.0, 0.0, 0.5])])  # Cholesky fails: eigenvalues decide
    for batch in (singular, singular[:1]):
        res = d_optimality(batch)
        assert isinstance(res, np.ndarray) and res.shape == (len(batch),)
        np.testing.assert_array_equal(res, 0.0)


@pytest.mark.parametrize("d", [2, 4])
def test_eq01_scalar_cholesky_takes_small_pivots(rng, d):
    """The scalar path of small matrices factorises pivots below 1 itself (it defers to numpy only
    for a non-positive pivot) and agrees with the eigenvalues."""
    from trustnav_core.slam.optimality import _small_cholesky_fd

    cov, lam = _spd(rng, d, cond=3.0, scale=1e-3)  # every pivot well below 1
    out = _small_cholesky_fd(cov.tolist(), d)
    assert out is not None
    assert out == pytest.approx(float(np.exp(np.mean(np.log(lam)))), rel=1e-12)
