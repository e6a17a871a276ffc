"""Numerical checks of the learning rule (Eq. 17, Eq. 18, δ detachment; book chapter 7).

- :func:`check_eq17_actor_gradient` — the actor gradient of Eq. 17, ``mean_t δ_t ∇ℓ_t − β∇KL``,
  assembled from per-transition autograd gradients of ℓ_t and of the KL, against central finite
  differences of the *implemented* actor objective (:func:`~trustnav_core.agents.losses.actor_objective`
  on the Trust-Nav moment forward, or log π for Det-Nav), on parameter coordinates spread over the
  network (weight means, biases and weight variances of the first, a middle and the last layer).
- :func:`check_eq18_critic_gradient` — Eq. 18, ``mean_t δ_t ∇_U δ_t``, against finite differences
  of the implemented critic loss ½δ² (Eq. 15), for the semi-gradient (target held fixed, our
  default) and the residual reading.
- :func:`check_delta_detached` — no gradient of the actor loss reaches the critic's parameters.

Finite differences: D(h/2) is the estimate; its error, ``|D(h) − D(h/2)|/3`` (Richardson) plus a
round-off floor, is the standard error, exactly as :func:`~trustnav_core.checks.slam.jacobian_check`
does. Float64, fixed seeds. Each check takes the formula under test as an argument so the tests
can feed it a wrong one (the unweighted likelihood of the authors' code, the printed descent sign,
the residual gradient where the semi-gradient is implemented, an undetached δ) and see it fail.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from trustnav_core.agents import losses
from trustnav_core.agents.networks import OBS_DIM
from trustnav_core.checks.result import CheckResult
from trustnav_core.registry import PAPER_AGENTS

__all__ = ["check_eq09_td_error", "td_reference", "td_through_terminals", "td_truncation_as_terminal", "GradientProbe", "small_agent", "random_batch", "eq17_gradient", "eq17_unweighted", "eq17_printed_sign",
           "check_eq17_actor_gradient", "eq18_gradient", "check_eq18_critic_gradient", "check_delta_detached",
           "undetached_objective", "step13_effect"]

F64 = torch.float64


def small_agent(agent: str = "trust-nav", seed: int = 0, init_var: float = 1e-3, beta: float = 1e-3,
                prior_var: float = 0.5, noise_std: float = 0.2):
    """A float64 agent of the §4.1 architecture for gradient checks (weight variance raised to
    ``init_var`` so that the KL and Σ_a are not negligible; prior c ≠ 1)."""
    from trustnav_core.agents.checkpoint import make_agent
    from trustnav_core.agents.presets import get_preset

    cfg = get_preset("smoke", agent).replace(beta=beta, prior_var=prior_var, init_var=init_var,
                                             likelihood_noise=noise_std)
    torch.manual_seed(seed)
    a = make_agent(agent, cfg)
    a.actor.double()
    a.critic.double()
    return a


def random_batch(n: int = 6, seed: int = 1, gamma_terminal: int = 1) -> dict[str, torch.Tensor]:
    """A float64 batch: observations in [0, 1] ``[n, 363]``, next observations, one-hot targets,
    actions, rewards (Eq. 10 scale), δ weights of both signs, and ``gamma_terminal`` terminal steps."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, OBS_DIM, generator=g, dtype=F64)
    next_obs = (obs + 0.05 * torch.randn(n, OBS_DIM, generator=g, dtype=F64)).clamp(0, 1)
    action = torch.randint(0, 3, (n,), generator=g)
    target = torch.nn.functional.one_hot(action, 3).to(F64)
    reward = torch.randn(n, generator=g, dtype=F64)
    terminated = torch.zeros(n, dtype=F64)
    terminated[:gamma_terminal] = 1.0
    delta = torch.randn(n, generator=g, dtype=F64)
    return {"obs": obs, "next_obs": next_obs, "action": action, "target": target, "reward": reward,
            "terminated": terminated, "delta": delta}


class GradientProbe:
    """Parameter coordinates to probe: ``(parameter, flat index, label)`` spread over a network."""

    def __init__(self, net: torch.nn.Module, n_per_tensor: int = 2, seed: int = 3, include=("weight_mean", "bias_mean", "weight_rho")):
        g = torch.Generator().manual_seed(seed)
        params = [(name, p) for name, p in net.named_parameters() if name.split(".")[-1] in include]
        # first, middle and last variational layer: the gradient must be right at every depth
        layers = sorted({name.split(".")[0] for name, _ in params}, key=int)
        chosen = {layers[0], layers[len(layers) // 2], layers[-1]}
        self.coords = []
        for name, p in params:
            if name.split(".")[0] not in chosen:
                continue
            for i in torch.randint(0, p.numel(), (n_per_tensor,), generator=g).tolist():
                self.coords.append((p, i, f"{name}[{i}]"))

    @property
    def labels(self) -> list[str]:
        return [c[2] for c in self.coords]

    def autograd(self, scalar: torch.Tensor) -> np.ndarray:
        grads = torch.autograd.grad(scalar, [c[0] for c in self.coords], allow_unused=True)
        return np.array([0.0 if gr is None else float(gr.reshape(-1)[c[1]]) for gr, c in zip(grads, self.coords)])

    def finite_differences(self, f: Callable[[], torch.Tensor], h: float) -> np.ndarray:
        out = np.empty(len(self.coords))
        with torch.no_grad():
            for j, (p, i, _) in enumerate(self.coords):
                flat = p.view(-1)
                x0 = float(flat[i])
                flat[i] = x0 + h
                fp = float(f())
                flat[i] = x0 - h
                fm = float(f())
                flat[i] = x0
                out[j] = (fp - fm) / (2 * h)
        return out

    def fd_check(self, name: str, f: Callable[[], torch.Tensor], analytic: np.ndarray, h: float, k: float,
                 notes: str = "") -> CheckResult:
        d_h = self.finite_differences(f, h)
        d_h2 = self.finite_differences(f, h / 2)
        with torch.no_grad():
            scale = abs(float(f())) + 1.0
        floor = 8 * np.finfo(np.float64).eps * scale / (h / 2)
        err = np.abs(d_h - d_h2) / 3 + floor
        return CheckResult(name, analytic, d_h2, err, k=k, notes=notes or f"central differences, h = {h:g}")


# ---------------------------------------------------------------------------------- Eq. 9
def td_reference(reward, v, v_next, terminated, truncated, gamma):
    """Eq. 9 per transition, from the definition: r + γ V(s') − V(s), V(s') = 0 after a terminal step."""
    return np.array([r + (0.0 if term else gamma * vn) - vv
                     for r, vv, vn, term in zip(reward, v, v_next, terminated)])


def td_through_terminals(reward, v, v_next, terminated, truncated, gamma):
    """A wrong Eq. 9: bootstraps from V(s') after a collision too (terminal treated as truncation)."""
    return np.array([r + gamma * vn - vv for r, vv, vn in zip(reward, v, v_next)])


def td_truncation_as_terminal(reward, v, v_next, terminated, truncated, gamma):
    """A wrong Eq. 9: no bootstrap after the time limit either (truncation treated as a collision)."""
    return np.array([r + (0.0 if (term or tr) else gamma * vn) - vv
                     for r, vv, vn, term, tr in zip(reward, v, v_next, terminated, truncated)])


def check_eq09_td_error(reference_fn: Callable | None = None, n_steps: int = 40, seed: int = 0,
                        gamma: float = 0.95) -> CheckResult:
    """δ of Eq. 9 as the training loop computes it for an on-policy rollout that spans episodes (a
    collision, a time-limit truncation and a mid-episode end), against ``reference_fn`` (default
    :func:`td_reference`) evaluated transition by transition with V(s) and V(s') of each
    transition's own observations. Exact up to float32 round-off, which is the "standard error".
    """
    from trustnav_core.agents.checkpoint import make_agent
    from trustnav_core.agents.presets import get_preset
    from trustnav_core.agents.buffers import RolloutBuffer
    from trustnav_core.agents.learner import Batch, Learner
    from trustnav_core.agents.training import training_env

    cfg = get_preset("smoke", "det-nav").replace(gamma=gamma, max_steps=20, reward_scale=1.0, gae_lambda=0.0)
    torch.manual_seed(seed)
    agent = make_agent("det-nav", cfg)
    learner = Learner(agent, cfg)
    env = training_env(cfg)
    rng = np.random.default_rng(seed)
    facing_wall = {"pose": [3.0, 0.0, np.pi / 2]}  # corridor centre, 0.5 m from the wall ahead
    rollout, truncs = [], []
    obs, _ = env.reset(seed=seed, options=facing_wall)
    t_ep = episode = 0
    while len(rollout) < n_steps:
        # episode 0: forward into the wall (a collision); then turning on the spot (time-limit truncations)
        action = 0 if episode == 0 else int(rng.integers(1, 3))
        next_obs, reward, term, trunc, _ = env.step(action)
        t_ep += 1
        trunc = bool(trunc or t_ep == cfg.max_steps)
        rollout.append((obs, action, np.eye(3, dtype=np.float32)[action], reward, next_obs, term, True, term or trunc))
        truncs.append(trunc and not term)
        obs = next_obs
        if term or trunc:
            episode += 1
            obs, _ = env.reset(seed=seed + episode, options=facing_wall)
            t_ep = 0
    env.close()
    buf = RolloutBuffer(1)
    for obs_t, a, tgt, r, nxt, term, pol, end in rollout:
        buf.add([0], [obs_t], [a], [tgt], [r], [nxt], [term], [pol], [end])
    b = Batch.from_arrays(buf.arrays(), consecutive=True)
    with torch.no_grad():
        delta = learner.losses(b)["delta"].double().numpy()
        v = agent.value(b.obs).double().numpy()
        v_next = agent.value(b.next_obs).double().numpy()
    ref = (reference_fn or td_reference)(b.reward.double().numpy(), v, v_next, b.terminated.numpy() > 0,
                                         np.array(truncs), gamma)
    scale = np.abs(ref) + np.abs(v) + 1.0
    stderr = 1e-5 * scale  # float32 network arithmetic
    n_term, n_trunc = int(b.terminated.sum()), int(np.sum(truncs))
    return CheckResult(f"Eq. 9 δ over a rollout ({n_steps} steps, {n_term} collision(s), {n_trunc} truncation(s))",
                       ref, delta, stderr, notes="float32 round-off as the error scale")


# ---------------------------------------------------------------------------------- Eq. 17
def eq17_gradient(probe: GradientProbe, agent, batch, beta: float) -> np.ndarray:
    """Eq. 17 assembled term by term: ``(1/B) Σ_t δ_t ∇ℓ_t − β ∇KL`` (per-transition autograd)."""
    grad = np.zeros(len(probe.coords))
    n = batch["obs"].shape[0]
    for t in range(n):
        ell_t = agent.log_likelihood(batch["obs"][t:t + 1], batch["action"][t:t + 1], batch["target"][t:t + 1])[0]
        grad += float(batch["delta"][t]) * probe.autograd(ell_t) / n
    if beta:
        grad -= beta * probe.autograd(agent.kl())
    return grad


def eq17_unweighted(probe: GradientProbe, agent, batch, beta: float) -> np.ndarray:
    """A wrong formula: the likelihood gradient *without* the δ weight (what the authors' code
    trained its Gaussian likelihood with), ``(1/B) Σ_t ∇ℓ_t − β∇KL``."""
    ones = dict(batch, delta=torch.ones_like(batch["delta"]))
    return eq17_gradient(probe, agent, ones, beta)


def eq17_printed_sign(probe: GradientProbe, agent, batch, beta: float) -> np.ndarray:
    """A wrong formula: the *update direction* of Algorithm 1 step 13 (−∇L_Actor) read as the gradient."""
    return -eq17_gradient(probe, agent, batch, beta)


def check_eq17_actor_gradient(agent: str = "trust-nav", gradient_fn: Callable | None = None, n: int = 6,
                              beta: float = 1e-3, h: float = 1e-5, k: float = 5.0, seed: int = 0) -> CheckResult:
    """Eq. 17 (``gradient_fn``, default :func:`eq17_gradient`) against finite differences of the
    implemented objective ``losses.actor_objective(δ, ℓ(φ), KL(φ), β)`` (Eq. 14), float64.

    Also asserts (raises if not) that autograd of that objective equals Eq. 17 to round-off, so the
    check covers the objective the training loop differentiates. Det-Nav: β = 0, ℓ = log π.
    """
    a = small_agent(agent, seed=seed, beta=beta)
    beta = beta if agent == "trust-nav" else 0.0
    b = random_batch(n, seed=seed + 1)
    probe = GradientProbe(a.actor, include=("weight_mean", "bias_mean", "weight_rho") if agent == "trust-nav"
                          else ("weight_mean", "bias_mean"))

    def objective() -> torch.Tensor:
        ell = a.log_likelihood(b["obs"], b["action"], b["target"])
        return losses.actor_objective(b["delta"], ell, a.kl() if beta else 0.0, beta)

    analytic = (gradient_fn or eq17_gradient)(probe, a, b, beta)
    auto = probe.autograd(objective())
    reference = eq17_gradient(probe, a, b, beta)
    if not np.allclose(auto, reference, rtol=1e-9, atol=1e-12 * (np.abs(reference).max() + 1)):
        raise AssertionError(f"autograd of actor_objective differs from Eq. 17 assembled term by term: "
                             f"max |diff| {np.abs(auto - reference).max():.3g}")
    return probe.fd_check(f"Eq. 17 actor gradient ({agent}, {len(probe.coords)} coordinates)", objective,
                          analytic, h, k)


# ---------------------------------------------------------------------------------- Eq. 18
def eq18_gradient(probe: GradientProbe, agent, batch, gamma: float, mode: str = "semi") -> np.ndarray:
    """Eq. 18 term by term: ``(1/B) Σ_t δ_t ∇_U δ_t`` with ∇_U δ_t = −∇V(s_t) (``mode="semi"``)
    or γ∇V(s_{t+1}) − ∇V(s_t) for non-terminal t (``"residual"``)."""
    if mode not in ("semi", "residual"):
        raise ValueError(f"mode must be 'semi' or 'residual', got {mode!r}")
    n = batch["obs"].shape[0]
    grad = np.zeros(len(probe.coords))
    for t in range(n):
        v = agent.value(batch["obs"][t:t + 1])[0]
        v_next = agent.value(batch["next_obs"][t:t + 1])[0]
        not_done = 1.0 - float(batch["terminated"][t])
        delta = float(batch["reward"][t]) + gamma * not_done * float(v_next.detach()) - float(v.detach())
        g_delta = -probe.autograd(v)
        if mode == "residual" and not_done:
            g_delta = g_delta + gamma * probe.autograd(v_next)
        grad += delta * g_delta / n
    return grad


def check_eq18_critic_gradient(mode: str = "semi", gradient_fn: Callable | None = None, n: int = 6,
                               gamma: float = 0.95, h: float = 1e-5, k: float = 5.0, seed: int = 0) -> CheckResult:
    """Eq. 18 (``gradient_fn(probe, agent, batch, gamma)``, default :func:`eq18_gradient` in
    ``mode``) against finite differences of the implemented critic loss ½δ² (Eq. 15).

    ``mode="semi"``: the bootstrapped target r + γV(s') is computed once and held fixed while U is
    perturbed (semi-gradient TD, what the training loop does); ``"residual"``: δ is recomputed with
    the perturbed U on both sides (Eq. 18 read literally).
    """
    a = small_agent("det-nav", seed=seed)
    b = random_batch(n, seed=seed + 2)
    probe = GradientProbe(a.critic, include=("weight_mean", "bias_mean"))
    with torch.no_grad():
        frozen_next = a.value(b["next_obs"]).clone()

    def loss() -> torch.Tensor:
        v = a.value(b["obs"])
        v_next = a.value(b["next_obs"]) if mode == "residual" else frozen_next
        return losses.critic_loss(losses.td_error(b["reward"], v, v_next, b["terminated"], gamma))

    fn = gradient_fn or (lambda p, ag, bb, gm: eq18_gradient(p, ag, bb, gm, mode))
    analytic = fn(probe, a, b, gamma)
    return probe.fd_check(f"Eq. 18 critic gradient ({mode}, {len(probe.coords)} coordinates)", loss, analytic, h, k)


# ---------------------------------------------------------------------------------- δ detached
def undetached_objective(advantage, loglik, kl, beta, mask=None):
    """A wrong actor objective: δ *not* detached (the actor loss would then train the critic)."""
    return (advantage * loglik).mean() - beta * kl


def check_delta_detached(agent: str = "trust-nav", objective_fn: Callable | None = None, n: int = 6,
                         seed: int = 0) -> CheckResult:
    """No actor gradient reaches the critic: ‖∂(actor loss)/∂U‖ per critic tensor must be 0.

    Runs :meth:`~trustnav_core.agents.training.Learner.losses` (the training loop's own loss code)
    on a float64 batch, with the actor objective replaced by ``objective_fn`` when given. The
    "standard error" is a round-off scale (1e-12 × the actor gradient's norm on the actor), so any
    real leak gives |z| ≫ 5.
    """
    from trustnav_core.agents.learner import Batch, Learner

    a = small_agent(agent, seed=seed)
    learner = Learner(a, a.config)
    raw = random_batch(n, seed=seed + 3)
    b = Batch(obs=raw["obs"], action=raw["action"], target=raw["target"], reward=raw["reward"],
              next_obs=raw["next_obs"], terminated=raw["terminated"], from_policy=torch.ones(n, dtype=F64),
              episode_end=raw["terminated"], consecutive=False)
    parts = learner.losses(b, actor_objective=objective_fn or losses.actor_objective)
    critic_params = list(a.critic.parameters())
    actor_params = [p for p in a.actor.parameters() if p.requires_grad]
    grads = torch.autograd.grad(parts["actor"], critic_params + actor_params, allow_unused=True)
    leak = np.array([0.0 if g is None else float(g.norm()) for g in grads[:len(critic_params)]])
    scale = float(torch.sqrt(sum((g.norm() ** 2 for g in grads[len(critic_params):] if g is not None),
                                 torch.zeros((), dtype=F64))))
    stderr = np.full(leak.shape, 1e-12 * (scale + 1.0))
    return CheckResult(f"δ detached: actor-loss gradient on {len(critic_params)} critic tensors ({agent})",
                       np.zeros_like(leak), leak, stderr, k=5.0, notes="exact zero expected")


# ---------------------------------------------------------------------------------- step 13
def step13_effect(eta: float = 1e-4, seed: int = 0) -> dict[str, float]:
    """Change of ℓ_t of one transition with δ_t = +1 after one plain gradient step on Eq. 14:
    ``"corrected"`` φ ← φ + η∇L_Actor (ascent) and ``"printed"`` φ ← φ − η∇L_Actor (Algorithm 1
    step 13). Also the first-order prediction ±η‖∇ℓ‖². A positive δ should make the action *more*
    likely."""
    a = small_agent("trust-nav", seed=seed, beta=0.0)
    b = random_batch(1, seed=seed + 4)
    params = [p for p in a.actor.parameters() if p.requires_grad]

    def ell() -> torch.Tensor:
        return a.log_likelihood(b["obs"], b["action"], b["target"])[0]

    base = ell()
    grads = torch.autograd.grad(losses.actor_objective(torch.ones(1, dtype=F64), base.reshape(1), 0.0, 0.0), params)
    sq = float(sum((g ** 2).sum() for g in grads))
    out = {"ell": float(base.detach()), "predicted_gain": eta * sq}
    for label, sign in (("corrected", +1.0), ("printed", -1.0)):
        with torch.no_grad():
            for p, g in zip(params, grads):
                p.add_(sign * eta * g)
            out[label] = float(ell()) - float(base)
            for p, g in zip(params, grads):
                p.sub_(sign * eta * g)
    return out


def actor_gradient_scales(n_states: int = 64, seed: int = 0, preset: str = "teaching") -> dict[str, dict[str, float]]:
    """Per agent at initialisation: the global gradient norm of the actor objective mean(A·ℓ_t)
    (A standard normal advantages, random executed actions) and of the mean entropy of μ_a, on
    ``n_states`` states visited by a random policy on the default map (book chapter 7, "evidence").

    Both agents get the same states, advantages and actions. The ratio ``actor / entropy`` is how
    strongly the advantage term outweighs an entropy bonus of weight 1 before gradient clipping;
    Trust-Nav's Gaussian ℓ_t carries a 1/r² that Det-Nav's log π does not.
    """
    from trustnav_core.agents import get_preset, make_agent
    from trustnav_core.agents.training import training_env

    rng = np.random.default_rng(seed)
    env = training_env(get_preset(preset, "det-nav"))
    obs, _ = env.reset(seed=seed)
    states = []
    for t in range(n_states):
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(3)))
        states.append(obs)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + t + 1)
    env.close()
    x = torch.tensor(np.array(states), dtype=torch.float32)
    action = torch.as_tensor(rng.integers(3, size=n_states))
    target = torch.nn.functional.one_hot(action, 3).to(torch.float32)
    adv = torch.as_tensor(rng.standard_normal(n_states), dtype=torch.float32)
    out = {}
    for name in PAPER_AGENTS:
        torch.manual_seed(seed)
        agent = make_agent(name, get_preset(preset, name))
        params = [p for p in agent.actor.parameters() if p.requires_grad]
        g = agent.policy(x)
        norms = {}
        for label, scalar in (("actor", (adv * agent.loglik_from(g, action, target)).mean()),
                              ("entropy", losses.mean_entropy(g.mean))):
            grads = torch.autograd.grad(scalar, params, retain_graph=True, allow_unused=True)
            norms[label] = float(torch.sqrt(sum((q.double() ** 2).sum() for q in grads if q is not None)))
        norms["ratio"] = norms["actor"] / norms["entropy"]
        out[name] = norms
    return out
