"""``trustnav train``: train Trust-Nav or Det-Nav from the command line (book chapter 7).

    trustnav train --agent trust-nav|det-nav|bbb|mc-dropout --preset smoke|teaching|paper --seed N --out DIR
                   [--resume] [--tensorboard] [--set KEY=VALUE ...] [--quiet]

Writes ``DIR/config.json``, ``DIR/metrics.csv`` (one row per episode), ``DIR/validation.csv`` and
``DIR/checkpoint.pt`` (atomically, after updates; ``torch.load(path, weights_only=True)`` reads it). ``--resume``
continues a killed run from its checkpoint with the same options; ``--set`` changes single
hyperparameters of the preset (``--set gamma=0.99 --set lr_actor=1e-4``; see ``presets.py``).
"""

from __future__ import annotations

import argparse
import sys

from trustnav_core.agents.presets import PRESET_NAMES as PRESETS
from trustnav_core.cli_types import nonneg_int  # argparse types shared by every command
from trustnav_core.registry import AGENT_NAMES as AGENTS  # the sampling baselines too (chapter 10b)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--agent", required=True, choices=AGENTS, help="which agent to train")
    parser.add_argument("--preset", default="teaching", choices=PRESETS,
                        help="hyperparameters: smoke (seconds), teaching (minutes), paper (Table 1; hours)")
    parser.add_argument("--seed", type=nonneg_int, default=0, help="random seed (network init, env, actions)")
    parser.add_argument("--out", required=True, help="run directory (config.json, metrics.csv, checkpoint.pt)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    parser.add_argument("--tensorboard", action="store_true",
                        help="also log to DIR/tensorboard (needs `pip install tensorboard`)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override one hyperparameter of the preset (repeatable)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from trustnav_core.agents.checkpoint import CheckpointError
    from trustnav_core.agents.presets import parse_overrides
    from trustnav_core.agents.training import train

    try:
        overrides = parse_overrides(args.overrides)
        result = train(args.agent, args.preset, args.seed, args.out, resume=args.resume,
                       tensorboard=args.tensorboard, progress=not args.quiet, overrides=overrides)
    except (ValueError, FileExistsError, NotADirectoryError, CheckpointError, RuntimeError) as err:
        print(f"trustnav train: error: {err}", file=sys.stderr)
        return 2
    m = result.metrics
    if m:
        last = m[-10:]
        mean_r = sum(r["reward"] for r in last) / len(last)
        print(f"{args.agent} {args.preset} seed {args.seed}: {len(m)} episodes, {m[-1]['env_steps']} steps, "
              f"mean reward of the last {len(last)} episodes {mean_r:.1f} -> {result.out_dir}")
    return 0
