"""A uniformly random policy with the agent API — the baseline of the teaching bar."""

from __future__ import annotations

import numpy as np

from trustnav_core.agents.networks import N_ACTIONS
from trustnav_core.moments import Gaussian

__all__ = ["RandomAgent"]


class RandomAgent:
    """``act(obs)`` draws 0, 1, 2 uniformly from its own generator; in the lockstep runtime
    (:meth:`lockstep_decide`) each episode draws from the episode's own generator instead, so an
    evaluated episode does not depend on the episodes beside it and can be replayed alone."""

    name = "random"

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def lockstep_decide(self, obs, specs):
        """The decider of :func:`~trustnav_core.runtime.run_episodes`: one uniform draw per live episode."""
        from trustnav_core.runtime import Decision

        return Decision(np.array([s.rng.integers(N_ACTIONS) for s in specs]),
                        {"mean_action_variance": np.zeros(len(specs))})

    def act(self, obs) -> int:
        return int(self.rng.integers(N_ACTIONS))

    def action_variance(self, obs) -> float:
        return 0.0

    def action_distribution(self, obs) -> Gaussian:
        import torch

        p = torch.full((N_ACTIONS,), 1.0 / N_ACTIONS)
        return Gaussian(p, torch.zeros(N_ACTIONS, N_ACTIONS), validate=False)
