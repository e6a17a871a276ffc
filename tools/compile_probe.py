"""Does ``torch.compile`` pay for the agents' networks on this CPU? Eager against compiled, side by side.

``python tools/compile_probe.py [--batches 1 16] [--rounds 7]``

For Trust-Nav's policy (the moment forward, diag trunk, full 3×3 action covariance) and Det-Nav's
(the same network with point weights), both built by the teaching preset with torch's seed 0:

- **forward**: ``agent.policy(obs)`` without gradients (acting, validation, the sweep);
- **update**: the forward plus a backward of a scalar of its output into the actor's parameters
  (the shape of the paper preset's per-step update on 16 replayed transitions, Table 1);

each eager and through ``torch.compile`` (inductor, default mode, static shapes), the compiled
one's first call timed separately as its compile time. Times are medians over ``--rounds``
interleaved rounds (one thread); ``max |Δ|`` is the largest difference of the action mean
between the two (compiled kernels fuse and reorder: not bit for bit). Issue 13 asked whether
TorchScript or ``torch.compile`` pays for the paper preset: this prints the measurement.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings


def _median_ms(fn, rounds: int, inner: int) -> float:
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t) / inner * 1e3)
    return sorted(times)[len(times) // 2]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args(argv)
    import torch
    import torch._dynamo

    from trustnav_core.agents import get_preset
    from trustnav_core.agents.checkpoint import make_agent

    torch.set_num_threads(1)
    warnings.filterwarnings("ignore")
    torch._dynamo.config.recompile_limit = 64  # every batch size is its own static graph
    print(f"torch {torch.__version__}, 1 thread; median of {args.rounds} rounds [ms]; compile = first compiled call [s]")
    print(f"{'agent':<10} {'B':>3} {'what':<8} {'eager':>8} {'compiled':>9} {'speed-up':>9} {'compile':>8} {'max |Δ| mean':>13}")
    for name in ("det-nav", "trust-nav"):
        torch.manual_seed(0)
        agent = make_agent(name, get_preset("teaching", name))
        policy = agent.policy
        compiled = torch.compile(policy, dynamic=False)
        params = list(agent.actor.parameters())
        for b in args.batches:
            obs = torch.rand(b, 363, generator=torch.Generator().manual_seed(b))

            def forward(f=policy):
                with torch.no_grad():
                    return f(obs)

            def update(f=policy):
                g = f(obs)
                loss = g.mean.sum() + (g.cov.sum() if g.cov is not None else 0.0)
                return torch.autograd.grad(loss, params, allow_unused=True)  # Det-Nav leaves the weight variances unused

            for what, fn in (("forward", forward), ("update", update)):
                fn()  # eager warm-up (oneDNN primitives)
                t = time.perf_counter()
                fn(compiled)
                compile_s = time.perf_counter() - t
                fn(compiled)
                delta = float((forward(compiled).mean - forward().mean).abs().max())
                one = max(_median_ms(fn, 1, 1), 1e-3)
                inner = max(1, int(50.0 / one))
                eager = _median_ms(fn, args.rounds, inner)
                comp = _median_ms(lambda: fn(compiled), args.rounds, inner)
                print(f"{name:<10} {b:>3} {what:<8} {eager:>8.3f} {comp:>9.3f} {eager / comp:>8.2f}x {compile_s:>8.1f} {delta:>13.1e}",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
