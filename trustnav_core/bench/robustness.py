"""Benchmark ``robustness``: evaluation frames per second, one episode at a time vs in lockstep.

``python -m trustnav_core.bench robustness [--episodes E] [--steps T] [--rounds R] [--checkpoint-dir RUNS]``

Contenders, side by side in interleaved rounds (machines here are noisy), for Trust-Nav and
Det-Nav and three conditions (clean, Gaussian σ = 0.1, FGSM ε = 0.01):

- ``sequential``: :func:`~trustnav_core.experiments.evaluate.evaluate_agent` with the perturbation's
  ``obs_transform`` — one forward (FGSM: forward, backward, forward) per frame;
- ``lockstep B``: :func:`~trustnav_core.experiments.rollout.evaluate_lockstep` on the same E
  episodes in batches of B (B = 1, 8, E): the forwards batched over B episodes;
- ``env only``: the same episodes driven by a fixed action sequence (the floor: env steps alone).

Both evaluators produce the same episodes (tested), so frames/s compare like for like. Printed:
frames/s, ms per frame, and the speed-up over ``sequential``. Agents: the teaching checkpoints in
``RUNS`` if given (``<agent>-seed0``), else freshly initialised teaching-preset networks.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np


def _agents(runs):
    import torch

    from trustnav_core.agents import get_preset, load_agent, make_agent

    out = {}
    for name in ("trust-nav", "det-nav"):
        path = pathlib.Path(runs) / f"{name}-seed0" / "checkpoint.pt" if runs else None
        if path is not None and path.is_file():
            out[name] = load_agent(path)
        else:
            torch.manual_seed(0)
            out[name] = make_agent(name, get_preset("teaching", name)).parameters_frozen()
    return out


def _env_only(episodes: int, steps: int, seed: int) -> int:
    import gymnasium

    import trustnav_core  # noqa: F401
    from trustnav_core.experiments.evaluate import episode_seed

    frames = 0
    env = gymnasium.make("trustnav/TurtleBot-v0", max_episode_steps=steps)
    for k in range(episodes):
        env.reset(seed=episode_seed(seed, k)[0])
        for t in range(steps):
            frames += 1
            _, _, term, trunc, _ = env.step(0 if t % 4 else 1)
            if term or trunc:
                break
    env.close()
    return frames


def main(argv: list[str] | None = None) -> int:
    import torch

    from trustnav_core.attacks import Perturbation, make_transform
    from trustnav_core.experiments.evaluate import evaluate_agent
    from trustnav_core.experiments.rollout import evaluate_lockstep

    p = argparse.ArgumentParser(prog="python -m trustnav_core.bench robustness", description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=16, help="episodes per contender")
    p.add_argument("--steps", type=int, default=100, help="max steps per episode")
    p.add_argument("--rounds", type=int, default=2, help="interleaved rounds (best of)")
    p.add_argument("--checkpoint-dir", default=None, help="runs directory with <agent>-seed0/checkpoint.pt")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    agents = _agents(args.checkpoint_dir)
    e, t, seed = args.episodes, args.steps, 11
    conditions = (("none", 0.0), ("gaussian", 0.1), ("fgsm", 0.01))
    batches = sorted({1, min(8, e), e})
    best: dict[tuple, float] = {}
    frames: dict[tuple, int] = {}

    def record(key, n, dt):
        frames[key] = n
        best[key] = min(best.get(key, np.inf), dt)

    for _ in range(args.rounds):
        t0 = time.perf_counter()
        n = _env_only(e, t, seed)
        record(("env only", "", ""), n, time.perf_counter() - t0)
        for name, agent in agents.items():
            for kind, level in conditions:
                t0 = time.perf_counter()
                res = evaluate_agent(agent, episodes=e, seed=seed, obs_transform=make_transform(kind, level), max_steps=t)
                record((name, f"{kind} {level:g}", "sequential"), sum(r["steps"] for r in res), time.perf_counter() - t0)
                for b in batches:
                    t0 = time.perf_counter()
                    n = 0
                    for start in range(0, e, b):
                        res = evaluate_lockstep(agent, min(b, e - start), seed, Perturbation(kind, level),
                                                max_steps=t, first_episode=start)
                        n += sum(r["steps"] for r in res)
                    record((name, f"{kind} {level:g}", f"lockstep {b}"), n, time.perf_counter() - t0)
    print(f"evaluation throughput, {e} episodes of up to {t} steps, best of {args.rounds} interleaved rounds, 1 thread")
    print(f"agents: {'checkpoints in ' + args.checkpoint_dir if args.checkpoint_dir else 'fresh teaching-preset networks'}")
    print(f"{'agent':<10} {'condition':<15} {'contender':<12} {'frames/s':>9} {'ms/frame':>9} {'vs sequential':>14}")
    for key in best:
        fps = frames[key] / best[key]
        seq = (key[0], key[1], "sequential")
        ratio = f"{fps / (frames[seq] / best[seq]):.2f}x" if seq in best else ""
        print(f"{key[0]:<10} {key[1]:<15} {key[2]:<12} {fps:>9.0f} {1e3 / fps:>9.2f} {ratio:>14}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
