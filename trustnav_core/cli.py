"""Command-line interface: ``trustnav <command> ...``.

Each command is listed in ``COMMANDS``: a module with ``add_arguments(parser)`` and ``run(args)``,
or ``module:name`` for a module holding several commands, each as ``name_arguments(parser)`` and
``name(args)``; a command's module is imported only when its command runs (fast ``--help``).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from trustnav_core import __version__

# command name -> (module or module:name, help): see the module docstring
COMMANDS: dict[str, tuple[str, str]] = {
    "bench": ("trustnav_core.bench", "Benchmarks that print side-by-side ratios."),
    "train": ("trustnav_core.agents.cli:train", "Train Trust-Nav or Det-Nav (checkpoints, metrics, resume)."),
    "evaluate": ("trustnav_core.experiments.cli:evaluate", "Evaluate a checkpoint under Gaussian noise or FGSM (one row per episode)."),
    "robustness": ("trustnav_core.experiments.cli:robustness", "The robustness sweep: both agents x every Table 2 level (resumable, parallel)."),
    "export": ("trustnav_core.agents.cli:export", "Export a checkpoint's policy to TorchScript: obs -> (action mean, covariance)."),
    "competence": ("trustnav_core.experiments.cli:competence", "The competence gate: train every (agent, seed), 20 greedy test episodes each, one row per unit (resumable)."),
    "study": ("trustnav_core.experiments.cli:study", "The decisive study: 3 arms x 20 seeds, competence gate, every level, a committed result."),
    "reproduce": ("trustnav_core.experiments.cli:reproduce", "Train, sweep, and write Tables 3-4 and Figs. 3-6 (end to end, resumable)."),
}


def _command(spec: str):
    """``(add_arguments, run)`` of a ``COMMANDS`` entry (its module imported now)."""
    module_name, _, name = spec.partition(":")
    module = importlib.import_module(module_name)
    return (getattr(module, f"{name}_arguments"), getattr(module, name)) if name else (module.add_arguments, module.run)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="trustnav", description="Trust-Nav: train, attack and evaluate agents.")
    parser.add_argument("--version", action="version", version=f"trustnav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        _command(module_name)[0](cmd)
        cmd.set_defaults(_module=module_name)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    return int(_command(args._module)[1](args) or 0)


if __name__ == "__main__":
    sys.exit(main())
