"""Checks of the sampling baselines (book chapter 10b): MC dropout's inverted dropout is unbiased
with the Bernoulli variance, and the k-sample action moments are the unbiased sample moments."""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from trustnav_core.checks.result import CheckResult, sample_moments

__all__ = ["check_inverted_dropout", "dropout_unscaled", "check_sample_moments_unbiased", "sample_cov_biased"]


def dropout_unscaled(h: torch.Tensor, p: float, generator=None) -> torch.Tensor:
    """A wrong dropout: masks without the 1/(1 − p) rescaling (its mean is (1 − p) h)."""
    keep = torch.rand(h.shape, dtype=h.dtype, generator=generator) >= p
    return h * keep.to(h.dtype)


def check_inverted_dropout(h, p: float, n_draws: int = 20000, seed: int = 0, dropout: Callable | None = None,
                           k: float = 5.0) -> CheckResult:
    """Monte Carlo, float64: over ``n_draws`` masks, ``dropout(h, p)`` has mean ``h`` and variance
    ``h² p / (1 − p)`` per entry (nonzero entries of ``h [n]``); the standard errors come from the draws."""
    from trustnav_core.agents.mc_dropout import inverted_dropout

    dropout = dropout or inverted_dropout
    h = torch.as_tensor(np.asarray(h, dtype=np.float64))
    if h.ndim != 1 or not (h != 0).any():
        raise ValueError("h must be a vector [n] with nonzero entries")
    h = h[h != 0]
    g = torch.Generator().manual_seed(seed)
    draws = dropout(h.unsqueeze(0).expand(n_draws, -1).contiguous(), p, g).numpy()
    m = sample_moments(draws)
    var_analytic = h.numpy() ** 2 * p / (1 - p)
    analytic = np.concatenate([h.numpy(), var_analytic])
    estimate = np.concatenate([m["mean"], np.diag(m["cov"])])
    stderr = np.concatenate([m["mean_se"], np.diag(m["cov_se"])])
    return CheckResult(f"inverted dropout p={p:g}: mean h, variance h²p/(1−p)", analytic, estimate, stderr, k=k,
                       n_samples=n_draws)


def sample_cov_biased(samples: torch.Tensor):
    """A wrong estimator: the covariance divided by k instead of k − 1 (biased low by (k − 1)/k)."""
    from trustnav_core.moments import Gaussian

    k = samples.shape[0]
    mean = samples.mean(0)
    c = samples - mean
    return Gaussian(mean, torch.einsum("kbi,kbj->bij", c, c) / k)


def check_sample_moments_unbiased(k_samples: int = 3, n_repeats: int = 20000, seed: int = 0,
                                  estimator: Callable | None = None, k: float = 5.0) -> CheckResult:
    """Monte Carlo, float64: the k-sample estimator of the action moments (``estimator``, default
    :func:`~trustnav_core.agents.sampling.sample_moments_torch`) applied to ``n_repeats`` independent
    sets of k draws from a known correlated 3-d Gaussian has expectation (μ, Σ) — unbiased for
    every k ≥ 2. Small k makes a wrong 1/k normalisation visible."""
    from trustnav_core.agents.sampling import sample_moments_torch

    estimator = estimator or sample_moments_torch
    g = torch.Generator().manual_seed(seed)
    mu = torch.tensor([0.2, 0.5, 0.3], dtype=torch.float64)
    a = torch.tensor([[0.10, 0.00, 0.00], [-0.05, 0.08, 0.00], [0.02, -0.03, 0.06]], dtype=torch.float64)
    sigma = a @ a.T
    x = mu + torch.randn(k_samples, n_repeats, 3, generator=g, dtype=torch.float64) @ a.T  # [k, R, 3]
    est = estimator(x)
    iu = np.triu_indices(3)
    per_repeat = np.concatenate([est.mean.numpy(), est.cov.numpy()[:, iu[0], iu[1]]], axis=1)  # [R, 3 + 6]
    m = sample_moments(per_repeat)
    analytic = np.concatenate([mu.numpy(), sigma.numpy()[iu]])
    return CheckResult(f"{k_samples}-sample action moments unbiased", analytic, m["mean"], m["mean_se"], k=k,
                       n_samples=n_repeats)
