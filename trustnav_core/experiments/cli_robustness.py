"""``trustnav robustness``: the sweep of chapter 9 — both agents × every Table 2 level × N episodes.

    trustnav robustness --preset smoke|teaching|paper --out DIR [--runs RUNS] [--seeds S ...]
                        [--episodes N] [--max-steps T] [--agents A ...] [--pgd-levels EPS ...] [--eot-samples K]
                        [--engine local|serial|ray] [--address RAY_ADDRESS] [--workers W]
                        [--restart-mismatched] [--quiet]

Reads the checkpoints ``RUNS/<agent>-seed<k>/checkpoint.pt`` (default ``RUNS = DIR/runs``, where
``trustnav reproduce`` trains them; ``trustnav train --out RUNS/trust-nav-seed0 ...`` makes one)
and writes ``DIR/results.csv`` (one row per episode) and ``DIR/sweep.json``. Resumable: run the
same command again after a kill and only the missing episodes run.
"""

from __future__ import annotations

import argparse
import sys

from trustnav_core.cli_types import engine_names, level, nonneg_int, positive_int
from trustnav_core.registry import AGENT_NAMES, PAPER_AGENTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="teaching", choices=["smoke", "teaching", "paper"],
                        help="sweep size and the agents' training preset (see SWEEP_PRESETS)")
    parser.add_argument("--out", required=True, help="output directory (results.csv, sweep.json)")
    parser.add_argument("--runs", default=None, help="directory of the trained runs (default: OUT/runs)")
    parser.add_argument("--seeds", type=nonneg_int, nargs="+", default=None, help="training seeds (default: the preset's)")
    parser.add_argument("--episodes", type=positive_int, default=None, help="episodes per condition and seed")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="episode length (default: the preset's)")
    parser.add_argument("--agents", nargs="+", default=None,
                        choices=list(AGENT_NAMES),
                        help="agents to sweep (default: trust-nav det-nav; bbb, mc-dropout: the sampling baselines)")
    parser.add_argument("--eot-samples", type=positive_int, default=None,
                        help="forwards averaged per PGD gradient for the sampled baselines (EOT; default 1)")
    parser.add_argument("--pgd-levels", type=level, nargs="+", default=None,
                        help="also run the 10-step PGD audit at these ε (chapter 10b)")
    parser.add_argument("--engine", default="local", choices=engine_names(), help="where the work units run")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address for --engine ray (default: start a local Ray instance)")
    parser.add_argument("--workers", type=positive_int, default=None, help="processes (default: one per core)")
    parser.add_argument("--restart-mismatched", action="store_true",
                        help="discard rows made with other settings or checkpoints instead of stopping")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    import pathlib

    from trustnav_core.experiments.engine import get_engine
    from trustnav_core.experiments.sweep import (SweepMismatchError, checkpoint_paths, get_sweep_preset,
                                                 run_sweep)
    from trustnav_core.experiments.tables import reward_table, reward_table_markdown

    changes = {k: v for k, v in (("seeds", tuple(args.seeds) if args.seeds else None), ("episodes", args.episodes),
                                 ("max_steps", args.max_steps),
                                 ("pgd_levels", tuple(args.pgd_levels) if args.pgd_levels else None),
                                 ("agents", tuple(args.agents) if args.agents else None),
                                 ("eot_samples", args.eot_samples)) if v is not None}
    out = pathlib.Path(args.out)
    runs = pathlib.Path(args.runs) if args.runs else out / "runs"
    try:
        config = get_sweep_preset(args.preset, **changes)
        engine = get_engine(args.engine, args.workers, args.address)
        df = run_sweep(config, checkpoint_paths(runs, config.agents, config.seeds), out, engine=engine,
                       workers=args.workers, progress=not args.quiet,
                       on_mismatch="restart" if args.restart_mismatched else "error")
    except FileNotFoundError as err:
        print(f"trustnav robustness: error: {err}\n  e.g. trustnav train --agent trust-nav --preset {args.preset} "
              f"--seed 0 --out {runs / 'trust-nav-seed0'}, or run `trustnav reproduce`", file=sys.stderr)
        return 2
    except (ValueError, SweepMismatchError) as err:
        print(f"trustnav robustness: error: {err}", file=sys.stderr)
        return 2
    from trustnav_core.experiments.tables import agents_table_markdown

    for pert in ("gaussian", "fgsm") + (("pgd",) if config.pgd_levels else ()):
        if set(config.agents) <= set(PAPER_AGENTS):
            print(reward_table_markdown(reward_table(df, pert), pert))
        else:
            print(agents_table_markdown(df, pert))
    print(f"{len(df)} episodes in {out / 'results.csv'}")
    return 0
