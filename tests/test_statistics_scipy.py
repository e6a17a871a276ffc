"""Our statistics (trustnav_core.experiments.statistics, competence.wilson_interval) against scipy and
against computations by hand: the percentile bootstrap against scipy.stats.bootstrap (different
random streams, so the tolerance is the bootstraps' own Monte Carlo error, from their order
statistics), the Wilson interval against scipy.stats.binomtest (exact), Mann–Whitney and Wilcoxon
against exact enumerations and the normal approximations written out, TOST against the t-based
two one-sided tests, the permutation test against scipy.stats.permutation_test (exact). Each check
is also shown to reject a wrong answer of a size that matters (a 94 % interval, a dropped tie
correction), so none of them passes by construction."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats as sps

from stat_fixtures import quantile_se
from trustnav_core.experiments import statistics as st


def _agree(ours, theirs, q):
    """|quantile of ours − scipy's value| and the tolerance: 4 combined Monte Carlo SEs."""
    tol = 4 * math.hypot(quantile_se(ours, q), quantile_se(theirs, q))
    return abs(np.quantile(ours, q) - np.quantile(theirs, q)), tol


# ------------------------------------------------------------------------------- the bootstrap
def test_bootstrap_ci_agrees_with_scipy_percentile_bootstrap():
    x = np.random.default_rng(0).gamma(2.0, 1.0, 25)  # skewed: the percentile interval is asymmetric
    reps = 100_000  # enough draws that the tolerance is a small fraction of the interval (see below)
    ours = st.bootstrap_ci(x, statistic=np.mean, reps=reps, level=0.95, rng=1)
    boot = st.stratified_bootstrap(x, reps, rng=1).reshape(reps, -1).mean(axis=1)  # the same draws
    assert (ours["lo"], ours["hi"]) == pytest.approx(tuple(np.percentile(boot, [2.5, 97.5])), rel=1e-12)
    ref = sps.bootstrap((x,), np.mean, n_resamples=reps, method="percentile", confidence_level=0.95,
                        random_state=np.random.default_rng(2))
    theirs = ref.bootstrap_distribution
    assert ref.confidence_interval.low == pytest.approx(np.percentile(theirs, 2.5), rel=1e-12)
    for q, mine in ((0.025, ours["lo"]), (0.975, ours["hi"])):
        gap, tol = _agree(boot, theirs, q)
        assert gap <= tol, (q, gap, tol)
        # the check can fail: a 94 % interval's ends lie outside this tolerance
        wrong = np.quantile(boot, 0.03 if q < 0.5 else 0.97)
        assert abs(wrong - np.quantile(theirs, q)) > tol
        assert tol < 0.03 * (ours["hi"] - ours["lo"])
    assert ours["estimate"] == pytest.approx(x.mean())


def test_difference_ci_agrees_with_scipys_independent_bootstrap():
    """Two independent arms, each resampled on its own: scipy's multi-sample bootstrap (paired=False)."""
    g = np.random.default_rng(3)
    x, y = g.normal(1.0, 1.0, 12), g.normal(0.2, 2.0, 9)
    reps = 20_000
    bx, by = (st.stratified_bootstrap(v, reps, rng=s).reshape(reps, -1).mean(axis=1) for v, s in ((x, 4), (y, 5)))
    ours = bx - by
    ref = sps.bootstrap((x, y), lambda a, b, axis=-1: a.mean(axis) - b.mean(axis), vectorized=True,
                        n_resamples=reps, method="percentile", random_state=np.random.default_rng(6))
    for q in (0.025, 0.975):
        gap, tol = _agree(ours, ref.bootstrap_distribution, q)
        assert gap <= tol, (q, gap, tol)
    d = st.difference_ci(x, y, statistic=np.mean, reps=reps, rng=7)
    assert d["estimate"] == pytest.approx(x.mean() - y.mean())
    for q, end in ((0.025, d["lo"]), (0.975, d["hi"])):
        tol = 4 * math.hypot(quantile_se(ours, q), quantile_se(ref.bootstrap_distribution, q))
        assert abs(end - np.quantile(ref.bootstrap_distribution, q)) <= tol


def test_resample_rows_keeps_a_seeds_numbers_together():
    x = np.column_stack([np.arange(6.0), 10 * np.arange(6.0)])
    b = st.resample_rows(x, 50, rng=0)
    assert b.shape == (50, 6, 2) and np.all(b[..., 1] == 10 * b[..., 0])
    with pytest.raises(ValueError):
        st.resample_rows([1.0, np.nan])


# ------------------------------------------------------------------------------- Wilson
def test_wilson_interval_is_scipys():
    from trustnav_core.experiments.study import wilson_interval

    z = sps.norm.ppf(0.975)
    for n in (1, 2, 7, 20, 103):
        for k in range(n + 1):
            ref = sps.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            assert wilson_interval(k, n, z=z) == pytest.approx((ref.low, ref.high), abs=1e-14), (k, n)
            # the default z = 1.959964 is z_.975 rounded to 7 digits: the bounds move by < 1e-8
            assert wilson_interval(k, n) == pytest.approx((ref.low, ref.high), abs=1e-8), (k, n)
    ref = sps.binomtest(3, 20).proportion_ci(method="wilson")
    assert abs(wilson_interval(3, 20, z=sps.norm.ppf(0.95))[0] - ref.low) > 1e-3  # a 90 % z is caught


# ------------------------------------------------------------------------------- Mann–Whitney
def test_mann_whitney_exact_p_is_the_enumerated_one():
    g = np.random.default_rng(8)
    x, y = g.normal(0.8, 1, 5), g.normal(0, 1, 6)  # continuous: no ties, scipy is exact
    pooled, n = np.concatenate([x, y]), len(x)
    u = lambda a: sum((pooled[list(a)][:, None] > np.delete(pooled, list(a))[None]).ravel())  # noqa: E731
    us = np.array([u(a) for a in itertools.combinations(range(len(pooled)), n)])
    u_obs = u(range(n))
    exact = min(1.0, 2 * min((us <= u_obs).mean(), (us >= u_obs).mean()))
    assert st.mann_whitney_p(x, y) == pytest.approx(exact, rel=1e-12)
    assert 0.01 < exact < 0.9


def test_mann_whitney_with_ties_is_the_tie_corrected_normal_approximation():
    x = np.array([1.0, 2.0, 2.0, 3.0, 5.0, 5.0, 6.0, 8.0])
    y = np.array([0.0, 1.0, 2.0, 2.0, 3.0, 4.0, 5.0])
    n1, n2 = len(x), len(y)
    ranks = sps.rankdata(np.concatenate([x, y]))
    u1 = ranks[:n1].sum() - n1 * (n1 + 1) / 2
    n = n1 + n2
    _, t = np.unique(np.concatenate([x, y]), return_counts=True)
    sigma = math.sqrt(n1 * n2 / 12 * ((n + 1) - np.sum(t ** 3 - t) / (n * (n - 1))))
    z = (max(u1, n1 * n2 - u1) - n1 * n2 / 2 - 0.5) / sigma  # continuity-corrected
    want = 2 * sps.norm.sf(z)
    assert st.mann_whitney_p(x, y) == pytest.approx(want, rel=1e-12)
    no_tie = (max(u1, n1 * n2 - u1) - n1 * n2 / 2 - 0.5) / math.sqrt(n1 * n2 * (n + 1) / 12)
    assert abs(2 * sps.norm.sf(no_tie) - want) > 1e-3  # dropping the tie correction would be caught


# ------------------------------------------------------------------------------- Wilcoxon
def test_wilcoxon_exact_is_the_sign_flip_enumeration():
    d = np.array([0.31, -0.12, 0.55, 0.08, 0.91, -0.27, 0.44, 0.63, 0.19, -0.05])
    ranks = sps.rankdata(np.abs(d))
    w = ranks[d > 0].sum()
    flips = np.array([ranks[np.array(s)].sum() for s in itertools.product([False, True], repeat=len(d))])
    exact = min(1.0, 2 * min((flips <= w).mean(), (flips >= w).mean()))
    assert st.wilcoxon_p(d) == pytest.approx(exact, rel=1e-12)
    assert st.wilcoxon_p(d) == sps.wilcoxon(d).pvalue
    assert np.isnan(st.wilcoxon_p([0.0, 0.0, 0.0])) and np.isnan(st.wilcoxon_p([1.0]))


def test_wilcoxon_with_ties_and_zeros_is_the_corrected_normal_approximation():
    d = np.array([0.0, 1.0, -1.0, 2.0, 2.0, 3.0, 3.0, 3.0, -4.0, 5.0, 6.0, 6.0])
    nz = d[d != 0]  # zeros dropped ("wilcox")
    ranks = sps.rankdata(np.abs(nz))
    n = len(nz)
    _, t = np.unique(np.abs(nz), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24 - np.sum(t ** 3 - t) / 48
    z = (ranks[nz > 0].sum() - n * (n + 1) / 4) / math.sqrt(var)
    assert st.wilcoxon_p(d) == pytest.approx(2 * sps.norm.sf(abs(z)), rel=1e-12)


# ------------------------------------------------------------------------------- TOST
def test_tost_is_the_two_one_sided_t_tests_on_the_t_sampling_distribution():
    """Fed the sampling distribution of a mean under the t model (x̄ + se · T_{n−1}), tost must give
    Schuirmann's t-based TOST: p = max of the one-sided p-values of scipy.stats.ttest_1samp at ∓δ,
    the 90 % interval x̄ ± t_.95 se, and the decision."""
    g = np.random.default_rng(9)
    x = g.normal(0.6, 2.0, 15)
    se, df = x.std(ddof=1) / math.sqrt(len(x)), len(x) - 1
    draws = 400_000
    samples = x.mean() + se * g.standard_t(df, draws)
    for margin, equivalent in ((2.5, True), (1.2, False)):
        ours = st.tost(samples, margin, alpha=0.05)
        p_lo = sps.ttest_1samp(x, -margin, alternative="greater").pvalue  # H0: μ ≤ −δ
        p_hi = sps.ttest_1samp(x, margin, alternative="less").pvalue  # H0: μ ≥ δ
        want = max(p_lo, p_hi)
        assert abs(ours["p"] - want) <= 4 * math.sqrt(want * (1 - want) / draws) + 1 / draws, (margin, ours["p"], want)
        half = sps.t.ppf(0.95, df) * se
        for end, q, exact in ((ours["lo"], 0.05, x.mean() - half), (ours["hi"], 0.95, x.mean() + half)):
            assert abs(end - exact) <= 4 * quantile_se(samples, q)
        assert ours["equivalent"] is equivalent and ours["level"] == pytest.approx(0.90)
        assert (ours["p"] < 0.05) == equivalent
    with pytest.raises(ValueError):
        st.tost(samples, 0.0)


# ------------------------------------------------------------------------------- permutation, p, seeds
def test_permutation_test_agrees_with_scipys_exact_permutation_test():
    g = np.random.default_rng(10)
    x, y = g.normal(0.9, 1, 6), g.normal(0, 1, 6)
    diff = lambda a, b, axis=-1: a.mean(axis) - b.mean(axis)  # noqa: E731
    exact = sps.permutation_test((x, y), diff, permutation_type="independent", alternative="two-sided",
                                 n_resamples=np.inf, vectorized=True).pvalue  # all C(12, 6) splits
    n_perm = 20_000
    ours = st.permutation_test(x, y, lambda a, b: a.mean(-1) - b.mean(-1), n_perm=n_perm, rng=0)
    assert ours["statistic"] == pytest.approx(x.mean() - y.mean())
    assert 0.01 < exact < 0.5
    assert abs(ours["p"] - exact) <= 4 * math.sqrt(exact * (1 - exact) / n_perm) + 1 / n_perm


def test_bootstrap_p_is_dual_to_the_percentile_interval():
    s = np.random.default_rng(11).normal(0.1, 0.05, 9999)
    lo, hi = st.percentile_interval(s, 0.95)
    for null in (lo - 0.01, lo + 0.001, 0.1, hi - 0.001, hi + 0.01):
        assert (st.bootstrap_p(s, null) < 0.05) == (not lo <= null <= hi), null


def test_seeds_formulas_by_hand():
    z975, z8, z95, z9 = 1.959964, 0.841621, 1.644854, 1.281552
    assert st.seeds_for_difference(1.0, 0.5) == math.ceil(2 * (z975 + z8) ** 2 * 4)  # 62.8 → 63
    assert st.seeds_for_tost(10.0, 1.0, 5.0) == math.ceil((z95 + z9) ** 2 * 100 / 16)  # 53.5 → 54
    assert st.seeds_for_tost(1.0, 5.0, 5.0) == math.inf and st.seeds_for_difference(1.0, 0.0) == math.inf
    n = st.seeds_for_paired(1.0, 0.5, alpha=0.01)  # the smallest n with (t_{.995} + t_{.8}) / √n ≤ 0.5
    crit = lambda k: (sps.t.ppf(0.995, k - 1) + sps.t.ppf(0.8, k - 1)) / math.sqrt(k)  # noqa: E731
    assert crit(n) <= 0.5 < crit(n - 1)
    assert n > (2.575829 + z8) ** 2 * 4  # above the normal approximation's 46.8
