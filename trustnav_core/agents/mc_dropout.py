"""MC dropout (Gal and Ghahramani 2016): Det-Nav's network with dropout, k masks per action.

Book chapter 10b, "The sampling baselines". The §4.1 network with point weights (Det-Nav's,
:func:`~trustnav_core.agents.networks.build_actor` ``"det-nav"``, same initialisation) and
inverted dropout with probability p = ``config.dropout`` on the output of every hidden activation
(the inputs of conv layers 2–9 and of the dense head; the LiDAR input and the pose are not
dropped), active in training *and* at test time. Each policy evaluation runs k = ``config.mc_samples``
masks; the predictive policy is their mean π̄(·|s) = μ̂_a, and Σ̂_a (:mod:`~trustnav_core.agents.sampling`)
is the uncertainty signal the paper reads from Trust-Nav's Σ_a.

Training rule: Det-Nav's, applied to the policy the agent acts by — ℓ_t = log π̄(a_t | s_t), Eq. 14
with β = 0 (no KL: the weight-decay term that makes dropout variational inference is not added,
as Det-Nav has none either). This is log E_mask[π] (the log predictive), not Gal's E_mask[log π]
(which it bounds from above by Jensen); with k masks per step the two differ by O(Var/k).
Exploration: a ~ π̄ then ε-greedy, as Det-Nav.
"""

from __future__ import annotations

import torch

from trustnav_core.agents.det_nav import DetNavAgent
from trustnav_core.agents.sampling import SampledPolicyMixin, sample_moments_torch
from trustnav_core.moments import Gaussian
from trustnav_core.moments.activations import MomentActivation
from trustnav_core.moments.reshape import ConcatExtra

__all__ = ["MCDropoutAgent", "dropout_forward", "inverted_dropout"]


def inverted_dropout(h: torch.Tensor, p: float, generator: torch.Generator | None = None) -> torch.Tensor:
    """``h · m / (1 − p)`` with ``m ~ Bernoulli(1 − p)`` per entry: unbiased, E_m[output] = h."""
    keep = torch.rand(h.shape, dtype=h.dtype, generator=generator) >= p
    return h * keep.to(h.dtype) / (1.0 - p)


def dropout_forward(net, ranges: torch.Tensor, pose: torch.Tensor, k: int, p: float,
                    generator: torch.Generator | None = None) -> torch.Tensor:
    """``k`` dropout passes of the point-weight network ``net``: probabilities ``[k, B, 3]``.

    ``ranges [B, 1, 360]``, ``pose [B, 3]``. Inverted dropout (kept units scaled by 1/(1−p)) after
    every activation except the output softmax; masks drawn from ``generator`` (or torch's global one).
    ``p = 0`` gives k copies of the deterministic forward.
    """
    if not 0.0 <= p < 1.0:
        raise ValueError(f"dropout probability must lie in [0, 1), got {p}")
    layers = list(net)
    h = ranges.unsqueeze(0).expand(k, *ranges.shape)
    for i, layer in enumerate(layers):
        h = layer(h, pose) if isinstance(layer, ConcatExtra) else layer(h)
        if p > 0 and isinstance(layer, MomentActivation) and i < len(layers) - 1:
            h = inverted_dropout(h, p, generator)
    return h


class MCDropoutAgent(SampledPolicyMixin, DetNavAgent):
    """MC-dropout policy (k masks per action) + deterministic critic. ``MCDropoutAgent(config)``."""

    name = "mc-dropout"

    def probs(self, obs: torch.Tensor) -> torch.Tensor:
        """π̄(·|s) ``[B, 3]``: the mean over k dropout masks (random per call)."""
        return self.policy(obs).mean

    def policy(self, obs: torch.Tensor) -> Gaussian:
        """k-mask estimate of the action moments, ``Gaussian([B, 3], [B, 3, 3])`` (differentiable)."""
        ranges, pose = self.inputs(obs)
        return sample_moments_torch(dropout_forward(self.actor, ranges, pose, self.k, self.config.dropout, self.generator))
