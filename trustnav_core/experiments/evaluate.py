"""Greedy evaluation of an agent, episode by episode, with a hook for perturbed observations.

``evaluate_agent(agent, episodes=N, seed=S)`` runs N episodes with the agent's greedy action
(``act``) and returns one dict per episode. Episode k resets the env with a seed derived from
(S, k) and hands ``obs_transform`` a numpy generator derived from (S, k), so any episode can be
replayed alone: ``evaluate_agent(agent, episodes=1, seed=S, first_episode=k)``.

``obs_transform(obs, agent, rng) -> obs`` is applied to every observation before the agent sees
it (the robustness study's Gaussian noise and FGSM plug in here); the env itself is untouched.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["evaluate_agent", "episode_seed", "summarise", "EPISODE_KEYS"]

EPISODE_KEYS = ("episode", "seed", "reward", "max_step_reward", "steps", "collisions", "truncated",
                "forward_fraction", "distance", "mean_action_variance", "mean_f_d")


def episode_seed(seed: int, episode: int) -> tuple[int, np.random.Generator]:
    """``(env reset seed, generator for obs_transform)`` of evaluation episode ``episode``."""
    env_seed = int(np.random.SeedSequence([seed, episode, 100]).generate_state(1)[0])
    return env_seed, np.random.default_rng(np.random.SeedSequence([seed, episode, 101]))


def evaluate_agent(agent, env_id: str = "trustnav/TurtleBot-v0", episodes: int = 10, seed: int = 0,
                   obs_transform=None, env_kwargs: dict | None = None, max_steps: int | None = None,
                   first_episode: int = 0, progress: bool = False, keep_path: bool = False) -> list[dict]:
    """Run ``episodes`` greedy episodes; one dict per episode (keys :data:`EPISODE_KEYS`).

    Parameters
    ----------
    agent : anything with ``act(obs) -> int`` (and optionally ``act_and_variance``,
        ``action_variance``, ``begin_episode(seed)``, ``config``).
    env_kwargs : keyword arguments of ``gymnasium.make``; default: the agent's training settings
        (``zeta``, ``fd_cov``) when it has a ``config``, so rewards are in the units it was trained on.
    max_steps : episode length (default: the env's 1500).
    obs_transform : ``f(obs, agent, rng) -> obs`` applied before the agent sees each observation.
    keep_path : also return the true positions ``path [steps + 1, 2]`` [m] of each episode.

    Per episode: ``reward`` (Σ r_t, Eq. 10), ``max_step_reward``, ``steps``, ``collisions`` (0/1),
    ``truncated`` (0/1), ``forward_fraction``, ``distance`` travelled [m] (true pose),
    ``mean_action_variance`` (tr Σ_a of the observations the agent saw, averaged), ``mean_f_d``.
    """
    import gymnasium

    import trustnav_core  # noqa: F401  (registers the ids)

    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if obs_transform is not None and not callable(obs_transform):
        raise TypeError("obs_transform must be callable as f(obs, agent, rng) -> obs")
    kwargs = dict(env_kwargs) if env_kwargs is not None else _default_env_kwargs(agent)
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    env = gymnasium.make(env_id, **kwargs)
    act_var = getattr(agent, "act_and_variance", None)
    results = []
    iterator = range(first_episode, first_episode + episodes)
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"evaluate {getattr(agent, 'name', 'agent')}", leave=False)
    try:
        for k in iterator:
            env_seed, rng = episode_seed(seed, k)
            if hasattr(agent, "begin_episode"):
                agent.begin_episode(env_seed)
            obs, info = env.reset(seed=env_seed)
            pose = np.asarray(info["pose"][:2])
            path = [pose]
            total = distance = var_sum = fd_sum = 0.0
            max_r = -math.inf
            steps = forward = 0
            collision = truncated = False
            while True:
                seen = obs_transform(obs, agent, rng) if obs_transform is not None else obs
                if act_var is not None:
                    action, var = act_var(seen)
                else:
                    action = agent.act(seen)
                    var = float(agent.action_variance(seen)) if hasattr(agent, "action_variance") else 0.0
                obs, reward, terminated, trunc, info = env.step(action)
                steps += 1
                forward += action == 0
                total += reward
                max_r = max(max_r, reward)
                var_sum += var
                fd_sum += info["f_d"]
                new_pose = np.asarray(info["pose"][:2])
                distance += float(np.hypot(*(new_pose - pose)))
                pose = new_pose
                if keep_path:
                    path.append(pose)
                if terminated or trunc:
                    collision = bool(info.get("collision", terminated))
                    truncated = bool(trunc and not terminated)
                    break
            results.append({"episode": k, "seed": env_seed, "reward": total, "max_step_reward": max_r,
                            "steps": steps, "collisions": int(collision), "truncated": int(truncated),
                            "forward_fraction": forward / steps, "distance": distance,
                            "mean_action_variance": var_sum / steps, "mean_f_d": fd_sum / steps})
            if keep_path:
                results[-1]["path"] = np.array(path)
    finally:
        env.close()
    return results


def _default_env_kwargs(agent) -> dict:
    cfg = getattr(agent, "config", None)
    if cfg is None:
        return {}
    return {"zeta": cfg.zeta, "fd_cov": cfg.fd_cov}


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
