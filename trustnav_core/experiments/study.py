"""The study that decides (book chapter 9): three arms × many training seeds, a competence gate,
every perturbation level, one committed result.

``trustnav study`` runs, resumably, in three phases:

1. **train and gate** — every (arm, seed) is trained at the teaching preset and measured by the
   competence criterion of chapter 7b (:mod:`~trustnav_core.experiments.competence`: 20 greedy
   1,500-step episodes from the test starts, both the best validated snapshot and the last state);
2. **anchor** — the uniform random policy on the sweep's clean episodes, the 0 of the normalised
   score (the 1 is the return of driving forward at every step without collision, Eq. 10);
3. **sweep** — every (arm, seed) under every condition of :data:`STUDY_SWEEP` on the same episodes
   (:func:`~trustnav_core.experiments.sweep.run_sweep`: episode k starts from the same pose under
   every condition, so conditions pair).

Arms (:data:`ARMS`): Trust-Nav; Det-Nav as the paper defines it; and the control ``det-nav-gauss``
(Det-Nav's point weights, Trust-Nav's recipe), so that Trust-Nav − control isolates Gaussian
against point weights and control − Det-Nav the training recipe.

``export`` copies what a reader needs into a results folder to be committed: ``competence.csv``,
``episodes.csv``, ``anchors.json``, ``sweep/results.csv`` + ``sweep/sweep.json``, each run's logs,
the ``best.pt`` of the spot-check seed of every arm, and ``manifest.json`` (commit, configs, command,
platform fingerprint, wall time). The analysis (IQM, bootstrap CIs, P(improvement), Holm) reads that
folder (:mod:`~trustnav_core.experiments.statistics`); the book never re-runs the study.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import shutil
import sys
import time

from trustnav_core.experiments.sweep import SweepConfig
from trustnav_core.world.reward import FORWARD_REWARD

__all__ = ["ARMS", "STUDY_SWEEP", "SPOT_SEED", "TRAIN_OVERRIDES", "FIRST_RUN_OVERRIDES", "random_anchor", "run_study",
           "export_study", "main"]

ARMS = ("trust-nav", "det-nav", "det-nav-gauss")
EPISODE_STEPS = 300  # sweep episode length [steps] (60 s of driving; the gate uses 1,500): sized so that
#                     3 arms × 20 seeds × 12 conditions × 20 episodes fit one session on 2 cores
# Levels in normalised units (ranges are divided by 3.5 m, so a Gaussian σ is σ·3.5 m of range noise;
# an ε of 0.01 moves a range by 3.5 cm). Table 2's levels plus levels between them where agents
# still drive (0.05, 0.03); below 0.01 neither noise nor FGSM changes much (chapter 9's sweep).
STUDY_SWEEP = SweepConfig(
    preset="teaching", seeds=tuple(range(20)), episodes=20, max_steps=EPISODE_STEPS, agents=ARMS,
    gaussian_levels=(0.05, 0.1, 0.2, 0.3, 0.5),
    fgsm_levels=(0.01, 0.03, 0.1),
    fgsm_common_levels=(0.03, 0.1),
    pgd_common_levels=(0.03,),
    chunk=120,  # every run of an (arm, seed) in one lockstep: the forwards stay batched
)
SPOT_SEED = 1  # the seed whose best.pt is committed for every arm (chapter 9's live spot check)
# The study trains at chapter 7b's teaching preset (results/study), as the preset was when it ran:
# best.pt kept by mean validation reward (the preset has since moved to select_on="driving",
# chapter 7b "Which snapshot?"). Its first run trained at the preset as it was in commits 11ad870 and
# b840f77 — η_actor = 3e-4, 500-step validation episodes, 40,960 env steps — and passed the competence
# gate on 10, 7 and 10 of 20 seeds; it is kept in results/study-eta3e-4-40960, and these values
# reproduce its runs (chapter 9 compares the two runs).
# Nor did it break ties (tiebreak_episodes, chapter 7b "Adopted: the tie-break"), which needs "driving".
TRAIN_OVERRIDES: dict = {"select_on": "reward", "tiebreak_episodes": 0}
FIRST_RUN_OVERRIDES = {"lr_actor": 3e-4, "eval_max_steps": 500, "total_steps": 40_960, "select_on": "reward",
                       "tiebreak_episodes": 0}


def random_anchor(config: SweepConfig = STUDY_SWEEP) -> dict:
    """The uniform random policy on the sweep's clean episodes (same starts and env seeds): the
    normalised score's 0. Returns ``{"random_return": mean, "random_return_sd": sd, "episodes": n, ...}``."""
    import numpy as np

    from trustnav_core.agents.random_agent import RandomAgent
    from trustnav_core.agents.presets import get_preset
    from trustnav_core.experiments.evaluate import evaluate_agent

    cfg = get_preset(config.preset, ARMS[0])
    rows = evaluate_agent(RandomAgent(), config.env_id, episodes=config.episodes, seed=config.eval_seed,
                          env_kwargs={"zeta": cfg.zeta, "fd_cov": cfg.fd_cov}, max_steps=config.max_steps)
    r = np.array([row["reward"] for row in rows])
    return {"random_return": float(r.mean()), "random_return_sd": float(r.std(ddof=1)), "episodes": len(r),
            "reference_return": config.max_steps * FORWARD_REWARD, "max_steps": config.max_steps, "eval_seed": config.eval_seed,
            "note": "score = (return - random_return) / (reference_return - random_return); reference = "
                    "forward at every step without collision (Eq. 10: +1 per step)"}


def run_study(runs_dir, results_dir, *, seeds=None, arms=ARMS, workers: int = 2, engine: str = "local",
              progress: bool = True, phases=("train", "anchor", "sweep"), config: SweepConfig = STUDY_SWEEP,
              gate: tuple[int, int] | None = None, train_overrides: dict | None = TRAIN_OVERRIDES) -> None:
    """Run (or finish) the phases of the study; every phase skips what is already done.
    ``config``: the sweep (default :data:`STUDY_SWEEP`; its ``preset`` is the training preset, with
    ``train_overrides`` on top); ``gate``: ``(episodes, max_steps)`` of the competence test instead of
    the criterion's (tests)."""
    from trustnav_core.experiments.competence import run_competence
    from trustnav_core.experiments.sweep import get_engine
    from trustnav_core.experiments.sweep import checkpoint_paths, run_sweep

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    res.mkdir(parents=True, exist_ok=True)
    config = config.replace(seeds=tuple(seeds) if seeds is not None else config.seeds, agents=tuple(arms))
    if "train" in phases:
        run_competence(config.agents, config.seeds, runs, config.preset, train_overrides, workers, engine, progress, gate)
    if "anchor" in phases and not (res / "anchors.json").is_file():
        tmp = res / "anchors.json.tmp"  # atomic: a kill leaves no half-written anchors
        tmp.write_text(json.dumps(random_anchor(config), indent=2) + "\n")
        tmp.replace(res / "anchors.json")
    if "sweep" in phases:
        run_sweep(config, checkpoint_paths(runs, config.agents, config.seeds), res / "sweep",
                  engine=get_engine(engine, workers), workers=workers, progress=progress)


def export_study(runs_dir, results_dir, argv, wall_s: float, workers: int) -> None:
    """Copy the gate's results and run logs into ``results_dir`` and write its ``manifest.json``."""
    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.experiments.competence import CRITERION, EPISODES, MAX_STEPS, MIN_DISTANCE_M, _configs_of_rows, _read
    from trustnav_core.experiments.manifest import write_manifest

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    rows = _read(runs / "competence.csv")
    configs = _configs_of_rows(runs, rows)  # each arm's config as its runs trained it: one per arm, or refused
    sweep = _sweep_of_rows(res / "sweep")
    for name in ("competence.csv", "episodes.csv"):
        shutil.copy2(runs / name, res / name)
    for r in rows:
        name = f"{r['agent']}-seed{r['seed']}"
        (res / "runs" / name).mkdir(parents=True, exist_ok=True)
        keep = [checkpoint_file(runs / name).name] if int(r["seed"]) == SPOT_SEED else []
        for f in ["config.json", "metrics.csv", "validation.csv"] + keep:
            if (runs / name / f).is_file():
                shutil.copy2(runs / name / f, res / "runs" / name / f)
    arms = sorted(configs)
    write_manifest(res / "manifest.json", command="trustnav study " + " ".join(argv),
                   configs=configs, wall_s=wall_s,
                   extra={"arms": arms, "units": len(rows), "workers": workers,
                          "gate": {"driving_fraction": CRITERION, "min_distance_m": MIN_DISTANCE_M,
                                   "episodes": EPISODES, "max_steps": MAX_STEPS, "stream": "test"},
                          "sweep": sweep, "spot_seed": SPOT_SEED},
                   threads=1)


def _sweep_of_rows(sweep_dir: pathlib.Path) -> dict:
    """The manifest's ``sweep`` from the rows actually in ``sweep_dir/results.csv``: the runs (with
    their checkpoint hashes from ``sweep.json``), the conditions and the episodes — refused unless the
    rows are every run × condition × episode once (an unfinished or mixed sweep is not exported)."""
    from trustnav_core.experiments.sweep import read_results
    from trustnav_core.records import RecordError

    rows = read_results(sweep_dir / "results.csv")
    meta = json.loads((sweep_dir / "sweep.json").read_text()) if (sweep_dir / "sweep.json").is_file() else {}
    if not rows:
        return {}
    runs = sorted({f"{r['agent']}-seed{r['train_seed']}" for r in rows})
    conditions = sorted({(r["perturbation"], r["level"]) for r in rows}, key=lambda c: (c[0] != "none", c))
    episodes = max(r["episode"] for r in rows) + 1
    keys = {(r["agent"], r["train_seed"], r["perturbation"], r["level"], r["episode"]) for r in rows}
    if len(keys) != len(rows) or len(rows) != len(runs) * len(conditions) * episodes:
        raise RecordError(f"{sweep_dir / 'results.csv'} holds {len(rows)} rows ({len(keys)} distinct), not every one of "
                          f"{len(runs)} runs × {len(conditions)} conditions × {episodes} episodes once; finish the sweep "
                          "(trustnav study --phases sweep) before exporting")
    # H(μ_a) is finite on every frame of every agent: NaN only in rows of a file from before the
    # column existed, and a folder mixing those with new rows holds two versions of the sweep
    versions = {math.isnan(r["mean_entropy"]) for r in rows}
    if len(versions) > 1:
        raise RecordError(f"{sweep_dir / 'results.csv'} mixes rows with and without the per-frame readings "
                          "(mean_entropy, mean_logit_variance): rows of two sweep versions; re-run the sweep in one folder")
    missing = [run for run in runs if run not in meta.get("checkpoints", {})]
    if missing:
        raise RecordError(f"{sweep_dir / 'sweep.json'} has no checkpoint hash for {missing[:3]}")
    return {"conditions": [list(c) for c in conditions], "episodes": episodes, "max_steps": meta.get("max_steps"),
            "eval_seed": meta.get("eval_seed"), "checkpoints": {run: meta["checkpoints"][run] for run in runs}}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from trustnav_core.cli_types import engine_names, positive_int

    parser.add_argument("--runs", default="runs/study", help="where the trained agents go (not committed)")
    parser.add_argument("--results", default="results/study", help="the folder to commit")
    parser.add_argument("--seeds", default="0-19", help="training seeds, e.g. 0-19 or 0,3,5")
    parser.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    parser.add_argument("--phases", nargs="+", default=["train", "anchor", "sweep", "export"],
                        choices=["train", "anchor", "sweep", "export"])
    parser.add_argument("--engine", default="local", choices=engine_names())
    parser.add_argument("--workers", type=positive_int, default=2)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from trustnav_core.experiments.competence import _seeds

    t0 = time.perf_counter()
    try:
        run_study(args.runs, args.results, seeds=_seeds(args.seeds), arms=args.arms, workers=args.workers,
                  engine=args.engine, progress=not args.quiet, phases=args.phases)
        if "export" in args.phases:
            export_study(args.runs, args.results, sys.argv[2:], time.perf_counter() - t0, args.workers)
    except (ValueError, FileNotFoundError) as err:  # RecordError is a ValueError
        print(f"trustnav study: error: {err}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="trustnav study", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
