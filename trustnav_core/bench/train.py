"""Benchmark ``train``: training throughput (env steps/s, updates and validation included), side by side.

``python -m trustnav_core.bench train [--steps N] [--rounds R] [--agents ...]``

Each contender is the real training loop (:func:`~trustnav_core.agents.training.train`, one torch
thread, checkpoints written) for ``--steps`` env steps in a temporary directory, interleaved over
``--rounds`` rounds (machines here are noisy):

- ``teaching``: the teaching preset as it is — 16 env slots in lockstep, one batched forward per step;
- ``teaching 1 env``: the same preset on one env slot with 128-step rollouts and no minibatches —
  the single-env path the lockstep runtime replaced (book chapter 7);
- ``paper``: Table 1 (one env, an update on 16 replayed transitions after every step).

Printed per contender: steps/s (min / median / max over rounds), the ratio of the lockstep path to
the single-env path, and the projected wall time of a full run (teaching: its step budget plus its
validations; paper: 200 episodes × 1,500 steps).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

DEFAULT_STEPS = 4096
DEFAULT_PAPER_STEPS = 512  # the paper preset updates after every step: ~50× slower per step, so fewer steps
DEFAULT_ROUNDS = 2
TARGET_PAPER_MIN = "<= 90"  # issue 13: the paper preset's full run, projected per agent on 2 cores [min]
CONTENDERS = {
    "teaching": ("teaching", {}),
    "teaching 1 env": ("teaching", {"num_envs": 1, "rollout_steps": 128, "minibatch_size": 0}),
    "paper": ("paper", {}),
}


def _rate(agent: str, preset: str, overrides: dict, steps: int, seed: int = 0) -> float:
    from trustnav_core.agents.training import train

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(agent, preset, seed, tmp, progress=False,
              overrides={**overrides, "total_steps": steps, "eval_every": 0, "epsilon_min": 0.05})
        return steps / (time.perf_counter() - t0)


def _fmt_time(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def main(argv: list[str] | None = None) -> int:
    from trustnav_core.agents.presets import get_preset
    from trustnav_core.bench import report
    from trustnav_core.registry import PAPER_AGENTS

    parser = argparse.ArgumentParser(prog="trustnav bench train", description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="env steps per teaching contender per round")
    parser.add_argument("--paper-steps", type=int, default=DEFAULT_PAPER_STEPS, help="env steps of the paper contender")
    parser.add_argument("--rounds", type=int, default=DEFAULT_ROUNDS, help="interleaved rounds")
    parser.add_argument("--agents", nargs="+", default=list(PAPER_AGENTS), choices=list(PAPER_AGENTS))
    parser.add_argument("--contenders", nargs="+", default=list(CONTENDERS), choices=list(CONTENDERS))
    parser.add_argument("--json", default=None, help="also write the measured rates (and a manifest) to this file")
    args = parser.parse_args(argv)
    if args.steps < 512 or args.rounds < 1:
        parser.error("--steps must be >= 512 (one teaching update) and --rounds >= 1")
    import torch

    rates: dict[tuple, list[float]] = {}
    for _ in range(args.rounds):
        for agent in args.agents:
            for name in args.contenders:
                preset, over = CONTENDERS[name]
                steps = args.paper_steps if preset == "paper" else args.steps
                rates.setdefault((agent, name), []).append(_rate(agent, preset, over, steps))
    print(f"training throughput: the training loop itself, {args.rounds} interleaved rounds × {args.steps} env steps "
          f"({args.paper_steps} for the paper preset), one torch thread per process (torch {torch.__version__})")
    print(f"{'agent':<10} {'contender':<15} {'steps/s min':>11} {'median':>7} {'max':>7} {'vs 1 env':>9} {'full run':>16}")
    for (agent, name), r in rates.items():
        preset, over = CONTENDERS[name]
        cfg = get_preset(preset, agent).replace(**over)
        med = statistics.median(r)
        single = rates.get((agent, "teaching 1 env"))
        ratio = f"{med / statistics.median(single):.2f}x" if single and name == "teaching" else ""
        budget = cfg.total_steps or cfg.episodes * cfg.max_steps
        # validation: eval_episodes greedy episodes of ≤ eval_max_steps every eval_every steps (env-bound)
        val_steps = (budget // cfg.eval_every) * cfg.eval_episodes * cfg.eval_max_steps if cfg.eval_every else 0
        full = f"{_fmt_time(budget / med)} ({budget // 1000}k)" + (f" + val ≤{val_steps // 1000}k steps" if val_steps else "")
        print(f"{agent:<10} {name:<15} {min(r):11.0f} {med:7.0f} {max(r):7.0f} {ratio:>9} {full:>16}")
        report("train", f"{agent} {name}: steps/s", r)
        if preset == "paper":
            report("train", f"{agent} paper preset: projected full run [min]", [budget / x / 60 for x in r], TARGET_PAPER_MIN)
    print("'vs 1 env': median steps/s of the lockstep teaching path over the single-env path, same agent, same run")
    if args.json:
        import json
        import pathlib

        from trustnav_core.experiments.manifest import git_commit, platform_fingerprint

        out = {"steps": args.steps, "paper_steps": args.paper_steps, "rounds": args.rounds, **git_commit(), "platform": platform_fingerprint(),
               "rates": [{"agent": a, "contender": n, "steps_per_s": r} for (a, n), r in rates.items()]}
        pathlib.Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
