"""Where transitions wait for an update: the on-policy :class:`RolloutBuffer` and the replay memory
of Table 1 (:class:`ReplayMemory`, 100,000 transitions). Book chapter 7.

**Rollouts** (the teaching preset): every env slot of the lockstep vector appends its steps; an
update takes them all as one batch — each slot's steps in time order, the last one of every slot
marked as a boundary (``episode_end``) where λ-returns stop and V(s_{t+1}) is evaluated — and the
buffer is emptied: each transition is used once, by the policy that generated it.

**Replay** (the paper preset), how it enters the actor-critic:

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

__all__ = ["RolloutBuffer", "ReplayMemory", "TRANSITION_FIELDS"]

_FIELDS = ("obs", "action", "target", "reward", "next_obs", "terminated", "from_policy")
TRANSITION_FIELDS = _FIELDS + ("episode_end",)  # a rollout also marks where each episode (or segment) ends
_DTYPES = {"obs": np.float32, "action": np.int64, "target": np.float32, "reward": np.float32, "next_obs": np.float32,
           "terminated": np.float32, "from_policy": np.float32, "episode_end": np.float32}


def _columns(rows: list[dict]) -> dict[str, np.ndarray]:
    """Transition rows (dicts) → one array per field of :data:`TRANSITION_FIELDS`."""
    return {f: np.asarray(np.stack([r[f] for r in rows]) if f in ("obs", "target", "next_obs") else [r[f] for r in rows],
                          dtype=_DTYPES[f]) for f in TRANSITION_FIELDS}


class RolloutBuffer:
    """The on-policy steps of ``n_slots`` env slots since the last update.

    :meth:`add` takes one lockstep step of some slots (arrays ``[B, ...]``); :meth:`arrays` gives
    the batch of an update (slot 0's steps in time order, then slot 1's, …; the last step of each
    slot's segment has ``episode_end = 1``); :meth:`clear` empties it. ``state``/``from_state``
    put a pending rollout in a checkpoint and back, bit for bit.
    """

    def __init__(self, n_slots: int):
        if not isinstance(n_slots, int) or n_slots < 1:
            raise ValueError(f"n_slots must be a positive int, got {n_slots!r}")
        self.n_slots = n_slots
        self.clear()

    def clear(self) -> None:
        self.steps: list[list[dict]] = [[] for _ in range(self.n_slots)]

    def __len__(self) -> int:
        return sum(len(s) for s in self.steps)

    def add(self, slots, obs, action, target, reward, next_obs, terminated, from_policy, episode_end) -> None:
        """One lockstep step of ``slots`` (per-slot rows of the other arguments)."""
        for j, i in enumerate(slots):
            self.steps[i].append({"obs": obs[j], "action": action[j], "target": target[j], "reward": reward[j],
                                  "next_obs": next_obs[j], "terminated": terminated[j],
                                  "from_policy": from_policy[j], "episode_end": episode_end[j]})

    def arrays(self) -> dict[str, np.ndarray]:
        """The pending steps as one batch of numpy arrays (:data:`TRANSITION_FIELDS`)."""
        rows = []
        for seg in self.steps:
            if seg:
                rows.extend(seg[:-1])
                rows.append({**seg[-1], "episode_end": 1.0})
        if not rows:
            raise ValueError("the rollout buffer is empty")
        return _columns(rows)

    def state(self) -> dict[str, np.ndarray] | None:
        """Pending steps with their slot numbers (for a checkpoint), or None when empty."""
        rows = [r for seg in self.steps for r in seg]
        if not rows:
            return None
        return {**_columns(rows), "slot": np.array([i for i, seg in enumerate(self.steps) for _ in seg], dtype=np.int64),
                "n_slots": np.array(self.n_slots, dtype=np.int64)}

    @classmethod
    def from_state(cls, state, n_slots: int) -> "RolloutBuffer":
        buf = cls(n_slots)
        if state:
            saved = int(np.asarray(state["n_slots"]).reshape(-1)[0])
            if saved != n_slots:
                raise ValueError(f"the saved rollout has {saved} slots, this run {n_slots}")
            cols = {f: np.asarray(state[f]) for f in TRANSITION_FIELDS}
            for j, i in enumerate(np.asarray(state["slot"]).tolist()):
                buf.steps[i].append({f: cols[f][j] for f in TRANSITION_FIELDS})
        return buf


class ReplayMemory:
    """Ring buffer of ``capacity`` transitions with observations ``[obs_dim]`` (float32)."""

    def __init__(self, capacity: int, obs_dim: int, n_actions: int = 3):
        if not isinstance(capacity, int) or capacity < 1:
            raise ValueError(f"capacity must be a positive int, got {capacity!r}")
        self.capacity = capacity
        self.obs_dim = obs_dim
        self.n_actions = n_actions
        width = {"obs": (obs_dim,), "next_obs": (obs_dim,), "target": (n_actions,)}
        for name in _FIELDS:  # one array per field: self.obs [capacity, obs_dim], self.action [capacity], …
            setattr(self, name, np.zeros((capacity, *width.get(name, ())), dtype=_DTYPES[name]))
        self.size = 0  # transitions stored (≤ capacity)
        self.pos = 0  # next slot to write
        self.added = 0  # transitions ever added

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action: int, target, reward: float, next_obs, terminated: bool, from_policy: bool) -> None:
        i = self.pos
        for name, value in zip(_FIELDS, (obs, action, target, reward, next_obs, float(terminated), float(from_policy))):
            getattr(self, name)[i] = value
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
