"""Lockstep evaluation: many greedy episodes at once, one batched network forward per step.

Book chapter 9. :func:`evaluate_lockstep` runs the episodes of one condition side by side — an env
per episode, each reset with the seed :func:`~trustnav_core.experiments.evaluate.episode_seed`
gives it and with its own noise generator — and batches the agent's forwards (the clean-action
forward, FGSM's gradient and the forward on the perturbed state) across them. Every episode's
numbers are those of :func:`~trustnav_core.experiments.evaluate.evaluate_agent` with the matching
``obs_transform`` (the tests check it); only the float32 round-off of a batched forward can differ.
Batching matters because a single-frame forward of the moment network costs several times the env
step (``python -m trustnav_core.bench robustness`` measures it).

Per episode it returns :data:`EPISODE_KEYS` of ``evaluate_agent``, the episode's ``perturbation``
and ``level``, and :data:`EXTRA_KEYS`:
``max_reward`` (the peak of the running return Σ_{τ≤t} r_τ, i.e. the return reached before a final
collision penalty), ``mean_snr_db`` (Eq. 20 per frame with the perturbation actually applied, averaged
over the episode's frames; NaN unperturbed), ``mean_snr_db_nominal`` (the same with the unclipped
σn or ε·sign ∇ℓ) and ``action_flip_fraction`` (FGSM: share of frames where the attacked action
differs from the clean greedy one; NaN otherwise).
"""

from __future__ import annotations

import math

import numpy as np

from trustnav_core.attacks.transforms import Perturbation, apply_perturbations
from trustnav_core.experiments.evaluate import EPISODE_KEYS, _default_env_kwargs, episode_seed

__all__ = ["evaluate_lockstep", "collect_states", "EXTRA_KEYS", "LOCKSTEP_KEYS"]

EXTRA_KEYS = ("max_reward", "mean_snr_db", "mean_snr_db_nominal", "action_flip_fraction")
LOCKSTEP_KEYS = EPISODE_KEYS + EXTRA_KEYS


def _batched_policy(agent, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Greedy actions ``[B]`` and tr Σ_a ``[B]`` of a batch ``obs [B, n]`` (one forward)."""
    g = agent.action_distribution(obs)
    actions = g.mean.argmax(-1).cpu().numpy().astype(np.int64)
    var = np.diagonal(g.cov.cpu().numpy(), axis1=-2, axis2=-1).sum(-1)
    return actions, var


class _Episode:
    __slots__ = ("k", "pert", "env_seed", "rng", "obs", "pose", "total", "peak", "max_r", "steps", "forward", "distance",
                 "var_sum", "fd_sum", "snr_sum", "snr_n", "nom_sum", "nom_n", "flips", "flip_n", "result")

    def __init__(self, k, pert, env_seed, rng, obs, pose):
        self.k, self.pert = k, pert
        self.env_seed, self.rng, self.obs, self.pose = env_seed, rng, obs, pose
        self.total = self.distance = self.var_sum = self.fd_sum = self.snr_sum = self.nom_sum = 0.0
        self.peak = self.max_r = -math.inf
        self.steps = self.forward = self.snr_n = self.nom_n = self.flips = self.flip_n = 0
        self.result = None


def evaluate_lockstep(agent, episodes=10, seed: int = 0, perturbation: Perturbation | None = None, *,
                      env_id: str = "trustnav/TurtleBot-v0", env_kwargs: dict | None = None,
                      max_steps: int | None = None, first_episode: int = 0, on_episode=None) -> list[dict]:
    """Greedy episodes in lockstep under ``perturbation``; one dict per episode, in the order given.

    Parameters
    ----------
    agent : a Trust-Nav or Det-Nav agent (anything with a batched ``action_distribution`` and, for
        FGSM, ``attack_objective``); agents with per-episode state (``begin_episode``) need
        :func:`~trustnav_core.experiments.evaluate.evaluate_agent` instead.
    episodes : a count (episodes ``first_episode … first_episode + count − 1``) or a list of indices
        (an index may repeat with different perturbations: the same start, another condition).
    seed : evaluation seed; episode k uses :func:`episode_seed` ``(seed, k)`` for the env reset and
        for its noise generator, exactly as ``evaluate_agent`` does.
    perturbation : a :class:`~trustnav_core.attacks.Perturbation` (default: none), or a list of
        them, one per episode (the sweep runs all levels of an agent in one lockstep, so the batch
        stays large while episodes end).
    env_kwargs, max_steps : as in ``evaluate_agent`` (default env kwargs: the agent's ζ and f_D covariance).
    on_episode : called with each finished episode's dict (progress bars).
    """
    import gymnasium

    import trustnav_core  # noqa: F401  (registers the ids)

    if hasattr(agent, "begin_episode"):
        raise TypeError(f"{type(agent).__name__} keeps per-episode state (begin_episode); evaluate it with "
                        "evaluate_agent, one episode at a time")
    if isinstance(episodes, (int, np.integer)) and not isinstance(episodes, bool):
        if episodes < 1:
            raise ValueError(f"episodes must be a positive int or a list of episode indices, got {episodes!r}")
        ids = list(range(first_episode, first_episode + int(episodes)))
    else:
        ids = [int(k) for k in episodes]
        if not ids or min(ids) < 0:
            raise ValueError(f"episode indices must be non-negative ints, got {episodes!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    perturbation = perturbation if perturbation is not None else Perturbation()
    perts = [perturbation] * len(ids) if isinstance(perturbation, Perturbation) else list(perturbation)
    if len(perts) != len(ids) or not all(isinstance(p, Perturbation) for p in perts):
        raise TypeError("perturbation must be a Perturbation or a list of Perturbations, one per episode")
    runs = [(k, p.kind, p.level, p.part) for k, p in zip(ids, perts)]
    if len(set(runs)) != len(runs):
        raise ValueError("an episode index appears twice with the same perturbation")
    kwargs = dict(env_kwargs) if env_kwargs is not None else _default_env_kwargs(agent)
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    envs, eps = [], []
    try:
        for k, pert in zip(ids, perts):
            env = gymnasium.make(env_id, **kwargs)
            envs.append(env)
            env_seed, rng = episode_seed(int(seed), k)
            obs, info = env.reset(seed=env_seed)
            eps.append(_Episode(k, pert, env_seed, rng, obs, np.asarray(info["pose"][:2])))
        active = list(range(len(ids)))
        while active:
            clean = np.stack([eps[i].obs for i in active])
            pf = apply_perturbations(agent, clean, [eps[i].rng for i in active], [eps[i].pert for i in active])
            actions, variances = _batched_policy(agent, pf.seen)
            still = []
            for j, i in enumerate(active):
                e, a = eps[i], int(actions[j])
                obs, reward, terminated, trunc, info = envs[i].step(a)
                e.steps += 1
                e.forward += a == 0
                e.total += reward
                e.peak = max(e.peak, e.total)
                e.max_r = max(e.max_r, reward)
                e.var_sum += float(variances[j])
                e.fd_sum += info["f_d"]
                if math.isfinite(pf.snr_db[j]):
                    e.snr_sum += float(pf.snr_db[j])
                    e.snr_n += 1
                if math.isfinite(pf.snr_db_nominal[j]):
                    e.nom_sum += float(pf.snr_db_nominal[j])
                    e.nom_n += 1
                if pf.clean_action is not None and pf.clean_action[j] >= 0:
                    e.flips += int(pf.clean_action[j] != a)
                    e.flip_n += 1
                pose = np.asarray(info["pose"][:2])
                e.distance += float(np.hypot(*(pose - e.pose)))
                e.pose = pose
                e.obs = obs
                if terminated or trunc:
                    e.result = _finish(e, bool(info.get("collision", terminated)), bool(trunc and not terminated))
                    if on_episode is not None:
                        on_episode(e.result)
                else:
                    still.append(i)
            active = still
    finally:
        for env in envs:
            env.close()
    return [e.result for e in eps]


def _finish(e: _Episode, collision: bool, truncated: bool) -> dict:
    nan = float("nan")
    return {"episode": e.k, "perturbation": e.pert.kind, "level": e.pert.level, "seed": e.env_seed, "reward": e.total, "max_step_reward": e.max_r, "steps": e.steps,
            "collisions": int(collision), "truncated": int(truncated), "forward_fraction": e.forward / e.steps,
            "distance": e.distance, "mean_action_variance": e.var_sum / e.steps, "mean_f_d": e.fd_sum / e.steps,
            "max_reward": e.peak, "mean_snr_db": e.snr_sum / e.snr_n if e.snr_n else nan,
            "mean_snr_db_nominal": e.nom_sum / e.nom_n if e.nom_n else nan,
            "action_flip_fraction": e.flips / e.flip_n if e.flip_n else nan}


def collect_states(agent, n_frames: int = 32, seed: int = 0, every: int = 10, *, env_id: str = "trustnav/TurtleBot-v0",
                   env_kwargs: dict | None = None, max_tries: int = 50) -> np.ndarray:
    """Clean states ``[n_frames, n]`` visited by the agent's greedy policy, every ``every``-th frame
    (a new episode, seed ``episode_seed(seed, k)``, after a collision or a time-out). For the checks
    of chapter 8: real observations, not uniform noise."""
    import gymnasium

    import trustnav_core  # noqa: F401

    if n_frames < 1 or every < 1:
        raise ValueError("n_frames and every must be positive")
    kwargs = dict(env_kwargs) if env_kwargs is not None else _default_env_kwargs(agent)
    env = gymnasium.make(env_id, **kwargs)
    frames: list[np.ndarray] = []
    try:
        for k in range(max_tries):
            obs, _ = env.reset(seed=episode_seed(seed, k)[0])
            t = 0
            while len(frames) < n_frames:
                if t % every == 0:
                    frames.append(obs.copy())
                obs, _, terminated, truncated, _ = env.step(agent.act(obs))
                t += 1
                if terminated or truncated:
                    break
            if len(frames) >= n_frames:
                break
    finally:
        env.close()
    return np.stack(frames)
