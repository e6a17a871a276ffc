"""What the two sampling baselines share: action moments estimated from k sampled passes.

Book chapter 10b, "The sampling baselines". Trust-Nav computes the mean μ_a and covariance Σ_a of
the action probabilities in one moment forward (Eq. 5–8). The baselines the paper says it beats
(§2.1: "sampling-based approximations … computationally costly") estimate the same two moments
from k random forward passes instead — k weight draws (Bayes-by-backprop) or k dropout masks
(MC dropout):

    μ̂_a = (1/k) Σ_i p_i,    Σ̂_a = 1/(k−1) Σ_i (p_i − μ̂_a)(p_i − μ̂_a)ᵀ,    p_i = f_{W_i}(s) ∈ Δ²

(unbiased; the standard error of μ̂_a is √(diag Σ_a / k)). The estimate is differentiable (the
randomness is reparameterised), so the same training rule and the same attack objective apply;
it is random per call, so an attack on it should average gradients over draws (EOT, chapter 10b).

Randomness comes from ``agent.generator`` when set (:meth:`reseed`; the sweep reseeds per work unit
so its rows are reproducible) and from torch's global generator otherwise (training: seeded by
``train``, whose checkpoint stores that generator's state, so a resumed run of either baseline is
bit-identical to an uninterrupted one, as for Trust-Nav and Det-Nav).
"""

from __future__ import annotations

import torch

from trustnav_core.moments import Gaussian

__all__ = ["sample_moments_torch", "SampledPolicyMixin"]


def sample_moments_torch(samples: torch.Tensor) -> Gaussian:
    """Mean ``[B, n]`` and unbiased covariance ``[B, n, n]`` of ``samples [k, B, n]`` (k ≥ 2), with gradients."""
    if samples.ndim != 3 or samples.shape[0] < 2:
        raise ValueError(f"samples must have shape [k >= 2, B, n], got {tuple(samples.shape)}")
    k = samples.shape[0]
    mean = samples.mean(0)
    c = samples - mean
    cov = torch.einsum("kbi,kbj->bij", c, c) / (k - 1)
    return Gaussian(mean, 0.5 * (cov + cov.transpose(-1, -2)), validate=False)


class SampledPolicyMixin:
    """``k`` (``config.mc_samples``), ``generator`` and :meth:`reseed` for a sampled policy."""

    sampled_policy = True
    generator: torch.Generator | None = None

    @property
    def k(self) -> int:
        """Sampled passes per policy evaluation (``config.mc_samples``)."""
        return int(self.config.mc_samples)

    @torch.no_grad()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """``argmax`` of the k-sample mean ``[B]``: a sampled policy's μ_a is not the mean-weight
        forward, so Trust-Nav's point-forward shortcut does not apply."""
        return self.policy(obs).mean.argmax(-1)

    def reseed(self, seed: int | None) -> None:
        """Draw the policy's randomness from a generator seeded with ``seed`` (None: torch's global one)."""
        if seed is None:
            self.generator = None
            return
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
        self.generator = torch.Generator().manual_seed(seed)
