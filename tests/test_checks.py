"""The check machinery itself: a true identity passes, a wrong one fails, bad input is refused."""

import numpy as np
import pytest

from trustnav_core.checks import ApproximationReport, CheckResult, sample_moments


def test_sample_moments_covariance_check_passes_for_true_covariance(rng):
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + 0.1 * np.eye(4)
    samples = rng.multivariate_normal(np.arange(4.0), cov, size=100_000)
    m = sample_moments(samples)
    assert CheckResult("cov", cov, m["cov"], m["cov_se"]).passed
    assert CheckResult("mean", np.arange(4.0), m["mean"], m["mean_se"]).passed


def test_sample_moments_check_fails_for_wrong_covariance(rng):
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + 0.1 * np.eye(4)
    samples = rng.multivariate_normal(np.zeros(4), cov, size=100_000)
    m = sample_moments(samples)
    wrong = cov.copy()
    wrong[0, 1] = wrong[1, 0] = cov[0, 1] + 0.1 * np.sqrt(cov[0, 0] * cov[1, 1])
    assert not CheckResult("cov", wrong, m["cov"], m["cov_se"]).passed


def test_cov_standard_error_matches_gaussian_theory(rng):
    # For a bivariate normal, Var(x y) = s_xx s_yy + s_xy^2 : the SE formula must agree.
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    n = 200_000
    m = sample_moments(rng.multivariate_normal(np.zeros(2), cov, size=n))
    theory = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
    np.testing.assert_allclose(m["cov_se"], theory, rtol=0.02)


def test_check_result_refuses_bad_input():
    with pytest.raises(ValueError, match="shapes differ"):
        CheckResult("x", np.zeros(2), np.zeros(3), np.ones(2))
    with pytest.raises(ValueError, match="positive"):
        CheckResult("x", np.zeros(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match=r"\[N, n\]"):
        sample_moments(np.zeros(5))


def test_approximation_report_measures_error():
    rep = ApproximationReport("a", approx=[1.0, 2.0], reference=[1.0, 2.5], reference_stderr=[0.01, 0.01])
    assert rep.abs_error == pytest.approx(0.5)
    assert rep.rel_error == pytest.approx(0.2)
    assert rep.error_to_noise == pytest.approx(50.0)


def test_require_raises_on_the_wrong_verdict():
    """``require`` is what makes a chapter's check cell fail its build: both directions must raise."""
    from trustnav_core.checks import CheckFailed, CheckResult

    good = CheckResult("good", analytic=[1.0, 2.0], estimate=[1.01, 1.98], stderr=[0.01, 0.01])
    bad = CheckResult("bad", analytic=[1.0, 2.0], estimate=[1.5, 2.0], stderr=[0.01, 0.01])
    assert good.require() is good and bad.require(fails=True) is bad
    with pytest.raises(CheckFailed, match="expected PASS"):
        bad.require()
    with pytest.raises(CheckFailed, match="expected FAIL"):
        good.require(fails=True)
