"""Benchmark ``baselines``: the cost of one action decision for every agent kind, side by side.

``python -m trustnav_core.bench baselines [--batch 1 32] [--samples 10] [--rounds 7] [--threads 1] [--runs RUNS]``

Contenders (book chapter 10b), each ``agent.action_distribution(obs [B, 363])`` — what one
evaluation step and one exploration step cost:

- ``det-nav``: the deterministic forward (the floor);
- ``trust-nav``: one moment forward with the full 3×3 action covariance (Eq. 5–8);
- ``mc-dropout``: k dropout passes of Det-Nav's network (k = ``--samples``);
- ``bbb``: k weight draws of Trust-Nav's network (k = ``--samples``);

plus the exported TorchScript module of Trust-Nav (deployment). Printed: ms per call (median
over interleaved rounds, so a load change hits all alike) and the ratio to ``det-nav``. Agents:
checkpoints ``RUNS/<agent>-seed0`` if given, else freshly initialised teaching-preset networks
(the cost does not depend on the weights).
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile
import warnings

KINDS = ("det-nav", "trust-nav", "mc-dropout", "bbb")


def _agents(runs, samples: int):
    import torch

    from trustnav_core.agents import get_preset, load_agent, make_agent

    out = {}
    for name in KINDS:
        path = pathlib.Path(runs) / f"{name}-seed0" if runs else None
        if path is not None and (path / "checkpoint.pt").is_file():
            agent = load_agent(path)
            if agent.sampled_policy:
                agent.config = agent.config.replace(mc_samples=samples)
        else:
            torch.manual_seed(0)
            agent = make_agent(name, get_preset("teaching", name).replace(mc_samples=samples)).parameters_frozen()
        out[name] = agent
    return out


def main(argv: list[str] | None = None) -> int:
    import torch

    from trustnav_core.agents import export_torchscript, load_exported
    from trustnav_core.bench import report
    from trustnav_core.bench.moments import interleaved_medians

    p = argparse.ArgumentParser(prog="python -m trustnav_core.bench baselines", description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, nargs="+", default=[1, 32], help="states per call")
    p.add_argument("--samples", type=int, default=10, help="k of the sampling baselines")
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--runs", default=None, help="directory with <agent>-seed0 runs (default: fresh networks)")
    args = p.parse_args(argv)
    if args.samples < 2 or args.rounds < 1 or min(args.batch) < 1:
        p.error("--samples must be >= 2, --rounds and --batch >= 1")
    torch.set_num_threads(args.threads)
    agents = _agents(args.runs, args.samples)
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        exported = load_exported(export_torchscript(agents["trust-nav"], pathlib.Path(tmp) / "tn.pt"))
        print(f"cost of action_distribution(obs [B, 363]); k = {args.samples} for the sampling baselines; "
              f"{args.threads} thread(s), median of {args.rounds} interleaved rounds")
        print(f"{'B':>4} {'contender':<24} {'ms/call':>9} {'× det-nav':>10}")
        for b in args.batch:
            obs = torch.rand(b, 363, generator=torch.Generator().manual_seed(b))
            fns = {name: (lambda a=a: a.action_distribution(obs)) for name, a in agents.items()}
            fns["trust-nav (TorchScript)"] = lambda: exported(obs)
            with torch.no_grad():
                times = interleaved_medians(fns, args.rounds)
            for name, t in times.items():
                print(f"{b:>4} {name:<24} {1e3 * t:>9.3f} {t / times['det-nav']:>10.2f}")
                if name != "det-nav":
                    report("baselines", f"{name} / det-nav, B={b} (median of rounds)", [t / times["det-nav"]])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
