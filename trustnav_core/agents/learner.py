"""The update of Algorithm 1, steps 9–13 (book chapter 7): :class:`Batch` and :class:`Learner`.

:meth:`Learner.update` takes a batch of transitions — an on-policy rollout from the
:class:`~trustnav_core.agents.buffers.RolloutBuffer`, or 16 transitions drawn from the replay memory
of Table 1 — and makes one critic step (descent on Eq. 15, or on the λ-return loss) and one actor
step (*ascent* on Eq. 14 plus the entropy bonus; Algorithm 1 line 13 prints a descent step: errata).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from trustnav_core.agents import losses
from trustnav_core.agents.presets import TrainConfig
from trustnav_core.moments.gaussian import portable_sqrt

__all__ = ["Batch", "Learner"]

_POOL = None


def _second_thread():
    """One worker thread shared by every learner in the process (created on first use)."""
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="trustnav-critic")
    return _POOL


def _fused_adam(params, lr: float, eps: float) -> torch.optim.Adam:
    """Adam with its fused kernel: every tensor's update in one pass instead of a dozen small
    kernels per tensor (about 4× faster a step for these networks' ~40 tensors; Adam's arithmetic,
    rounded differently). The fused kernel writes the parameters without bumping their in-place
    version counters, which the layers' caches of weight-derived maps key on
    (:meth:`~trustnav_core.moments.base.VariationalLayer.derived`): a post-step hook bumps them."""
    params = list(params)
    optimizer = torch.optim.Adam(params, lr=lr, eps=eps, fused=True)
    optimizer.register_step_post_hook(lambda *_: torch.autograd.graph.increment_version(params))
    return optimizer


@dataclass
class Batch:
    """Transitions for one update (tensors ``[B, ...]``).

    ``consecutive``: an on-policy rollout in time order (it may span episodes; ``episode_end`` marks
    the last step of each, terminated or truncated) — then λ-returns are defined and ``next_obs[t]``
    equals ``obs[t+1]`` except at episode ends. Otherwise (a replay batch) transitions are unrelated.
    """

    obs: torch.Tensor
    action: torch.Tensor
    target: torch.Tensor
    reward: torch.Tensor
    next_obs: torch.Tensor
    terminated: torch.Tensor
    from_policy: torch.Tensor
    episode_end: torch.Tensor
    consecutive: bool

    @classmethod
    def from_arrays(cls, d: dict, consecutive: bool) -> "Batch":
        t = {k: torch.as_tensor(np.asarray(v)) for k, v in d.items()}
        end = t.get("episode_end", t["terminated"])
        return cls(obs=t["obs"].float(), action=t["action"].long(), target=t["target"].float(),
                   reward=t["reward"].float(), next_obs=t["next_obs"].float(), terminated=t["terminated"].float(),
                   from_policy=t["from_policy"].float(), episode_end=end.float(), consecutive=consecutive)


class Learner:
    """Algorithm 1 steps 9–13 for one agent: two Adam optimisers and :meth:`update`."""

    def __init__(self, agent, config: TrainConfig):
        self.agent = agent
        self.config = config
        self.opt_critic = _fused_adam(agent.critic.parameters(), config.lr_critic, config.adam_eps)
        self.opt_actor = _fused_adam(agent.actor.parameters(), config.lr_actor, config.adam_eps)
        self.is_trust = agent.variational  # has a KL term (Trust-Nav, BBB)
        self.actor_active = config.actor_starts == 0
        self.entropy_coef = config.entropy_coef  # current bonus weight (entropy_anneal decays it)
        self.adv_var = torch.zeros((), dtype=torch.float64)  # running variance of advantages ("running")
        self.adv_count = 0  # updates that fed it (bias correction, like Adam's)

    def normalise(self, adv: torch.Tensor) -> torch.Tensor:
        """The advantage weights of the actor loss (``advantage_norm``): as they are, standardised per
        batch, or centred per batch and divided by the running RMS of past batches' advantages."""
        mode = self.config.advantage_norm
        if mode == "none":
            return adv
        if mode == "batch":
            return losses.standardise(adv)
        centred = adv - adv.mean() if adv.numel() > 1 else adv
        d = self.config.advantage_decay
        self.adv_var = d * self.adv_var + (1 - d) * centred.detach().double().pow(2).mean()
        self.adv_count += 1
        var = self.adv_var / (1 - d ** self.adv_count)
        return centred / (portable_sqrt(var).to(adv.dtype) + 1e-8)

    def losses(self, b: Batch, actor_objective=losses.actor_objective) -> dict[str, torch.Tensor]:
        """Critic loss (Eq. 15 / λ-return), actor loss −(Eq. 14 + entropy bonus) and parts, with graphs.

        ``actor_objective`` is Eq. 14 (:func:`~trustnav_core.agents.losses.actor_objective`); the
        checks pass a wrong one to show that :func:`~trustnav_core.checks.agents.check_delta_detached` fails.
        """
        critic, delta, adv = self._critic_loss(b)
        # Step 11: actor objective δ·ℓ − β KL (Eq. 14), plus the entropy bonus. δ still carries the critic's
        # graph here: actor_objective detaches it — the one place, checked by check_delta_detached.
        actor, ell, kl, entropy = self._actor_loss(self.normalise(adv), b, None, actor_objective)
        return {"critic": critic, "actor": actor, "delta": delta.detach(), "advantage": adv.detach(), "loglik": ell, "kl": kl,
                "entropy": entropy}

    def _critic_loss(self, b: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Steps 9–10: the critic loss, δ (Eq. 9) and the advantages (= δ for λ = 0), with the critic's graph."""
        cfg, agent = self.config, self.agent
        n = b.obs.shape[0]
        # Step 9: value forward and δ (Eq. 9). For a rollout, V(s_{t+1}) = V(s_{t+1} as the next obs)
        # is already among the V(s_t) except at episode ends and after the last step: one extra small forward.
        if b.consecutive:
            v, v_next = self._rollout_values(b)
        elif cfg.critic_gradient == "semi":  # the target is held fixed: V(s') needs no graph, and the
            v = agent.value(b.obs)            # backward runs over the n states instead of 2n
            with torch.no_grad():
                v_next = agent.value(b.next_obs)
        else:
            v_all = agent.value(torch.cat([b.obs, b.next_obs]))
            v, v_next = v_all[:n], v_all[n:]
        if cfg.critic_gradient == "semi":
            v_next = v_next.detach()
        delta = losses.td_error(b.reward * cfg.reward_scale, v, v_next, b.terminated, cfg.gamma)
        # Step 10: critic loss. λ = 0: ½δ² (Eq. 15); λ > 0: ½(G^λ − V)² with G^λ = A^λ + V.
        adv = losses.lambda_advantages(delta, b.episode_end, cfg.gamma, cfg.gae_lambda)  # = δ for λ = 0
        if cfg.gae_lambda > 0:
            critic = 0.5 * (adv.detach() + v.detach() - v).pow(2).mean()
        else:
            critic = losses.critic_loss(delta)
        return critic, delta, adv

    def _rollout_values(self, b: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """V(s_t), V(s_{t+1}) ``[n]`` of a consecutive batch: V(s_{t+1}) is the next step's V(s_t) except
        at episode ends and after the last step, where one extra small forward evaluates ``next_obs``."""
        n = b.obs.shape[0]
        v = self.agent.value(b.obs)
        ends = torch.nonzero(b.episode_end[:-1] > 0).flatten().tolist() + [n - 1]
        v_ends = self.agent.value(b.next_obs[ends])
        return v, torch.cat([v[1:], v.new_zeros(1)]).index_put((torch.tensor(ends),), v_ends)

    def _actor_loss(self, weight, b: Batch, idx, actor_objective=None):
        """Step 11 on the transitions ``idx`` of ``b`` (None: all): −(δ·ℓ − β KL + entropy bonus)
        (Eq. 14) with advantage weights ``weight`` (a tensor, or a function returning it, called after
        the policy forward). Returns ``(actor loss, ℓ_t, KL, entropy)``."""
        cfg, agent = self.config, self.agent
        pick = (lambda x: x) if idx is None else (lambda x: x[idx])
        g = agent.policy(pick(b.obs))
        ell = agent.loglik_from(g, pick(b.action), pick(b.target))
        kl = agent.kl() if self.is_trust and cfg.beta > 0 else torch.zeros(())
        if callable(weight):
            weight = weight()
        # ε-greedy actions were drawn from the uniform distribution, not from π: an on-policy actor
        # gradient must skip them; with the sampled target they have no matching vector at all.
        on_policy_only = cfg.actor_on_policy or (self.is_trust and cfg.likelihood_target == "sampled")
        mask = pick(b.from_policy) if on_policy_only else None
        objective = (actor_objective or losses.actor_objective)(weight, ell, kl, cfg.beta, mask)
        entropy = losses.mean_entropy(g.mean) if self.entropy_coef > 0 else torch.zeros(())
        return -(objective + self.entropy_coef * entropy), ell, kl, entropy

    def set_progress(self, env_steps: int) -> None:
        """Before an update after ``env_steps`` steps: whether the actor learns yet (``actor_starts``),
        and the linear annealing of the entropy weight (``entropy_anneal``) and of the learning rates
        (``lr_anneal``): x_n = x (1 − n / total_steps)."""
        cfg = self.config
        self.actor_active = env_steps >= cfg.actor_starts
        frac = max(0.0, 1.0 - env_steps / cfg.total_steps) if cfg.total_steps else 1.0
        self.entropy_coef = cfg.entropy_coef * (frac if cfg.entropy_anneal else 1.0)
        if not cfg.lr_anneal:
            return
        for opt, lr in ((self.opt_actor, cfg.lr_actor), (self.opt_critic, cfg.lr_critic)):
            for group in opt.param_groups:
                group["lr"] = lr * frac

    def update(self, b: Batch, rng: np.random.Generator | None = None) -> dict[str, float]:
        """Steps 12–13: one descent step on the critic loss, one ascent step on Eq. 14.

        With ``minibatch_size`` set, a rollout is first scored whole (δ, λ-advantages and value
        targets from the current networks, no gradients), then cut into shuffled minibatches (order
        from ``rng``), and each minibatch gets one critic and one actor step — every transition is
        still used once, but consecutive gradient steps see decorrelated samples.
        """
        cfg = self.config
        if cfg.minibatch_size and b.consecutive and b.obs.shape[0] > cfg.minibatch_size:
            return self._minibatch_update(b, rng if rng is not None else np.random.default_rng(0))
        return self._concurrent_step(b)

    def _concurrent_step(self, b: Batch) -> dict[str, float]:
        """Steps 9–13 with the critic (forward, Eq. 15, its descent step) on the second thread and the
        actor (moment forward, Eq. 14, its ascent step) here. The two graphs share no tensor — the actor
        needs only the value of δ, handed over once the critic's forward has it — so the numbers are
        those of :meth:`losses` followed by the critic's step and the actor's (a test holds them
        equal); on two cores the update of Table 1's preset (one per env step) takes the longer of
        the two instead of their sum. If the critic's forward raises, the update raises too."""
        from concurrent.futures import Future

        handoff: Future = Future()

        def critic_side() -> float:
            try:
                critic, _, adv = self._critic_loss(b)
            except BaseException as exc:
                handoff.set_exception(exc)
                raise
            handoff.set_result(adv.detach())
            self._descend(self.opt_critic, self.agent.critic, critic)
            return float(critic.detach())

        critic_job = _second_thread().submit(critic_side)
        actor, _, kl, _ = self._actor_loss(lambda: self.normalise(handoff.result()), b, None)
        if self.actor_active:
            self._descend(self.opt_actor, self.agent.actor, actor)
        return {"actor_loss": float(actor.detach()), "critic_loss": critic_job.result(), "kl": float(kl.detach())}

    def _minibatch_update(self, b: Batch, rng: np.random.Generator) -> dict[str, float]:
        cfg, agent = self.config, self.agent
        n = b.obs.shape[0]
        with torch.no_grad():
            v, v_next = self._rollout_values(b)
            delta = losses.td_error(b.reward * cfg.reward_scale, v, v_next, b.terminated, cfg.gamma)
            adv = losses.lambda_advantages(delta, b.episode_end, cfg.gamma, cfg.gae_lambda)
            target = adv + v  # the λ-return (λ = 0: r + γV(s'), the bootstrapped target of Eq. 15)
        minibatches = list(torch.from_numpy(rng.permutation(n)).split(cfg.minibatch_size))

        def critic_steps() -> list[float]:
            out = []
            for idx in minibatches:
                loss = 0.5 * (target[idx] - agent.value(b.obs[idx])).pow(2).mean()
                self._descend(self.opt_critic, agent.critic, loss)
                out.append(float(loss.detach()))
            return out

        # With the targets and advantages fixed above, the critic's minibatch steps and the actor's
        # share no tensor: the critic runs on a second thread (a second core, when one is free) and
        # the numbers are those of running them one after the other.
        critic = _second_thread().submit(critic_steps)
        actor_losses, kls = [], []
        for idx in minibatches:
            actor, _, kl, _ = self._actor_loss(self.normalise(adv[idx]), b, idx)
            if self.actor_active:
                self._descend(self.opt_actor, agent.actor, actor)
            actor_losses.append(float(actor.detach()))
            kls.append(float(kl.detach()))
        return {"actor_loss": float(np.mean(actor_losses)), "critic_loss": float(np.mean(critic.result())),
                "kl": float(np.mean(kls))}

    def _descend(self, optimizer: torch.optim.Optimizer, net: torch.nn.Module, loss: torch.Tensor) -> None:
        """One optimiser step on ``loss`` for ``net`` (gradient clipped to ``grad_clip``)."""
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(net.parameters(), self.config.grad_clip)
        optimizer.step()

    def state_dict(self) -> dict:
        return {"actor_optimizer": self.opt_actor.state_dict(), "critic_optimizer": self.opt_critic.state_dict(),
                "advantage_stats": {"var": self.adv_var.clone(), "count": self.adv_count}}

    def load_state_dict(self, d: dict) -> None:
        self.opt_actor.load_state_dict(d["actor_optimizer"])
        self.opt_critic.load_state_dict(d["critic_optimizer"])
        stats = d.get("advantage_stats") or {"var": torch.zeros((), dtype=torch.float64), "count": 0}
        self.adv_var, self.adv_count = stats["var"].clone().double(), int(stats["count"])
