"""Action selection during training: Algorithm 1 step 7 and ε-greedy (book chapter 7, "Step 7").

**Trust-Nav.** Step 7 samples ``a_t ~ N(μ_a, Σ_a)``, a Gaussian over the three action
probabilities. We sample from ``N(μ_a, Σ_a + r² I)`` — the moment-matched marginal policy under
the observation model ``p(a | s, W) = N(a; f_W(s), r² I)`` of chapter 4 (with r = 0 this is the
printed step 7) — and execute ``argmax(a_t)``, the action whose probability came out largest
(``action_rule="argmax"``). Or (``action_rule="categorical"``) we read the sample as what it is, a
vector of action probabilities: ``a ~ N(μ_a, Σ_a)``, projected onto the simplex (negative entries
clipped to 0, renormalised), and the executed action drawn from it, ``k ~ Categorical(a)``. Then
``P(k) = E[a_k] ≈ μ_k`` (exactly, when no clipping occurs): the robot explores with its mean
policy's own probabilities plus the epistemic spread of Σ_a, whereas the argmax of a sample is far
more decisive than μ_a (book chapter 7, "Line 7").

**Det-Nav.** Samples the executed action from its softmax, ``k ~ Categorical(π(·|s))``.

**ε-greedy** (Table 1's "exploration decay rate" 0.999) replaces the policy's action, with
probability ε, by a uniformly random one. ε decays *per step* by default:
``ε_n = max(ε_min, ε_0 · 0.999ⁿ)`` after n env steps. Per episode, the paper's 200 episodes would
end at ε = 0.999²⁰⁰ ≈ 0.82 — a mostly random robot, which a random-policy collision every ~50
steps would keep from ever finishing an episode; per step, ε reaches 0.05 after 3,000 steps (two
episodes of 1,500 steps) and the policy's own stochasticity takes over. ε is a closed-form function
of the step (or episode) counter, so a resumed run continues the schedule exactly.

All randomness comes from one ``numpy.random.Generator`` per episode (see ``training.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from trustnav_core.agents.base import ExploreStep

__all__ = ["EpsilonSchedule", "sample_gaussian_argmax", "sample_gaussian_categorical", "sample_categorical", "epsilon_greedy",
           "gaussian_policy_step"]


@dataclass(frozen=True)
class EpsilonSchedule:
    """``ε = max(minimum, start · decay^n)`` with n the step count (``per="step"``) or episode count."""

    start: float = 1.0
    decay: float = 0.999
    minimum: float = 0.01
    per: str = "step"

    def __post_init__(self) -> None:
        if not (0.0 <= self.start <= 1.0 and 0.0 <= self.minimum <= 1.0 and 0.0 < self.decay <= 1.0):
            raise ValueError(f"need 0 ≤ start, minimum ≤ 1 and 0 < decay ≤ 1; got {self}")
        if self.per not in ("step", "episode"):
            raise ValueError(f"per must be 'step' or 'episode', got {self.per!r}")

    def value(self, step: int, episode: int) -> float:
        """ε for the next action, after ``step`` env steps and ``episode`` finished episodes."""
        n = step if self.per == "step" else episode
        return max(self.minimum, self.start * math.pow(self.decay, n))


def _gaussian_draw(mean, cov, rng: np.random.Generator, noise_std: float = 0.0) -> np.ndarray:
    """One draw ``a ~ N(mean, cov + r² I)`` ``[K]`` in float64 (one ``standard_normal(K)`` from ``rng``).

    ``cov`` is PSD and possibly singular (the softmax covariance is): a symmetric square root from
    the eigen-decomposition, negative round-off eigenvalues clipped, works for r = 0 too.
    """
    mean = np.asarray(mean, dtype=np.float64)
    cov = np.asarray(cov, dtype=np.float64)
    k = mean.shape[0]
    s = 0.5 * (cov + cov.T)
    if noise_std:
        s = s + noise_std**2 * np.eye(k)
    evals, evecs = np.linalg.eigh(s)
    return mean + (evecs * np.sqrt(np.clip(evals, 0.0, None))) @ rng.standard_normal(k)


def sample_gaussian_argmax(mean: np.ndarray, cov: np.ndarray, noise_std: float,
                           rng: np.random.Generator) -> tuple[int, np.ndarray]:
    """Algorithm 1 step 7 for Trust-Nav: ``a ~ N(mean, cov + r² I)`` ``[3]``; returns ``(argmax a, a)``.

    ``mean [K]``, ``cov [K, K]`` (PSD, possibly singular), float64; r = 0 is the printed step 7.
    """
    a = _gaussian_draw(mean, cov, rng, noise_std)
    return int(np.argmax(a)), a


def sample_gaussian_categorical(mean: np.ndarray, cov: np.ndarray,
                                rng: np.random.Generator) -> tuple[int, np.ndarray]:
    """Step 7, ``action_rule="categorical"``: ``a ~ N(mean, cov)`` ``[K]``, projected onto the simplex
    (``max(a, 0)`` renormalised; the clipped mean, or uniform, if every entry is ≤ 0), then ``k ~ Categorical(a)``.
    Returns ``(k, a)`` with ``a`` the raw Gaussian sample. ``P(k) = μ_k`` whenever the sample stays
    inside the simplex's positive orthant, since E[a] = μ and the draw is linear in a.
    """
    a = _gaussian_draw(mean, cov, rng)
    p = np.clip(a, 0.0, None)
    if p.sum() <= 0.0:  # every sampled probability ≤ 0 (only for a huge Σ): fall back to the mean, then uniform
        m = np.clip(np.asarray(mean, dtype=np.float64), 0.0, None)
        p = m if m.sum() > 0 else np.ones(len(a))
    return sample_categorical(p, rng), a


def sample_categorical(probs: np.ndarray, rng: np.random.Generator) -> int:
    """Det-Nav's action: ``k ~ Categorical(probs)`` (``probs [K]``, renormalised in float64)."""
    p = np.asarray(probs, dtype=np.float64)
    p = np.clip(p, 0.0, None)
    cdf = np.cumsum(p)
    return int(min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), len(p) - 1))


def epsilon_greedy(action: int, epsilon: float, n_actions: int, rng: np.random.Generator) -> tuple[int, bool]:
    """With probability ε a uniform random action: returns ``(action, from_policy)``.

    Two draws every step (whether or not the coin says "explore"), so the random stream does not
    depend on ε — runs with different ε schedules stay comparable step by step.
    """
    coin = rng.random()
    random_action = int(rng.integers(n_actions))
    if coin < epsilon:
        return random_action, False
    return int(action), True


def gaussian_policy_step(config, mean: np.ndarray, cov: np.ndarray, epsilon: float,
                         rng: np.random.Generator) -> ExploreStep:
    """Algorithm 1 step 7 on the action moments ``mean [3]``, ``cov [3, 3]`` (float64), then ε-greedy.

    ``action_rule="argmax"``: ``a ~ N(μ_a, Σ_a + r² I)``, execute ``argmax a``; ``"categorical"``:
    ``a ~ N(μ_a, Σ_a)`` on the simplex, execute ``k ~ Cat(a)``. ``target`` is the executed one-hot
    action (``likelihood_target="executed"``) or the sampled vector (``"sampled"``; an ε-greedy step
    then has no matching vector and is masked out). Shared by Trust-Nav and the control arm of
    chapter 9 (Σ_a = 0 there, so ``"categorical"`` reduces to ``k ~ Cat(π)``).
    """
    if config.action_rule == "categorical":
        k, a_vec = sample_gaussian_categorical(mean, cov, rng)
    else:
        k, a_vec = sample_gaussian_argmax(mean, cov, float(config.likelihood_noise), rng)
    action, from_policy = epsilon_greedy(k, epsilon, len(mean), rng)
    if config.likelihood_target == "sampled":
        target = a_vec.astype(np.float32)
    else:
        target = np.zeros(len(mean), dtype=np.float32)
        target[action] = 1.0
    return ExploreStep(action, target, float(np.trace(cov)), from_policy)
