"""N gymnasium envs stepped in lockstep (book chapter 7, "The lockstep runtime").

:class:`LockstepEnvs` keeps the conventions of gymnasium's vector API — observations in and out as
one array ``[B, obs_dim]``, rewards and ``terminated``/``truncated`` flags as arrays, the last
observation of an ended episode handed back before the slot is reset (gymnasium's "same-step"
autoreset, ``final_obs``) — and departs from ``gymnasium.vector.SyncVectorEnv`` in two places the
lockstep loop needs: only the slots that hold a live episode are stepped (``SyncVectorEnv`` steps
every sub-env, so a slot with no episode left would idle through resets at the end of an
evaluation), and every episode is reset with its *own* seed (:mod:`~trustnav_core.runtime.seeding`)
instead of the sub-env's running generator, so an episode does not depend on its slot.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from trustnav_core.runtime.seeding import EpisodeSpec

__all__ = ["LockstepEnvs", "make_env"]


def make_env(env_id: str = "trustnav/TurtleBot-v0", **kwargs):
    """``gymnasium.make(env_id, **kwargs)`` with the env ids registered (imports the package)."""
    import gymnasium

    import trustnav_core  # noqa: F401  (registers the ids)

    return gymnasium.make(env_id, **kwargs)


class LockstepEnvs:
    """``n`` envs made by ``make()``; slot ``i`` runs at most one episode at a time.

    ``obs`` ``[n, obs_dim]`` float32 holds every slot's current observation (stale for idle slots);
    ``live`` the slots with an episode running.
    """

    def __init__(self, make: Callable[[], object], n: int):
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ValueError(f"the number of env slots must be a positive int, got {n!r}")
        self.envs = [make() for _ in range(n)]
        self.n = n
        self.obs = np.zeros((n, *self.envs[0].observation_space.shape), dtype=np.float32)
        self.specs: list[EpisodeSpec | None] = [None] * n

    @property
    def live(self) -> list[int]:
        """Slots with an episode running, in slot order."""
        return [i for i, s in enumerate(self.specs) if s is not None]

    @property
    def free(self) -> list[int]:
        return [i for i, s in enumerate(self.specs) if s is None]

    def start(self, slot: int, spec: EpisodeSpec) -> dict:
        """Reset slot ``slot`` for episode ``spec``; returns the reset ``info``."""
        obs, info = self.envs[slot].reset(seed=spec.env_seed, options=spec.reset_options)
        self.obs[slot] = obs
        self.specs[slot] = spec
        return info

    def replay(self, slot: int, spec: EpisodeSpec, actions) -> dict:
        """Restart episode ``spec`` in ``slot`` and step it through ``actions`` again: the env is a
        deterministic function of its seed and its actions, so this rebuilds the state it had
        (physics, EKF, sensor generator) without pickling it — how a resumed training run picks up
        episodes that were running when it was checkpointed. Returns the last ``info``."""
        info = self.start(slot, spec)
        env = self.envs[slot]
        for a in actions:
            obs, _, terminated, truncated, info = env.step(int(a))
            if terminated or truncated:
                raise RuntimeError(f"episode {spec.k} ended while being replayed: not the episode that was saved")
            self.obs[slot] = obs
        return info

    def step(self, slots: list[int], actions: np.ndarray):
        """Step ``slots`` with ``actions`` ``[B]``. Returns ``(next_obs [B, obs_dim], reward [B],
        terminated [B], truncated [B], infos)``; ``next_obs`` is the observation after the step, the
        final one for an episode that ended (its slot is then free, ``obs`` keeps it until reset)."""
        b = len(slots)
        next_obs = np.empty((b, self.obs.shape[1]), dtype=np.float32)
        reward = np.empty(b)
        terminated = np.zeros(b, dtype=bool)
        truncated = np.zeros(b, dtype=bool)
        infos = []
        for j, (i, a) in enumerate(zip(slots, actions)):
            o, reward[j], terminated[j], truncated[j], info = self.envs[i].step(int(a))
            next_obs[j] = o
            self.obs[i] = o
            infos.append(info)
            if terminated[j] or truncated[j]:
                self.specs[i] = None
        return next_obs, reward, terminated, truncated, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def __enter__(self) -> "LockstepEnvs":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
