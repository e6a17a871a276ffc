"""The fast gradient sign method of Eq. 19 (§4.2), with the sign that makes the attack an attack.

Book chapter 8, "FGSM from the first-order expansion".

To first order, ``ℓ(s + δ) ≈ ℓ(s) + ∇_s ℓ · δ``. Over the ℓ∞ ball ‖δ‖∞ ≤ ε the right-hand side is
*smallest* at ``δ = −ε sign(∇_s ℓ)`` (Hölder: ∇ℓ·δ ≥ −ε‖∇ℓ‖₁, with equality there), where the
clean action's log-likelihood drops by ε‖∇ℓ‖₁. Eq. 19 prints ``s + ε sign(∇_s ℓ)``, the step that
*raises* the likelihood of the clean action by the same amount — it makes the agent more sure of
what it was going to do anyway (errata; chapter 8 measures both). We implement

    s_adv = clip(s − ε · sign(∇_s ℓ_t(φ, s; a_t)), 0, 1),   a_t = argmax μ_a(s) (the clean greedy action),

with ℓ_t the agent's :meth:`attack_objective` — Eq. 16 for Trust-Nav (differentiated exactly,
by autograd, through the moment propagation of Eq. 5–8), log π(a|s) for Det-Nav — and the
parameters frozen: gradients are taken with respect to the state only (``torch.autograd.grad``),
so no parameter's ``.grad`` is touched.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from trustnav_core.attacks.noise import check_level, part_mask

__all__ = ["FGSMResult", "fgsm", "fgsm_details", "clean_actions", "objective_gradient", "CommonObjective"]


@dataclass(frozen=True)
class FGSMResult:
    """Everything one FGSM call computed, batch-first (``B`` frames of ``n`` entries).

    - ``adversarial [B, n]`` — the clipped adversarial state, in the input's dtype (what the agent sees)
    - ``unclipped [B, n]`` — ``s ∓ ε sign(∇ℓ)`` before clipping, float64
    - ``step [B, n]`` — the unclipped perturbation ``∓ε sign(∇ℓ)`` (masked by ``part``), float64
    - ``gradient [B, n]`` — ∇_s ℓ_t at the clean state, float64 (from the float32 forward)
    - ``action [B]`` — the action whose likelihood is attacked (the clean greedy action by default)
    - ``objective [B]`` — ℓ_t(s; a_t) at the clean state
    - ``eps`` (a float, or an array ``[B]`` of per-frame ε), ``printed_sign``
    """

    adversarial: np.ndarray
    unclipped: np.ndarray
    step: np.ndarray
    gradient: np.ndarray
    action: np.ndarray
    objective: np.ndarray
    eps: float | np.ndarray
    printed_sign: bool


class CommonObjective:
    """``agent`` attacked on one objective shared by every agent: ``log μ_a`` of the attacked action.

    Eq. 19 differentiates each agent's *own* training objective — Eq. 16's Gaussian ℓ for Trust-Nav,
    log π for Det-Nav — so two agents attacked "with the same ε" are attacked on different
    functions (book chapter 9). This wrapper gives every agent the same one, the log of its mean
    action probability, ``log μ_a(s)[a]`` (μ_a: Trust-Nav's propagated mean, Det-Nav's π), to which
    FGSM and PGD apply unchanged. Everything else is the wrapped agent's.
    """

    def __init__(self, agent):
        self.agent = agent

    def __getattr__(self, name):  # policy, action_distribution, greedy_actions, sampled_policy, ...
        return getattr(self.agent, name)

    def loglik_from(self, g, action: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """``log μ_a[action]`` ``[B]`` from the action moments ``g`` (``target`` unused)."""
        return torch.log(g.mean.gather(-1, action.long().unsqueeze(-1)).squeeze(-1).clamp_min(1e-12))

    def attack_objective(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``log μ_a(obs)[action]`` ``[B]``, differentiable w.r.t. ``obs [B, n]``."""
        with torch.enable_grad():
            return self.loglik_from(self.agent.policy(obs.to(torch.float32)), action, None)


def _as_batch(obs) -> tuple[np.ndarray, bool]:
    x = obs.detach().cpu().numpy() if isinstance(obs, torch.Tensor) else np.asarray(obs)
    if not np.issubdtype(x.dtype, np.floating):
        raise TypeError(f"obs must be a floating-point array, got {x.dtype}")
    if x.ndim not in (1, 2):
        raise ValueError(f"obs must have shape [n] or [B, n], got {x.shape}")
    return (x[None], True) if x.ndim == 1 else (x, False)


def clean_actions(agent, obs: np.ndarray) -> np.ndarray:
    """Greedy actions ``argmax μ_a(s)`` ``[B]`` of a batch ``obs [B, n]`` (one batched forward)."""
    if hasattr(agent, "action_distribution"):
        g = agent.action_distribution(obs)
        return g.mean.argmax(-1).cpu().numpy().astype(np.int64)
    return np.array([agent.act(o) for o in obs], dtype=np.int64)


def objective_gradient(agent, obs: np.ndarray, action: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ℓ_t [B], ∇_s ℓ_t [B, n], action [B])`` of ``agent.attack_objective`` at ``obs [B, n]``.

    ``action=None`` attacks the clean greedy action argmax μ_a(s). For the library's agents that
    action and ℓ_t come from *one* moment forward (``agent.policy`` then ``agent.loglik_from``, the
    two halves of ``attack_objective``; the tests check that both give the same ℓ_t); other agents
    get a separate forward for the action. The gradient is exact (autograd through the moment
    propagation); parameters are not touched.
    """
    s = torch.tensor(np.asarray(obs, dtype=np.float32), requires_grad=True)
    with torch.enable_grad():
        if action is None and hasattr(agent, "policy") and hasattr(agent, "loglik_from"):
            g = agent.policy(s)
            a = g.mean.detach().argmax(-1)
            target = torch.nn.functional.one_hot(a, g.mean.shape[-1]).to(g.mean.dtype)
            ell = agent.loglik_from(g, a, target)
        else:
            a = torch.as_tensor(clean_actions(agent, np.asarray(obs)) if action is None
                                else np.asarray(action, dtype=np.int64))
            ell = agent.attack_objective(s, a)
        if ell.shape != (s.shape[0],):
            raise ValueError(f"attack_objective must return shape [{s.shape[0]}], got {tuple(ell.shape)}")
        (grad,) = torch.autograd.grad(ell.sum(), s)
    return ell.detach().double().numpy(), grad.double().numpy(), a.numpy().astype(np.int64)


def _check_eps(eps, batch: int) -> np.ndarray:
    if isinstance(eps, (str, bytes, bool)):
        raise TypeError(f"eps must be a number or an array of numbers, got {type(eps).__name__}")
    if isinstance(eps, (int, float, np.integer, np.floating)):
        e = np.full(batch, check_level(eps, "eps"))
    else:
        e = np.asarray(eps, dtype=np.float64)
        if e.shape not in ((), (batch,)):
            raise ValueError(f"eps must be a number or an array [{batch}], got shape {e.shape}")
        e = np.broadcast_to(e, (batch,)).copy()
        for v in e:
            check_level(float(v), "eps")
    if (e > 1).any():
        raise ValueError(f"eps must lie in [0, 1] (the observation box is [0, 1]), got {e.max()}")
    return e


def _check_action(action, batch: int) -> np.ndarray | None:
    """``action`` (None: the clean greedy action) as integers ``[batch]``, else ValueError."""
    if action is None:
        return None
    action = np.atleast_1d(np.asarray(action))
    if not np.issubdtype(action.dtype, np.integer) or action.shape != (batch,):
        raise ValueError(f"action must be integers of shape [{batch}], got {action.dtype} {action.shape}")
    return action


def _like_obs(obs, adversarial: np.ndarray) -> np.ndarray:
    """The batch-first ``adversarial [B, n]`` in the shape of ``obs`` (``[n]`` for a single frame)."""
    return adversarial[0] if np.ndim(obs) == 1 else adversarial


def fgsm_details(agent, obs, eps, *, action=None, part: str = "all", clip: bool = True,
                 printed_sign: bool = False) -> FGSMResult:
    """Eq. 19 (corrected sign) on ``obs [n]`` or ``[B, n]``; returns an :class:`FGSMResult` (batch-first).

    ``eps``: one ε or one per frame ``[B]``. ``action``: the action(s) whose likelihood is lowered
    (default: the clean greedy action). ``part``: ``"all"`` (the whole state) or ``"ranges"``.
    ``clip``: clip to [0, 1] (the paper's "normalisation constraint"). ``printed_sign=True`` takes
    the step as printed, ``s + ε sign(∇ℓ)`` (for the errata evidence only: it *raises* the clean
    action's likelihood).
    """
    x, _ = _as_batch(obs)
    e = _check_eps(eps, x.shape[0])
    action = _check_action(action, x.shape[0])
    ell, grad, action = objective_gradient(agent, x, action)
    direction = 1.0 if printed_sign else -1.0
    step = direction * e[:, None] * np.sign(grad)
    if part != "all":
        step = step * part_mask(x.shape[-1], part)
    unclipped = x.astype(np.float64) + step
    adv = np.clip(unclipped, 0.0, 1.0) if clip else unclipped
    scalar = float(e[0]) if np.all(e == e[0]) else e
    return FGSMResult(adv.astype(x.dtype), unclipped, step, grad, action, ell, scalar, printed_sign)


def fgsm(agent, obs, eps: float, *, action=None, part: str = "all", clip: bool = True,
         printed_sign: bool = False) -> np.ndarray:
    """Eq. 19 with the corrected sign: ``clip(s − ε sign(∇_s ℓ_t(s; a_t)), 0, 1)``.

    Parameters
    ----------
    agent : has ``attack_objective(obs [B, n] Tensor, action [B] LongTensor) -> [B]`` (ℓ_t of Eq. 16
        for Trust-Nav, log π(a|s) for Det-Nav) and ``action_distribution`` (for the clean action).
    obs : the clean state ``[n]`` or a batch ``[B, n]`` in [0, 1] (numpy or torch).
    eps : ε ∈ [0, 1], the ℓ∞ size of the step before clipping (Table 2: 1e-4 … 0.1); one per frame allowed.

    Returns the adversarial state with the shape and dtype of ``obs`` (numpy). See
    :func:`fgsm_details` for the other options and for the intermediate quantities.
    """
    res = fgsm_details(agent, obs, eps, action=action, part=part, clip=clip, printed_sign=printed_sign)
    return _like_obs(obs, res.adversarial)
