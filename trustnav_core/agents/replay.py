"""Replay memory of Table 1 (100,000 transitions) and how it enters the actor-critic.

Algorithm 1 updates once per step on the transition it just saw; Table 1 adds a replay memory and
a batch size of 16. Our reading (the ``paper`` preset): every step stores ``(s, a, a_vec, r, s',
terminated)``; once the memory holds ``learning_starts`` transitions, every step draws 16 of them
uniformly (with replacement) and makes one critic and one actor update on them, with δ recomputed by
the *current* critic and ℓ by the *current* policy. A transition drawn from the memory was generated
by an older policy, so both δ (an advantage of the old action under the current critic) and the
score-function weight δ·∇ℓ are off-policy, and no importance weight corrects them: this is not the
on-policy gradient of Eq. 12 (book chapter 7, "Replay memory and batch 16").

The memory is a ring buffer of numpy arrays; :meth:`ReplayMemory.state` / :meth:`from_state` give
the arrays for a checkpoint (saved beside ``checkpoint.pt`` as ``replay.npz``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ReplayMemory"]

_FIELDS = ("obs", "action", "target", "reward", "next_obs", "terminated", "from_policy")


class ReplayMemory:
    """Ring buffer of ``capacity`` transitions with observations ``[obs_dim]`` (float32)."""

    def __init__(self, capacity: int, obs_dim: int, n_actions: int = 3):
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        self.capacity = capacity
        self.obs_dim = obs_dim
        self.n_actions = n_actions
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.target = np.zeros((capacity, n_actions), dtype=np.float32)
        self.reward = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.from_policy = np.zeros(capacity, dtype=np.float32)
        self.size = 0  # transitions stored (≤ capacity)
        self.pos = 0  # next slot to write
        self.added = 0  # transitions ever added

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action: int, target, reward: float, next_obs, terminated: bool, from_policy: bool) -> None:
        i = self.pos
        self.obs[i] = obs
        self.action[i] = action
        self.target[i] = target
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.from_policy[i] = float(from_policy)
        self.pos = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.added += 1

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``batch_size`` transitions drawn uniformly with replacement: a dict of arrays ``[B, ...]``."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay memory")
        idx = rng.integers(self.size, size=batch_size)
        return {name: getattr(self, name)[idx] for name in _FIELDS}

    # ------------------------------------------------------------------ checkpointing
    def state(self) -> dict[str, np.ndarray]:
        """The filled part and the counters, as numpy arrays (for ``np.savez``)."""
        n = self.size
        out = {name: getattr(self, name)[:n] for name in _FIELDS}
        out["counters"] = np.array([self.capacity, self.size, self.pos, self.added, self.obs_dim, self.n_actions],
                                   dtype=np.int64)
        return out

    @classmethod
    def from_state(cls, state) -> "ReplayMemory":
        try:
            capacity, size, pos, added, obs_dim, n_actions = (int(v) for v in state["counters"])
        except (KeyError, ValueError, TypeError) as err:
            raise ValueError(f"not a replay-memory file (counters missing or malformed): {err}") from None
        mem = cls(capacity, obs_dim, n_actions)
        for name in _FIELDS:
            arr = np.asarray(state[name])
            if arr.shape[0] != size:
                raise ValueError(f"replay field {name!r} holds {arr.shape[0]} rows, the counters say {size}")
            getattr(mem, name)[:size] = arr
        mem.size, mem.pos, mem.added = size, pos, added
        return mem
