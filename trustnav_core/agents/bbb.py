"""Bayes-by-backprop (Blundell et al. 2015): Trust-Nav's variational model, *sampled* instead of propagated.

Book chapter 10b, "The sampling baselines". Same network and same weight posterior
q_φ(W) = N(μ, σ I) per neuron as Trust-Nav (:func:`~trustnav_core.agents.networks.build_actor`
``"trust-nav"``, same initialisation), same prior and KL (Eq. 4), same training rule — Eq. 14,
``δ_t ℓ_t − β KL``, with ℓ_t = log N(a_t; μ_a, Σ_a + r² I) — and the same action selection
(Algorithm 1 step 7). The one difference: μ_a and Σ_a are the k-sample estimates of
:mod:`~trustnav_core.agents.sampling` (k = ``config.mc_samples`` weight draws by
reparameterisation, W_i = μ + σ^{1/2} ε_i, one draw shared by the batch per pass), not the
moment forward of Eq. 5–8. So this agent measures what the moment propagation buys against the
sampling it replaces, with everything else equal.
"""

from __future__ import annotations

import torch

from trustnav_core.agents.sampling import SampledPolicyMixin, sample_moments_torch
from trustnav_core.agents.trust_nav import TrustNavAgent
from trustnav_core.moments import Gaussian

__all__ = ["BBBAgent"]


class BBBAgent(SampledPolicyMixin, TrustNavAgent):
    """Bayes-by-backprop policy (k weight draws per action) + deterministic critic. ``BBBAgent(config)``."""

    name = "bbb"

    def policy(self, obs: torch.Tensor) -> Gaussian:
        """k-sample estimate of the action moments, ``Gaussian([B, 3], [B, 3, 3])``, differentiable
        w.r.t. ``obs [B, 363]`` and the weight parameters (reparameterisation). Random per call."""
        ranges, pose = self.inputs(obs)
        probs = self.actor.sample_forward(ranges, self.k, extra=pose, generator=self.generator)  # [k, B, 3]
        return sample_moments_torch(probs)
