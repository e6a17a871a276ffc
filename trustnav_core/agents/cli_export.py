"""``trustnav export``: a checkpoint's policy as TorchScript, for deployment (book chapter 10b).

    trustnav export --checkpoint PATH --out FILE [--which best|last]

FILE holds a module whose ``forward(obs [B, 363]) -> (mean [B, 3], cov [B, 3, 3])`` gives the action
probabilities and their covariance (zeros for Det-Nav); load it with ``torch.jit.load(FILE)``.
The export is verified against the agent before the command returns.
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="a checkpoint.pt / best.pt or a run directory")
    parser.add_argument("--out", required=True, help="output file (e.g. policy.pt)")
    parser.add_argument("--which", default="best", choices=["best", "last"],
                        help="for a run directory: best.pt (default, when kept) or the last checkpoint.pt")


def run(args: argparse.Namespace) -> int:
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
