"""``trustnav reproduce``: train both agents, run the sweep, write Tables 3–4 and Figs. 3–6.

    trustnav reproduce --preset smoke|teaching|paper --out DIR [--seeds S ...] [--episodes N]
                       [--max-steps T] [--runs RUNS] [--engine local|serial|ray] [--address A] [--workers W]
                       [--restart-mismatched] [--quiet]

End to end and resumable (see :mod:`trustnav_core.experiments.reproduce`): ``DIR/runs/`` (the
trained agents), ``DIR/sweep/results.csv``, ``DIR/tables/``, ``DIR/figures/``, ``DIR/REPORT.md``.
"""

from __future__ import annotations

import argparse
import sys

from trustnav_core.cli_types import engine_names, nonneg_int, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="teaching", choices=["smoke", "teaching", "paper"],
                        help="training preset and sweep size: teaching ≈ 30 min on 2 cores; paper = Table 1, 200 episodes")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--seeds", type=nonneg_int, nargs="+", default=None, help="training seeds (default: the preset's)")
    parser.add_argument("--episodes", type=positive_int, default=None, help="evaluation episodes per condition and seed")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="evaluation episode length")
    parser.add_argument("--runs", default=None, help="where the trained agents live (default: OUT/runs)")
    parser.add_argument("--engine", default="local", choices=engine_names())
    parser.add_argument("--address", default=None, help="Ray cluster address for --engine ray (default: a local instance)")
    parser.add_argument("--workers", type=positive_int, default=None, help="processes (default: one per core)")
    parser.add_argument("--restart-mismatched", action="store_true",
                        help="retrain runs / discard sweep rows made with other settings instead of stopping")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from trustnav_core.agents import CheckpointError
    from trustnav_core.experiments.engine import get_engine
    from trustnav_core.experiments.reproduce import reproduce
    from trustnav_core.experiments.sweep import SweepMismatchError

    try:
        reproduce(args.preset, args.out, seeds=args.seeds, episodes=args.episodes, max_steps=args.max_steps,
                  engine=get_engine(args.engine, args.workers, args.address), workers=args.workers, runs_dir=args.runs, progress=not args.quiet,
                  on_mismatch="restart" if args.restart_mismatched else "error")
    except (ValueError, SweepMismatchError, CheckpointError, FileNotFoundError) as err:
        print(f"trustnav reproduce: error: {err}", file=sys.stderr)
        return 2
    return 0
