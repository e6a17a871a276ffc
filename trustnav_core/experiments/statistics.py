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

Shapes: a *score matrix* is ``[n_runs, n_tasks]`` (one row per training seed, one column per
condition); a 1-D array is one task. NaN entries are not allowed (average episodes first).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

__all__ = ["iqm", "stratified_bootstrap", "bootstrap_ci", "difference_ci", "performance_profile",
           "probability_of_improvement", "mann_whitney_p", "holm", "min_detectable_effect", "CI_LEVEL"]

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
