"""Benchmark ``robustness``: evaluation frames per second, one episode at a time vs in lockstep.

``python -m trustnav_core.bench robustness [--episodes E] [--steps T] [--rounds R] [--checkpoint-dir RUNS]``

Contenders, side by side in interleaved rounds (machines here are noisy), for Trust-Nav and
Det-Nav and three conditions (clean, Gaussian σ = 0.1, FGSM ε = 0.01):

- ``sequential``: :func:`~trustnav_core.experiments.evaluate.evaluate_lockstep` with one env slot —
  one forward (FGSM: forward, backward, forward) per frame, one episode after the other;
- ``lockstep B``: the same E episodes on B env slots (B = 8, E): the forwards batched over B episodes;
- ``env only``: the same episodes driven by a fixed action sequence (the floor: env steps alone).

Every contender runs the same episodes (an episode does not depend on its slot: tested), so frames/s compare like for like. Printed:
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
    from trustnav_core.registry import PAPER_AGENTS

    for name in PAPER_AGENTS:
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
    from trustnav_core.runtime import episode_specs

    frames = 0
    env = gymnasium.make("trustnav/TurtleBot-v0", max_episode_steps=steps)
    for spec in episode_specs(seed, "test", episodes):
        env.reset(seed=spec.env_seed, options=spec.reset_options)
        for t in range(steps):
            frames += 1
            _, _, term, trunc, _ = env.step(0 if t % 4 else 1)
            if term or trunc:
                break
    env.close()
    return frames


def main(argv: list[str] | None = None) -> int:
    import torch

    from trustnav_core.attacks import Perturbation
    from trustnav_core.bench import report
    from trustnav_core.experiments.evaluate import evaluate_lockstep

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
                for b in batches:  # b env slots side by side (1: one episode at a time, the sequential path)
                    t0 = time.perf_counter()
                    res = evaluate_lockstep(agent, e, seed, Perturbation(kind, level), max_steps=t, slots=b)
                    record((name, f"{kind} {level:g}", "sequential" if b == 1 else f"lockstep {b}"),
                           sum(r["steps"] for r in res), time.perf_counter() - t0)
    print(f"evaluation throughput, {e} episodes of up to {t} steps, best of {args.rounds} interleaved rounds, 1 thread")
    print(f"agents: {'checkpoints in ' + args.checkpoint_dir if args.checkpoint_dir else 'fresh teaching-preset networks'}")
    print(f"{'agent':<10} {'condition':<15} {'contender':<12} {'frames/s':>9} {'ms/frame':>9} {'vs sequential':>14}")
    for key in best:
        fps = frames[key] / best[key]
        seq = (key[0], key[1], "sequential")
        ratio = f"{fps / (frames[seq] / best[seq]):.2f}x" if seq in best else ""
        print(f"{key[0]:<10} {key[1]:<15} {key[2]:<12} {fps:>9.0f} {1e3 / fps:>9.2f} {ratio:>14}")
        if ratio and key[2] != "sequential":
            report("robustness", f"{key[0]} {key[1]}: {key[2]} / sequential frames/s (best of rounds)",
                   [fps / (frames[seq] / best[seq])])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
