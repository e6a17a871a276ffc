"""``trustnav evaluate``: greedy episodes of one checkpoint under one perturbation (book chapter 9).

    trustnav evaluate --checkpoint PATH --perturbation none|gaussian|fgsm|pgd --level X --episodes N
                      --seed S --out FILE [--max-steps T] [--part all|ranges] [--batch B] [--quiet]

Writes one row per episode to FILE (CSV; JSON lines if FILE ends in ``.jsonl``/``.json``): the
perturbation, the level, the episode and its reset seed, reward, peak return, collisions, mean
action variance, mean SNR (Eq. 20) … (:data:`~trustnav_core.experiments.rollout.LOCKSTEP_KEYS`),
and prints the mean ± std. ``--batch`` episodes run in lockstep (batched forwards).
"""

from __future__ import annotations

import argparse
import sys

from trustnav_core.cli_types import level, nonneg_int, positive_int


def add_arguments(parser: argparse.ArgumentParser) -> None:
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


def run(args: argparse.Namespace) -> int:
    import json
    import pathlib

    import pandas as pd
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    from trustnav_core.agents import CheckpointError, load_agent
    from trustnav_core.attacks import Perturbation
    from trustnav_core.experiments.rollout import LOCKSTEP_KEYS, evaluate_lockstep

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
