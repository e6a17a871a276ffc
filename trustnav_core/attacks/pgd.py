"""Multi-step attacks for the attack audit: projected gradient descent (PGD) and expectation over
transformation (EOT), next to the one-step FGSM of Eq. 19.

Book chapter 10b, "Attack audit". A policy can look robust to FGSM because its objective is flat
or noisy where FGSM takes its single gradient (gradient masking), not because no nearby state
changes its action. Two standard audits:

- **PGD** (Madry et al. 2018): repeat the corrected-sign FGSM step with a smaller step size α and
  project back after each step onto the feasible set — the ℓ∞ ball ‖s' − s‖∞ ≤ ε around the *clean*
  state intersected with the observation box [0, 1]::

      s_0 = s  (or s + U(−ε, ε)ⁿ, clipped, with a random start)
      s_{k+1} = clip( clip(s_k − α sign(∇_s ℓ_t(s_k; a_t)), s − ε, s + ε), 0, 1 )

  with a_t the clean greedy action (fixed over the iterations) and ℓ_t the agent's
  ``attack_objective`` — the same objective and the same sign as :func:`~trustnav_core.attacks.fgsm`
  (the step *lowers* the clean action's likelihood). Default α = 2.5 ε / steps (Madry's choice):
  then ``steps=1`` without random start takes the step 2.5 ε, the projection cuts it to ε, and
  PGD equals FGSM exactly (a test checks it).
- **EOT** (Athalye et al. 2018): for a policy whose forward is random (weights sampled per call:
  the Bayes-by-backprop and MC-dropout baselines), one sampled gradient is a noisy estimate of the
  gradient of the expected objective; EOT averages ``samples`` sampled gradients (each a fresh
  forward) before taking the sign. For a deterministic forward it changes nothing.

Parameters are never touched (``torch.autograd.grad`` w.r.t. the state only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trustnav_core.attacks.fgsm import _as_batch, _check_action, _check_eps, _like_obs, objective_gradient
from trustnav_core.attacks.noise import check_count, part_mask

__all__ = ["PGDResult", "pgd", "pgd_details", "eot_fgsm", "eot_pgd", "attack_objective_values", "expected_gradient"]


@dataclass(frozen=True)
class PGDResult:
    """One PGD / EOT call, batch-first (``B`` frames of ``n`` entries).

    - ``adversarial [B, n]`` — the final iterate (in the input's dtype: what the agent sees)
    - ``action [B]`` — the attacked clean greedy action a_t
    - ``objective [B]`` — ℓ_t(s; a_t) at the clean state (EOT: averaged over ``samples`` forwards)
    - ``trajectory [steps + 1, B]`` — ℓ_t(s_k; a_t) at every iterate s_0 … s_steps (EOT-averaged);
      the last row is the final objective (NaN when ``final_objective=False``)
    - ``eps [B]``, ``steps``, ``step_size [B]``, ``samples``, ``random_start``
    """

    adversarial: np.ndarray
    action: np.ndarray
    objective: np.ndarray
    trajectory: np.ndarray
    eps: np.ndarray
    steps: int
    step_size: np.ndarray
    samples: int
    random_start: bool


def expected_gradient(agent, obs: np.ndarray, action: np.ndarray | None, samples: int = 1):
    """``(ℓ̄ [B], ∇̄ [B, n], action [B])``: objective and state gradient averaged over ``samples``
    forwards of ``agent.attack_objective`` (EOT). ``action=None``: the clean greedy action, taken
    from the first forward and then held fixed. ``samples=1`` is :func:`objective_gradient`."""
    samples = check_count(samples, "samples")
    ell, grad, action = objective_gradient(agent, obs, action)
    for _ in range(samples - 1):
        e, g, _ = objective_gradient(agent, obs, action)
        ell, grad = ell + e, grad + g
    return ell / samples, grad / samples, action


def attack_objective_values(agent, obs, action, samples: int = 1) -> np.ndarray:
    """ℓ_t(obs; action) ``[B]`` (float64), averaged over ``samples`` forwards (one for a
    deterministic agent). ``obs [B, n]``, ``action [B]`` integers. No gradients."""
    import torch

    samples = check_count(samples, "samples")
    x, _ = _as_batch(obs)
    a = torch.as_tensor(np.asarray(action, dtype=np.int64))
    with torch.no_grad():
        s = torch.tensor(np.asarray(x, dtype=np.float32))
        total = sum(agent.attack_objective(s, a).double().numpy() for _ in range(samples))
    return total / samples


def pgd_details(agent, obs, eps, *, steps: int = 10, step_size=None, rng: np.random.Generator | None = None,
                random_start: bool | None = None, samples: int = 1, action=None, part: str = "all",
                start=None, final_objective: bool = True) -> PGDResult:
    """PGD (``samples=1``) or EOT-PGD (``samples > 1``) on ``obs [n]`` or ``[B, n]``; see the module docstring.

    Parameters
    ----------
    eps : ℓ∞ radius ε ∈ [0, 1] around the clean state (one, or one per frame ``[B]``) [normalised units].
    steps : iterations (each one gradient, or ``samples`` gradients with EOT).
    step_size : α per iteration [normalised units]; default 2.5 ε / steps. A number (or ``[B]``).
    rng : generator of the random start (uniform in the ε-ball); ``random_start=None`` means "random
        start iff ``rng`` is given"; ``random_start=True`` without ``rng`` is an error.
    samples : forwards averaged per gradient (EOT); 1 = plain PGD.
    action : the attacked action(s) ``[B]`` (default: the clean greedy action, from the clean state).
    part : ``"all"`` or ``"ranges"`` (entries outside the part are never changed).
    start : ``(objective [B], gradient [B, n])`` at the clean state for ``action``, as
        :func:`expected_gradient` ``(agent, obs, action, samples)`` returns them: the first gradient,
        computed once by a caller that attacks the same states at several ε (the attack audit) instead
        of once per call. Needs ``action`` and no random start; a sampled agent's generator must be
        where that gradient left it, for the iterates to draw what they would have drawn.
    final_objective : ``False`` skips evaluating ℓ_t at the final iterate (``samples`` forwards) for a
        caller that evaluates it its own way; the trajectory's last row is then NaN.
    """
    x, _ = _as_batch(obs)
    b = x.shape[0]
    e = _check_eps(eps, b)
    steps = check_count(steps, "steps")
    samples = check_count(samples, "samples")
    if random_start is None:
        random_start = rng is not None
    if random_start and not isinstance(rng, np.random.Generator):
        raise ValueError("random_start=True needs rng (a numpy.random.Generator)")
    if step_size is None:
        alpha = 2.5 * e / steps
    else:
        alpha = np.broadcast_to(np.asarray(step_size, dtype=np.float64), (b,)).copy()
        if not np.all(np.isfinite(alpha)) or (alpha <= 0).any():
            raise ValueError(f"step_size must be positive and finite, got {step_size!r}")
    action = _check_action(action, b)
    mask = part_mask(x.shape[-1], part).astype(np.float64)
    clean = x.astype(np.float64)
    lo, hi = np.clip(clean - e[:, None], 0.0, 1.0), np.clip(clean + e[:, None], 0.0, 1.0)
    if start is None:
        # the clean objective and action (and, without random start, the first gradient: one forward fewer)
        ell0, grad, action = expected_gradient(agent, clean, action, samples)
    else:
        if action is None or random_start:
            raise ValueError("start (the clean-state gradient) needs action and no random start")
        ell0, grad = (np.asarray(v, dtype=np.float64) for v in start)
        if ell0.shape != (b,) or grad.shape != x.shape:
            raise ValueError(f"start must be (objective [{b}], gradient {list(x.shape)}), got {ell0.shape}, {grad.shape}")
    cur = clean
    if random_start:
        cur = np.clip(clean + mask * rng.uniform(-1.0, 1.0, clean.shape) * e[:, None], lo, hi)
        ell, grad, _ = expected_gradient(agent, cur, action, samples)
    else:
        ell = ell0
    traj = [ell]
    for k in range(steps):
        cur = np.clip(cur - mask * alpha[:, None] * np.sign(grad), lo, hi)  # projection onto ball ∩ box
        if k + 1 < steps:
            ell, grad, _ = expected_gradient(agent, cur, action, samples)
            traj.append(ell)
    traj.append(attack_objective_values(agent, cur.astype(x.dtype), action, samples) if final_objective
                else np.full(b, np.nan))
    return PGDResult(cur.astype(x.dtype), action, ell0, np.stack(traj), e, steps, alpha, samples, bool(random_start))


def pgd(agent, obs, eps, steps: int = 10, step_size=None, rng: np.random.Generator | None = None, *,
        random_start: bool | None = None, action=None, part: str = "all") -> np.ndarray:
    """Projected gradient descent on the clean action's ``attack_objective`` in the ℓ∞ ball of
    radius ``eps`` around ``obs`` (``[n]`` or ``[B, n]``, in [0, 1]), clipped to [0, 1].

    Same objective and sign as :func:`~trustnav_core.attacks.fgsm` (Eq. 19, corrected): ``steps=1``
    without random start *is* FGSM. Returns the adversarial state with ``obs``'s shape and dtype.
    See :func:`pgd_details` for the parameters and the per-iterate objective.
    """
    res = pgd_details(agent, obs, eps, steps=steps, step_size=step_size, rng=rng, random_start=random_start,
                      action=action, part=part)
    return _like_obs(obs, res.adversarial)


def eot_fgsm(agent, obs, eps, samples: int = 10, *, action=None, part: str = "all") -> np.ndarray:
    """FGSM (corrected sign) with the gradient averaged over ``samples`` random forwards (EOT):
    ``clip(s − ε sign(mean_i ∇_s ℓ_t^{(i)}), 0, 1)``, for sampled (stochastic) policies."""
    res = pgd_details(agent, obs, eps, steps=1, samples=samples, action=action, part=part)
    return _like_obs(obs, res.adversarial)


def eot_pgd(agent, obs, eps, samples: int = 10, steps: int = 10, step_size=None,
            rng: np.random.Generator | None = None, *, action=None, part: str = "all") -> np.ndarray:
    """PGD whose every gradient is the average over ``samples`` random forwards (EOT)."""
    res = pgd_details(agent, obs, eps, steps=steps, step_size=step_size, rng=rng, samples=samples,
                      action=action, part=part)
    return _like_obs(obs, res.adversarial)
