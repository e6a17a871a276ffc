"""Active SLAM that acts (book chapter 7c): does the uncertainty bonus change what the robot does?

Three arms, one agent, the same training budget, many training seeds (the seed is the replicate):

- ``"none"``      — ζ = 0: Eq. 10 without its bonus (collision penalty and motion terms only);
- ``"eq10"``      — Eq. 10 as printed, ``tanh(ζ / f_D(Σ_s))`` with the *full-state* EKF covariance and
  ζ = :data:`ZETA_EQ10`, the median f_D of scripted episodes in the room (chapter 7c measures it), so
  that the bonus varies over an episode instead of saturating;
- ``"info-gain"`` — beyond the paper: ``ζ · IG_t``, the entropy of the SLAM belief the step removed,
  with unmapped landmarks at a uniform prior over the room (:mod:`trustnav_core.world.reward`), ζ =
  :data:`ZETA_IG` reward per nat.

Every arm trains on the room map (``trustnav/TurtleBotRoom-v0``: a new random room each episode, 25
landmarks) with the teaching preset and :data:`TRAIN_OVERRIDES`, and is measured on
:data:`EVAL_EPISODES` greedy episodes of :data:`EVAL_STEPS` steps from the *test* starts of its seed
(:func:`evaluate_slam`): landmarks mapped, area covered, information gained, pose error and NEES,
collisions, the arm's own return and the bonus-free motion return that all arms share.

``python studies/active_slam.py --seeds 0-9 --runs runs/active-slam --results
results/active-slam`` trains (or loads, or resumes) every (arm, seed), appends one row per unit to
``seeds.csv`` and its episodes to ``episodes.csv`` as soon as the unit finishes (a re-run skips the
units already there), keeps the trajectory of episode 0 of :data:`SPOT_SEED` for each arm (the figure
of chapter 7c), and writes ``manifest.json`` (commit, configs, command, platform, wall time) with the
run logs and the spot seed's ``best.pt`` of each arm. :func:`spot_check` re-evaluates a committed
snapshot live and compares it with the committed rows; :func:`spot_retrain` (``--spot ARM:SEED``)
re-runs a whole unit, training included, and compares its row.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import time
from dataclasses import dataclass, field, replace

import numpy as np

from trustnav_core.experiments.sweep import read_rows as _read  # a results CSV, or [] before the first row
from trustnav_core.registry import PAPER_AGENTS
from trustnav_core.world.reward import motion_reward

__all__ = ["ARMS", "ARM_SETTINGS", "ZETA_EQ10", "ZETA_IG", "ENV_ID", "FD_COV", "AGENT", "PRESET", "TRAIN_OVERRIDES",
           "EVAL_EPISODES", "EVAL_STEPS", "SPOT_SEED", "MEASURES", "ActiveSlamConfig", "FULL", "arm_config",
           "evaluate_slam", "run_active_slam", "load_results", "seed_scores", "arm_summary", "arm_differences",
           "spot_check", "spot_retrain", "main"]

ENV_ID = "trustnav/TurtleBotRoom-v0"  # a random 6 m room per episode: 25 landmarks to map
FD_COV = "full"  # Σ_s of Eq. 10 read as the whole pose + map covariance (chapter 6)
ZETA_EQ10 = 5e-6  # ζ of Eq. 10 [units of f_D]: ≈ the median full-state f_D of scripted room episodes (chapter 7c)
ZETA_IG = 1.0  # ζ of the information-gain bonus [reward per nat]: ≈ the same episode total as Eq. 10's (chapter 7c)
ARMS = ("none", "eq10", "info-gain")
ARM_SETTINGS = {"none": {"zeta": 0.0, "bonus": "d_opt"},
                "eq10": {"zeta": ZETA_EQ10, "bonus": "d_opt"},
                "info-gain": {"zeta": ZETA_IG, "bonus": "info_gain"}}
ARM_LABEL = {"none": "no bonus (ζ = 0)", "eq10": "Eq. 10 as printed", "info-gain": "information gain"}
AGENT = "trust-nav"  # the paper's agent (fits the 30-unit budget; chapter 7c times a unit)
PRESET = "teaching"
# the teaching preset's budget and actor step when this experiment ran (commit 8bb26f2), spelled out so
# that a change of the preset (it has since moved to 81,920 steps and η_actor = 1e-4: chapter 7b) does
# not silently change this experiment (its other values are recorded in the manifest's configs)
TRAIN_OVERRIDES = {"total_steps": 40_960, "max_steps": 500, "eval_every": 8_192, "eval_episodes": 4,
                   "eval_max_steps": 500, "lr_actor": 3e-4, "select_on": "reward", "tiebreak_episodes": 0}
EVAL_EPISODES = 10  # greedy test episodes per trained seed
EVAL_STEPS = 500  # their length [steps] (100 s of robot time, the training episodes' length)
SPOT_SEED = 0  # the seed whose trajectory and best.pt are kept for every arm
CELL_M = 0.25  # grid cell of the area-covered measure [m]
# per-episode measures (the per-seed score is their mean over the seed's episodes)
MEASURES = ("landmarks", "new_landmarks", "area_m2", "info_gain", "pose_rmse_m", "nees", "collision", "return",
            "motion_return", "steps", "mean_bonus", "mean_f_d")
MEASURE_LABEL = {"landmarks": "landmarks mapped (of 25)", "new_landmarks": "landmarks mapped after the start",
                 "area_m2": "area covered [m²]", "info_gain": "information gained [nats]",
                 "pose_rmse_m": "position RMSE [m]", "nees": "pose NEES (honest: 3)", "collision": "collision rate",
                 "return": "return (own reward)", "motion_return": "motion return (no bonus)", "steps": "steps",
                 "mean_bonus": "bonus per step", "mean_f_d": "mean f_D (full)"}
SEED_COLUMNS = ("arm", "seed", "agent", "episodes", *MEASURES, "train_env_steps", "train_wall_s", "best_val_reward",
                "unit_wall_s", "unit_cpu_s")
EPISODE_COLUMNS = ("arm", "seed", "episode", "env_seed", *MEASURES)


@dataclass(frozen=True)
class ActiveSlamConfig:
    """What one run of the experiment trains and measures (the manifest records it)."""

    agent: str = AGENT
    preset: str = PRESET
    seeds: tuple = tuple(range(10))
    arms: tuple = ARMS
    episodes: int = EVAL_EPISODES
    max_steps: int = EVAL_STEPS
    train_overrides: dict = field(default_factory=lambda: dict(TRAIN_OVERRIDES))
    spot_seed: int = SPOT_SEED
    pilot: bool = False  # a shortened run, labelled as such in its manifest (chapter 7c reads it only as a stand-in)

    def replace(self, **kw) -> "ActiveSlamConfig":
        return replace(self, **kw)

    def to_dict(self) -> dict:
        return {"agent": self.agent, "preset": self.preset, "seeds": list(self.seeds), "arms": list(self.arms),
                "episodes": self.episodes, "max_steps": self.max_steps, "train_overrides": dict(self.train_overrides),
                "spot_seed": self.spot_seed, "pilot": self.pilot, "env_id": ENV_ID, "fd_cov": FD_COV,
                "arm_settings": {a: ARM_SETTINGS[a] for a in self.arms}}


FULL = ActiveSlamConfig()


def arm_config(arm: str, config: ActiveSlamConfig = FULL) -> dict:
    """The training overrides of one arm: the room, the full-state covariance, its bonus and ζ."""
    if arm not in ARM_SETTINGS:
        raise ValueError(f"unknown arm {arm!r}; choose one of {ARMS}")
    return {**config.train_overrides, "env_id": ENV_ID, "fd_cov": FD_COV, **ARM_SETTINGS[arm]}


# ------------------------------------------------------------------------------ measuring an episode
class _EpisodeLog:
    """What :func:`evaluate_slam` accumulates over one episode (from the env's info and its EKF)."""

    def __init__(self, env, info, keep: bool):
        self.n0 = int(info["n_landmarks"])
        self.n_total = len(info["map"]["landmarks"])
        self.h0 = env.belief_entropy()
        self.cells = {_cell(info["pose"])}
        self.err2 = []
        self.nees = []
        self.ret = self.motion = self.bonus = self.fd = 0.0
        self.steps = 0
        self.collision = 0
        self.keep = keep
        if keep:
            m = info["map"]
            self.traj = {"segments": m["segments"].tolist(), "poles": m["poles"].tolist(),
                         "landmarks": m["landmarks"].tolist(), "bounds": m["bounds"].tolist(),
                         "pose": [info["pose"].tolist()], "estimate": [info["pose_estimate"].tolist()],
                         "pose_cov": [info["pose_cov"].tolist()], "n_landmarks": [self.n0], "bonus": [0.0],
                         "f_d": [float(info["f_d"])], "actions": []}

    def record(self, action: int, reward: float, info: dict) -> None:
        self.steps += 1
        self.ret += reward
        self.motion += motion_reward(bool(info["collision"]), action)
        self.bonus += float(info["bonus"])
        self.fd += float(info["f_d"])
        self.collision = int(info["collision"])
        self.cells.add(_cell(info["pose"]))
        e = np.asarray(info["pose"], dtype=np.float64) - np.asarray(info["pose_estimate"], dtype=np.float64)
        e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
        self.err2.append(float(e[0] ** 2 + e[1] ** 2))
        self.nees.append(float(e @ np.linalg.solve(info["pose_cov"], e)))
        if self.keep:
            t = self.traj
            t["pose"].append(info["pose"].tolist())
            t["estimate"].append(info["pose_estimate"].tolist())
            t["pose_cov"].append(info["pose_cov"].tolist())
            t["n_landmarks"].append(int(info["n_landmarks"]))
            t["bonus"].append(float(info["bonus"]))
            t["f_d"].append(float(info["f_d"]))
            t["actions"].append(int(action))

    def finish(self, env, spec) -> dict:
        slam = env.slam
        n = max(self.steps, 1)
        row = {"episode": spec.k, "env_seed": spec.env_seed, "landmarks": slam.n_landmarks,
               "new_landmarks": slam.n_landmarks - self.n0, "area_m2": len(self.cells) * CELL_M ** 2,
               "info_gain": self.h0 - env.belief_entropy(), "pose_rmse_m": math.sqrt(float(np.mean(self.err2))),
               "nees": float(np.mean(self.nees)), "collision": self.collision, "return": self.ret,
               "motion_return": self.motion, "steps": self.steps, "mean_bonus": self.bonus / n, "mean_f_d": self.fd / n}
        if self.keep:
            ids, pos, cov = slam.landmark_estimates()
            self.traj.update(landmark_ids=ids.tolist(), landmark_estimates=pos.tolist(), landmark_covs=cov.tolist())
            row["_trajectory"] = self.traj
        return row


def _cell(pose) -> tuple[int, int]:
    return (int(math.floor(pose[0] / CELL_M)), int(math.floor(pose[1] / CELL_M)))


def evaluate_slam(agent, env_kwargs: dict, seed: int, episodes: int = EVAL_EPISODES, max_steps: int = EVAL_STEPS,
                  first_episode: int = 0, keep: tuple = (), env_id: str = ENV_ID) -> list[dict]:
    """Greedy episodes ``first_episode …`` of stream ``"test"`` of ``seed`` on the lockstep runtime, one
    row per episode (:data:`MEASURES`): ``landmarks`` mapped at the end (of 25), ``new_landmarks`` mapped
    after the start, ``area_m2`` covered (0.25 m cells the true position entered), ``info_gain`` H_0 − H_T
    [nats] of the SLAM belief (unmapped landmarks at their prior), ``pose_rmse_m`` (true against EKF
    position), ``nees`` (mean pose NEES, 3 for an honest filter), ``collision`` (0/1), ``return`` (the
    reward the env pays: the arm's own), ``motion_return`` (Eq. 10 without bonus, the same for every
    arm), ``steps``, ``mean_bonus`` and ``mean_f_d`` per step. Episodes in ``keep`` also carry their
    ``_trajectory`` (poses, estimates, pose covariances, the final map with its covariances)."""
    import torch

    from trustnav_core.runtime import EpisodeRunner, LockstepEnvs, episode_specs, greedy_decider
    from trustnav_core.runtime.vector import make_env

    specs = episode_specs(seed, "test", range(first_episode, first_episode + episodes))
    envs = LockstepEnvs(lambda: make_env(env_id, max_episode_steps=max_steps, **env_kwargs), min(episodes, 16))
    logs: dict[int, _EpisodeLog] = {}
    rows: dict[int, dict] = {}

    def on_start(spec, info):
        slot = next(i for i, s in enumerate(envs.specs) if s is spec)
        logs[spec.k] = _EpisodeLog(envs.envs[slot].unwrapped, info, spec.k in keep)

    def on_step(step):
        for j, (slot, spec) in enumerate(zip(step.slots, step.specs)):
            log = logs[spec.k]
            log.record(int(step.decision.actions[j]), float(step.reward[j]), step.infos[j])
            if step.terminated[j] or step.truncated[j]:
                rows[spec.k] = log.finish(envs.envs[slot].unwrapped, spec)

    runner = EpisodeRunner(envs, specs, on_start=on_start)
    decide = greedy_decider(agent, with_variance=False)
    try:
        with torch.no_grad():
            runner.fill()
            while runner.running:
                runner.step(decide, on_step)
    finally:
        envs.close()
    return [rows[s.k] for s in specs]


# ------------------------------------------------------------------------------ one unit: (arm, seed)
def _unit(task: tuple) -> dict:
    """Train (or load) one (arm, seed) and measure it; returns its seed row with ``_episodes`` (and
    ``_trajectory`` for the spot seed)."""
    arm, seed, cfg_dict, runs = task
    config = ActiveSlamConfig(**{k: (tuple(v) if k in ("seeds", "arms") else v) for k, v in cfg_dict.items()
                                 if k in ActiveSlamConfig.__dataclass_fields__})
    from trustnav_core.agents.checkpoint import kept_validation, load_checkpoint
    from trustnav_core.experiments.sweep import ensure_trained

    t0, c0 = time.perf_counter(), time.process_time()
    run = pathlib.Path(runs) / f"{arm}-seed{seed}"
    agent = ensure_trained(config.agent, config.preset, seed, run, overrides=arm_config(arm, config), progress=False,
                           on_mismatch="retrain")
    ckpt = load_checkpoint(run / "checkpoint.pt")
    kwargs = {"zeta": ARM_SETTINGS[arm]["zeta"], "fd_cov": FD_COV, "bonus": ARM_SETTINGS[arm]["bonus"]}
    keep = (0,) if seed == config.spot_seed else ()
    episodes = evaluate_slam(agent, kwargs, seed, config.episodes, config.max_steps, keep=keep)
    row = {"arm": arm, "seed": seed, "agent": config.agent, "episodes": len(episodes),
           **{m: float(np.mean([e[m] for e in episodes])) for m in MEASURES},
           "train_env_steps": int(ckpt["env_steps"]), "train_wall_s": round(float(ckpt["wall_s"]), 1),
           "best_val_reward": float(kept_validation(run)["reward"]),
           "unit_wall_s": round(time.perf_counter() - t0, 1), "unit_cpu_s": round(time.process_time() - c0, 1)}
    trajectories = [e.pop("_trajectory") for e in episodes if "_trajectory" in e]
    row["_episodes"] = [{"arm": arm, "seed": seed, **e} for e in episodes]
    if trajectories:
        row["_trajectory"] = trajectories[0]
    return row


def run_active_slam(runs_dir, results_dir, config: ActiveSlamConfig = FULL, *, workers: int = 2,
                    engine: str = "local", progress: bool = True) -> list[dict]:
    """Every (arm, seed) of ``config`` trained in ``runs_dir`` and measured into ``results_dir``
    (``seeds.csv``, ``episodes.csv``, ``trajectories/``); units already in ``seeds.csv`` are skipped."""
    from trustnav_core.experiments.sweep import resume_rows, run_units

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    res.mkdir(parents=True, exist_ok=True)
    seeds_path, ep_path = res / "seeds.csv", res / "episodes.csv"
    done = resume_rows(seeds_path, ep_path, ("arm", "seed"))
    have = {(r["arm"], int(r["seed"])) for r in done}
    tasks = [(a, int(s), config.to_dict(), str(runs)) for s in config.seeds for a in config.arms if (a, int(s)) not in have]

    def keep_trajectory(row: dict) -> None:
        traj = row.pop("_trajectory", None)
        if traj is not None:
            (res / "trajectories").mkdir(exist_ok=True)
            (res / "trajectories" / f"{row['arm']}-seed{row['seed']}.json").write_text(json.dumps(_rounded(traj)) + "\n")

    done.extend(run_units(_unit, tasks, engine, workers, rows=(seeds_path, SEED_COLUMNS), episodes=(ep_path, EPISODE_COLUMNS),
                          desc="active-slam (arm, seed) units", progress=progress, on_row=keep_trajectory,
                          postfix=lambda row: f"{row['arm']} s{row['seed']} landmarks={float(row['landmarks']):.1f}"))
    return done


def _rounded(obj):
    """Floats to 6 significant digits (the trajectories file stays small and diff-able)."""
    if isinstance(obj, float):
        return float(f"{obj:.6g}")
    if isinstance(obj, list):
        return [_rounded(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    return obj


def export_results(runs_dir, results_dir, config: ActiveSlamConfig, argv, wall_s: float, workers: int) -> dict:
    """Run logs of every unit, the spot seed's ``best.pt`` per arm, and ``manifest.json``."""
    import shutil

    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.agents.runfiles import resolve_config
    from trustnav_core.manifest import write_manifest

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    rows = _read(res / "seeds.csv")
    for r in rows:
        name = f"{r['arm']}-seed{r['seed']}"
        (res / "runs" / name).mkdir(parents=True, exist_ok=True)
        keep = [checkpoint_file(runs / name).name] if int(r["seed"]) == config.spot_seed else []
        for f in ["config.json", "metrics.csv", "validation.csv"] + keep:
            if (runs / name / f).is_file():
                shutil.copy2(runs / name / f, res / "runs" / name / f)
    configs = {a: resolve_config(config.agent, config.preset, arm_config(a, config)).to_dict() for a in config.arms}
    previous = {}
    if (res / "manifest.json").is_file():  # a resumed run: add this invocation's wall time to the earlier ones
        previous = json.loads((res / "manifest.json").read_text())
    units_wall = sum(float(r["unit_wall_s"]) for r in rows)
    return write_manifest(res / "manifest.json", command="python studies/active_slam.py " + " ".join(argv),
                          configs=configs, wall_s=float(previous.get("wall_s", 0.0)) + wall_s,
                          extra={"experiment": config.to_dict(), "units": len(rows), "workers": workers,
                                 "units_wall_s": round(units_wall, 1),
                                 "units_cpu_s": round(sum(float(r["unit_cpu_s"]) for r in rows), 1),
                                 "pilot": config.pilot,
                                 "invocations": int(previous.get("invocations", 0)) + 1},
                          threads=1)


# ------------------------------------------------------------------------------ analysis (seed = replicate)
def load_results(results_dir) -> dict:
    """``{"seeds": DataFrame, "episodes": DataFrame, "manifest": dict, "trajectories": {arm: dict}}``."""
    import pandas as pd

    res = pathlib.Path(results_dir)
    if not (res / "seeds.csv").is_file():
        raise FileNotFoundError(f"no active-SLAM results in {res} (seeds.csv missing)")
    trajectories = {}
    for p in sorted((res / "trajectories").glob("*.json")) if (res / "trajectories").is_dir() else []:
        arm = p.stem.rsplit("-seed", 1)[0]
        trajectories[arm] = json.loads(p.read_text())
    manifest = json.loads((res / "manifest.json").read_text()) if (res / "manifest.json").is_file() else {}
    return {"seeds": pd.read_csv(res / "seeds.csv"), "episodes": pd.read_csv(res / "episodes.csv"),
            "manifest": manifest, "trajectories": trajectories}


def seed_scores(seeds_df, arm: str, measure: str) -> np.ndarray:
    """The per-seed values ``[n_seeds]`` (each the mean of that seed's episodes) of one arm, seed order."""
    g = seeds_df[seeds_df["arm"] == arm].sort_values("seed")
    return g[measure].to_numpy(dtype=np.float64)


def arm_summary(seeds_df, measures=MEASURES, arms=ARMS, reps: int = 2000, rng=0) -> "pandas.DataFrame":
    """IQM across seeds with its stratified-bootstrap 95 % CI, per (measure, arm): columns
    ``measure, arm, iqm, lo, hi, n``."""
    import pandas as pd

    from trustnav_core.experiments.statistics import bootstrap_ci

    out = []
    for m in measures:
        for a in arms:
            x = seed_scores(seeds_df, a, m)
            if len(x) == 0:
                continue
            ci = bootstrap_ci(x, reps=reps, rng=rng)
            out.append({"measure": m, "arm": a, "iqm": ci["estimate"], "lo": ci["lo"], "hi": ci["hi"], "n": ci["n"]})
    return pd.DataFrame(out)


def arm_differences(seeds_df, measures=MEASURES, reference: str = "none", arms=ARMS, reps: int = 2000,
                    rng=0) -> "pandas.DataFrame":
    """IQM(arm) − IQM(reference) with a bootstrap CI (seeds of each arm resampled independently) and
    the probability of improvement P(arm > reference): columns ``measure, arm, diff, lo, hi, poi``."""
    import pandas as pd

    from trustnav_core.experiments.statistics import difference_ci, probability_of_improvement

    out = []
    for m in measures:
        y = seed_scores(seeds_df, reference, m)
        for a in arms:
            if a == reference:
                continue
            x = seed_scores(seeds_df, a, m)
            if len(x) == 0 or len(y) == 0:
                continue
            d = difference_ci(x, y, reps=reps, rng=rng)
            p = probability_of_improvement(x, y, reps=reps, rng=rng)
            out.append({"measure": m, "arm": a, "diff": d["estimate"], "lo": d["lo"], "hi": d["hi"], "poi": p["estimate"]})
    return pd.DataFrame(out)


def spot_check(results_dir, arm: str, seed: int | None = None, episodes: int | None = None) -> dict:
    """Re-evaluate the committed ``best.pt`` of (arm, seed) live on its first ``episodes`` test
    episodes and compare with the committed episode rows. Returns ``{"stored", "live", "max_abs_diff",
    "same_platform"}`` (DataFrames of :data:`MEASURES` and the largest absolute difference per measure):
    on the platform the results were made on the rows agree to round-off; elsewhere a float kernel may
    flip a near-tie action and the episodes drift apart, so compare within the seeds' spread."""
    import pandas as pd

    from trustnav_core.agents.checkpoint import load_agent
    from trustnav_core.manifest import same_platform

    data = load_results(results_dir)
    exp = data["manifest"].get("experiment", {})
    seed = int(exp.get("spot_seed", SPOT_SEED)) if seed is None else int(seed)
    stored = data["episodes"][(data["episodes"]["arm"] == arm) & (data["episodes"]["seed"] == seed)].sort_values("episode")
    if stored.empty:
        raise FileNotFoundError(f"no committed episodes of ({arm}, seed {seed}) in {results_dir}")
    n = len(stored) if episodes is None else min(int(episodes), len(stored))
    stored = stored.head(n)
    agent = load_agent(pathlib.Path(results_dir) / "runs" / f"{arm}-seed{seed}")
    kwargs = {"zeta": ARM_SETTINGS[arm]["zeta"], "fd_cov": FD_COV, "bonus": ARM_SETTINGS[arm]["bonus"]}
    live = pd.DataFrame(evaluate_slam(agent, kwargs, seed, n, int(exp.get("max_steps", EVAL_STEPS))))
    cols = list(MEASURES)
    diff = (live[cols].reset_index(drop=True) - stored[cols].reset_index(drop=True)).abs().max()
    return {"stored": stored[["episode", *cols]].reset_index(drop=True), "live": live[["episode", *cols]],
            "max_abs_diff": diff, "same_platform": same_platform(data["manifest"]) if data["manifest"] else False}


def spot_retrain(results_dir, arm: str, seed: int, runs_dir) -> dict:
    """Re-run one whole unit live — train (arm, seed) afresh into ``runs_dir`` and evaluate it — and
    compare its seed row with the committed one. Returns ``{"stored", "live", "max_abs_diff",
    "same_platform"}`` (Series over :data:`MEASURES`): identical on the platform of the manifest (training
    is deterministic there), otherwise a different policy within the arm's spread across seeds."""
    import pandas as pd

    from trustnav_core.manifest import same_platform

    data = load_results(results_dir)
    exp = data["manifest"].get("experiment") or FULL.to_dict()
    stored = data["seeds"][(data["seeds"]["arm"] == arm) & (data["seeds"]["seed"] == int(seed))]
    if stored.empty:
        raise FileNotFoundError(f"no committed unit ({arm}, seed {seed}) in {results_dir}")
    run = pathlib.Path(runs_dir) / f"{arm}-seed{seed}"
    if run.exists():
        raise FileExistsError(f"{run} exists: the spot check trains afresh into an empty folder")
    live = _unit((arm, int(seed), exp, str(runs_dir)))
    cols = list(MEASURES)
    live_s = pd.Series({m: float(live[m]) for m in cols})
    stored_s = stored.iloc[0][cols].astype(float)
    return {"stored": stored_s, "live": live_s, "max_abs_diff": (live_s - stored_s).abs(),
            "same_platform": same_platform(data["manifest"]) if data["manifest"] else False}


# ------------------------------------------------------------------------------ command line
def pd_frame(spot: dict) -> "pandas.DataFrame":
    """A spot check's stored, live and |difference| side by side (one row per measure)."""
    import pandas as pd

    return pd.DataFrame({"committed": spot["stored"], "live": spot["live"], "|diff|": spot["max_abs_diff"]})


def _seeds(text: str) -> list[int]:
    from trustnav_core.experiments.cli import parse_seeds as parse

    return parse(text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python studies/active_slam.py",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-9", help="training seeds, e.g. 0-9 or 0,3,5")
    parser.add_argument("--arms", nargs="+", default=list(ARMS), choices=list(ARMS))
    parser.add_argument("--runs", default="runs/active-slam", help="where the trained agents go (not committed)")
    parser.add_argument("--results", default="results/active-slam", help="the folder to commit")
    parser.add_argument("--agent", default=AGENT, choices=list(PAPER_AGENTS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--engine", default="local", choices=["local", "serial"])
    parser.add_argument("--episodes", type=int, default=EVAL_EPISODES, help="greedy test episodes per seed")
    parser.add_argument("--total-steps", type=int, default=TRAIN_OVERRIDES["total_steps"],
                        help="training env steps per unit (the pilot shortens it)")
    parser.add_argument("--pilot", action="store_true", help="label the results a pilot (a shortened run)")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument("--spot", metavar="ARM:SEED", default=None,
                        help="instead of running: re-train one committed unit live into --runs and compare it with "
                             "the committed row of --results (e.g. eq10:0)")
    args = parser.parse_args(argv)
    if args.spot:
        arm, seed = args.spot.split(":")
        r = spot_retrain(args.results, arm, int(seed), args.runs)
        print(pd_frame(r).to_string(float_format=lambda v: f"{v:.6g}"))
        print(f"same platform as the results: {r['same_platform']}; largest |live - committed| "
              f"{float(r['max_abs_diff'].max()):.3g}")
        return 0
    config = FULL.replace(agent=args.agent, seeds=tuple(_seeds(args.seeds)), arms=tuple(args.arms),
                          episodes=args.episodes, pilot=args.pilot,
                          train_overrides={**TRAIN_OVERRIDES, "total_steps": args.total_steps})
    t0 = time.perf_counter()
    run_active_slam(args.runs, args.results, config, workers=args.workers, engine=args.engine, progress=not args.quiet)
    export_results(args.runs, args.results, config, argv if argv is not None else sys.argv[1:],
                   time.perf_counter() - t0, args.workers)
    data = load_results(args.results)
    table = arm_summary(data["seeds"], measures=("landmarks", "area_m2", "info_gain", "pose_rmse_m", "collision",
                                                 "motion_return"), arms=config.arms, reps=1000)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
