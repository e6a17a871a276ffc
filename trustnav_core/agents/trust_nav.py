"""Trust-Nav: the variational actor-critic of §3 and Algorithm 1 (book chapter 7).

The policy is the §4.1 network with Gaussian weights q_φ(W) = N(μ, σ I) per neuron; one moment
forward (Eq. 5–8) gives the action moments μ_a ``[3]`` (softmax mean) and Σ_a ``[3, 3]``. Training
maximises Eq. 14, ``δ_t ℓ_t − β KL``, with ℓ_t = log N(a_t; μ_a, Σ_a + r² I) (Eq. 16 under the
observation model of chapter 4) and the KL of Eq. 4. The value network is deterministic.
"""

from __future__ import annotations

import numpy as np
import torch

from trustnav_core.agents.base import Agent, ExploreStep
from trustnav_core.agents.exploration import gaussian_policy_step
from trustnav_core.agents.losses import trust_log_likelihood
from trustnav_core.agents.networks import build_actor
from trustnav_core.agents.presets import TrainConfig
from trustnav_core.moments import DiagGaussian, Gaussian, MomentSequential
from trustnav_core.moments.activations import Softmax
from trustnav_core.moments.gaussian import as_moments
from trustnav_core.moments.reshape import ConcatExtra

__all__ = ["TrustNavAgent"]


class TrustNavAgent(Agent):
    """Variational policy (moments) + deterministic critic. ``TrustNavAgent(config)``."""

    name = "trust-nav"
    variational = True

    def __init__(self, config: TrainConfig, actor=None, critic=None):
        if actor is None:
            actor = build_actor("trust-nav", init=config.init, head_gain=config.policy_head_gain,
                                prior_var=config.prior_var, init_var=config.init_var or None,
                                trunk_cov=config.trunk_cov, rule=config.moment_rule, activation=config.activation)
        super().__init__(config, actor, critic)
        self.noise_std = float(config.likelihood_noise)  # r [probability units]

    def policy(self, obs: torch.Tensor) -> Gaussian:
        """Eq. 5–8: moments of the action probabilities, ``Gaussian([B, 3], [B, 3, 3])``."""
        ranges, pose = self.inputs(obs)
        g = self.actor(ranges, extra=pose)
        return g if isinstance(g, Gaussian) else g.to_full()

    @torch.no_grad()
    def action_and_logit_moments(self, obs) -> tuple[Gaussian, Gaussian | DiagGaussian | None]:
        """Evaluation only: ``(action moments, logit moments)`` at ``obs [B, 363]``, one moment forward.

        The logits z ``[B, 3]`` are the dense head's output, the softmax's input: μ_z and Σ_z
        (``[B, 3, 3]``; a DiagGaussian for ``head_cov="diag"``) of Eq. 5–7. The loop below is
        :meth:`~trustnav_core.moments.MomentSequential.moment_forward` stopped before the last layer
        and then finished, so the action moments are :meth:`policy`'s bit for bit (a test holds it);
        under the Taylor rule Σ_a = J Σ_z Jᵀ with J = diag(μ_a) − μ_a μ_aᵀ (Eq. 8). A sampled
        subclass (BBB) has no propagated logits: None, as the base class."""
        head = self.actor[-1] if len(self.actor) else None
        if self.sampled_policy or self.actor.mode != "moments" or not isinstance(head, Softmax):
            return super().action_and_logit_moments(obs)
        ranges, pose = self.inputs(self.obs_tensor(obs))
        h = as_moments(ranges)
        for layer in list(self.actor)[:-1]:
            if isinstance(layer, ConcatExtra):
                h = layer(h, pose)
            else:
                h = layer.moment_forward(h) if isinstance(layer, MomentSequential) else layer(h)
        g = head(h)
        g = g if isinstance(g, Gaussian) else g.to_full()
        return Gaussian(g.mean, g.cov, validate=False), h

    def loglik_from(self, g: Gaussian, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """ℓ_t = log N(target; μ_a, Σ_a + r² I) ``[B]`` (Eq. 16) from the moments ``g``; ``action``
        unused (the target carries it)."""
        return trust_log_likelihood(g, target, self.noise_std)

    @torch.no_grad()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """``argmax μ_a`` ``[B]`` for ``obs [B, 363]``. Under the first-order rule of Eq. 8 the
        propagated mean is the mean network's output (E[Wx] = μ_W x and μ_y = f(μ_z) layer by layer,
        softmax included), so the cheap point-weight forward gives the same μ_a; other rules
        (unscented, exact ReLU) move the mean with the variance and take the moment forward."""
        if self._mean_is_point_forward():
            ranges, pose = self.inputs(obs)
            return self.actor.mean_forward(ranges, extra=pose).argmax(-1)
        return self.policy(obs).mean.argmax(-1)

    def _mean_is_point_forward(self) -> bool:
        rules = [m.rule for m in self.actor.modules() if hasattr(m, "rule") and hasattr(m.rule, "name")]
        return all(r.name == "taylor" for r in rules)

    def kl(self) -> torch.Tensor:
        """KL[q_φ ‖ N(0, c I)] of all policy weights (Eq. 4, corrected) [nats]."""
        return self.actor.kl()

    def select(self, mean: np.ndarray, cov: np.ndarray, epsilon: float, rng: np.random.Generator) -> ExploreStep:
        """Step 7, then ε-greedy (:func:`gaussian_policy_step`)."""
        return gaussian_policy_step(self.config, mean, cov, epsilon, rng)


