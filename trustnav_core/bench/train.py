"""Benchmark ``train``: training throughput (env steps/s, updates included) of both agents.

``python -m trustnav_core.bench train [--steps N] [--rounds R] [--presets teaching paper]``

Contenders, run side by side in interleaved rounds (machines here are noisy): Trust-Nav and
Det-Nav at the ``teaching`` preset (on-policy rollouts, one update per rollout) and at the ``paper`` preset (Table 1: one update per step on a replay batch of 16),
plus the bare env driven by a random policy (the floor). Each contender runs the training loop's
own pieces — ``agent.explore``, ``env.step``, ``Learner.update`` — on one thread, without
checkpoint I/O. Printed: steps/s, ms per step split into acting / env / update, the ratio to
Det-Nav at the same preset, and the projected wall time of a full run (teaching: its step budget;
paper: 200 episodes × 1,500 steps = 300,000 steps, the upper bound of Table 1's schedule).
Default run: about a minute and a half.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

DEFAULT_STEPS = 400
DEFAULT_ROUNDS = 2


def _contender(agent_name: str, preset: str, seed: int = 0):
    import torch

    from trustnav_core.agents.checkpoint import make_agent
    from trustnav_core.agents.presets import get_preset
    from trustnav_core.agents.replay import ReplayMemory
    from trustnav_core.agents.training import Batch, Learner, make_env, rollout_batch
    from trustnav_core.agents.networks import OBS_DIM

    cfg = get_preset(preset, agent_name)
    torch.manual_seed(seed)
    agent = make_agent(agent_name, cfg)
    learner = Learner(agent, cfg)
    n_envs = cfg.num_envs
    envs = [make_env(cfg) for _ in range(n_envs)]
    rngs = [np.random.default_rng(seed + i) for i in range(n_envs)]
    memory = ReplayMemory(cfg.replay_capacity, OBS_DIM) if cfg.uses_replay else None
    state = {"obs": [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)], "rollout": [[] for _ in envs],
             "since": 0, "episode": n_envs}

    def run(n_steps: int) -> dict[str, float]:
        """At least ``n_steps`` env steps (whole time steps of all envs)."""
        t_act = t_env = t_upd = 0.0
        done = 0
        while done < n_steps:
            t0 = time.perf_counter()
            steps = agent.explore_batch(state["obs"], 0.05, rngs)
            t1 = time.perf_counter()
            t_e = t_u = 0.0
            for i, (env, step) in enumerate(zip(envs, steps)):
                a = time.perf_counter()
                next_obs, reward, term, trunc, _ = env.step(step.action)
                b = time.perf_counter()
                tr = (state["obs"][i], step.action, step.target, reward, next_obs, term, step.from_policy)
                if memory is not None:
                    memory.add(*tr)
                    if len(memory) >= cfg.batch_size:
                        learner.update(Batch.from_arrays(memory.sample(cfg.batch_size, rngs[i]), consecutive=False))
                else:
                    state["rollout"][i].append((*tr, term or trunc))
                state["obs"][i] = next_obs
                if term or trunc:
                    state["episode"] += 1
                    state["obs"][i] = env.reset(seed=seed + state["episode"])[0]
                t_e += b - a
                t_u += time.perf_counter() - b
            done += n_envs
            c = time.perf_counter()
            if memory is None:
                state["since"] += 1
                if state["since"] == cfg.rollout_steps:
                    learner.update(rollout_batch(state["rollout"]), rngs[0])
                    state["rollout"] = [[] for _ in envs]
                    state["since"] = 0
            t_upd += t_u + time.perf_counter() - c
            t_act += t1 - t0
            t_env += t_e
        return {"act": t_act, "env": t_env, "update": t_upd, "steps": done}

    return cfg, run


def _env_only(seed: int = 0):
    import gymnasium

    import trustnav_core  # noqa: F401

    env = gymnasium.make("trustnav/TurtleBot-v0")
    rng = np.random.default_rng(seed)
    state = {"obs": env.reset(seed=seed)[0]}

    def run(n_steps: int) -> dict[str, float]:
        t = 0.0
        for _ in range(n_steps):
            t0 = time.perf_counter()
            _, _, term, trunc, _ = env.step(int(rng.integers(3)))
            if term or trunc:
                env.reset()
            t += time.perf_counter() - t0
        return {"act": 0.0, "env": t, "update": 0.0, "steps": n_steps}

    return None, run


def _fmt_time(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="trustnav bench train", description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="env steps per contender per round")
    parser.add_argument("--rounds", type=int, default=DEFAULT_ROUNDS, help="interleaved rounds")
    parser.add_argument("--presets", nargs="+", default=["teaching", "paper"], choices=["teaching", "paper", "smoke"])
    args = parser.parse_args(argv)
    if args.steps < 20 or args.rounds < 1:
        parser.error("--steps must be >= 20 and --rounds >= 1")

    import torch

    torch.set_num_threads(1)
    contenders = {("env only", "-"): _env_only()}
    for preset in args.presets:
        for agent in ("trust-nav", "det-nav"):
            contenders[(agent, preset)] = _contender(agent, preset)
    # warm-up: a replay batch needs 16 transitions; first calls allocate
    for _, run in contenders.values():
        run(20)
    # (the teaching rollouts' first update happens inside the timed rounds: --steps ≥ 2 rollouts is advised)
    totals = {key: {"act": 0.0, "env": 0.0, "update": 0.0} for key in contenders}
    counts = {key: 0 for key in contenders}
    for _ in range(args.rounds):
        for key, (_, run) in contenders.items():
            res = run(args.steps)
            counts[key] += res.pop("steps")
            for part, t in res.items():
                totals[key][part] += t
    print(f"training throughput, {args.rounds} interleaved rounds × ≥{args.steps} steps each, one thread "
          f"(torch {torch.__version__})")
    print(f"{'agent':<10} {'preset':<9} {'steps/s':>8} {'ms/step':>8} {'act':>6} {'env':>6} {'update':>7} "
          f"{'vs det':>7} {'full run':>14}")
    rates = {key: counts[key] / sum(t.values()) for key, t in totals.items()}
    for key, t in totals.items():
        agent, preset = key
        cfg = contenders[key][0]
        ms = {p: 1e3 * v / counts[key] for p, v in t.items()}
        ratio = ""
        full = ""
        if cfg is not None:
            det = rates.get(("det-nav", preset))
            ratio = f"{det / rates[key]:.2f}x" if det else ""
            budget = cfg.total_steps or cfg.episodes * cfg.max_steps
            full = f"{_fmt_time(budget / rates[key])} ({budget // 1000}k)"
        print(f"{agent:<10} {preset:<9} {rates[key]:8.0f} {sum(ms.values()):8.2f} {ms['act']:6.2f} {ms['env']:6.2f} "
              f"{ms['update']:7.2f} {ratio:>7} {full:>14}")
    if ("trust-nav", "paper") in rates:
        k = ("trust-nav", "paper")
        cfg = contenders[k][0]
        print(f"\nprojected wall time of the paper preset on this machine (one core each): Trust-Nav "
              f"{_fmt_time(cfg.episodes * cfg.max_steps / rates[k])}, Det-Nav "
              f"{_fmt_time(cfg.episodes * cfg.max_steps / rates[('det-nav', 'paper')])} "
              f"(if every episode runs its 1,500 steps; episodes cut short by collisions end sooner)")
    print("'vs det': time per step relative to Det-Nav at the same preset")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
