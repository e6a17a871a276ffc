"""The learning rule of Trust-Nav and Det-Nav: Eq. 9, 14, 15, 16 (book chapter 7, "The losses").

Sign convention. The paper's L_Actor (Eq. 14) is an objective to *maximise* (its gradient, Eq. 17,
raises ℓ_t where δ_t > 0 and lowers the KL); Algorithm 1 step 13 writes a descent step
φ ← φ − η∇L_Actor, which would do the opposite (errata). We minimise ``actor_loss = −L_Actor``.
The critic loss (Eq. 15) is minimised, as step 12 says.

Sums and means. Eq. 14 sums over t; we average over the batch, which rescales η and β by the batch
size: β is therefore "KL weight per transition" (β = 1/N for N transitions is the ELBO's weight).
"""

from __future__ import annotations

import torch

from trustnav_core.moments import Gaussian, gaussian_log_likelihood

__all__ = ["td_error", "lambda_advantages", "critic_loss", "trust_log_likelihood", "det_log_likelihood",
           "mean_entropy", "actor_objective", "standardise"]


def td_error(reward: torch.Tensor, value: torch.Tensor, next_value: torch.Tensor, terminated: torch.Tensor,
             gamma: float) -> torch.Tensor:
    """Eq. 9: ``δ_t = r_t + γ V(s_{t+1}) − V(s_t)``, with V(s_{t+1}) = 0 after a terminal step.

    All arguments ``[B]`` (``terminated`` 0/1 floats or bools). A truncated step (time limit) is
    *not* terminal: its next value is bootstrapped. Whether gradients flow through ``next_value``
    is the caller's choice (semi-gradient TD detaches it; Eq. 18 read literally does not).
    """
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma must lie in [0, 1), got {gamma}")
    not_done = 1.0 - terminated.to(value.dtype)
    return reward.to(value.dtype) + gamma * not_done * next_value - value


def lambda_advantages(delta: torch.Tensor, episode_end: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """λ-advantages ``A_t = Σ_k (γλ)^k δ_{t+k}`` over consecutive steps ``[T]``, not crossing episodes.

    The multi-step extension of Eq. 9 (§3.3: "δ_t … can be expanded to a multi-step update"; Schulman
    et al. 2016). λ = 0 returns δ itself. The sum stops after the last step of an episode
    (``episode_end`` = terminated or truncated; a truncated step's δ already bootstraps from
    V(s_{t+1})). Differentiable: the result carries ``delta``'s graph (the actor objective detaches it).
    """
    if lam == 0.0:
        return delta
    adv = torch.empty_like(delta)
    running = delta.new_zeros(())
    not_done = 1.0 - episode_end.to(delta.dtype)
    for t in range(delta.shape[0] - 1, -1, -1):
        running = delta[t] + gamma * lam * not_done[t] * running
        adv[t] = running
    return adv


def critic_loss(delta: torch.Tensor) -> torch.Tensor:
    """Eq. 15: ``½ δ_t²``, averaged over the batch ``[B]`` → scalar.

    Its gradient is Eq. 18, ``δ_t ∇_U δ_t``: with the bootstrapped target detached (semi-gradient
    TD(0), the default) ``∇_U δ_t = −∇_U V(s_t)``; with it attached (``critic_gradient="residual"``)
    ``∇_U δ_t = γ∇_U V(s_{t+1}) − ∇_U V(s_t)`` (the residual gradient).
    """
    return 0.5 * delta.pow(2).mean()


def trust_log_likelihood(g: Gaussian, target: torch.Tensor, noise_std: float) -> torch.Tensor:
    """Eq. 16 with the observation model of chapter 4: ``ℓ_t = log N(a_t; μ_a, Σ_a + r² I)`` [nats].

    ``g`` the propagated action moments (mean ``[B, 3]``, cov ``[B, 3, 3]``), ``target`` a_t ``[B, 3]``
    (the executed one-hot action, or the sampled vector of Algorithm 1 step 7), ``noise_std`` r in
    probability units. With r > 0 the density lives in R³ (``subspace="full"``); with r = 0 it is
    the printed Eq. 16, evaluated on the probability plane for a one-hot target
    (:func:`~trustnav_core.moments.gaussian_log_likelihood`, jitter 1e-6).
    """
    if noise_std < 0:
        raise ValueError(f"noise_std must be >= 0, got {noise_std}")
    if noise_std > 0:
        eye = torch.eye(g.n, dtype=g.dtype, device=g.device)
        return gaussian_log_likelihood(target, Gaussian(g.mean, g.cov + noise_std**2 * eye, validate=False), subspace="full")
    return gaussian_log_likelihood(target, g)


def det_log_likelihood(probs: torch.Tensor, action: torch.Tensor, floor: float = 1e-12) -> torch.Tensor:
    """Det-Nav's ℓ_t: ``log π(a_t | s_t)`` of its softmax output ``probs [..., 3]``, ``action [...]`` (long) → ``[...]``."""
    return torch.log(probs.gather(-1, action.long().unsqueeze(-1)).squeeze(-1).clamp_min(floor))


def mean_entropy(probs: torch.Tensor, floor: float = 1e-12) -> torch.Tensor:
    """Entropy of the categorical ``probs [..., 3]`` (for Trust-Nav: of the mean μ_a), averaged over every batch entry [nats]."""
    return -(probs * torch.log(probs.clamp_min(floor))).sum(-1).mean()


def standardise(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``(x − mean) / (std + eps)`` over the batch ``[B]``; a batch of one (std undefined) is
    returned unchanged, so a lone advantage keeps its sign and size."""
    if x.numel() < 2:
        return x
    return (x - x.mean()) / (x.std() + eps)


def actor_objective(advantage: torch.Tensor, loglik: torch.Tensor, kl: torch.Tensor | float, beta: float,
                    mask: torch.Tensor | None = None) -> torch.Tensor:
    """Eq. 14 per transition: ``mean_t(δ_t ℓ_t) − β KL`` (to be maximised), scalar.

    ``advantage [B]`` is detached here — δ is a weight, no actor gradient may reach the critic
    (§3.5, verified in chapter 7). ``loglik [B]`` is ℓ_t (Eq. 16, or log π for Det-Nav); ``kl``
    the policy's KL[q‖p] (Eq. 4; 0 for Det-Nav). ``mask [B]`` (0/1) drops transitions from the
    mean (e.g. ε-greedy steps when the target is the sampled vector). Its gradient is Eq. 17.
    """
    weight = advantage.detach()
    if mask is None:
        data = (weight * loglik).mean()
    else:
        mask = mask.to(loglik.dtype)
        data = (weight * loglik * mask).sum() / mask.sum().clamp_min(1.0)
    return data - beta * kl
