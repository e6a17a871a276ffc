"""The reward of Eq. 10: a collision penalty, a motion term and the D-optimal exploration bonus.

Book chapter 6, "The reward (Eq. 10)":

    r_t = −100                           if collision
          1    + tanh(ζ / f_D(Σ_s))      if straight (action 0)
          −0.1 + tanh(ζ / f_D(Σ_s))      if turning (actions 1, 2)

The paper's text calls the turning reward "a smaller positive reward" while Eq. 10 (and the bullet
list after it) gives −0.1; we implement Eq. 10 (errata appendix). The bonus tanh(ζ/f_D) lies in
(0, 1]: it is largest when the SLAM is most certain (small f_D) and saturates at 1 once
f_D ≪ ζ. ζ has the units of f_D (for the pose block, the geometric mean of m² and rad²).
"""

from __future__ import annotations

import math

__all__ = ["COLLISION_REWARD", "FORWARD_REWARD", "TURN_REWARD", "ZETA", "exploration_bonus", "reward"]

COLLISION_REWARD = -100.0  # Eq. 10, collision
FORWARD_REWARD = 1.0  # Eq. 10, straight motion
TURN_REWARD = -0.1  # Eq. 10, turning (the text's "positive" contradicts the equation)
ZETA = 0.01  # scale ζ of the bonus; the authors' code used 0.01 [units of f_D]


def exploration_bonus(f_d: float, zeta: float = ZETA) -> float:
    """``tanh(ζ / f_D)`` of Eq. 10; ``f_D = 0`` (a singular covariance) gives the limit 1."""
    if f_d < 0 or math.isnan(f_d):
        raise ValueError(f"f_D must be >= 0, got {f_d}")
    if zeta < 0:
        raise ValueError(f"zeta must be >= 0, got {zeta}")
    if f_d == 0.0:
        return 1.0 if zeta > 0 else 0.0
    return math.tanh(zeta / f_d)


def reward(collision: bool, action: int, f_d: float, zeta: float = ZETA) -> float:
    """Eq. 10 for one step: ``action`` 0 is straight, 1 and 2 are turns; a collision overrides both."""
    if collision:
        return COLLISION_REWARD
    if action not in (0, 1, 2):
        raise ValueError(f"action must be 0 (forward), 1 (left) or 2 (right), got {action!r}")
    base = FORWARD_REWARD if action == 0 else TURN_REWARD
    return base + exploration_bonus(f_d, zeta)
