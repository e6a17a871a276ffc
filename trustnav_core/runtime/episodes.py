"""The one episode loop: training rollouts, validation, evaluation, the sweep, state collection.

Book chapter 7. :class:`EpisodeRunner` keeps a :class:`~trustnav_core.runtime.vector.LockstepEnvs`
full from a queue of :class:`~trustnav_core.runtime.seeding.EpisodeSpec` (slots take the next
episode as they free up, in slot order) and, at every lockstep step,

1. asks a *decider* for the actions of all live slots at once — one batched policy forward:
   ``decide(obs [B, n], specs) -> Decision(actions [B], frame, extra)``;
2. steps those envs, adds each step to its episode's :class:`EpisodeStats`;
3. hands the step to ``on_step`` (training stores the transitions and updates there), finished
   episodes to ``on_episode``, and starts the next episodes in the freed slots.

Greedy evaluation, validation and the robustness sweep are deciders (:func:`greedy_decider`, the
sweep's perturbing one); training's is Algorithm 1 step 7 with ε-greedy. ``frame`` carries per-frame
scalars (tr Σ_a, SNR, …) that :class:`EpisodeStats` averages over the episode's frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Iterator

import numpy as np

from trustnav_core.runtime.seeding import EpisodeSpec
from trustnav_core.runtime.vector import LockstepEnvs

__all__ = ["EPISODE_KEYS", "MIN_DISTANCE_M", "Decision", "EpisodeStats", "EpisodeRunner", "Step", "drives",
           "greedy_decider", "run_episodes"]

# Every episode result has these keys, then the frame columns of its decider.
EPISODE_KEYS = ("episode", "stream", "seed", "reward", "max_step_reward", "max_reward", "steps", "collisions",
                "truncated", "forward_fraction", "distance", "mean_f_d")
# An episode *drives* when it ends without a collision and covers at least this distance [m]: half
# of the 60 m that 1,500 forward steps cover, about one lap of the circuit (31 m). A policy that
# turns on the spot is collision-free too; this clause is what tells the two apart (chapter 7b).
MIN_DISTANCE_M = 30.0


def drives(row: dict) -> bool:
    """Whether the episode result ``row`` (keys ``collisions``, ``distance`` [m]) *drives*."""
    return row["collisions"] == 0 and row["distance"] >= MIN_DISTANCE_M


@dataclass
class Decision:
    """A decider's answer for ``B`` live slots: ``actions`` int ``[B]``; ``frame`` ``{column: [B]}``
    per-frame scalars averaged into the episode result (NaN entries are skipped); ``extra``
    anything ``on_step`` needs (training's step-7 targets)."""

    actions: np.ndarray
    frame: dict | None = None
    extra: object = None


@dataclass
class Step:
    """One lockstep step as ``on_step`` sees it (arrays ``[B]`` over the live slots ``slots``)."""

    slots: list
    specs: list
    obs: np.ndarray
    decision: Decision
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list


class EpisodeStats:
    """Running statistics of one episode; :meth:`result` is its row.

    ``reward`` Σ r_t (Eq. 10); ``max_step_reward`` max r_t; ``max_reward`` the peak of the running
    return Σ_{τ≤t} r_τ (the return reached before a final collision penalty); ``forward_fraction``;
    ``distance`` travelled [m] (true pose); ``mean_f_d`` (Eq. 1); and the decider's frame columns,
    each the mean over the frames where it was finite (NaN if none).
    """

    __slots__ = ("spec", "columns", "total", "peak", "max_r", "steps", "forward", "distance", "fd_sum", "pose",
                 "sums", "counts", "actions")

    def __init__(self, spec: EpisodeSpec, pose, columns: tuple = ()):
        self.spec, self.columns = spec, tuple(columns)
        self.total = self.distance = self.fd_sum = 0.0
        self.peak = self.max_r = -math.inf
        self.steps = self.forward = 0
        self.pose = np.asarray(pose[:2], dtype=np.float64)
        self.sums = [0.0] * len(self.columns)
        self.counts = [0] * len(self.columns)
        self.actions: list[int] = []

    def record(self, action: int, reward: float, info: dict, frame_values=()) -> None:
        self.steps += 1
        self.actions.append(action)
        self.forward += action == 0
        self.total += reward
        self.peak = max(self.peak, self.total)
        self.max_r = max(self.max_r, reward)
        self.fd_sum += float(info["f_d"])
        pose = info["pose"]
        self.distance += float(math.hypot(pose[0] - self.pose[0], pose[1] - self.pose[1]))
        self.pose = np.asarray(pose[:2], dtype=np.float64)
        for c, v in enumerate(frame_values):
            v = float(v)
            if math.isfinite(v):
                self.sums[c] += v
                self.counts[c] += 1

    def result(self, collision: bool, truncated: bool) -> dict:
        n = max(self.steps, 1)
        row = {"episode": self.spec.k, "stream": self.spec.stream, "seed": self.spec.env_seed,
               "reward": self.total, "max_step_reward": self.max_r, "max_reward": self.peak, "steps": self.steps,
               "collisions": int(collision), "truncated": int(truncated), "forward_fraction": self.forward / n,
               "distance": self.distance, "mean_f_d": self.fd_sum / n}
        for c, name in enumerate(self.columns):
            row[name] = self.sums[c] / self.counts[c] if self.counts[c] else float("nan")
        return row

    # ------------------------------------------------------------------ checkpointing (training resume)
    def state(self) -> dict:
        s = self.spec
        return {"k": s.k, "stream": s.stream, "env_seed": s.env_seed, "rng": s.rng.bit_generator.state,
                "tag": s.tag, "options": s.options, "columns": list(self.columns), "total": self.total,
                "peak": self.peak, "max_r": self.max_r, "steps": self.steps, "forward": self.forward,
                "distance": self.distance, "fd_sum": self.fd_sum, "pose": self.pose.tolist(), "sums": list(self.sums),
                "counts": list(self.counts), "actions": list(self.actions)}

    @classmethod
    def from_state(cls, d: dict) -> "EpisodeStats":
        rng = np.random.default_rng()
        rng.bit_generator.state = d["rng"]
        spec = EpisodeSpec(int(d["k"]), d["stream"], int(d["env_seed"]), rng, tag=d.get("tag"),
                           options=dict(d.get("options") or {}))
        st = cls(spec, d["pose"], tuple(d["columns"]))
        for name in ("total", "peak", "max_r", "distance", "fd_sum"):
            setattr(st, name, float(d[name]))
        st.steps, st.forward = int(d["steps"]), int(d["forward"])
        st.sums, st.counts = [float(v) for v in d["sums"]], [int(v) for v in d["counts"]]
        st.actions = [int(a) for a in d["actions"]]
        return st


class EpisodeRunner:
    """Episodes from ``queue`` on ``envs``, one lockstep step at a time (see the module docstring).

    ``columns``: the frame columns the decider returns (fixed, so results have stable keys).
    """

    def __init__(self, envs: LockstepEnvs, queue: Iterable[EpisodeSpec], columns: tuple = (), on_start=None):
        self.envs = envs
        self.on_start = on_start  # called as on_start(spec, reset info) when an episode starts
        self.queue: Iterator[EpisodeSpec] = iter(queue)
        self.columns = tuple(columns)
        self.stats: list[EpisodeStats | None] = [None] * envs.n
        self.exhausted = False
        self.lockstep_steps = 0

    def fill(self) -> None:
        """Start the next queued episodes in the free slots (slot order)."""
        for i in self.envs.free:
            if self.exhausted:
                return
            spec = next(self.queue, None)
            if spec is None:
                self.exhausted = True
                return
            info = self.envs.start(i, spec)
            self.stats[i] = EpisodeStats(spec, info["pose"], self.columns)
            if self.on_start is not None:
                self.on_start(spec, info)

    @property
    def running(self) -> bool:
        return bool(self.envs.live)

    def step(self, decide: Callable, on_step=None, on_episode=None) -> list[dict]:
        """One lockstep step of every live slot; returns the results of the episodes that ended."""
        slots = self.envs.live
        specs = [self.envs.specs[i] for i in slots]
        obs = self.envs.obs[slots]
        decision = decide(obs, specs)
        actions = np.asarray(decision.actions, dtype=np.int64)
        next_obs, reward, terminated, truncated, infos = self.envs.step(slots, actions)
        frame = decision.frame or {}
        # a column the decider did not compute this step is NaN (skipped by the episode means)
        frame_cols = [np.asarray(frame[c], dtype=np.float64) if c in frame else np.full(len(slots), np.nan)
                      for c in self.columns]
        ended = []
        for j, i in enumerate(slots):
            st = self.stats[i]
            st.record(int(actions[j]), float(reward[j]), infos[j], [col[j] for col in frame_cols])
            if terminated[j] or truncated[j]:
                collision = bool(infos[j].get("collision", terminated[j]))
                ended.append((st.result(collision, bool(truncated[j] and not terminated[j])), st.spec))
                self.stats[i] = None
        self.lockstep_steps += 1
        if on_step is not None:
            on_step(Step(slots, specs, obs, decision, reward, next_obs, terminated, truncated, infos))
        for row, spec in ended:
            if on_episode is not None:
                on_episode(row, spec)
        self.fill()
        return [row for row, _ in ended]

    # ------------------------------------------------------------------ checkpointing (training resume)
    def state(self) -> dict:
        """The running episodes (seeds, generator states, statistics, actions so far) and the counters."""
        return {"lockstep_steps": self.lockstep_steps,
                "episodes": {str(i): st.state() for i, st in enumerate(self.stats) if st is not None}}

    def restore(self, state: dict) -> None:
        """Put the saved running episodes back in their slots, replaying their actions (bit-identical env
        states), before :meth:`fill` starts anything new. The queue must be positioned after them."""
        self.lockstep_steps = int(state["lockstep_steps"])
        for key, d in state["episodes"].items():
            i = int(key)
            st = EpisodeStats.from_state(d)
            self.envs.replay(i, st.spec, st.actions)
            self.stats[i] = st


def run_episodes(envs: LockstepEnvs, decide: Callable, episodes: Iterable[EpisodeSpec], *, columns: tuple = (),
                 on_start=None, on_step=None, on_episode=None,
                 should_stop: Callable[[], bool] | None = None) -> list[dict]:
    """Run ``episodes`` to their ends on ``envs`` (or until ``should_stop()`` after a step).

    Returns the finished episodes' results in the order the episodes were given (a list), or in
    the order they ended (any other iterable). ``tag`` of a spec is copied to its result as ``tag``
    when it is not None.
    """
    episodes = list(episodes) if isinstance(episodes, tuple) else episodes
    rank = {id(s): n for n, s in enumerate(episodes)} if isinstance(episodes, list) else None
    finished: list[tuple[int, dict]] = []

    def collect(row: dict, spec: EpisodeSpec) -> None:
        if spec.tag is not None:
            row["tag"] = spec.tag
        finished.append((rank[id(spec)] if rank is not None else len(finished), row))
        if on_episode is not None:
            on_episode(row, spec)

    runner = EpisodeRunner(envs, episodes, columns, on_start)
    runner.fill()
    while runner.running:
        runner.step(decide, on_step, collect)
        if should_stop is not None and should_stop():
            break
    return [row for _, row in sorted(finished, key=lambda t: t[0])]


def greedy_decider(agent, with_variance: bool = True):
    """The evaluation policy: ``argmax μ_a`` of one batched forward, and tr Σ_a as the frame column
    ``mean_action_variance`` (NaN-free; 0 for point-weight agents). Agents with their own lockstep
    rule (the random policy draws from each episode's generator) provide ``lockstep_decide``."""
    own = getattr(agent, "lockstep_decide", None)
    if own is not None:
        return own
    if not with_variance:
        import torch

        def decide(obs, specs):
            with torch.no_grad():
                return Decision(agent.greedy_actions(agent.obs_tensor(obs)).numpy())
        return decide

    def decide_with_variance(obs, specs):
        g = agent.action_distribution(obs)
        actions = g.mean.argmax(-1).cpu().numpy()
        var = np.diagonal(g.cov.cpu().numpy(), axis1=-2, axis2=-1).sum(-1)
        return Decision(actions, {"mean_action_variance": var})
    return decide_with_variance
