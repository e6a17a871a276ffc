"""Benchmarks: ``python -m trustnav_core.bench NAME`` or ``trustnav bench NAME``.

Every benchmark measures its contenders side by side in one run and prints ratios (machines here
are noisy; absolute times from different runs are not comparable). Benchmarks are never tests.
Each module in ``BENCHMARKS`` defines ``main(argv: list[str]) -> int`` and hands every ratio it
prints, with its target, to :func:`report` as well: ``bench all`` (:mod:`trustnav_core.bench.all`)
collects them into one Markdown table.
"""

from __future__ import annotations

import argparse
import importlib

# name -> (module, one-line description). Subsystems add their own entry.
BENCHMARKS: dict[str, tuple[str, str]] = {
    "moments": ("trustnav_core.bench.moments", "moment forward vs deterministic vs MC weight sampling (time, action-cov error)"),
    "env": ("trustnav_core.bench.env", "env steps/s with 360 beams and the EKF vs the bare 360-beam cast"),
    "train": ("trustnav_core.bench.train", "training env steps/s of Trust-Nav and Det-Nav, teaching and paper presets, projected paper wall time"),
    "robustness": ("trustnav_core.bench.robustness", "evaluation frames/s: one episode at a time vs lockstep batches (clean, Gaussian, FGSM)"),
    "rules": ("trustnav_core.bench.rules", "activation moment rules (Taylor, unscented, exact ReLU) vs MC: error vs σ/|μ| and depth, cost"),
    "baselines": ("trustnav_core.bench.baselines", "one action decision of Det-Nav, Trust-Nav (moments, TorchScript), MC dropout and BBB (k samples): ms and ratios"),
    "sb3": ("trustnav_core.bench.sb3", "PPO and DQN (stable-baselines3) trained briefly on our env and evaluated clean / noise / FGSM / PGD, for context"),
    "structures": ("trustnav_core.bench.structures", "conv-trunk covariance structures (diag, channel, low rank, full): time, memory, error vs layer size"),
    "mode": ("trustnav_core.bench.mode", "the reproducibility mode's cost: train update, moment forward, env step with the mode on and off"),
    "all": ("trustnav_core.bench.all", "every benchmark above (--quick: short settings), one Markdown table of the ratios against their targets"),
}

# What the benchmarks measured in this process, one row per quantity (``bench all`` writes them out).
REPORTS: list[dict] = []


def report(benchmark: str, quantity: str, values, target: str | None = None) -> None:
    """Records one measured quantity: ``values`` per round (min/median/max are taken from them) and
    its ``target`` (``"<= 3"``, ``">= 3000"``; None when the benchmark has none)."""
    REPORTS.append({"benchmark": benchmark, "quantity": quantity, "values": [float(v) for v in values], "target": target})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", choices=sorted(BENCHMARKS) or ["(none yet)"], help="which benchmark")
    parser.add_argument("rest", nargs=argparse.REMAINDER, help="options passed to the benchmark")


def run(args: argparse.Namespace) -> int:
    if args.name not in BENCHMARKS:
        raise SystemExit(f"unknown benchmark {args.name!r}; choose from {sorted(BENCHMARKS)}")
    module = importlib.import_module(BENCHMARKS[args.name][0])
    return int(module.main(list(args.rest)) or 0)
