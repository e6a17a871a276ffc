"""What Trust-Nav and Det-Nav share: networks, the evaluation API, tensors in and out.

The public API (the robustness experiments rely on it; keep it stable):

- ``name`` — ``"trust-nav"`` | ``"det-nav"`` | ``"bbb"`` | ``"mc-dropout"`` (the sampling baselines,
  chapter 10b: their ``policy`` is a k-sample estimate, random per call — ``sampled_policy``).
- ``act(obs) -> int`` — the greedy action ``argmax μ_a`` for evaluation; ``obs`` numpy ``[363]`` float32.
- ``action_distribution(obs) -> Gaussian`` — mean action probabilities ``[3]`` and their 3×3
  covariance Σ_a (zeros for Det-Nav).
- ``action_and_logit_moments(obs [B, 363]) -> (Gaussian, Gaussian | None)`` — evaluation only: the
  action moments and, for a moment-propagating policy (Trust-Nav), the moments of the logits
  before the softmax (None otherwise).
- ``action_variance(obs) -> float`` — ``tr Σ_a`` [probability²], the scalar of the paper's Fig. 6:
  the total variance of the three action probabilities (the sum of the in-plane eigenvalues,
  basis-free; 0 for Det-Nav).
- ``attack_objective(obs [B, 363], action [B]) -> [B]`` — ℓ_t of Eq. 16 (Trust-Nav) or log π(a|s)
  (Det-Nav), differentiable w.r.t. ``obs``; FGSM (Eq. 19) differentiates it. Parameters are not
  touched (their ``requires_grad`` is left as it is; :func:`~trustnav_core.agents.load_agent`
  freezes them).
- ``value(obs [B, 363]) -> [B]`` — the critic V(s; U).
"""

from __future__ import annotations

import numpy as np
import torch

from trustnav_core.agents.networks import N_ACTIONS, OBS_DIM, build_critic, split_obs
from trustnav_core.agents.presets import TrainConfig
from trustnav_core.moments import Gaussian

__all__ = ["Agent", "ExploreStep"]


class ExploreStep:
    """One training-time action: ``action`` executed, ``target`` a_t for ℓ_t ``[3]`` float32,
    ``variance`` tr Σ_a at this state, ``from_policy`` False for an ε-greedy step."""

    __slots__ = ("action", "target", "variance", "from_policy")

    def __init__(self, action: int, target: np.ndarray, variance: float, from_policy: bool):
        self.action, self.target, self.variance, self.from_policy = action, target, variance, from_policy


class Agent:
    """Base class: an actor (``self.actor``), a deterministic critic (``self.critic``), a config."""

    name = "agent"
    variational = False  # the policy has weight distributions and a KL term (Eq. 4) in its objective
    sampled_policy = False  # the policy's forward is random (k sampled passes): attacks need EOT

    def __init__(self, config: TrainConfig, actor: torch.nn.Module, critic: torch.nn.Module | None = None):
        if not isinstance(config, TrainConfig):
            raise TypeError(f"config must be a TrainConfig, got {type(config).__name__}")
        if config.agent != self.name:
            raise ValueError(f"config is for {config.agent!r}, not {self.name!r}")
        self.config = config
        self.actor = actor
        self.critic = critic if critic is not None else build_critic(init=config.init, head_gain=config.value_head_gain)

    # ------------------------------------------------------------------ tensors
    @staticmethod
    def obs_tensor(obs) -> torch.Tensor:
        """numpy/torch ``[363]`` or ``[B, 363]`` → float32 tensor ``[B, 363]``."""
        t = torch.as_tensor(np.asarray(obs, dtype=np.float32) if not isinstance(obs, torch.Tensor) else obs)
        if t.ndim == 1:
            t = t.unsqueeze(0)
        if t.ndim != 2 or t.shape[-1] != OBS_DIM:
            raise ValueError(f"obs must have shape [{OBS_DIM}] or [B, {OBS_DIM}], got {tuple(t.shape)}")
        if not t.is_floating_point():
            raise TypeError(f"obs must be floating point, got {t.dtype}")
        return t.to(torch.float32)

    @staticmethod
    def _check_action(action: torch.Tensor, batch: int) -> torch.Tensor:
        if not isinstance(action, torch.Tensor) or action.dtype not in (torch.int64, torch.int32):
            raise TypeError("action must be an integer torch tensor (LongTensor) [B]")
        if action.shape != (batch,):
            raise ValueError(f"action must have shape [{batch}], got {tuple(action.shape)}")
        if bool(((action < 0) | (action >= N_ACTIONS)).any()):
            raise ValueError(f"actions must lie in 0..{N_ACTIONS - 1}")
        return action.long()

    # ------------------------------------------------------------------ to implement
    def policy(self, obs: torch.Tensor) -> Gaussian:
        """Action moments ``Gaussian([B, 3], [B, 3, 3])`` for ``obs [B, 363]`` (with gradients)."""
        raise NotImplementedError

    def loglik_from(self, g: Gaussian, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """ℓ_t ``[B]`` of the training rule (Eq. 16 / log π) from the policy output ``g``."""
        raise NotImplementedError

    def log_likelihood(self, obs: torch.Tensor, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """ℓ_t ``[B]`` of the training rule at ``obs [B, 363]``."""
        return self.loglik_from(self.policy(obs), action, target)

    def select(self, mean: np.ndarray, cov: np.ndarray, epsilon: float, rng: np.random.Generator) -> ExploreStep:
        """Training-time action at one state from its action moments (``mean [3]``, ``cov [3, 3]``,
        float64): Algorithm 1 step 7 + ε-greedy."""
        raise NotImplementedError

    @torch.no_grad()
    def explore_batch(self, obs_list, epsilon: float, rngs) -> list[ExploreStep]:
        """:meth:`select` for several states at once (one batched policy forward); ``rngs[i]`` draws
        the randomness of state ``i``."""
        g = self.policy(self.obs_tensor(np.stack(obs_list)))
        mean, cov = g.mean.double().numpy(), g.cov.double().numpy()
        return [self.select(mean[i], cov[i], epsilon, rngs[i]) for i in range(len(obs_list))]

    def explore(self, obs: np.ndarray, epsilon: float, rng: np.random.Generator) -> ExploreStep:
        """Training-time action at one observation ``[363]`` (Algorithm 1 step 7 + ε-greedy)."""
        return self.explore_batch([obs], epsilon, [rng])[0]

    def kl(self) -> torch.Tensor:
        """KL[q ‖ p] of the policy's weights (Eq. 4); 0 for a deterministic policy."""
        return torch.zeros(())

    def attack_objective(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """ℓ_t of the training rule for the one-hot ``action [B]`` at ``obs [B, 363]`` → ``[B]``,
        differentiable w.r.t. ``obs`` (the FGSM objective of Eq. 19): Eq. 16 for Trust-Nav (same r as in
        training), log π(a|s) for Det-Nav. Parameters are not touched."""
        if not isinstance(obs, torch.Tensor) or not obs.is_floating_point():
            raise TypeError("obs must be a floating-point torch tensor [B, 363]")
        action = self._check_action(action, obs.shape[0])
        with torch.enable_grad():
            target = torch.nn.functional.one_hot(action, N_ACTIONS).to(torch.float32)
            return self.loglik_from(self.policy(obs.to(torch.float32)), action, target)

    # ------------------------------------------------------------------ evaluation API
    @torch.no_grad()
    def action_distribution(self, obs) -> Gaussian:
        """Mean action probabilities ``[3]`` and covariance ``[3, 3]`` at one state ``obs [363]``
        (a batch ``[B, 363]`` gives ``[B, 3]``, ``[B, 3, 3]``)."""
        single = np.ndim(obs) == 1
        g = self.policy(self.obs_tensor(obs))
        return (Gaussian(g.mean[0], g.cov[0], validate=False) if single  # the network's own output: valid
                else Gaussian(g.mean, g.cov, validate=False))

    @torch.no_grad()
    def action_and_logit_moments(self, obs) -> tuple[Gaussian, Gaussian | None]:
        """Evaluation only: ``(action moments, logit moments)`` at ``obs [B, 363]`` from one forward.

        The action moments are :meth:`action_distribution`'s, bit for bit (``[B, 3]``, ``[B, 3, 3]``,
        probability units). The logits z ``[B, 3]`` are the input of the policy's softmax; their
        moments (μ_z, Σ_z) exist where the policy propagates moments (Trust-Nav, Eq. 5–7 up to the
        dense head) and are None here: point weights have no Σ_z, and a sampled policy's k logit
        vectors are not kept (its ``cov`` is the sample covariance of the k probability vectors)."""
        return self.action_distribution(self.obs_tensor(obs)), None

    @classmethod
    def one_obs_tensor(cls, obs, caller: str) -> torch.Tensor:
        """One observation ``[363]`` → ``[1, 363]`` (:meth:`obs_tensor`); a batch is refused, naming ``caller``."""
        if np.ndim(obs) != 1:
            raise ValueError(f"{caller} takes one observation [{OBS_DIM}], got shape {np.shape(obs)}")
        return cls.obs_tensor(obs)

    @torch.no_grad()
    def greedy_actions(self, obs: torch.Tensor) -> torch.Tensor:
        """``argmax μ_a`` ``[B]`` (LongTensor) for ``obs [B, 363]``: :meth:`act` for a batch."""
        return self.policy(obs).mean.argmax(-1)

    @torch.no_grad()
    def act(self, obs) -> int:
        """Greedy action ``argmax μ_a`` for one observation ``[363]`` (evaluation)."""
        return int(self.greedy_actions(self.one_obs_tensor(obs, "act"))[0])

    @torch.no_grad()
    def action_variance(self, obs) -> float:
        """``tr Σ_a`` at one observation [probability²] (0 for Det-Nav)."""
        return float(torch.diagonal(self.policy(self.one_obs_tensor(obs, "action_variance")).cov[0]).sum())

    def inputs(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs [B, 363]`` → the networks' inputs ``(ranges [B, 1, 360], pose [B, 3])`` with this
        agent's scan shift and transform (:func:`~trustnav_core.agents.networks.split_obs`)."""
        return split_obs(obs, self.config.scan_shift, self.config.scan_transform)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s; U) ``[B]`` for ``obs [B, 363]`` (Eq. 9's value network)."""
        if self.critic is None:
            raise RuntimeError(f"{self!r} was loaded from a policy file, which keeps no value network; "
                               "load the run's best.pt or checkpoint.pt for V(s)")
        ranges, pose = self.inputs(obs)
        return self.critic(ranges, extra=pose)[:, 0]

    def parameters_frozen(self) -> "Agent":
        """Set ``requires_grad=False`` on every parameter (evaluation, attacks) and eval mode."""
        for net in (self.actor, self.critic):
            if net is None:  # loaded from a policy file: no critic
                continue
            net.eval()
            for p in net.parameters():
                p.requires_grad_(False)
        return self

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, preset={self.config.preset!r})"
