"""Benchmark ``train``: training throughput (env steps/s, updates and validation included), side by side.

``python -m trustnav_core.bench train [--steps N] [--rounds R] [--agents ...]``

Each contender is the real training loop (:func:`~trustnav_core.agents.training.train`, one torch
thread, checkpoints written) for ``--steps`` env steps in a temporary directory, interleaved over
``--rounds`` rounds (machines here are noisy):

- ``teaching``: the teaching preset as it is — 16 env slots in lockstep, one batched forward per step;
- ``teaching 1 env``: the same preset on one env slot with 128-step rollouts and no minibatches —
  the single-env path the lockstep runtime replaced (book chapter 7);
- ``paper``: Table 1 (one env, an update on 16 replayed transitions after every step);
- ``paper 2 threads``: the same with two torch intra-op threads (``train(threads=2)``; the other
  contenders use one). Table 1's update already runs the critic on a second Python thread beside the
  actor (:meth:`~trustnav_core.agents.learner.Learner.update`), so this asks whether intra-op
  threads add anything on top of that (book chapter 7b, "Throughput").

Printed per contender: steps/s (min / median / max over rounds), the ratio of the lockstep path to
the single-env path, and the projected wall time of a full run (teaching: its step budget plus its
validations; paper: 200 episodes × 1,500 steps).

Then, per contender, where an env step's wall time goes (medians over rounds, in ms per env step):
``env`` (the env slots' steps, EKF included), ``act`` (the batched policy forward and ε-greedy
draws), ``learn`` (the updates: the rollout's scoring, every minibatch's critic and actor steps)
and ``rest`` (the loop's bookkeeping: buffers, metrics, checkpoints). The loop's own methods are
timed (``LockstepEnvs.step``, ``_Run._decide``, ``_Run._update``), so the split is of the real run.
The ``learn`` share bounds the lockstep ratio: every transition gets one gradient step on either
path, so even with free env steps and forwards the lockstep path is at most
(single-env ms per step) / (lockstep ``learn`` ms per step) times faster — printed as ``ceiling``.
The rest bounds it from the other side: the update costs about the same per env step on both paths,
and adding the same cost to numerator and denominator moves a quotient towards 1, so no learning
rule makes the lockstep path more than (single-env ms − its ``learn``) / (lockstep ms − its ``learn``)
times faster — printed as ``free upd`` (book chapter 7b, "Throughput").
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import tempfile
import time

DEFAULT_STEPS = 4096
DEFAULT_PAPER_STEPS = 512  # the paper preset updates after every step: ~50× slower per step, so fewer steps
DEFAULT_ROUNDS = 2
TARGET_PAPER_MIN = "<= 90"  # issue 13: the paper preset's full run, projected per agent on 2 cores [min]
CONTENDERS = {  # name: (preset, config overrides, torch threads, the contender its speed ratio is taken against)
    "teaching": ("teaching", {}, 1, "teaching 1 env"),
    "teaching 1 env": ("teaching", {"num_envs": 1, "rollout_steps": 128, "minibatch_size": 0}, 1, None),
    "paper": ("paper", {}, 1, None),
    "paper 2 threads": ("paper", {}, 2, "paper"),
}


PHASES = ("env", "act", "learn")  # what the loop's time is split into; the remainder is "rest"


@contextlib.contextmanager
def _phase_clock():
    """Wall seconds spent in each of :data:`PHASES`, summed while the block runs: the methods of the
    training loop that do them are wrapped in timers and restored afterwards (the numbers they
    compute are untouched)."""
    from trustnav_core.agents.training import _Run
    from trustnav_core.runtime import LockstepEnvs

    spent = dict.fromkeys(PHASES, 0.0)
    methods = {"env": (LockstepEnvs, "step"), "act": (_Run, "_decide"), "learn": (_Run, "_update")}
    originals = {phase: getattr(cls, name) for phase, (cls, name) in methods.items()}

    def timed(phase, method):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return method(*args, **kwargs)
            finally:
                spent[phase] += time.perf_counter() - t0
        return call

    for phase, (cls, name) in methods.items():
        setattr(cls, name, timed(phase, originals[phase]))
    try:
        yield spent
    finally:
        for phase, (cls, name) in methods.items():
            setattr(cls, name, originals[phase])


def _rate(agent: str, preset: str, overrides: dict, steps: int, seed: int = 0, threads: int = 1) -> tuple[float, dict]:
    """Env steps per second of one training run of ``steps`` steps, and its ms per env step by phase."""
    from trustnav_core.agents.training import train

    with tempfile.TemporaryDirectory() as tmp, _phase_clock() as spent:
        t0 = time.perf_counter()
        train(agent, preset, seed, tmp, progress=False, threads=threads,
              overrides={**overrides, "total_steps": steps, "eval_every": 0, "epsilon_min": 0.05})
        wall = time.perf_counter() - t0
    per_step = {phase: 1e3 * s / steps for phase, s in spent.items()}
    per_step["rest"] = 1e3 * wall / steps - sum(per_step.values())
    return steps / wall, per_step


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

    # The first Adam in a process imports torch._dynamo (seconds): pay it here, not in the first contender.
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])
    rates: dict[tuple, list[float]] = {}
    phases: dict[tuple, list[dict]] = {}
    for _ in range(args.rounds):
        for agent in args.agents:
            for name in args.contenders:
                preset, over, threads, _ = CONTENDERS[name]
                steps = args.paper_steps if preset == "paper" else args.steps
                rate, split = _rate(agent, preset, over, steps, threads=threads)
                rates.setdefault((agent, name), []).append(rate)
                phases.setdefault((agent, name), []).append(split)
    print(f"training throughput: the training loop itself, {args.rounds} interleaved rounds × {args.steps} env steps "
          f"({args.paper_steps} for the paper preset), one torch thread unless the contender names two (torch {torch.__version__})")
    print(f"{'agent':<10} {'contender':<16} {'steps/s min':>11} {'median':>7} {'max':>7} {'vs base':>9} {'full run':>16}")
    for (agent, name), r in rates.items():
        preset, over, threads, base = CONTENDERS[name]
        cfg = get_preset(preset, agent).replace(**over)
        med = statistics.median(r)
        base_rates = rates.get((agent, base))
        ratio = f"{med / statistics.median(base_rates):.2f}x" if base_rates else ""
        budget = cfg.total_steps or cfg.episodes * cfg.max_steps
        # validation: eval_episodes greedy episodes of ≤ eval_max_steps every eval_every steps (env-bound)
        val_steps = (budget // cfg.eval_every) * cfg.eval_episodes * cfg.eval_max_steps if cfg.eval_every else 0
        full = f"{_fmt_time(budget / med)} ({budget // 1000}k)" + (f" + val ≤{val_steps // 1000}k steps" if val_steps else "")
        print(f"{agent:<10} {name:<16} {min(r):11.0f} {med:7.0f} {max(r):7.0f} {ratio:>9} {full:>16}")
        report("train", f"{agent} {name}: steps/s", r)
        if preset == "paper":  # the target is for the run as the library trains it, on one torch thread
            on = "" if threads == 1 else f" on {threads} threads"
            report("train", f"{agent} paper preset: projected full run{on} [min]", [budget / x / 60 for x in r],
                   TARGET_PAPER_MIN if threads == 1 else None)
            if base_rates:  # round by round, as for the lockstep ratio
                report("train", f"{agent} paper preset: {threads} threads / 1 thread, steps/s",
                       [x / y for x, y in zip(r, base_rates)])
    print("'vs base': median steps/s over the contender it is measured against, same agent, same run: the lockstep "
          "teaching path over the single-env path; 'paper 2 threads' over the one-thread paper contender")
    print(f"\nwhere an env step goes, ms per env step (median over rounds); 'ceiling': the most the lockstep path "
          f"could gain over one env slot with free env steps and forwards (single-env ms / lockstep learn ms); "
          f"'free upd': the most it could gain with free updates, under any learning rule (both ms without learn)")
    print(f"{'agent':<10} {'contender':<16} " + " ".join(f"{p:>6}" for p in (*PHASES, "rest"))
          + f" {'total':>6} {'ceiling':>8} {'free upd':>8}")
    for (agent, name), splits in phases.items():
        med = {p: statistics.median(s[p] for s in splits) for p in (*PHASES, "rest")}
        total = 1e3 / statistics.median(rates[agent, name])
        single, one = rates.get((agent, "teaching 1 env")), phases.get((agent, "teaching 1 env"))
        bounds = ("", "")
        if single and name == "teaching":
            total_1, learn_1 = 1e3 / statistics.median(single), statistics.median(s["learn"] for s in one)
            bounds = (f"{total_1 / med['learn']:.1f}x", f"{(total_1 - learn_1) / (total - med['learn']):.1f}x")
            # round by round: round k of the single-env path against round k of the lockstep path
            pairs = [(1e3 / r1, s1["learn"], 1e3 / r, s["learn"])
                     for r1, s1, r, s in zip(single, one, rates[agent, name], splits)]
            report("train", f"{agent} teaching: lockstep ratio ceiling (free env and act)", [t1 / u for t1, _, _, u in pairs])
            report("train", f"{agent} teaching: lockstep ratio with free updates (any learning rule)",
                   [(t1 - u1) / (t - u) for t1, u1, t, u in pairs])
        print(f"{agent:<10} {name:<16} " + " ".join(f"{med[p]:6.2f}" for p in (*PHASES, "rest"))
              + f" {total:6.2f} {bounds[0]:>8} {bounds[1]:>8}")
    if args.json:
        import json
        import pathlib

        from trustnav_core.manifest import git_commit, platform_fingerprint

        out = {"steps": args.steps, "paper_steps": args.paper_steps, "rounds": args.rounds, **git_commit(), "platform": platform_fingerprint(),
               "rates": [{"agent": a, "contender": n, "steps_per_s": r, "ms_per_step": phases[a, n]} for (a, n), r in rates.items()]}
        pathlib.Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
