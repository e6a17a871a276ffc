"""The experiments' commands of ``trustnav`` (:mod:`trustnav_core.cli`): each is a pair
``<name>_arguments(parser)`` and ``<name>(args) -> exit code``, imported only when it runs.

``trustnav evaluate`` — greedy episodes of one checkpoint under one perturbation (book chapter 9)::

    trustnav evaluate --checkpoint PATH --perturbation none|gaussian|fgsm|pgd --level X --episodes N
                      --seed S --out FILE [--max-steps T] [--part all|ranges] [--batch B] [--quiet]

  writes one row per episode to FILE (CSV; JSON lines if FILE ends in ``.jsonl``/``.json``): the
  perturbation, the level, the episode and its reset seed, reward, peak return, collisions, mean
  action variance, mean SNR (Eq. 20) … (:data:`~trustnav_core.experiments.evaluate.LOCKSTEP_KEYS`),
  and prints the mean ± std. ``--batch`` episodes run in lockstep (batched forwards).

``trustnav robustness`` — the sweep of chapter 9, both agents × every Table 2 level × N episodes::

    trustnav robustness --preset smoke|teaching|paper --out DIR [--runs RUNS] [--seeds S ...]
                        [--episodes N] [--max-steps T] [--agents A ...] [--pgd-levels EPS ...] [--eot-samples K]
                        [--engine local|serial|ray] [--address RAY_ADDRESS] [--workers W]
                        [--restart-mismatched] [--quiet]

  reads the checkpoints ``RUNS/<agent>-seed<k>/checkpoint.pt`` (default ``RUNS = DIR/runs``, where
  ``trustnav reproduce`` trains them; ``trustnav train --out RUNS/trust-nav-seed0 ...`` makes one)
  and writes ``DIR/results.csv`` (one row per episode) and ``DIR/sweep.json``. Resumable: run the
  same command again after a kill and only the missing episodes run.

``trustnav reproduce`` — train both agents, run the sweep, write Tables 3–4 and Figs. 3–6::

    trustnav reproduce --preset smoke|teaching|paper --out DIR [--seeds S ...] [--episodes N]
                       [--max-steps T] [--runs RUNS] [--engine local|serial|ray] [--address A] [--workers W]
                       [--restart-mismatched] [--quiet]

  end to end and resumable (see :mod:`trustnav_core.experiments.paper`): ``DIR/runs/`` (the
  trained agents), ``DIR/sweep/results.csv``, ``DIR/tables/``, ``DIR/figures/``, ``DIR/REPORT.md``.

``trustnav competence`` — the competence gate of chapter 7b (:mod:`~trustnav_core.experiments.study`)::

    trustnav competence --out DIR [--agents A ...] [--seeds 0-19] [--preset P] [--workers W]
                        [--set KEY=VALUE ...] [--results RESULTS [--keep-checkpoints S ...]]

  trains (or loads, or resumes) every (agent, seed) into ``DIR/<agent>-seed<k>``, measures it and
  appends its row to ``DIR/competence.csv`` (a re-run skips the rows there); ``--results`` also
  exports the result to a folder to be committed.

``trustnav study`` — the decisive study of chapter 9 (three arms, the gate, every level; phases
train, anchor, sweep, export)::

    trustnav study [--runs RUNS] [--results RESULTS] [--seeds 0-19] [--arms A ...] [--phases P ...]
                   [--engine local|serial|ray] [--workers W] [--quiet]
"""

from __future__ import annotations

import argparse
import sys

from trustnav_core.cli_types import level, nonneg_int, positive_int
from trustnav_core.registry import AGENT_NAMES, PAPER_AGENTS


# ------------------------------------------------------------------------------ trustnav evaluate

def _engine_names() -> list[str]:
    """The engines a sweep can run on (imported when a parser is built: the sweep module is heavy)."""
    from trustnav_core.experiments.sweep import ENGINES

    return sorted(ENGINES)

def evaluate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="a checkpoint.pt or a run directory")
    parser.add_argument("--perturbation", default="none", choices=["none", "gaussian", "fgsm", "pgd"],
                        help="pgd: 10-step PGD in the ε-ball (the attack audit of chapter 10b)")
    parser.add_argument("--level", type=level, default=0.0, help="Gaussian std or FGSM/PGD ε (0 for none)")
    parser.add_argument("--episodes", type=positive_int, default=10)
    parser.add_argument("--seed", type=nonneg_int, default=0, help="evaluation seed (episode k: its own reset seed)")
    parser.add_argument("--out", required=True, help="output file (.csv, or .json/.jsonl for JSON lines)")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="episode length (default 1500)")
    parser.add_argument("--part", default="all", choices=["all", "ranges"], help="perturbed entries of the state")
    parser.add_argument("--batch", type=positive_int, default=25, help="episodes run in lockstep")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def evaluate(args: argparse.Namespace) -> int:
    import json
    import pathlib

    import pandas as pd
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    from trustnav_core.agents import CheckpointError, load_agent
    from trustnav_core.attacks import Perturbation
    from trustnav_core.experiments.evaluate import LOCKSTEP_KEYS, evaluate_lockstep

    try:
        pert = Perturbation(args.perturbation, args.level, args.part)
        if args.perturbation != "none" and args.level == 0:
            raise ValueError(f"--perturbation {args.perturbation} needs --level > 0 (use --perturbation none for clean)")
        agent = load_agent(args.checkpoint)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"trustnav evaluate: error: {err}", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out)
    if out.exists() and out.is_dir():
        print(f"trustnav evaluate: error: --out {out} is a directory; give a file name", file=sys.stderr)
        return 2
    rows = []
    with tqdm(total=args.episodes, desc=f"{agent.name} {pert}", unit="episode", disable=args.quiet) as bar:
        for start in range(0, args.episodes, args.batch):
            n = min(args.batch, args.episodes - start)
            rows += evaluate_lockstep(agent, n, args.seed, pert, max_steps=args.max_steps, first_episode=start,
                                      on_episode=lambda r: bar.update(1))
    meta = {"agent": agent.name, "checkpoint": str(args.checkpoint), "perturbation": args.perturbation,
            "level": args.level, "part": args.part, "eval_seed": args.seed}
    df = pd.DataFrame([{**meta, **{k: r[k] for k in LOCKSTEP_KEYS}} for r in rows])
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix in (".json", ".jsonl"):
        out.write_text("".join(json.dumps(rec) + "\n" for rec in df.to_dict(orient="records")))
    else:
        df.to_csv(out, index=False)
    sd = lambda c: df[c].std(ddof=1) if len(df) > 1 else 0.0  # noqa: E731
    print(f"{agent.name} {args.perturbation} {args.level:g}: {len(df)} episodes, reward {df['reward'].mean():.1f} "
          f"± {sd('reward'):.1f}, peak return {df['max_reward'].mean():.1f}, collisions {df['collisions'].mean():.2f}, "
          f"mean tr Σ_a {df['mean_action_variance'].mean():.3g}, mean SNR {df['mean_snr_db'].mean():.1f} dB -> {out}")
    return 0


# ------------------------------------------------------------------------------ trustnav robustness
def robustness_arguments(parser: argparse.ArgumentParser) -> None:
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
    parser.add_argument("--engine", default="local", choices=_engine_names(), help="where the work units run")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address for --engine ray (default: start a local Ray instance)")
    parser.add_argument("--workers", type=positive_int, default=None, help="processes (default: one per core)")
    parser.add_argument("--restart-mismatched", action="store_true",
                        help="discard rows made with other settings or checkpoints instead of stopping")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def robustness(args: argparse.Namespace) -> int:
    import pathlib

    from trustnav_core.experiments.sweep import get_engine
    from trustnav_core.experiments.sweep import (SweepMismatchError, checkpoint_paths, get_sweep_preset,
                                                 run_sweep)
    from trustnav_core.experiments.paper import reward_table, reward_table_markdown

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
    from trustnav_core.experiments.paper import agents_table_markdown

    for pert in ("gaussian", "fgsm") + (("pgd",) if config.pgd_levels else ()):
        if set(config.agents) <= set(PAPER_AGENTS):
            print(reward_table_markdown(reward_table(df, pert), pert))
        else:
            print(agents_table_markdown(df, pert))
    print(f"{len(df)} episodes in {out / 'results.csv'}")
    return 0


# ------------------------------------------------------------------------------ trustnav reproduce
def reproduce_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="teaching", choices=["smoke", "teaching", "paper"],
                        help="training preset and sweep size: teaching ≈ 30 min on 2 cores; paper = Table 1, 200 episodes")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--seeds", type=nonneg_int, nargs="+", default=None, help="training seeds (default: the preset's)")
    parser.add_argument("--episodes", type=positive_int, default=None, help="evaluation episodes per condition and seed")
    parser.add_argument("--max-steps", type=positive_int, default=None, help="evaluation episode length")
    parser.add_argument("--runs", default=None, help="where the trained agents live (default: OUT/runs)")
    parser.add_argument("--engine", default="local", choices=_engine_names())
    parser.add_argument("--address", default=None, help="Ray cluster address for --engine ray (default: a local instance)")
    parser.add_argument("--workers", type=positive_int, default=None, help="processes (default: one per core)")
    parser.add_argument("--restart-mismatched", action="store_true",
                        help="retrain runs / discard sweep rows made with other settings instead of stopping")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def reproduce(args: argparse.Namespace) -> int:
    from trustnav_core.agents import CheckpointError
    from trustnav_core.experiments.paper import reproduce as run_reproduce
    from trustnav_core.experiments.sweep import SweepMismatchError, get_engine

    try:
        run_reproduce(args.preset, args.out, seeds=args.seeds, episodes=args.episodes, max_steps=args.max_steps,
                  engine=get_engine(args.engine, args.workers, args.address), workers=args.workers, runs_dir=args.runs, progress=not args.quiet,
                  on_mismatch="restart" if args.restart_mismatched else "error")
    except (ValueError, SweepMismatchError, CheckpointError, FileNotFoundError) as err:
        print(f"trustnav reproduce: error: {err}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------ seeds
def parse_seeds(text: str) -> list[int]:
    """``"0-19"``, ``"0,3,5"`` or ``"0-4,9"`` as a list of distinct non-negative seeds, in order;
    ``ValueError`` naming the part that is not one."""
    out: list[int] = []
    for part in text.split(","):
        bounds = part.strip().split("-")
        if not all(b.strip().isdigit() for b in bounds) or len(bounds) > 2:
            raise ValueError(f"--seeds {text!r}: {part!r} is not a seed (N) or a range (A-B) of non-negative integers")
        a, b = int(bounds[0]), int(bounds[-1])
        if b < a:
            raise ValueError(f"--seeds {text!r}: the range {part!r} is empty (its end is below its start)")
        out.extend(range(a, b + 1))
    if len(set(out)) != len(out):
        raise ValueError(f"--seeds {text!r} names a seed twice")
    return out


def seeds_arg(text: str) -> list[int]:
    """:func:`parse_seeds` as an argparse type (a usage error, not a traceback)."""
    try:
        return parse_seeds(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


# ------------------------------------------------------------------------------ trustnav competence
def competence_arguments(parser: argparse.ArgumentParser) -> None:
    from trustnav_core.agents.presets import PRESET_NAMES

    parser.add_argument("--agents", nargs="+", default=list(PAPER_AGENTS), choices=AGENT_NAMES)
    parser.add_argument("--seeds", default="0-19", type=seeds_arg, help="e.g. 0-19 or 0,3,5")
    parser.add_argument("--out", required=True)
    parser.add_argument("--preset", default="teaching", choices=PRESET_NAMES)
    parser.add_argument("--workers", type=positive_int, default=2)
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--results", default=None, help="also export the result (CSV, run logs, manifest) to this "
                        "folder, to be committed (e.g. results/competence-teaching)")
    parser.add_argument("--keep-checkpoints", type=int, nargs="*", default=[1],
                        help="seeds whose best.pt and checkpoint.pt are exported with --results (spot checks re-run them, "
                        "chapters reuse them)")


def competence(args: argparse.Namespace) -> int:
    import time

    from trustnav_core.agents.presets import parse_overrides
    from trustnav_core.experiments.study import _config_sha, competence_summary, export_results, run_competence
    from trustnav_core.records import RecordError, require_writable

    t0 = time.perf_counter()
    try:  # everything that can be checked is checked before any work or file is made
        overrides = parse_overrides(args.overrides) or None
        for agent in args.agents:
            _config_sha(agent, args.preset, overrides)  # a --set this agent's config refuses
        for folder, option in ((args.out, "--out"), (args.results, "--results")):
            if folder:
                require_writable(folder, option)
        rows = run_competence(tuple(args.agents), args.seeds, args.out, args.preset, overrides, args.workers)
        print(competence_summary(rows).to_markdown(floatfmt=".2f"))
        if args.results:
            export_results(args.out, args.results, rows, sys.argv[2:], time.perf_counter() - t0,
                           args.preset, overrides, args.keep_checkpoints, args.workers)
    except (ValueError, FileNotFoundError, RecordError) as err:
        print(f"trustnav competence: error: {err}", file=sys.stderr)
        return 2
    return 0


# ------------------------------------------------------------------------------ trustnav study
def study_arguments(parser: argparse.ArgumentParser) -> None:
    from trustnav_core.experiments.study import ARMS

    parser.add_argument("--runs", default="runs/study", help="where the trained agents go (not committed)")
    parser.add_argument("--results", default="results/study", help="the folder to commit")
    parser.add_argument("--seeds", default="0-19", help="training seeds, e.g. 0-19 or 0,3,5")
    parser.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    parser.add_argument("--phases", nargs="+", default=["train", "anchor", "sweep", "export"],
                        choices=["train", "anchor", "sweep", "export"])
    parser.add_argument("--engine", default="local", choices=_engine_names())
    parser.add_argument("--workers", type=positive_int, default=2)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def study(args: argparse.Namespace) -> int:
    import time

    from trustnav_core.experiments.study import export_study, run_study

    t0 = time.perf_counter()
    try:
        run_study(args.runs, args.results, seeds=parse_seeds(args.seeds), arms=args.arms, workers=args.workers,
                  engine=args.engine, progress=not args.quiet, phases=args.phases)
        if "export" in args.phases:
            export_study(args.runs, args.results, sys.argv[2:], time.perf_counter() - t0, args.workers)
    except (ValueError, FileNotFoundError) as err:  # RecordError is a ValueError
        print(f"trustnav study: error: {err}", file=sys.stderr)
        return 2
    return 0
