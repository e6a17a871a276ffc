"""A study over many training seeds, designed, run and analysed (book chapters 7b and 9): the
competence gate, the decisive study's three arms, its analysis, its spot check, and a synthetic
study folder of the same schema.

**Competence: does a training seed learn to drive?** The gate of every robustness comparison.
Criterion (stated before the many-seed results): a trained agent is *competent* when its greedy
policy *drives* in at least :data:`CRITERION` = 80 % of :data:`EPISODES` = 20 clean episodes of the
full 1,500 steps, from start poses of the ``"test"`` split — start positions never used for
training or for validation (model selection) — with the episodes of stream ``"test"`` of the
training seed (:mod:`trustnav_core.runtime.seeding`). An episode *drives* when it ends without a
collision **and** the robot covered at least :data:`MIN_DISTANCE_M` = 30 m (half of the 60 m that
1,500 forward steps cover, and about one lap of the circuit, 31 m). The distance clause is there
because a policy that turns on the spot is collision-free too: a pilot seed did exactly that
(chapter 7b). A seed that fails is reported, not dropped: the competence rate over seeds, with its
Wilson 95 % interval, is a result of its own. ``trustnav competence --agents trust-nav det-nav
--seeds 0-19 --out DIR`` (:func:`run_competence`) trains (or loads, or resumes) every (agent, seed)
into ``DIR/<agent>-seed<k>``, evaluates it, and appends one row per (agent, seed) to
``DIR/competence.csv`` as soon as it is known (a re-run skips the rows already there). Workers run
in parallel processes, one torch thread each.

**The study that decides** (``trustnav study``, :func:`run_study`): three arms × many training
seeds, a competence gate, every perturbation level, one committed result. It runs, resumably, in
three phases:

1. **train and gate** — every (arm, seed) is trained at the teaching preset and measured by the
   competence criterion (both the best validated snapshot and the last state);
2. **anchor** — the uniform random policy on the sweep's clean episodes, the 0 of the normalised
   score (the 1 is the return of driving forward at every step without collision, Eq. 10);
3. **sweep** — every (arm, seed) under every condition of :data:`STUDY_SWEEP` on the same episodes
   (:func:`~trustnav_core.experiments.sweep.run_sweep`: episode k starts from the same pose under
   every condition, so conditions pair).

Arms (:data:`ARMS`): Trust-Nav; Det-Nav as the paper defines it; and the control ``det-nav-gauss``
(Det-Nav's point weights, Trust-Nav's recipe), so that Trust-Nav − control isolates Gaussian
against point weights and control − Det-Nav the training recipe. :func:`export_study` copies what a
reader needs into a results folder to be committed: ``competence.csv``, ``episodes.csv``,
``anchors.json``, ``sweep/results.csv`` + ``sweep/sweep.json``, each run's logs, the ``best.pt`` of
the spot-check seed of every arm, and ``manifest.json`` (commit, configs, command, platform
fingerprint, wall time). The book never re-runs the study.

**The analysis**: from the study folder's files to per-seed scores, endpoints, tests and verdicts.
The folder (``results/study/`` by default, or ``$TRUSTNAV_STUDY_DIR``) holds ``competence.csv``
(one row per (agent, seed), the gate), ``sweep/results.csv`` (one row per evaluation episode,
:data:`~trustnav_core.experiments.sweep.RESULT_COLUMNS`), ``anchors.json`` (``random_return`` and
``reference_return``, the normalisation anchors; ``max_steps``) and ``manifest.json`` (provenance,
:mod:`trustnav_core.manifest`). The **unit is the training seed** (Agarwal et al.,
NeurIPS 2021; :mod:`.statistics`): episodes are averaged within a seed first, then normalised,
s = (R̄ − R_random) / (R_reference − R_random) (random policy 0, forward-at-every-step 1; Eq. 10
pays +1 per forward step). The pre-registered endpoints (chapter 9, written before the results)
are per-seed mean drops over a perturbation kind's levels, E = mean_level (s_clean − s_level): E1
Gaussian noise, E2 FGSM on each agent's own objective (Eq. 19); secondary S1 FGSM and S2 PGD on the
objective common to every arm. Nothing here knows the levels: they are read from the data.

**Spot check** (:func:`spot_check`): re-run one (arm, seed, condition) of a committed study live
and compare with its rows. The sweep stores one row per episode; a finished work unit's rows all
carry the same ``wall_s`` (the unit's seconds over its episodes), which identifies the unit — the
lockstep batch — an episode ran in. Episodes are seeded one by one, so re-running a condition's
episodes alone gives the same trajectories **up to the float32 round-off of the batched forward,
which depends on the batch** (and can, rarely, flip a near-tie greedy action). Hence two modes:
``whole_unit=True`` re-runs every run of the stored unit in one lockstep — the same batches — and
expects the stored rows **bit for bit** where the platform matches the manifest
(:func:`~trustnav_core.manifest.same_platform`); ``whole_unit=False`` (the book's,
≤ 30 s) re-runs the condition's episodes alone and checks the mean return against the condition's
own spread (|z| ≤ 4 with z = Δmean / (sd √(2/n))), reporting how many episodes are bit-identical.

**A synthetic study** (:func:`write_synthetic_study`), for the tests and for chapter 9's
placeholder until a study folder is committed. **Nothing in it is a result**: returns are drawn
from a made-up model (per-seed clean score, a drop proportional to the level's rank times an arm's
made-up sensitivity, episode noise), and its manifest says ``"synthetic": true`` so the chapter can
say so loudly. Its schema is exactly the study's.
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import shutil
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

from trustnav_core.experiments import statistics as st
from trustnav_core.experiments.sweep import SweepConfig, read_rows
from trustnav_core.registry import PAPER_AGENTS
from trustnav_core.runtime.episodes import MIN_DISTANCE_M, drives
from trustnav_core.world.reward import FORWARD_REWARD

__all__ = ["CRITERION", "MIN_DISTANCE_M", "EPISODES", "test_episodes", "MAX_STEPS", "evaluate_competence",
           "run_competence", "wilson_interval", "competence_summary", "ARMS", "STUDY_SWEEP", "SPOT_SEED",
           "TRAIN_OVERRIDES", "random_anchor", "write_anchors", "run_study", "export_study",
           "ARM_LABEL", "COMPARISONS", "ENDPOINTS", "STUDY_DIR_ENV", "ALPHA", "Study", "default_study_dir",
           "load_study", "seed_scores", "endpoints", "compare_arms", "iqm_curves", "profiles", "profile_levels",
           "variance_test", "competence_counts", "tables_beside_paper", "paper_gap", "gap_in_score_points",
           "verdict", "headline", "attribution", "analyse", "TRAJECTORY_COLUMNS", "stored_unit", "spot_check",
           "PLANNED_LEVELS", "SENSITIVITY", "write_synthetic_study"]


# -------------------------------------------------------- the competence gate (chapter 7b)
CRITERION = 0.8  # fraction of driving episodes a competent agent reaches
EPISODES = 20  # greedy test episodes per trained agent
MAX_STEPS = 1500  # their length [steps] (the env's limit, §4.1)
GATE = {"driving_fraction": CRITERION, "min_distance_m": MIN_DISTANCE_M, "episodes": EPISODES, "max_steps": MAX_STEPS,
        "stream": "test"}  # the criterion as a manifest records it
# a row is keyed on everything that made it: (agent, seed, config hash, code hash)
COLUMNS = ("agent", "seed", "preset", "config_sha256", "source_sha256", "competent", "driving", "collision_free", "distance_mean", "reward_mean", "reward_std", "steps_mean",
           "forward_fraction", "train_env_steps", "train_wall_s", "best_val_reward", "best_val_env_steps",
           "last_driving", "last_collision_free", "eval_s")


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default z)."""
    if n <= 0:
        return (float("nan"), float("nan"))
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (max(0.0, centre - half), min(1.0, centre + half))


EPISODE_COLUMNS = ("agent", "seed", "snapshot", "episode", "env_seed", "reward", "steps", "collisions", "distance",
                   "forward_fraction", "drives")


def test_episodes(agent, seed: int, episodes: int = EPISODES, first_episode: int = 0,
                  max_steps: int = MAX_STEPS) -> list[dict]:
    """The criterion's greedy episodes ``first_episode …`` of one trained agent (``"test"`` starts of
    ``seed``), each with ``drives`` (no collision and at least :data:`MIN_DISTANCE_M`)."""
    from trustnav_core.experiments.evaluate import evaluate_agent

    rows = evaluate_agent(agent, episodes=episodes, seed=seed, max_steps=max_steps, stream="test", variance=False,
                          first_episode=first_episode)
    for r in rows:
        r["drives"] = int(drives(r))
    return rows


def evaluate_competence(agent, seed: int, episodes: int = EPISODES, max_steps: int = MAX_STEPS,
                        rows: list[dict] | None = None) -> dict:
    """The criterion's numbers for one trained agent (greedy, ``"test"`` starts of ``seed``)."""
    from trustnav_core.experiments.evaluate import summarise

    rows = rows if rows is not None else test_episodes(agent, seed, episodes, max_steps=max_steps)
    s = summarise(rows)
    driving = float(np.mean([r["drives"] for r in rows]))
    return {"driving": driving, "collision_free": s["collision_free_fraction"], "distance_mean": s["distance_mean"],
            "reward_mean": s["reward_mean"], "reward_std": s["reward_std"], "steps_mean": s["steps_mean"],
            "forward_fraction": s["forward_fraction_mean"], "competent": int(driving >= CRITERION)}


def _unit(task: tuple) -> dict:
    """Train (or load) one (agent, seed) and measure it: the best validated snapshot, and the last state."""
    agent_name, seed, preset, out, overrides, *gate = task  # gate: (episodes, max_steps) when not the criterion's
    episodes_n, max_steps = gate if gate else (EPISODES, MAX_STEPS)
    from trustnav_core.agents.checkpoint import kept_validation, load_agent, load_checkpoint
    from trustnav_core.experiments.sweep import ensure_trained
    from trustnav_core.records import code_hash

    run = pathlib.Path(out) / f"{agent_name}-seed{seed}"
    t0 = time.perf_counter()
    best = ensure_trained(agent_name, preset, seed, run, overrides=overrides, progress=False, on_mismatch="retrain")
    ckpt = load_checkpoint(run / "checkpoint.pt")
    kept = kept_validation(run)
    episodes = {"best": test_episodes(best, seed, episodes_n, max_steps=max_steps),
                "last": test_episodes(load_agent(run, which="last"), seed, episodes_n, max_steps=max_steps)}
    row = {"agent": agent_name, "seed": seed, "preset": preset, "config_sha256": _config_sha(agent_name, preset, overrides),
           "source_sha256": code_hash(), **evaluate_competence(best, seed, rows=episodes["best"]),
           "train_env_steps": int(ckpt["env_steps"]), "train_wall_s": round(float(ckpt["wall_s"]), 1),
           "best_val_reward": float(kept["reward"]),  # best.pt's own: the tie-break may keep another than the rule's
           "best_val_env_steps": int(kept["env_steps"])}
    # what best-snapshot selection does: the last state on the same test episodes
    last = evaluate_competence(None, seed, rows=episodes["last"])
    row["last_driving"], row["last_collision_free"] = last["driving"], last["collision_free"]
    row["eval_s"] = round(time.perf_counter() - t0, 1)
    row["_episodes"] = [{**r, "env_seed": r["seed"], "agent": agent_name, "seed": seed, "snapshot": snap}
                        for snap, rs in episodes.items() for r in rs]
    return row


def _config_sha(agent: str, preset: str, overrides: dict | None) -> str:
    from trustnav_core.agents.runfiles import resolve_config
    from trustnav_core.manifest import config_hash

    return config_hash(resolve_config(agent, preset, overrides).to_dict())


def check_rows(path, rows: list[dict], wanted: dict[str, str], code: str) -> None:
    """Refuse the rows of ``path`` that another config or other code made: a folder's rows must share,
    per agent, the config hash ``wanted[agent]``, and all the code hash ``code``
    (:class:`~trustnav_core.records.RecordError` naming the line, the field, both values)."""
    from trustnav_core.records import RecordError

    for i, r in enumerate(rows, start=2):
        if "config_sha256" not in r or "source_sha256" not in r:
            raise RecordError(f"{path} was written before rows carried their config and code hashes; "
                              "use another --out (or move it away) to run the gate again")
        for field, want in (("config_sha256", wanted.get(r["agent"])), ("source_sha256", code)):
            if want is not None and r[field] != want:
                raise RecordError(f"{path}, line {i} ({r['agent']} seed {r['seed']}): {field} {r[field]} there, {want} "
                                  f"now — its rows were made with another {'config' if field[0] == 'c' else 'code'}; "
                                  "use another --out, or the same --preset/--set and code")


def run_competence(agents=PAPER_AGENTS, seeds=range(20), out_dir="runs/competence",
                   preset: str = "teaching", overrides: dict | None = None, workers: int = 2,
                   engine: str = "local", progress: bool = True, gate: tuple[int, int] | None = None) -> list[dict]:
    """Every (agent, seed) trained and measured; rows of ``DIR/competence.csv`` (existing ones kept).
    ``gate``: ``(episodes, max_steps)`` of the test instead of the criterion's (smoke tests only).

    One writer at a time (``DIR/.lock``). The rows already there must have been made with this
    config and this code (:func:`check_rows`), and a run folder ``DIR/<agent>-seed<k>`` still to be
    measured must not record another config: otherwise nothing is run and a
    :class:`~trustnav_core.records.RecordError` says what differs."""
    from trustnav_core.experiments.sweep import resume_rows, run_units
    from trustnav_core.records import RecordError, code_hash, folder_lock, read_record

    out = pathlib.Path(out_dir)
    path = out / "competence.csv"
    wanted = {a: _config_sha(a, preset, overrides) for a in agents}
    with folder_lock(out):
        done = resume_rows(path, out / "episodes.csv", ("agent", "seed"))
        check_rows(path, done, wanted, code_hash())
        have = {(r["agent"], int(r["seed"])) for r in done}
        # seed by seed (every agent of seed s, then s + 1): a study stopped early has whole seeds
        tasks = [(a, int(s), preset, str(out), overrides, *(gate or ())) for s in seeds for a in agents
                 if (a, int(s)) not in have]
        for a, s, *_ in tasks:
            record = read_record(out / f"{a}-seed{s}") or {}
            if record.get("config_sha256", wanted[a]) != wanted[a]:
                raise RecordError(f"{out / f'{a}-seed{s}' / 'run.json'} records config {record['config_sha256']}, this "
                                  f"gate trains {wanted[a]} ({preset} {overrides or ''}); use another --out")
        done.extend(run_units(_unit, tasks, engine, workers, rows=(path, COLUMNS), episodes=(out / "episodes.csv", EPISODE_COLUMNS),
                              desc="competence (agent, seed) units", progress=progress,
                              postfix=lambda row: f"{row['agent']} s{row['seed']} driving={row['driving']:.2f}"))
    return done


def competence_summary(rows) -> pd.DataFrame:
    """Per agent: competent seeds of all, the rate with its Wilson 95 % interval, the mean
    collision-free fraction of the best snapshot and of the last state."""
    import pandas as pd

    df = pd.DataFrame(rows)
    out = []
    for agent, g in df.groupby("agent", sort=False):
        k, n = int(g["competent"].astype(int).sum()), len(g)
        lo, hi = wilson_interval(k, n)
        out.append({"agent": agent, "competent seeds": f"{k} / {n}", "rate": k / n, "Wilson 95% low": lo,
                    "Wilson 95% high": hi, "driving (best)": g["driving"].astype(float).mean(),
                    "driving (last)": g["last_driving"].astype(float).mean(),
                    "collision-free (best)": g["collision_free"].astype(float).mean(),
                    "train wall [s]": g["train_wall_s"].astype(float).median()})
    return pd.DataFrame(out).set_index("agent")


def _copy_run_files(src: pathlib.Path, dest: pathlib.Path, files) -> None:
    """The ``files`` of run folder ``src`` that exist, copied into ``dest`` (made if missing)."""
    dest.mkdir(parents=True, exist_ok=True)
    for f in files:
        if (src / f).is_file():
            shutil.copy2(src / f, dest / f)


def _configs_of_rows(out: pathlib.Path, rows: list[dict]) -> dict:
    """Each agent's config as its rows' runs trained it (their ``config.json``), checked against the
    rows' ``config_sha256``: one config per agent, or a :class:`~trustnav_core.records.RecordError`."""
    from trustnav_core.agents.presets import TrainConfig
    from trustnav_core.manifest import config_hash
    from trustnav_core.records import RecordError

    configs = {}
    for r in sorted(rows, key=lambda r: (r["agent"], int(r["seed"]))):
        d = json.loads((out / f"{r['agent']}-seed{r['seed']}" / "config.json").read_text())
        cfg = TrainConfig.from_dict({k: v for k, v in d.items() if k != "seed"}).to_dict()
        h = config_hash(cfg)
        if r.get("config_sha256", h) != h:
            raise RecordError(f"{out}/{r['agent']}-seed{r['seed']}/config.json (config {h}) is not the config of its "
                              f"row in competence.csv ({r['config_sha256']}); the run was retrained after it was measured")
        if configs.setdefault(r["agent"], cfg) != cfg:
            raise RecordError(f"the rows of {r['agent']} in {out / 'competence.csv'} come from more than one config "
                              f"(seed {r['seed']} differs from the first); export one config per folder")
    return configs


def export_results(out_dir, results_dir, rows, argv, wall_s: float, preset: str, overrides, keep_seeds, workers: int):
    """Copy what a reader needs into ``results_dir``: ``competence.csv``, every run's ``config.json``,
    ``metrics.csv``, ``validation.csv``, ``tiebreak.csv`` (where training broke a tie), the snapshots of ``keep_seeds`` (``best.pt``, and ``checkpoint.pt``:
    what ``ensure_trained(..., committed=...)`` reuses and ``tools/verify_committed_runs.py`` retrains
    from), and ``manifest.json``."""
    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.manifest import write_manifest

    out, res = pathlib.Path(out_dir), pathlib.Path(results_dir)
    res.mkdir(parents=True, exist_ok=True)
    shutil.copy2(out / "competence.csv", res / "competence.csv")
    shutil.copy2(out / "episodes.csv", res / "episodes.csv")
    for r in rows:
        name = f"{r['agent']}-seed{r['seed']}"
        # the snapshot load_agent reads (best.pt when the run validated) for the spot checks, and the
        # final checkpoint a chapter reuses the run from
        keep = sorted({checkpoint_file(out / name).name, "checkpoint.pt"}) if int(r["seed"]) in keep_seeds else []
        _copy_run_files(out / name, res / "runs" / name, ["config.json", "metrics.csv", "validation.csv", "tiebreak.csv"] + keep)
    configs = _configs_of_rows(out, rows)
    write_manifest(res / "manifest.json", command="trustnav competence " + " ".join(argv),
                   configs=configs, wall_s=wall_s,
                   extra={"criterion": GATE, "workers": workers, "units": len(rows)},
                   threads=1)  # every unit runs single-threaded (train() and the engine's workers set it)



# ------------------------------------------------- the decisive study: design, run, export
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
# chapter 7b "Which snapshot?"). Nor did it break ties (tiebreak_episodes, chapter 7b "Adopted: the
# tie-break"), which needs "driving".
TRAIN_OVERRIDES: dict = {"select_on": "reward", "tiebreak_episodes": 0}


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


def write_anchors(results_dir, config: SweepConfig) -> None:
    """``results_dir/anchors.json``: :func:`random_anchor` of ``config``, unless the file is there
    (atomic: a kill leaves no half-written anchors)."""
    path = pathlib.Path(results_dir) / "anchors.json"
    if not path.is_file():
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(random_anchor(config), indent=2) + "\n")
        tmp.replace(path)


def run_study(runs_dir, results_dir, *, seeds=None, arms=ARMS, workers: int = 2, engine: str = "local",
              progress: bool = True, phases=("train", "anchor", "sweep"), config: SweepConfig = STUDY_SWEEP,
              gate: tuple[int, int] | None = None, train_overrides: dict | None = TRAIN_OVERRIDES) -> None:
    """Run (or finish) the phases of the study; every phase skips what is already done.
    ``config``: the sweep (default :data:`STUDY_SWEEP`; its ``preset`` is the training preset, with
    ``train_overrides`` on top); ``gate``: ``(episodes, max_steps)`` of the competence test instead of
    the criterion's (tests)."""
    from trustnav_core.experiments.sweep import checkpoint_paths, get_engine, run_sweep

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    res.mkdir(parents=True, exist_ok=True)
    config = config.replace(seeds=tuple(seeds) if seeds is not None else config.seeds, agents=tuple(arms))
    if "train" in phases:
        run_competence(config.agents, config.seeds, runs, config.preset, train_overrides, workers, engine, progress, gate)
    if "anchor" in phases:
        write_anchors(res, config)
    if "sweep" in phases:
        run_sweep(config, checkpoint_paths(runs, config.agents, config.seeds), res / "sweep",
                  engine=get_engine(engine, workers), workers=workers, progress=progress)


def export_study(runs_dir, results_dir, argv, wall_s: float, workers: int) -> None:
    """Copy the gate's results and run logs into ``results_dir`` and write its ``manifest.json``."""
    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.manifest import write_manifest

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    rows = read_rows(runs / "competence.csv")
    configs = _configs_of_rows(runs, rows)  # each arm's config as its runs trained it: one per arm, or refused
    sweep = _sweep_of_rows(res / "sweep")
    for name in ("competence.csv", "episodes.csv"):
        shutil.copy2(runs / name, res / name)
    for r in rows:
        name = f"{r['agent']}-seed{r['seed']}"
        keep = [checkpoint_file(runs / name).name] if int(r["seed"]) == SPOT_SEED else []
        _copy_run_files(runs / name, res / "runs" / name, ["config.json", "metrics.csv", "validation.csv"] + keep)
    arms = sorted(configs)
    write_manifest(res / "manifest.json", command="trustnav study " + " ".join(argv),
                   configs=configs, wall_s=wall_s,
                   extra={"arms": arms, "units": len(rows), "workers": workers,
                          "gate": GATE, "sweep": sweep, "spot_seed": SPOT_SEED},
                   threads=1)


def _sweep_of_rows(sweep_dir: pathlib.Path) -> dict:
    """The manifest's ``sweep`` from the rows actually in ``sweep_dir/results.csv``: the runs (with
    their checkpoint hashes from ``sweep.json``), the conditions and the episodes — refused unless the
    rows are every run × condition × episode once (an unfinished or mixed sweep is not exported)."""
    from trustnav_core.experiments.sweep import complete_runs, read_results
    from trustnav_core.records import RecordError

    rows = read_results(sweep_dir / "results.csv")
    meta = json.loads((sweep_dir / "sweep.json").read_text()) if (sweep_dir / "sweep.json").is_file() else {}
    if not rows:
        return {}
    runs = sorted({f"{r['agent']}-seed{r['train_seed']}" for r in rows})
    conditions = sorted({(r["perturbation"], r["level"]) for r in rows}, key=lambda c: (c[0] != "none", c))
    episodes = max(r["episode"] for r in rows) + 1
    keys = {(r["agent"], r["train_seed"], r["perturbation"], r["level"], r["episode"]) for r in rows}
    if len(keys) != len(rows) or complete_runs(rows, conditions, episodes) != runs:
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


# ---------------------------------------- the analysis: scores, endpoints, tests, verdicts
ARM_LABEL = {"trust-nav": "Trust-Nav", "det-nav": "Det-Nav", "det-nav-gauss": "control (Det-Nav, Gaussian ℓ)"}
# (better-hypothesised arm X, arm Y, what the contrast isolates)
COMPARISONS = (("trust-nav", "det-nav", "the paper's claim"),
               ("trust-nav", "det-nav-gauss", "the variational weights"),
               ("det-nav-gauss", "det-nav", "the training recipe"))
# endpoint -> (perturbation kind, tier); Holm runs within (comparison, tier)
ENDPOINTS = {"E1": ("gaussian", "primary"), "E2": ("fgsm", "primary"),
             "S1": ("fgsm-common", "secondary"), "S2": ("pgd-common", "secondary")}
STUDY_DIR_ENV = "TRUSTNAV_STUDY_DIR"
ALPHA = 0.05


@dataclass
class Study:
    """The files of one study folder, read. ``results``: the sweep's episode rows (DataFrame)."""

    path: pathlib.Path
    competence: pd.DataFrame
    results: pd.DataFrame
    anchors: dict
    manifest: dict

    @property
    def synthetic(self) -> bool:
        return bool(self.manifest.get("synthetic", False))


def default_study_dir(root: pathlib.Path | None = None) -> pathlib.Path:
    """``$TRUSTNAV_STUDY_DIR`` if set, else ``<repo>/results/study``."""
    if os.environ.get(STUDY_DIR_ENV):
        return pathlib.Path(os.environ[STUDY_DIR_ENV])
    root = root or pathlib.Path(__file__).resolve().parents[2]
    return root / "results" / "study"


def _json(path: pathlib.Path) -> dict:
    from trustnav_core.records import RecordError

    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise RecordError(f"{path} is not readable JSON ({err}); restore it from git or re-export the study") from None
    if not isinstance(data, dict):
        raise RecordError(f"{path} holds a {type(data).__name__}, expected a JSON object")
    return data


def _check_complete(path: pathlib.Path, results: pd.DataFrame, manifest: dict) -> None:
    """Refuse a sweep whose rows are not exactly runs × conditions × episodes of its manifest (a torn
    or cut file would otherwise move the endpoints without a word): no row missing, none twice,
    none extra. The manifest's ``sweep`` says what there should be (``checkpoints``: the runs,
    ``conditions``, ``episodes``)."""
    from trustnav_core.experiments.sweep import KEY_COLUMNS, complete_runs
    from trustnav_core.records import RecordError

    sweep = manifest.get("sweep")
    if not isinstance(sweep, dict) or not {"checkpoints", "conditions", "episodes"} <= set(sweep):
        raise RecordError(f"{path / 'manifest.json'} does not say what the sweep holds (its 'sweep' needs checkpoints, "
                          "conditions and episodes), so sweep/results.csv cannot be checked complete; re-export the study")
    runs, episodes = sorted(sweep["checkpoints"]), int(sweep["episodes"])
    rows = results[list(KEY_COLUMNS)].to_dict("records")
    cells = len(runs) * len({(k, float(x)) for k, x in sweep["conditions"]}) * episodes
    if complete_runs(rows, sweep["conditions"], episodes) != runs or len(rows) != cells:  # whole runs, each row once
        expected = {(run.rsplit("-seed", 1)[0], int(run.rsplit("-seed", 1)[1]), kind, float(level), k)
                    for run in runs for kind, level in sweep["conditions"] for k in range(episodes)}
        keys = list(zip(*(results[c] for c in KEY_COLUMNS)))
        have = {(a, int(s), p, float(x), int(e)) for a, s, p, x, e in keys}
        twice = len(keys) - len(have)
        missing, extra = expected - have, have - expected
        example = sorted(missing or extra)[:2]
        raise RecordError(f"{path / 'sweep/results.csv'} holds {len(keys)} rows, its manifest expects {len(expected)} "
                          f"({len(runs)} runs × {len(sweep['conditions'])} conditions × {sweep['episodes']} episodes): "
                          f"{len(missing)} missing, {len(extra)} not in the manifest, {twice} twice (e.g. {example}); "
                          "a cut or mixed file: restore it from git, or finish the sweep (trustnav study --phases sweep export)")


def load_study(path) -> Study:
    """Read a study folder (see the module docstring); raises ``FileNotFoundError`` naming what is
    missing, and :class:`~trustnav_core.records.RecordError` naming the file (and line) of a torn,
    malformed or incomplete one — every row the manifest expects, each once."""
    from trustnav_core.experiments.sweep import read_results, RESULT_COLUMNS
    from trustnav_core.records import RecordError, read_table

    path = pathlib.Path(path)
    files = {k: path / f for k, f in (("competence", "competence.csv"), ("results", "sweep/results.csv"),
                                       ("anchors", "anchors.json"), ("manifest", "manifest.json"))}
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise FileNotFoundError(f"study folder incomplete, missing: {missing}")
    manifest = _json(files["manifest"])
    results = pd.DataFrame(read_results(files["results"]), columns=list(RESULT_COLUMNS))
    _check_complete(path, results, manifest)
    header, rows = read_table(files["competence"], required=("agent", "seed", "competent"), integer=("seed", "competent"))
    comp = pd.DataFrame(rows, columns=header)
    if not comp["competent"].isin([0, 1]).all():
        raise RecordError(f"{files['competence']}: 'competent' must be 0 or 1, found {sorted(set(comp['competent']))}")
    anchors = _json(files["anchors"])
    for key in ("random_return", "reference_return"):
        if not isinstance(anchors.get(key), (int, float)) or isinstance(anchors.get(key), bool):
            raise RecordError(f"{files['anchors']} lacks a number {key!r} (found {anchors.get(key)!r})")
    if not anchors["reference_return"] > anchors["random_return"]:
        raise ValueError(f"{files['anchors']}: reference_return must exceed random_return, got {anchors}")
    return Study(path, comp, results, anchors, manifest)


def seed_scores(study: Study) -> pd.DataFrame:
    """One row per (agent, train_seed, perturbation, level): ``episodes``, ``reward`` (mean return),
    ``max_reward`` (mean peak running return), ``score`` (normalised, from the mean return),
    ``variance`` (mean tr Σ_a), ``collision_rate``, ``competent`` (0/1 from competence.csv; 0 where
    the seed has no competence row)."""
    r = study.results
    g = r.groupby(["agent", "train_seed", "perturbation", "level"], sort=True)
    out = g.agg(episodes=("reward", "size"), reward=("reward", "mean"), max_reward=("max_reward", "mean"),
                variance=("mean_action_variance", "mean"), collision_rate=("collisions", "mean")).reset_index()
    lo, hi = study.anchors["random_return"], study.anchors["reference_return"]
    out["score"] = (out["reward"] - lo) / (hi - lo)
    flag = {(a, int(s)): int(c) for a, s, c in zip(study.competence["agent"], study.competence["seed"],
                                                  study.competence["competent"])}
    out["competent"] = [flag.get((a, int(s)), 0) for a, s in zip(out["agent"], out["train_seed"])]
    return out


def _subset(scores: pd.DataFrame, subset: str) -> pd.DataFrame:
    if subset == "all":
        return scores
    if subset == "competent":
        return scores[scores["competent"] == 1]
    raise ValueError(f"subset must be 'all' or 'competent', got {subset!r}")


def endpoints(scores: pd.DataFrame, subset: str = "all") -> pd.DataFrame:
    """Per (agent, train_seed): ``s_clean`` and each endpoint of :data:`ENDPOINTS`, the mean over the
    kind's levels of s_clean − s_level (positive: the score fell). NaN where a kind is absent for
    the seed (a partial study) or the seed has no clean row."""
    sc = _subset(scores, subset)
    rows = []
    for (agent, seed), g in sc.groupby(["agent", "train_seed"], sort=True):
        clean = g.loc[g["perturbation"] == "none", "score"]
        row = {"agent": agent, "train_seed": int(seed), "competent": int(g["competent"].iloc[0]),
               "s_clean": float(clean.iloc[0]) if len(clean) else np.nan}
        for name, (kind, _) in ENDPOINTS.items():
            lv = g.loc[g["perturbation"] == kind, "score"]
            row[name] = float(np.mean(row["s_clean"] - lv)) if len(lv) and len(clean) else np.nan
            row[f"{name}_levels"] = len(lv)
        rows.append(row)
    return pd.DataFrame(rows)


def compare_arms(ep: pd.DataFrame, reps: int = 2000, rng=0) -> pd.DataFrame:
    """Every comparison of :data:`COMPARISONS` × endpoint present: ``n_x``, ``n_y``, ``iqm_x``,
    ``iqm_y`` (IQM of the per-seed drops), ``diff`` = iqm_y − iqm_x (positive: X degrades less) with a
    bootstrap CI ``diff_lo``/``diff_hi`` (seeds resampled within each arm), ``poi`` = P(X degrades
    less than Y) with CI, ``p`` (two-sided Mann–Whitney) and ``p_holm`` (Holm within the comparison's
    tier: E1/E2 together, S1/S2 together)."""
    rng = np.random.default_rng(rng)
    rows = []
    for x_arm, y_arm, isolates in COMPARISONS:
        for name, (kind, tier) in ENDPOINTS.items():
            x = ep.loc[ep["agent"] == x_arm, name].dropna().to_numpy()
            y = ep.loc[ep["agent"] == y_arm, name].dropna().to_numpy()
            row = {"x": x_arm, "y": y_arm, "isolates": isolates, "endpoint": name, "perturbation": kind, "tier": tier,
                   "n_x": len(x), "n_y": len(y)}
            if len(x) >= 2 and len(y) >= 2:
                d = st.difference_ci(y, x, reps=reps, rng=rng)  # drop of Y minus drop of X
                poi = st.probability_of_improvement(-x, -y, reps=reps, rng=rng)  # smaller drop is better
                row.update(iqm_x=float(st.iqm(x)), iqm_y=float(st.iqm(y)), diff=d["estimate"], diff_lo=d["lo"],
                           diff_hi=d["hi"], poi=poi["estimate"], poi_lo=poi["lo"], poi_hi=poi["hi"],
                           p=st.mann_whitney_p(x, y))
            rows.append(row)
    out = pd.DataFrame(rows)
    for col in ("iqm_x", "iqm_y", "diff", "diff_lo", "diff_hi", "poi", "poi_lo", "poi_hi", "p"):
        if col not in out:
            out[col] = np.nan
    out["p_holm"] = np.nan
    for _, idx in out.groupby(["x", "y", "tier"]).groups.items():
        out.loc[idx, "p_holm"] = st.holm(out.loc[idx, "p"].to_numpy())
    return out


def iqm_curves(scores: pd.DataFrame, subset: str = "all", reps: int = 2000, rng=0) -> pd.DataFrame:
    """Per (agent, perturbation, level): IQM of the per-seed normalised scores with a 95 %
    bootstrap CI over seeds and ``n``. The clean row is repeated as level 0 of every kind."""
    rng = np.random.default_rng(rng)
    sc = _subset(scores, subset)
    kinds = [k for k in sc["perturbation"].unique() if k != "none"]
    rows = []
    for (agent, kind, level), g in sc.groupby(["agent", "perturbation", "level"], sort=True):
        s = g["score"].to_numpy()
        ci = st.bootstrap_ci(s, reps=reps, rng=rng) if len(s) >= 2 else {"estimate": float(s.mean()), "lo": np.nan, "hi": np.nan}
        for k in (kinds if kind == "none" else [kind]):
            rows.append({"agent": agent, "perturbation": k, "level": float(level), "clean": kind == "none",
                         "n": len(s), "iqm": ci["estimate"], "lo": ci["lo"], "hi": ci["hi"]})
    return pd.DataFrame(rows).sort_values(["agent", "perturbation", "level"]).reset_index(drop=True)


def profile_levels(scores: pd.DataFrame) -> dict[str, float]:
    """The pre-registered mid-strength level of each perturbation kind: the upper median of the
    kind's levels present in the data (index ``len // 2`` of the sorted levels)."""
    out = {}
    for kind, g in scores[scores["perturbation"] != "none"].groupby("perturbation"):
        lv = sorted(g["level"].unique())
        out[kind] = float(lv[len(lv) // 2])
    return out


def profiles(scores: pd.DataFrame, subset: str = "all", taus=None, reps: int = 2000, rng=0) -> pd.DataFrame:
    """Performance profiles (fraction of seeds with s > τ, bootstrap band) per agent, at the clean
    condition and at each kind's :func:`profile_levels` level. Long format: agent, condition, tau,
    fraction, lo, hi, n."""
    rng = np.random.default_rng(rng)
    sc = _subset(scores, subset)
    taus = np.linspace(-0.25, 1.0, 51) if taus is None else np.asarray(taus, float)
    conds = [("none", 0.0)] + sorted(profile_levels(scores).items())
    rows = []
    for agent in sc["agent"].unique():
        for kind, level in conds:
            s = sc[(sc["agent"] == agent) & (sc["perturbation"] == kind) & np.isclose(sc["level"], level)]["score"].to_numpy()
            if len(s) == 0:
                continue
            pp = st.performance_profile(s, taus, reps=reps, rng=rng)
            label = "clean" if kind == "none" else f"{kind} {level:g}"
            for i, tau in enumerate(taus):
                rows.append({"agent": agent, "condition": label, "tau": tau, "fraction": pp["fraction"][i],
                             "lo": pp["lo"][i], "hi": pp["hi"][i], "n": len(s)})
    return pd.DataFrame(rows)


def variance_test(scores: pd.DataFrame, subset: str = "all") -> pd.DataFrame:
    """Does tr Σ_a rise with the level? Per seed, Spearman ρ of its per-condition mean tr Σ_a
    against the level (clean = level 0), within each perturbation kind; then a two-sided Wilcoxon
    signed-rank test of the seeds' ρ against 0 (:func:`~.statistics.wilcoxon_p`: exact without
    ties, else the normal approximation with scipy's tie and zero corrections), Holm over Gaussian
    and FGSM for each agent. Agents whose variance is identically 0 (point weights) are reported as
    not testable (p NaN)."""
    sc = _subset(scores, subset)
    rows = []
    for agent, ga in sc.groupby("agent", sort=True):
        for kind in sorted(k for k in ga["perturbation"].unique() if k != "none"):
            rhos = []
            for _, g in ga.groupby("train_seed"):
                g = g[(g["perturbation"] == kind) | (g["perturbation"] == "none")]
                v = g["variance"].to_numpy()
                if len(g) >= 3 and np.all(np.isfinite(v)) and np.ptp(v) > 0:
                    rhos.append(float(sps.spearmanr(g["level"], v).statistic))
            rhos = np.array(rhos)
            row = {"agent": agent, "perturbation": kind, "n_seeds": len(rhos),
                   "median_rho": float(np.median(rhos)) if len(rhos) else np.nan,
                   "positive": int((rhos > 0).sum()), "p": st.wilcoxon_p(rhos)}
            rows.append(row)
    out = pd.DataFrame(rows)
    out["p_holm"] = np.nan
    for kinds in (("gaussian", "fgsm"),):  # the pre-registered family; other kinds are descriptive
        for agent, idx in out[out["perturbation"].isin(kinds)].groupby("agent").groups.items():
            out.loc[idx, "p_holm"] = st.holm(out.loc[idx, "p"].to_numpy())
    return out


def competence_counts(study: Study) -> pd.DataFrame:
    """Per arm: competent seeds k of n (competence.csv), the rate with its Wilson 95 % interval,
    and the seeds the sweep has for that arm."""

    rows = []
    in_sweep = study.results.groupby("agent")["train_seed"].nunique().to_dict()
    for agent, g in study.competence.groupby("agent", sort=False):
        k, n = int(g["competent"].sum()), len(g)
        lo, hi = wilson_interval(k, n)
        rows.append({"agent": agent, "competent": k, "n": n, "rate": k / n if n else np.nan, "wilson_lo": lo,
                     "wilson_hi": hi, "seeds_in_sweep": int(in_sweep.get(agent, 0))})
    return pd.DataFrame(rows).set_index("agent")


def tables_beside_paper(scores: pd.DataFrame, kind: str, subset: str = "all", reps: int = 2000, rng=0) -> pd.DataFrame:
    """Our Table 3 (``kind="gaussian"``) or 4 (``"fgsm"``) with CIs across seeds, beside the paper's:
    per level (clean included) and agent, the mean over seeds of the per-seed mean return (``avg``)
    and of the mean peak running return (``max``), each with a 95 % bootstrap CI across seeds, and
    the paper's (mean, ±) at the same level where it has one."""
    from trustnav_core.experiments.paper import PAPER_TABLES

    rng = np.random.default_rng(rng)
    sc = _subset(scores, subset)
    sc = sc[(sc["perturbation"] == kind) | (sc["perturbation"] == "none")]
    paper = PAPER_TABLES.get(kind, {})
    rows = []
    for (level, agent), g in sc.groupby(["level", "agent"], sort=True):
        row = {"level": float(level), "agent": agent, "n": len(g)}
        for stat, col in (("avg", "reward"), ("max", "max_reward")):
            v = g[col].to_numpy()
            ci = st.bootstrap_ci(v, statistic=np.mean, reps=reps, rng=rng) if len(v) >= 2 else {"lo": np.nan, "hi": np.nan}
            row.update({f"{stat}_mean": float(v.mean()), f"{stat}_lo": ci["lo"], f"{stat}_hi": ci["hi"]})
        p = next((paper[lv].get(agent) for lv in paper if np.isclose(lv, level)), None)
        row["paper_avg"], row["paper_avg_pm"] = (p["avg"] if p else (np.nan, np.nan))
        row["paper_max"], row["paper_max_pm"] = (p["max"] if p else (np.nan, np.nan))
        rows.append(row)
    return pd.DataFrame(rows)


def paper_gap(kind: str) -> float:
    """The paper's own Det-Nav − Trust-Nav gap of the endpoint, from its Table 3 (``gaussian``) or
    4 (``fgsm``): each agent's mean over the levels above the lowest of its relative drop from the
    lowest (practically clean) level, in units of that clean reward. NaN for kinds the paper lacks."""
    from trustnav_core.experiments.paper import PAPER_TABLES

    if kind not in PAPER_TABLES:
        return float("nan")
    t = PAPER_TABLES[kind]
    lo, rest = min(t), sorted(t)[1:]
    drop = {a: np.mean([(t[lo][a]["avg"][0] - t[lv][a]["avg"][0]) / t[lo][a]["avg"][0] for lv in rest])
            for a in ("trust-nav", "det-nav")}
    return float(drop["det-nav"] - drop["trust-nav"])


def gap_in_score_points(relative_gap: float, clean_return: float, anchors: dict) -> float:
    """A relative drop (or a gap of relative drops, :func:`paper_gap`) converted into normalised
    score points: a drop d of the clean reward R̄_clean is d · R̄_clean in reward, and a reward
    difference ΔR is ΔR / (R_reference − R_random) score points, so the factor is
    R̄_clean / (R_reference − R_random). It is not s_clean = (R̄_clean − R_random) /
    (R_reference − R_random), which leaves out R_random (at results/study's anchors s_clean is
    1.34× the right factor). ``anchors``: ``random_return`` and ``reference_return``."""
    span = anchors["reference_return"] - anchors["random_return"]
    return float(relative_gap * clean_return / span)


def verdict(row, target: float = float("nan"), alpha: float = ALPHA) -> tuple[str, str]:
    """The pre-registered reading of one comparison row of :func:`compare_arms` (X vs Y):

    - ``"reproduced"``: Holm-adjusted p < α **and** the CI of diff lies above 0 (X degrades less);
    - ``"refuted"``: the CI's upper end lies below ``target`` (the paper's effect, when it has one;
      0 otherwise — then it is "X degrades more", significant as above);
    - ``"not resolvable at this scale"``: anything else (the CI contains both 0 and the target).

    Returns ``(label, sentence)``; the sentence quotes the numbers."""
    name = f"{ARM_LABEL.get(row['x'], row['x'])} vs {ARM_LABEL.get(row['y'], row['y'])}"
    if not np.isfinite(row.get("diff", np.nan)):
        return "not resolvable at this scale", f"{name}, {row['endpoint']}: too few seeds (n = {row['n_x']}, {row['n_y']})."
    nums = (f"drop difference {row['diff']:+.3f} (95 % CI {row['diff_lo']:+.3f} to {row['diff_hi']:+.3f}), "
            f"P({ARM_LABEL.get(row['x'], row['x'])} degrades less) = {row['poi']:.2f} "
            f"[{row['poi_lo']:.2f}, {row['poi_hi']:.2f}], Holm-adjusted p = {row['p_holm']:.3g}, "
            f"n = {row['n_x']} and {row['n_y']} seeds")
    significant = row["p_holm"] < alpha
    bar = target if np.isfinite(target) else 0.0
    if significant and row["diff_lo"] > 0:
        size = ""
        if np.isfinite(target) and row["diff_hi"] < target:
            size = f", but smaller than the paper's effect ({target:.3f})"
        return "reproduced", f"{name}, {row['endpoint']}: reproduced{size} — {nums}."
    if row["diff_hi"] < bar and (np.isfinite(target) or significant):
        how = "reversed (X degrades more)" if significant and row["diff_hi"] < 0 else f"the paper's effect ({target:.3f}) lies above the CI"
        return "refuted", f"{name}, {row['endpoint']}: refuted, {how} — {nums}."
    return "not resolvable at this scale", f"{name}, {row['endpoint']}: not resolvable at this scale — {nums}."


def headline(comparisons: pd.DataFrame) -> str:
    """One sentence on the paper's claim from the primary endpoints (Trust-Nav vs Det-Nav, E1 and
    E2, Holm over the two): which verdict each got, computed by :func:`verdict`."""
    prim = comparisons[(comparisons["x"] == "trust-nav") & (comparisons["y"] == "det-nav") & (comparisons["tier"] == "primary")]
    labels = dict(zip(prim["endpoint"], prim["verdict"]))
    kinds = {"E1": "Gaussian noise", "E2": "FGSM on each agent's own objective"}
    if len(set(labels.values())) == 1 and labels:
        v = next(iter(labels.values()))
        return f"The paper's claim that Trust-Nav degrades less than Det-Nav is {v} for both primary endpoints ({' and '.join(kinds[e] for e in labels)})."
    parts = [f"{v} under {kinds.get(e, e)} ({e})" for e, v in labels.items()]
    return "The paper's claim that Trust-Nav degrades less than Det-Nav is " + "; ".join(parts) + "."


def attribution(comparisons: pd.DataFrame, endpoint: str) -> str:
    """What the control arm says about ``endpoint``: whether Trust-Nav − control (the variational
    weights) and control − Det-Nav (the training recipe) differ significantly (Holm-adjusted p < α
    with the CI excluding 0, either sign)."""
    c = comparisons.set_index(["x", "y", "endpoint"])

    def reading(x, y):
        if (x, y, endpoint) not in c.index or not np.isfinite(c.loc[(x, y, endpoint), "diff"]):
            return None, "too few seeds"
        r = c.loc[(x, y, endpoint)]
        sig = r["p_holm"] < ALPHA and (r["diff_lo"] > 0 or r["diff_hi"] < 0)
        side = "less" if r["diff"] > 0 else "more"
        return sig, (f"{ARM_LABEL[x]} degrades {side} than {ARM_LABEL[y]} by {abs(r['diff']):.3f} "
                     f"(CI {r['diff_lo']:+.3f} to {r['diff_hi']:+.3f}, Holm-adjusted p = {r['p_holm']:.3g})")

    w_sig, w = reading("trust-nav", "det-nav-gauss")
    r_sig, rr = reading("det-nav-gauss", "det-nav")
    if w_sig is None or r_sig is None:
        return f"{endpoint}: the control arm cannot attribute the difference yet ({w}; {rr})."
    who = {(True, True): "both the variational weights and the training recipe contribute",
           (True, False): "the difference is the variational weights, not the recipe",
           (False, True): "the difference is the training recipe, not the variational weights",
           (False, False): "neither contrast is resolvable at this scale"}[(bool(w_sig), bool(r_sig))]
    return f"{endpoint}: {who} — weights: {w}; recipe: {rr}."


def analyse(study: Study, subsets=("all", "competent"), reps: int = 2000, rng=0) -> dict:
    """Everything chapter 9 shows, per subset: ``scores``, ``endpoints``, ``comparisons`` (with
    ``verdict`` and ``sentence`` columns), ``curves``, ``profiles``, ``variance``; plus
    ``competence`` and ``levels`` (per kind, from the data)."""
    scores = seed_scores(study)
    out = {"scores": scores, "competence": competence_counts(study),
           "levels": {k: sorted(g["level"].unique().tolist()) for k, g in scores[scores["perturbation"] != "none"].groupby("perturbation")}}
    # the paper's effect in score points: its relative gap times our clean reward (IQM over every
    # arm's seeds) over the normalising span (gap_in_score_points)
    clean = scores[scores["perturbation"] == "none"]["reward"]
    r_clean = float(st.iqm(clean)) if len(clean) else np.nan
    for subset in subsets:
        ep = endpoints(scores, subset)
        cmp_ = compare_arms(ep, reps=reps, rng=rng)
        targets = [gap_in_score_points(paper_gap(ENDPOINTS[e][0]), r_clean, study.anchors)
                   if (x, y) == ("trust-nav", "det-nav") else np.nan
                   for x, y, e in zip(cmp_["x"], cmp_["y"], cmp_["endpoint"])]
        cmp_["target"] = targets
        v = [verdict(r, t) for (_, r), t in zip(cmp_.iterrows(), targets)]
        cmp_["verdict"], cmp_["sentence"] = [a for a, _ in v], [b for _, b in v]
        out[subset] = {"endpoints": ep, "comparisons": cmp_, "curves": iqm_curves(scores, subset, reps, rng),
                       "profiles": profiles(scores, subset, reps=reps, rng=rng), "variance": variance_test(scores, subset)}
    return out


# --------------------------------------------------------- spot check of a committed study
# what an episode did (a function of its actions only): bit-identical when the actions are
TRAJECTORY_COLUMNS = ("reward", "max_reward", "steps", "collisions", "distance", "forward_fraction")


def stored_unit(results, agent: str, seed: int, perturbation: str, level: float):
    """Rows of the work unit that ran this condition's episodes (those of ``(agent, seed)`` sharing
    the condition's ``wall_s``), or ``None`` when its episodes ran in more than one unit (a resumed
    sweep)."""
    r = results[(results["agent"] == agent) & (results["train_seed"] == seed)]
    cond = r[(r["perturbation"] == perturbation) & np.isclose(r["level"], level)]
    walls = cond["wall_s"].unique()
    if len(walls) != 1:
        return None
    return r[r["wall_s"] == walls[0]]


def spot_check(study, agent: str, seed: int, perturbation: str = "none", level: float = 0.0, *,
               whole_unit: bool = False, episodes: int | None = None, checkpoint=None) -> dict:
    """Re-run stored episodes of ``study`` (a :class:`Study`) from the committed
    checkpoint ``runs/<agent>-seed<seed>`` and compare. ``episodes``: re-run only the first few of
    the condition (quick builds; ignored with ``whole_unit``). Returns a dict: ``mode``, ``n``,
    ``identical`` (episodes equal in every :data:`TRAJECTORY_COLUMNS`), ``all_identical``,
    ``stored_mean``, ``rerun_mean``, ``max_abs_diff``, ``sd``, ``z``, ``same_platform``, ``wall_s``."""
    import torch

    from trustnav_core.agents import load_agent
    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.attacks import Perturbation
    from trustnav_core.manifest import same_platform
    from trustnav_core.experiments.evaluate import evaluate_lockstep
    from trustnav_core.experiments.sweep import run_unit

    res = study.results
    cond = res[(res["agent"] == agent) & (res["train_seed"] == seed) & (res["perturbation"] == perturbation)
               & np.isclose(res["level"], level)].sort_values("episode")
    if cond.empty:
        raise ValueError(f"no stored rows for {agent} seed {seed} {perturbation} {level:g}")
    ckpt = pathlib.Path(checkpoint) if checkpoint else study.path / "runs" / f"{agent}-seed{seed}"
    torch.set_num_threads(int(study.manifest.get("platform", {}).get("torch_threads", 1) or 1))
    sweep = _sweep_settings(study)
    eval_seed, max_steps, part, env_id = int(cond["eval_seed"].iloc[0]), sweep["max_steps"], sweep["part"], sweep["env_id"]
    clip = sweep["clip"]
    t0 = time.perf_counter()
    if whole_unit:
        unit = stored_unit(res, agent, seed, perturbation, level)
        if unit is None:
            raise ValueError("the condition's episodes ran in more than one unit; use whole_unit=False")
        runs = [(p, float(lv), int(k)) for p, lv, k in zip(unit["perturbation"], unit["level"], unit["episode"])]
        rows = run_unit({"agent": agent, "train_seed": seed, "checkpoint": str(checkpoint_file(ckpt)), "part": part,
                         "runs": runs, "eval_seed": eval_seed, "max_steps": max_steps, "env_id": env_id, "clip": clip})
        stored = unit
    else:
        stored = cond if episodes is None else cond.iloc[:episodes]
        agent_obj = load_agent(ckpt)
        rows = evaluate_lockstep(agent_obj, [int(k) for k in stored["episode"]], eval_seed,
                                 Perturbation(perturbation, float(level), part, clip=clip if perturbation == "gaussian" else True),
                                 env_id=env_id, max_steps=max_steps)
        rows = [{**r, "level": float(level)} for r in rows]
    wall = time.perf_counter() - t0
    key = lambda r: (r["perturbation"], round(float(r["level"]), 12), int(r["episode"]))  # noqa: E731
    got = {key(r): r for r in rows}
    want = {key(r): r for r in stored.to_dict("records")}
    if set(got) != set(want):
        raise RuntimeError(f"re-run covers other episodes than the stored rows ({len(got)} vs {len(want)})")
    keys = sorted(want)
    identical = sum(all(got[k][c] == want[k][c] for c in TRAJECTORY_COLUMNS) for k in keys)
    ck = [k for k in keys if k[0] == perturbation and np.isclose(k[1], level)]
    a = np.array([got[k]["reward"] for k in ck])
    b = np.array([want[k]["reward"] for k in ck])
    sd = float(max(np.std(b, ddof=1) if len(b) > 1 else 0.0, np.std(a, ddof=1) if len(a) > 1 else 0.0, 1e-9))
    z = float((a.mean() - b.mean()) / (sd * np.sqrt(2.0 / len(b))))
    return {"mode": "whole unit" if whole_unit else "condition alone", "n": len(keys), "identical": int(identical),
            "all_identical": identical == len(keys), "stored_mean": float(b.mean()), "rerun_mean": float(a.mean()),
            "max_abs_diff": float(np.max(np.abs(a - b))), "sd": sd, "z": z, "same_platform": same_platform(study.manifest),
            "wall_s": wall}


def _sweep_settings(study) -> dict:
    """Episode length, perturbed part, Gaussian clipping and env of the stored sweep: ``sweep/sweep.json``
    where the study folder has it, else the anchors' ``max_steps`` and the sweep's defaults."""
    path = study.path / "sweep" / "sweep.json"
    s = json.loads(path.read_text()) if path.is_file() else {}
    return {"max_steps": s.get("max_steps", study.anchors.get("max_steps")), "part": s.get("part", "all"),
            "clip": bool(s.get("clip", True)), "env_id": s.get("env_id", "trustnav/TurtleBot-v0")}


# ------------------------------- a synthetic study folder (tests, chapter 9's placeholder)
# the study's planned levels (the analysis never uses these: it reads levels from the data)
PLANNED_LEVELS = {"gaussian": (0.01, 0.05, 0.1, 0.2, 0.3, 0.5), "fgsm": (0.001, 0.01, 0.03, 0.1),
                  "fgsm-common": (0.01, 0.03, 0.1), "pgd-common": (0.01, 0.03)}
SENSITIVITY = {"trust-nav": 0.25, "det-nav": 0.45, "det-nav-gauss": 0.27}  # made-up drop at the strongest level


def write_synthetic_study(path, seeds: dict | int = 6, episodes: int = 10, levels: dict | None = None,
                          sensitivity: dict | None = None, max_steps: int = 500, rng=0) -> pathlib.Path:
    """Write a synthetic study folder at ``path``; returns it. ``seeds``: seeds per arm (an int for
    every arm, or ``{agent: n}``: a partial study); ``sensitivity``: ``{agent: mean drop of the
    normalised score at a kind's strongest level}`` (default :data:`SENSITIVITY`)."""
    from trustnav_core.experiments.sweep import EVAL_SEED, RESULT_COLUMNS

    path = pathlib.Path(path)
    (path / "sweep").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(rng)
    sens = {**SENSITIVITY, **(sensitivity or {})}
    levels = levels or PLANNED_LEVELS
    seeds = seeds if isinstance(seeds, dict) else {a: seeds for a in sens}
    random_return, reference = -95.0, float(max_steps)
    comp_rows, res_rows = [], []
    for agent, n in seeds.items():
        for seed in range(n):
            q = float(np.clip(rng.normal(0.75, 0.2), -0.1, 1.0))  # the seed's clean normalised score
            seed_sens = sens[agent] * float(rng.lognormal(0.0, 0.3))
            driving = float(np.clip(q + rng.normal(0, 0.1), 0, 1))
            comp_rows.append({"agent": agent, "seed": seed, "preset": "synthetic", "config_sha256": "synthetic",
                              "source_sha256": "synthetic", "competent": int(driving >= 0.8),
                              "driving": driving, "collision_free": driving, "distance_mean": 55 * driving,
                              "reward_mean": random_return + q * 3 * (reference - random_return), "reward_std": 50.0,
                              "steps_mean": 1500 * driving, "forward_fraction": 0.9 * driving, "train_env_steps": 40960,
                              "train_wall_s": 300.0, "best_val_reward": 400 * q, "best_val_env_steps": 36864,
                              "last_driving": driving, "last_collision_free": driving, "eval_s": 1.0})
            conds = [("none", 0.0, 0.0)] + [(k, lv, (i + 1) / len(lvs)) for k, lvs in levels.items()
                                            for i, lv in enumerate(lvs)]
            for kind, level, strength in conds:
                s = q - seed_sens * strength + rng.normal(0, 0.03)
                var = (1e-3 * (1 + 3 * strength) * rng.lognormal(0, 0.2)) if agent == "trust-nav" else 0.0
                for k in range(episodes):
                    reward = random_return + (s + rng.normal(0, 0.08)) * (reference - random_return)
                    collided = int(rng.random() < np.clip(1 - s, 0, 1))
                    steps = max_steps if not collided else int(rng.integers(20, max_steps))
                    res_rows.append({"agent": agent, "train_seed": seed, "perturbation": kind, "level": float(level),
                                     "episode": k, "eval_seed": EVAL_SEED, "env_seed": 1000 + k, "reward": float(reward),
                                     "max_reward": float(reward + abs(rng.normal(0, 10))), "max_step_reward": 1.1,
                                     "steps": steps, "collisions": collided, "truncated": 1 - collided,
                                     "forward_fraction": 0.9, "distance": 0.04 * steps, "mean_action_variance": var,
                                     # no draws of rng (the synthetic study's numbers stay as they were)
                                     "mean_logit_variance": 50.0 * var if agent == "trust-nav" else float("nan"),
                                     "mean_entropy": 0.5 + 0.3 * strength,
                                     "mean_snr_db": float("nan") if kind == "none" else float(20 - 10 * np.log10(level * 1e3)),
                                     "mean_snr_db_nominal": float("nan") if kind == "none" else 20.0,
                                     "action_flip_fraction": float("nan") if kind in ("none", "gaussian") else 0.1,
                                     "mean_f_d": 1e-5, "wall_s": 0.1})
    with open(path / "competence.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(comp_rows)
    with open(path / "sweep" / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=RESULT_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in res_rows:
            w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
    (path / "anchors.json").write_text(json.dumps({"random_return": random_return, "reference_return": reference,
                                                   "max_steps": max_steps, "synthetic": True}, indent=2) + "\n")
    conditions = [["none", 0.0]] + [[k, float(lv)] for k, lvs in levels.items() for lv in lvs]
    sweep = {"checkpoints": {f"{a}-seed{s}": "synthetic" for a, n in seeds.items() for s in range(n)},
             "conditions": conditions, "episodes": episodes}  # what load_study checks the rows against
    (path / "manifest.json").write_text(json.dumps({"synthetic": True, "command": "write_synthetic_study",
                                                    "wall_s": 0.0, "platform": {}, "configs": {}, "sweep": sweep},
                                                   indent=2) + "\n")
    return path
