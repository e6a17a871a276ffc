"""Benchmark ``sb3``: PPO and DQN (stable-baselines3) trained briefly on our env and evaluated, for context.

``python -m trustnav_core.bench sb3 [--steps 10000] [--episodes 4] [--max-steps 300] [--seed 0] [--out DIR] [--runs RUNS]``

Trains SB3's PPO and DQN (``MlpPolicy``, :mod:`trustnav_core.agents.sb3`) for ``--steps`` env steps
each with the teaching preset's env settings, then evaluates them greedily in lockstep on the same
evaluation episodes as the robustness sweep (seed 7919) — clean, Gaussian σ = 0.3, FGSM ε = 0.05,
PGD ε = 0.05 — and prints training wall time and episode return mean ± std per condition. With
``--runs RUNS`` the library's agents found in ``RUNS/<agent>-seed0`` are evaluated beside them
(chapter 10b trains all four with a 10,000-step budget: the same budget as the default here).
"""

from __future__ import annotations

import argparse
import pathlib
import time

CONDITIONS = (("none", 0.0), ("gaussian", 0.3), ("fgsm", 0.05), ("pgd", 0.05))


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    from trustnav_core.agents.sb3 import train_sb3
    from trustnav_core.attacks import Perturbation
    from trustnav_core.experiments.evaluate import evaluate_lockstep
    from trustnav_core.experiments.sweep import EVAL_SEED

    p = argparse.ArgumentParser(prog="python -m trustnav_core.bench sb3", description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=10_000, help="training env steps per algorithm")
    p.add_argument("--episodes", type=int, default=4, help="evaluation episodes per condition")
    p.add_argument("--max-steps", type=int, default=300, help="evaluation episode length")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="save the trained models here (ppo.zip, dqn.zip)")
    p.add_argument("--runs", default=None, help="also evaluate RUNS/<agent>-seed0 of the library's agents")
    args = p.parse_args(argv)
    if min(args.steps, args.episodes, args.max_steps) < 1:
        p.error("--steps, --episodes and --max-steps must be positive")
    agents, wall = {}, {}
    for algo in ("ppo", "dqn"):
        t0 = time.perf_counter()
        agents[algo] = train_sb3(algo, args.steps, args.seed, args.out)
        wall[algo] = time.perf_counter() - t0
    if args.runs:
        from trustnav_core.agents import load_agent

        from trustnav_core.registry import AGENT_NAMES

        for name in AGENT_NAMES:
            path = pathlib.Path(args.runs) / f"{name}-seed0"
            if (path / "checkpoint.pt").is_file():
                agents[name] = load_agent(path)
                if agents[name].sampled_policy:
                    agents[name].reseed(args.seed)
    print(f"training: {args.steps:,} env steps each; " + ", ".join(f"{a} {w:.0f} s" for a, w in wall.items()))
    print(f"evaluation: {args.episodes} episodes of ≤ {args.max_steps} steps per condition, return mean ± std")
    header = f"{'agent':<11}" + "".join(f"{(k if k == 'none' else f'{k} {v:g}'):>22}" for k, v in CONDITIONS)
    print(header)
    for name, agent in agents.items():
        cells = []
        for kind, level in CONDITIONS:
            rows = evaluate_lockstep(agent, args.episodes, EVAL_SEED, Perturbation(kind, level), max_steps=args.max_steps)
            r = np.array([x["reward"] for x in rows])
            c = np.mean([x["collisions"] for x in rows])
            cells.append(f"{r.mean():8.1f} ± {r.std(ddof=1) if len(r) > 1 else 0:6.1f} ({c:.0%})")
        print(f"{name:<11}" + "".join(f"{c:>22}" for c in cells))
    print("(in parentheses: share of episodes ending in a collision)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
