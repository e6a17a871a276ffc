"""Scripted policies for demonstrations, checks and benchmarks (not learning agents).

:class:`WallAvoider` drives forward until something is closer than ``threshold`` within ±``cone``
of the heading, then turns left until the way is clear — enough to keep the robot moving without
collisions for hundreds of steps, so that chapters 5–6 can show episodes and the filter checks can
run long, collision-free trajectories.
"""

from __future__ import annotations

import numpy as np

from trustnav_core.world.lidar import N_BEAMS, RANGE_MAX

__all__ = ["WallAvoider"]


class WallAvoider:
    """``policy(obs) -> action`` for the LiDAR observation layout of ``TurtleBotEnv``.

    Parameters
    ----------
    n_beams : beams in the observation (its first ``n_beams`` entries are ranges / 3.5 m).
    threshold : clearance ahead that triggers a turn [m]. cone : half-width of the look-ahead [deg].
    turn : action to take when blocked (1 left, 2 right).
    """

    def __init__(self, n_beams: int | None = N_BEAMS, threshold: float = 0.45, cone: float = 25.0, turn: int = 1) -> None:
        if n_beams is None:
            raise ValueError("WallAvoider needs the LiDAR observation (observation='lidar')")
        self.n_beams = int(n_beams)
        self.level = float(threshold) / RANGE_MAX
        w = max(1, int(round(cone / 360.0 * self.n_beams)))
        self._ahead = np.r_[0 : w + 1, self.n_beams - w : self.n_beams]
        self.turn = int(turn)

    def __call__(self, obs: np.ndarray) -> int:
        return 0 if obs[self._ahead].min() > self.level else self.turn
