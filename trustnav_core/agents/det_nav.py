"""Det-Nav: the deterministic baseline — the same §4.1 network with point weights (book chapter 7).

The policy is :func:`~trustnav_core.moments.build_policy` in ``mode="mean"`` (the weight means of
the same module class as Trust-Nav's), a softmax over three actions. Training uses the same rule
as Trust-Nav with ℓ_t = log π(a_t | s_t) of the softmax and no KL: the one-step actor-critic
(Eq. 9, 14 with β = 0, 15). The value network is the same deterministic network as Trust-Nav's.
"""

from __future__ import annotations

import numpy as np
import torch

from trustnav_core.agents.base import Agent, ExploreStep
from trustnav_core.agents.exploration import epsilon_greedy, sample_categorical
from trustnav_core.agents.losses import det_log_likelihood
from trustnav_core.agents.networks import N_ACTIONS, build_actor
from trustnav_core.agents.presets import TrainConfig
from trustnav_core.agents.trust_nav import TrustNavAgent
from trustnav_core.moments import Gaussian

__all__ = ["DetNavAgent", "GaussianLikelihoodDetNav"]


class DetNavAgent(Agent):
    """Point-weight policy + deterministic critic. ``DetNavAgent(config)``."""

    name = "det-nav"

    def __init__(self, config: TrainConfig, actor=None, critic=None):
        if actor is None:
            actor = build_actor("det-nav", init=config.init, head_gain=config.policy_head_gain,
                                activation=config.activation)
        super().__init__(config, actor, critic)

    def probs(self, obs: torch.Tensor) -> torch.Tensor:
        """π(·|s) ``[B, 3]``."""
        ranges, pose = self.inputs(obs)
        return self.actor(ranges, extra=pose)

    def policy(self, obs: torch.Tensor) -> Gaussian:
        """π(·|s) as a Gaussian with zero covariance (point weights carry no uncertainty)."""
        p = self.probs(obs)
        return Gaussian(p, p.new_zeros(*p.shape, p.shape[-1]), validate=False)  # the hot loop: built here, valid

    def loglik_from(self, g: Gaussian, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """ℓ_t = log π(a_t | s_t) ``[B]`` from the policy output ``g`` (its mean is π); ``target`` unused."""
        return det_log_likelihood(g.mean, action)

    def select(self, mean: np.ndarray, cov: np.ndarray, epsilon: float, rng: np.random.Generator) -> ExploreStep:
        """``k ~ π(·|s)`` (``mean`` is π), then ε-greedy; target = the executed one-hot action; variance
        tr Σ_a (0 for point weights, the k-mask estimate for MC dropout)."""
        action, from_policy = epsilon_greedy(sample_categorical(mean, rng), epsilon, N_ACTIONS, rng)
        target = np.zeros(N_ACTIONS, dtype=np.float32)
        target[action] = 1.0
        return ExploreStep(action, target, float(np.trace(cov)), from_policy)


class GaussianLikelihoodDetNav(DetNavAgent):
    """The control arm of chapter 9: Det-Nav's point-weight network trained with Trust-Nav's recipe.

    Trust-Nav and Det-Nav differ in more than their weights: the likelihood family (Gaussian ℓ of
    Eq. 16 with r = 0.2 against log π), the entropy bonus, the learning rates and the objective FGSM
    differentiates. This agent keeps Det-Nav's point weights and takes everything else from
    Trust-Nav: ℓ_t = log N(a_t; π, r² I) — Eq. 16 with Σ_a = 0, what Trust-Nav's ℓ becomes when every
    weight variance is zero —, Trust-Nav's step 7 (:func:`~trustnav_core.agents.exploration.gaussian_policy_step`)
    and Trust-Nav's preset values (the registry's ``recipe``). Trust-Nav against it isolates Gaussian
    against point weights; it against Det-Nav isolates the training recipe.
    """

    name = "det-nav-gauss"

    # Trust-Nav's ℓ_t = log N(target; π, r² I) (Eq. 16, here with Σ_a = 0) and its step 7
    loglik_from, select = TrustNavAgent.loglik_from, TrustNavAgent.select

    def __init__(self, config: TrainConfig, actor=None, critic=None):
        super().__init__(config, actor, critic)
        self.noise_std = float(config.likelihood_noise)  # r [probability units], as Trust-Nav's
