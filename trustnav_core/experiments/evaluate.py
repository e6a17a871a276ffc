"""Greedy evaluation of an agent on the lockstep runtime, with a hook for perturbed observations.

``evaluate_agent(agent, episodes=N, seed=S)`` runs N greedy episodes (``argmax μ_a``) side by side,
one batched forward per step, and returns one dict per episode (:data:`EPISODE_KEYS`). Episode k
is episode k of stream ``"test"`` of seed S (:mod:`trustnav_core.runtime.seeding`): its env seed,
its start pose (from the test start positions, never trained on or validated on) and the
generator handed to ``obs_transform`` depend on (S, k) only, so any episode can be replayed alone:
``evaluate_agent(agent, episodes=1, seed=S, first_episode=k)`` (book chapters 7 and 9).

``obs_transform(obs, agent, rng) -> obs`` is applied to every observation before the agent sees it
(noise, attacks); the env itself is untouched. The robustness sweep has its own decider
(:mod:`~trustnav_core.experiments.rollout`) on the same loop.
"""

from __future__ import annotations

import numpy as np

from trustnav_core.runtime import EPISODE_KEYS as _RUNTIME_KEYS, LockstepEnvs, episode_specs, greedy_decider, run_episodes
from trustnav_core.runtime.vector import make_env

__all__ = ["evaluate_agent", "summarise", "EPISODE_KEYS", "default_env_kwargs", "MAX_SLOTS"]

EPISODE_KEYS = _RUNTIME_KEYS + ("mean_action_variance",)
MAX_SLOTS = 32  # env slots of an evaluation (episodes beyond wait for a free slot)


def default_env_kwargs(agent) -> dict:
    """The agent's training settings (ζ, f_D covariance, bonus), so rewards are in the units it was trained on."""
    cfg = getattr(agent, "config", None)
    return {} if cfg is None else {"zeta": cfg.zeta, "fd_cov": cfg.fd_cov, "bonus": getattr(cfg, "bonus", "d_opt")}


def evaluate_agent(agent, env_id: str = "trustnav/TurtleBot-v0", episodes: int = 10, seed: int = 0,
                   obs_transform=None, env_kwargs: dict | None = None, max_steps: int | None = None,
                   first_episode: int = 0, progress: bool = False, keep_path: bool = False,
                   stream: str = "test", slots: int | None = None, variance: bool = True) -> list[dict]:
    """Run ``episodes`` greedy episodes; one dict per episode (keys :data:`EPISODE_KEYS`), in episode order.

    Parameters
    ----------
    agent : anything with a batched ``action_distribution(obs [B, n])`` (or a ``lockstep_decide``).
    env_kwargs : keyword arguments of ``gymnasium.make``; default :func:`default_env_kwargs`.
    max_steps : episode length (default: the env's 1500).
    obs_transform : ``f(obs [n], agent, rng) -> obs`` applied before the agent sees each observation.
    keep_path : also return the true positions ``path [steps + 1, 2]`` [m] of each episode.
    stream : ``"test"`` (default), ``"validation"`` or ``"train"`` start poses and seeds.
    slots : env slots run side by side (default: ``min(episodes, MAX_SLOTS)``).
    variance : compute tr Σ_a (the moment forward); ``False`` acts through the point-weight forward,
        which gives the same greedy actions under Eq. 8 and is cheaper (``mean_action_variance`` NaN).

    Per episode: ``reward`` (Σ r_t, Eq. 10), ``max_step_reward``, ``max_reward`` (peak running
    return), ``steps``, ``collisions`` (0/1), ``truncated`` (0/1), ``forward_fraction``, ``distance``
    travelled [m] (true pose), ``mean_f_d``, ``mean_action_variance`` (tr Σ_a of what the agent saw).
    """
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if obs_transform is not None and not callable(obs_transform):
        raise TypeError("obs_transform must be callable as f(obs, agent, rng) -> obs")
    kwargs = dict(env_kwargs) if env_kwargs is not None else default_env_kwargs(agent)
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    greedy = greedy_decider(agent, with_variance=variance)
    decide = greedy if obs_transform is None else (
        lambda obs, specs: greedy(np.stack([obs_transform(o, agent, s.rng) for o, s in zip(obs, specs)]), specs))
    paths: dict[int, list] = {}
    on_start = on_step = None
    if keep_path:
        def on_start(spec, info):
            paths[spec.k] = [np.asarray(info["pose"][:2])]

        def on_step(step):
            for spec, info in zip(step.specs, step.infos):
                paths[spec.k].append(np.asarray(info["pose"][:2]))

    specs = episode_specs(seed, stream, range(first_episode, first_episode + episodes))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, desc=f"evaluate {getattr(agent, 'name', 'agent')}", leave=False)
    envs = LockstepEnvs(lambda: make_env(env_id, **kwargs), slots or min(episodes, MAX_SLOTS))
    try:
        rows = run_episodes(envs, decide, specs, columns=("mean_action_variance",), on_start=on_start, on_step=on_step,
                            on_episode=(lambda row, spec: bar.update()) if bar is not None else None)
    finally:
        envs.close()
        if bar is not None:
            bar.close()
    if keep_path:
        for row in rows:
            row["path"] = np.array(paths[row["episode"]])
    return rows


def summarise(results: list[dict], keys=("reward", "steps", "collisions", "forward_fraction", "distance",
                                         "mean_action_variance")) -> dict:
    """Mean and std (ddof 1 when n > 1) of ``keys`` over episodes, plus the collision-free fraction."""
    if not results:
        raise ValueError("no episodes to summarise")
    out = {"episodes": len(results)}
    for key in keys:
        v = np.array([r[key] for r in results], dtype=np.float64)
        out[f"{key}_mean"] = float(v.mean())
        out[f"{key}_std"] = float(v.std(ddof=1)) if len(v) > 1 else 0.0
    out["collision_free_fraction"] = float(np.mean([1 - r["collisions"] for r in results]))
    return out
