"""The reward of Eq. 10: a collision penalty, a motion term and the D-optimal exploration bonus.

Book chapter 6, "The reward (Eq. 10)":

    r_t = −100                           if collision
          1    + tanh(ζ / f_D(Σ_s))      if straight (action 0)
          −0.1 + tanh(ζ / f_D(Σ_s))      if turning (actions 1, 2)

The paper's text calls the turning reward "a smaller positive reward" while Eq. 10 (and the bullet
list after it) gives −0.1; we implement Eq. 10 (errata appendix). The bonus tanh(ζ/f_D) lies in
(0, 1]: it is largest when the SLAM is most certain (small f_D) and saturates at 1 once
f_D ≪ ζ. ζ has the units of f_D (for the pose block, the geometric mean of m² and rad²).

**Beyond the paper: the information-gain bonus** (``bonus="info_gain"``, book chapter 7c). The
bonus above is a decreasing function of f_D, so it pays for *being* certain, and with the full-state
covariance it drops whenever a landmark is mapped. The bonus that pays for *becoming* certain is the
entropy the step removes from the SLAM belief. Give every landmark not yet mapped its prior — anywhere
in the map's bounding box, independent, variance ``v₀ = (w²/12, h²/12)`` per axis (a uniform's) — so
that the belief has a fixed dimension 3 + 2L over the whole episode, with covariance Σ̃_t (the EKF's
Σ_s for the pose and the mapped landmarks, the prior blocks for the others). The entropy of a Gaussian
is ½ log det(2πe Σ̃), so the information a step gains is

    IG_t = H_{t−1} − H_t = ½ [ log det Σ_{t−1} + k_t log(v₀ₓ v₀ᵧ) − log det Σ_t ]   [nats]

with Σ the EKF covariance (dimension 3 + 2·mapped) and k_t the landmarks first mapped at step t
(each leaves its prior block and enters the EKF state). Mapping a landmark pays about log(v₀ / σ_m²)
(its prior against its first-reading variance); re-observing mapped landmarks pays the shrinkage of
the whole map they are correlated with (loop closure); a step that sees nothing pays a small negative
amount (odometry noise grows the pose block). The reward is then

    r_t = −100 if collision, else (1 or −0.1) + ζ · IG_t,          ζ [reward per nat]

and over an episode the bonus telescopes: Σ_t ζ IG_t = ζ (H_0 − H_T), the information gained about
pose and map between the start and the end, whatever the path.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BONUSES", "COLLISION_REWARD", "FORWARD_REWARD", "TURN_REWARD", "ZETA", "exploration_bonus",
           "information_gain", "motion_reward", "reward", "reward_information_gain"]

COLLISION_REWARD = -100.0  # Eq. 10, collision
FORWARD_REWARD = 1.0  # Eq. 10, straight motion
TURN_REWARD = -0.1  # Eq. 10, turning (the text's "positive" contradicts the equation)
ZETA = 0.01  # scale ζ of the bonus; the authors' code used 0.01 [units of f_D]
BONUSES = ("d_opt", "info_gain")  # Eq. 10's tanh(ζ / f_D), or ζ · IG_t (beyond the paper, chapter 7c)


def exploration_bonus(f_d: float, zeta: float = ZETA) -> float:
    """``tanh(ζ / f_D)`` of Eq. 10; ``f_D = 0`` (a singular covariance) gives the limit 1."""
    if f_d < 0 or math.isnan(f_d):
        raise ValueError(f"f_D must be >= 0, got {f_d}")
    if zeta < 0:
        raise ValueError(f"zeta must be >= 0, got {zeta}")
    if f_d == 0.0:
        return 1.0 if zeta > 0 else 0.0
    return math.tanh(zeta / f_d)


def motion_reward(collision: bool, action: int) -> float:
    """Eq. 10 without its bonus: −100 on collision, else 1 (straight, action 0) or −0.1 (turns 1, 2)."""
    if collision:
        return COLLISION_REWARD
    if action not in (0, 1, 2):
        raise ValueError(f"action must be 0 (forward), 1 (left) or 2 (right), got {action!r}")
    return FORWARD_REWARD if action == 0 else TURN_REWARD


def reward(collision: bool, action: int, f_d: float, zeta: float = ZETA) -> float:
    """Eq. 10 for one step: ``action`` 0 is straight, 1 and 2 are turns; a collision overrides both."""
    base = motion_reward(collision, action)
    return base if collision else base + exploration_bonus(f_d, zeta)


def information_gain(logdet_before: float, logdet_after: float, new_landmarks: int, prior_logdet: float) -> float:
    """IG_t = ½ [log det Σ_{t−1} + k_t · prior_logdet − log det Σ_t] [nats] (module docstring).

    ``logdet_before``/``logdet_after``: log det of the EKF's full covariance before and after the
    step (their dimensions differ by 2 k_t); ``new_landmarks``: k_t; ``prior_logdet``: log det of
    one landmark's 2×2 prior covariance, log(v₀ₓ v₀ᵧ). Positive when the step removed uncertainty."""
    if not isinstance(new_landmarks, (int, np.integer)) or new_landmarks < 0:
        raise ValueError(f"new_landmarks must be a non-negative int, got {new_landmarks!r}")
    for name, v in (("logdet_before", logdet_before), ("logdet_after", logdet_after), ("prior_logdet", prior_logdet)):
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite (a positive-definite covariance), got {v}")
    return 0.5 * (logdet_before + new_landmarks * prior_logdet - logdet_after)


def reward_information_gain(collision: bool, action: int, info_gain: float, zeta: float) -> float:
    """Eq. 10 with the information-gain bonus in place of tanh(ζ/f_D): base + ζ · IG_t; a collision
    overrides both. ``zeta`` [reward per nat] >= 0."""
    if zeta < 0:
        raise ValueError(f"zeta must be >= 0, got {zeta}")
    base = motion_reward(collision, action)
    return base if collision else base + zeta * info_gain
