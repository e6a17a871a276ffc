"""Statistics with the training seed as the unit (book chapter 9).

The tools of Agarwal, Schwarzer, Castro, Courville & Bellemare, "Deep reinforcement learning at the
edge of the statistical precipice", NeurIPS 2021 (its library is ``rliable``; these functions use
its definitions and are cross-checked against it in ``tests/test_experiments_statistics.py`` when it
is installed):

- :func:`iqm` — the interquartile mean, the mean of the middle 50 % of all runs × tasks scores
  (``scipy.stats.trim_mean(x, 0.25)``, as ``rliable.metrics.aggregate_iqm``);
- :func:`stratified_bootstrap` / :func:`bootstrap_ci` — percentile bootstrap CIs where the runs
  (training seeds) are resampled with replacement *independently within each task* (condition),
  as ``rliable.library.StratifiedBootstrap``;
- :func:`performance_profile` — the fraction of runs with a score above τ, with bootstrap bands;
- :func:`probability_of_improvement` — P(X > Y) + ½ P(X = Y) per task (the Mann–Whitney U statistic
  divided by n_x n_y), averaged over tasks, with a CI from resampling X and Y independently;
- :func:`holm` — Holm–Bonferroni adjusted p-values (Holm 1979, "A simple sequentially rejective
  multiple test procedure");
- :func:`min_detectable_effect` — the smallest difference of means two arms of n seeds detect with
  a two-sided two-sample test at level α and the given power (normal and t approximations).

For the claims study (``results/canonical/PROTOCOL.md``, :mod:`.claims`), tests whose replicate is
a training seed carrying *several* numbers (its mean return at two levels, say), so a seed's numbers
are resampled together:

- :func:`resample_rows` — seeds (rows) drawn with replacement, a row's columns kept together;
- :func:`percentile_interval`, :func:`bootstrap_p` — the percentile interval of a sampling
  distribution and its dual two-sided p-value;
- :func:`tost` — two one-sided tests of equivalence within ±margin (the 1 − 2α interval inside);
- :func:`permutation_test` — a two-sided permutation test of a statistic of two independent arms;
- :func:`wilcoxon_p` — the two-sided Wilcoxon signed-rank test, exact where that is valid;
- :func:`seeds_for_difference`, :func:`seeds_for_tost`, :func:`seeds_for_paired` — the seeds per
  arm at which an effect is resolved at the given power (normal or t approximations).

Shapes: a *score matrix* is ``[n_runs, n_tasks]`` (one row per training seed, one column per
condition); a 1-D array is one task. NaN entries are not allowed (average episodes first).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["iqm", "stratified_bootstrap", "bootstrap_ci", "difference_ci", "performance_profile",
           "probability_of_improvement", "mann_whitney_p", "holm", "min_detectable_effect", "resample_rows",
           "percentile_interval", "bootstrap_p", "tost", "permutation_test", "wilcoxon_p", "seeds_for_difference",
           "seeds_for_tost", "seeds_for_paired", "CI_LEVEL"]

CI_LEVEL = 0.95


def _matrix(scores) -> np.ndarray:
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(f"scores must be [n_runs] or [n_runs, n_tasks], got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("scores contain NaN or inf: average each seed's episodes first")
    return x


def iqm(scores, axis=None) -> float | np.ndarray:
    """Interquartile mean: the mean of the scores between the 25th and 75th percentile, 25 % cut
    from each end of all runs × tasks (``axis=None``) or along ``axis``."""
    return stats.trim_mean(np.asarray(scores, dtype=np.float64), 0.25, axis=axis)


def stratified_bootstrap(scores, reps: int = 2000, rng=None) -> np.ndarray:
    """Resampled score matrices ``[reps, n_runs, n_tasks]``: for every task, its runs drawn with
    replacement independently of the other tasks (stratified over tasks)."""
    x = _matrix(scores)
    rng = np.random.default_rng(rng)
    n, t = x.shape
    idx = rng.integers(0, n, size=(reps, n, t))
    return np.take_along_axis(np.broadcast_to(x, (reps, n, t)), idx, axis=1)


def _vectorised(statistic, boot: np.ndarray) -> np.ndarray:
    """``statistic`` of each resampled matrix of ``boot [reps, n, T]`` (one number each)."""
    flat = boot.reshape(len(boot), -1)
    if statistic is iqm:
        return iqm(flat, axis=1)
    if statistic is np.mean:
        return flat.mean(axis=1)
    return np.array([statistic(b) for b in boot])


def _interval(samples: np.ndarray, level: float) -> tuple[float, float]:
    a = (1.0 - level) / 2.0
    lo, hi = np.percentile(samples, [100 * a, 100 * (1 - a)], axis=0)
    return lo, hi


def bootstrap_ci(scores, statistic=iqm, reps: int = 2000, level: float = CI_LEVEL, rng=None) -> dict:
    """Point estimate and percentile stratified-bootstrap CI of ``statistic`` (of a
    ``[n_runs, n_tasks]`` matrix, ``axis=None`` semantics: one number) — rliable's
    ``get_interval_estimates`` with ``method="percentile"``. Returns ``{"estimate", "lo", "hi", "n"}``."""
    x = _matrix(scores)
    boot = stratified_bootstrap(x, reps, rng)
    lo, hi = _interval(_vectorised(statistic, boot), level)
    return {"estimate": float(statistic(x)), "lo": float(lo), "hi": float(hi), "n": int(x.shape[0])}


def difference_ci(x, y, statistic=iqm, reps: int = 2000, level: float = CI_LEVEL, rng=None) -> dict:
    """``statistic(x) − statistic(y)`` for two independent arms (score matrices with the same
    tasks, any numbers of runs), with a percentile CI from resampling each arm's runs (stratified
    over tasks) independently. Returns ``{"estimate", "lo", "hi", "n_x", "n_y"}``."""
    x, y = _matrix(x), _matrix(y)
    rng = np.random.default_rng(rng)
    bx, by = stratified_bootstrap(x, reps, rng), stratified_bootstrap(y, reps, rng)
    lo, hi = _interval(_vectorised(statistic, bx) - _vectorised(statistic, by), level)
    return {"estimate": float(statistic(x) - statistic(y)), "lo": float(lo), "hi": float(hi),
            "n_x": int(x.shape[0]), "n_y": int(y.shape[0])}


def performance_profile(scores, taus, reps: int = 2000, level: float = CI_LEVEL, rng=None) -> dict:
    """Score distribution (rliable's performance profile with ``use_score_distribution=True``): for
    each τ in ``taus [k]``, the fraction of runs × tasks with score > τ, with a stratified-bootstrap
    band. Returns arrays ``{"tau", "fraction", "lo", "hi"}`` of shape ``[k]``."""
    x = _matrix(scores)
    taus = np.asarray(taus, dtype=np.float64)
    boot = stratified_bootstrap(x, reps, rng).reshape(reps, -1)
    frac = (x.reshape(-1)[None, :] > taus[:, None]).mean(axis=1)
    bfrac = (boot[:, None, :] > taus[None, :, None]).mean(axis=2)  # [reps, k]
    lo, hi = _interval(bfrac, level)
    return {"tau": taus, "fraction": frac, "lo": lo, "hi": hi}


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Mean over tasks of P(X > Y) + ½ P(X = Y); x ``[..., n_x, T]``, y ``[..., n_y, T]`` → ``[...]``."""
    gt = (x[..., :, None, :] > y[..., None, :, :]).mean(axis=(-3, -2))
    eq = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return np.mean(gt + 0.5 * eq, axis=-1)


def probability_of_improvement(x, y, reps: int = 2000, level: float = CI_LEVEL, rng=None) -> dict:
    """P(X > Y): the probability that a run of arm X scores higher than a run of arm Y on a task
    (ties count ½), averaged over tasks — the Mann–Whitney U of each task over n_x n_y (Agarwal et
    al. 2021, §4 "probability of improvement"). CI: runs of X and of Y resampled independently,
    stratified over tasks. Returns ``{"estimate", "lo", "hi", "n_x", "n_y"}``."""
    x, y = _matrix(x), _matrix(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y need the same tasks, got {x.shape[1]} and {y.shape[1]}")
    rng = np.random.default_rng(rng)
    bx, by = stratified_bootstrap(x, reps, rng), stratified_bootstrap(y, reps, rng)
    lo, hi = _interval(_poi(bx, by), level)
    return {"estimate": float(_poi(x, y)), "lo": float(lo), "hi": float(hi), "n_x": int(x.shape[0]), "n_y": int(y.shape[0])}


def mann_whitney_p(x, y) -> float:
    """Two-sided Mann–Whitney U test p-value of two independent samples of per-seed values
    (``scipy.stats.mannwhitneyu``, exact where scipy uses it: small samples without ties)."""
    x, y = np.asarray(x, dtype=np.float64).ravel(), np.asarray(y, dtype=np.float64).ravel()
    if len(x) < 1 or len(y) < 1:
        return float("nan")
    return float(stats.mannwhitneyu(x, y, alternative="two-sided").pvalue)


def holm(p_values) -> np.ndarray:
    """Holm–Bonferroni adjusted p-values ``[m]`` (in the input order): the i-th smallest p is
    multiplied by (m − i + 1), made monotone, capped at 1. Reject where adjusted p < α; this controls
    the family-wise error rate at α. NaN entries stay NaN and do not count in m."""
    p = np.asarray(p_values, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    m = len(ok)
    if m == 0:
        return out
    order = ok[np.argsort(p[ok], kind="stable")]
    adj = np.maximum.accumulate((m - np.arange(m)) * p[order])
    out[order] = np.minimum(adj, 1.0)
    return out


def min_detectable_effect(sd: float, n: int, alpha: float = 0.05, power: float = 0.8,
                          method: str = "t") -> float:
    """Smallest true difference of means that a two-sided two-sample test of two arms with ``n``
    seeds each and between-seed standard deviation ``sd`` detects with probability ``power``:

    normal approximation ``(z_{1−α/2} + z_{power}) · sd · √(2/n)``; ``method="t"`` uses Student t
    quantiles with 2n − 2 degrees of freedom in their place (slightly larger for small n). A
    Mann–Whitney test has asymptotic relative efficiency 3/π ≈ 0.955 against the t-test under
    normal scores: it needs about n / 0.955 seeds for the same power."""
    if n < 2 or not (sd >= 0) or not (0 < alpha < 1) or not (0 < power < 1):
        raise ValueError(f"need n ≥ 2, sd ≥ 0, 0 < alpha, power < 1; got n={n}, sd={sd}, alpha={alpha}, power={power}")
    if method == "normal":
        q = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    elif method == "t":
        df = 2 * n - 2
        q = stats.t.ppf(1 - alpha / 2, df) + stats.t.ppf(power, df)
    else:
        raise ValueError(f"method must be 'normal' or 't', got {method!r}")
    return float(q * sd * math.sqrt(2.0 / n))


# ------------------------------------------------------------------ seeds carrying several numbers
def resample_rows(x, reps: int = 2000, rng=None) -> np.ndarray:
    """``[reps, n, ...]``: the rows of ``x [n, ...]`` (one per training seed) drawn with replacement,
    each row whole — unlike :func:`stratified_bootstrap`, which draws every column on its own and so
    would unpair a seed's numbers at two levels."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1 or len(x) < 1:
        raise ValueError(f"need at least one row, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("rows contain NaN or inf: average each seed's episodes first")
    idx = np.random.default_rng(rng).integers(0, len(x), size=(reps, len(x)))
    return x[idx]


def percentile_interval(samples, level: float = CI_LEVEL) -> tuple[float, float]:
    """The central ``level`` percentile interval of a sampling distribution ``samples [B]``."""
    lo, hi = _interval(np.asarray(samples, dtype=np.float64), level)
    return float(lo), float(hi)


def bootstrap_p(samples, null: float = 0.0) -> float:
    """Two-sided p-value of ``H0: θ = null`` from a sampling distribution ``samples [B]`` of θ̂,
    the dual of :func:`percentile_interval`: ``2 min(#{θ* ≤ null} + 1, #{θ* ≥ null} + 1) / (B + 1)``,
    capped at 1. The +1 keeps a Monte Carlo p above 0, so p < α implies that the 1 − α interval
    excludes ``null``."""
    s = np.asarray(samples, dtype=np.float64)
    b = len(s)
    return float(min(1.0, 2 * min((s <= null).sum() + 1, (s >= null).sum() + 1) / (b + 1)))


def tost(samples, margin: float, alpha: float = 0.05) -> dict:
    """Two one-sided tests of equivalence, ``H0: |θ| ≥ margin`` against ``|θ| < margin``, from a
    sampling distribution ``samples [B]`` of θ̂ (a bootstrap's, say). Equivalent at level α when
    the 1 − 2α percentile interval lies inside (−margin, +margin) (Schuirmann 1987); the p-value
    is the larger one-sided one, ``max(P*(θ* ≤ −margin), P*(θ* ≥ margin))`` (+1 as in
    :func:`bootstrap_p`). Returns ``{"lo", "hi", "level", "p", "equivalent"}``."""
    if not margin > 0:
        raise ValueError(f"margin must be positive, got {margin}")
    s = np.asarray(samples, dtype=np.float64)
    lo, hi = percentile_interval(s, 1 - 2 * alpha)
    b = len(s)
    p = max(((s <= -margin).sum() + 1) / (b + 1), ((s >= margin).sum() + 1) / (b + 1))
    return {"lo": lo, "hi": hi, "level": 1 - 2 * alpha, "p": float(min(1.0, p)), "equivalent": bool(-margin < lo and hi < margin)}


def permutation_test(x, y, statistic, n_perm: int = 10_000, rng=None) -> dict:
    """Two-sided permutation test of ``statistic`` between two independent arms ``x [n_x, ...]`` and
    ``y [n_y, ...]`` (rows: training seeds): the seeds are pooled and split at random into arms of
    the same sizes ``n_perm`` times. ``statistic(a [B, n_x, ...], b [B, n_y, ...]) -> [B]`` (e.g. a
    difference of the arms' means). p = (1 + #{|T*| ≥ |T|}) / (n_perm + 1), with a relative slack of
    1e-12 on ≥ so that a permutation equal to the data counts despite rounding. Returns
    ``{"statistic", "p", "n_perm"}``."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    pooled = np.concatenate([x, y])
    nx = len(x)
    t_obs = float(statistic(x[None], y[None])[0])
    rng = np.random.default_rng(rng)
    perm = np.argsort(rng.random((n_perm, len(pooled))), axis=1)  # a uniform permutation per row
    t = statistic(pooled[perm[:, :nx]], pooled[perm[:, nx:]])
    hits = int((np.abs(t) >= abs(t_obs) * (1 - 1e-12)).sum())
    return {"statistic": t_obs, "p": (hits + 1) / (n_perm + 1), "n_perm": int(n_perm)}


def wilcoxon_p(d) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired differences ``d [n]`` against 0
    (``scipy.stats.wilcoxon``): the exact null distribution where it is valid (no zeros, no tied
    |d|, n ≤ 50), else the normal approximation with scipy's tie and zero corrections. NaN for
    fewer than 2 differences or all of them 0."""
    d = np.asarray(d, dtype=np.float64).ravel()
    if len(d) < 2 or not np.any(d != 0):
        return float("nan")
    exact = len(d) <= 50 and np.all(d != 0) and len(np.unique(np.abs(d))) == len(d)
    return float(stats.wilcoxon(d, alternative="two-sided", method="exact" if exact else "asymptotic").pvalue)


def _ceil_seeds(n: float) -> float:
    return float(math.ceil(n - 1e-9)) if math.isfinite(n) else float("inf")


def seeds_for_difference(sd: float, delta: float, alpha: float = 0.05, power: float = 0.8) -> float:
    """Seeds per arm at which a two-sided two-sample test at level α detects a true difference
    ``delta`` with the given power, between-seed SD ``sd``: n = 2 (z_{1−α/2} + z_power)² sd² / Δ²
    (normal approximation), rounded up; inf for Δ = 0."""
    if delta == 0:
        return float("inf")
    q = stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)
    return _ceil_seeds(2 * (q * sd / delta) ** 2)


def seeds_for_tost(sd: float, mu: float, margin: float, alpha: float = 0.05, power_quantile: float = 0.9) -> float:
    """Seeds at which TOST within ±margin (level α each side) shows equivalence of a true value
    ``mu`` (|mu| < margin), between-seed SD ``sd``: n = (z_{1−α} + z_q)² sd² / (margin − |mu|)² with
    z_q = z_{power_quantile} (the protocol registers q = 0.9, i.e. z_{1−β/2} at 80 % power),
    rounded up; inf where |mu| ≥ margin (equivalence cannot be shown)."""
    gap = margin - abs(mu)
    if gap <= 0:
        return float("inf")
    q = stats.norm.ppf(1 - alpha) + stats.norm.ppf(power_quantile)
    return _ceil_seeds((q * sd / gap) ** 2)


def seeds_for_paired(sd: float, delta: float, alpha: float = 0.05, power: float = 0.8, n_max: int = 100_000) -> float:
    """Seeds (pairs) at which a two-sided paired test at level α detects a mean difference
    ``delta`` with the given power, SD of the differences ``sd``: the t approximation, the smallest
    n ≥ 2 with (t_{1−α/2, n−1} + t_{power, n−1}) sd / √n ≤ |Δ| (a Wilcoxon signed-rank test needs
    about n / 0.955 under normal differences); inf for Δ = 0 or beyond ``n_max``."""
    if delta == 0:
        return float("inf")
    z = (stats.norm.ppf(1 - alpha / 2) + stats.norm.ppf(power)) * sd / abs(delta)
    n = max(2, int(math.floor(z * z)))  # the normal answer, from below: t quantiles only raise it
    while n <= n_max:
        if (stats.t.ppf(1 - alpha / 2, n - 1) + stats.t.ppf(power, n - 1)) * sd / math.sqrt(n) <= abs(delta):
            return float(n)
        n += 1
    return float("inf")
