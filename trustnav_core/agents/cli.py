"""The agents' commands of ``trustnav`` (:mod:`trustnav_core.cli`): each a pair ``<name>_arguments(parser)``
and ``<name>(args) -> exit code``, imported only when it runs (torch loads inside ``run``, not at ``--help``).

``trustnav train`` — train an agent (book chapter 7)::

    trustnav train --agent trust-nav|det-nav|bbb|mc-dropout --preset smoke|teaching|paper --seed N --out DIR
                   [--resume] [--tensorboard] [--set KEY=VALUE ...] [--quiet]

  writes ``DIR/config.json``, ``DIR/metrics.csv`` (one row per episode), ``DIR/validation.csv`` and
  ``DIR/checkpoint.pt`` (atomically, after updates; ``torch.load(path, weights_only=True)`` reads it).
  ``--resume`` continues a killed run from its checkpoint with the same options; ``--set`` changes
  single hyperparameters of the preset (``--set gamma=0.99 --set lr_actor=1e-4``; see ``presets.py``).

``trustnav export`` — a checkpoint's policy as TorchScript, for deployment (book chapter 10b)::

    trustnav export --checkpoint PATH --out FILE [--which best|last]

  FILE holds a module whose ``forward(obs [B, 363]) -> (mean [B, 3], cov [B, 3, 3])`` gives the
  action probabilities and their covariance (zeros for Det-Nav); load it with ``torch.jit.load(FILE)``.
  The export is verified against the agent before the command returns.
"""

from __future__ import annotations

import argparse
import sys

from trustnav_core.agents.presets import PRESET_NAMES as PRESETS
from trustnav_core.cli_types import nonneg_int  # argparse types shared by every command
from trustnav_core.registry import AGENT_NAMES as AGENTS  # the sampling baselines too (chapter 10b)


def train_arguments(parser: argparse.ArgumentParser) -> None:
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


def train(args: argparse.Namespace) -> int:
    from trustnav_core.agents.checkpoint import CheckpointError
    from trustnav_core.agents.presets import parse_overrides
    from trustnav_core.agents.training import train as train_agent

    try:
        overrides = parse_overrides(args.overrides)
        result = train_agent(args.agent, args.preset, args.seed, args.out, resume=args.resume,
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


def export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="a checkpoint.pt / best.pt or a run directory")
    parser.add_argument("--out", required=True, help="output file (e.g. policy.pt)")
    parser.add_argument("--which", default="best", choices=["best", "last"],
                        help="for a run directory: best.pt (default, when kept) or the last checkpoint.pt")


def export(args: argparse.Namespace) -> int:
    from trustnav_core.agents.checkpoint import CheckpointError, load_agent
    from trustnav_core.agents.export import ExportError, export_torchscript

    try:
        agent = load_agent(args.checkpoint, which=args.which)
        path = export_torchscript(agent, args.out)
    except (FileNotFoundError, IsADirectoryError, CheckpointError, ValueError, ExportError) as err:
        print(f"trustnav export: error: {err}", file=sys.stderr)
        return 2
    print(f"{agent.name} policy -> {path}: forward(obs [B, 363]) -> (mean [B, 3], cov [B, 3, 3]); "
          f"torch.jit.load('{path}')")
    return 0
