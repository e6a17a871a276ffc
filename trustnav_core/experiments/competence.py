"""Competence: does a training seed learn to drive? The gate of every robustness comparison (book chapter 7).

**Criterion** (stated before the many-seed results): a trained agent is *competent* when its greedy
policy *drives* in at least :data:`CRITERION` = 80 % of :data:`EPISODES` = 20 clean episodes of
the full 1,500 steps, from start poses of the ``"test"`` split — start positions never used for
training or for validation (model selection) — with the episodes of stream ``"test"`` of the
training seed (:mod:`trustnav_core.runtime.seeding`). An episode *drives* when it ends without a
collision **and** the robot covered at least :data:`MIN_DISTANCE_M` = 30 m (half of the 60 m that
1,500 forward steps cover, and about one lap of the circuit, 31 m). The distance clause is there
because a policy that turns on the spot is collision-free too: a pilot seed did exactly that
(book chapter 7b). A seed that fails is reported, not
dropped: the competence rate over seeds, with its Wilson 95 % interval, is a result of its own.

``python -m trustnav_core.experiments.competence --agents trust-nav det-nav --seeds 0-19 --out DIR``
trains (or loads, or resumes) every (agent, seed) into ``DIR/<agent>-seed<k>``, evaluates it, and
appends one row per (agent, seed) to ``DIR/competence.csv`` as soon as it is known (a re-run skips
the rows already there). Workers run in parallel processes, one torch thread each.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time

import numpy as np

from trustnav_core.experiments.sweep import read_rows as _read  # a results CSV, or [] before the first row
from trustnav_core.registry import AGENT_NAMES, PAPER_AGENTS
from trustnav_core.runtime.episodes import MIN_DISTANCE_M, drives  # the "drives" clause, shared with validation

__all__ = ["CRITERION", "MIN_DISTANCE_M", "EPISODES", "test_episodes", "MAX_STEPS", "evaluate_competence", "run_competence", "wilson_interval",
           "competence_summary", "main"]

CRITERION = 0.8  # fraction of driving episodes a competent agent reaches
EPISODES = 20  # greedy test episodes per trained agent
MAX_STEPS = 1500  # their length [steps] (the env's limit, §4.1)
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
    from trustnav_core.experiments.manifest import config_hash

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


def competence_summary(rows) -> "pandas.DataFrame":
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


def _seeds(text: str) -> list[int]:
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
    """:func:`_seeds` as an argparse type (a usage error, not a traceback)."""
    try:
        return _seeds(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def main(argv: list[str] | None = None) -> int:
    from trustnav_core.agents.presets import PRESET_NAMES, parse_overrides
    from trustnav_core.cli_types import positive_int
    from trustnav_core.records import RecordError, require_writable

    parser = argparse.ArgumentParser(prog="python -m trustnav_core.experiments.competence",
                                     description=__doc__.splitlines()[0])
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
    args = parser.parse_args(argv)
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
            export_results(args.out, args.results, rows, argv if argv is not None else sys.argv[1:], time.perf_counter() - t0,
                           args.preset, overrides, args.keep_checkpoints, args.workers)
    except (ValueError, FileNotFoundError, RecordError) as err:
        print(f"competence: error: {err}", file=sys.stderr)
        return 2
    return 0


def _configs_of_rows(out: pathlib.Path, rows: list[dict]) -> dict:
    """Each agent's config as its rows' runs trained it (their ``config.json``), checked against the
    rows' ``config_sha256``: one config per agent, or a :class:`~trustnav_core.records.RecordError`."""
    import json

    from trustnav_core.agents.presets import TrainConfig
    from trustnav_core.experiments.manifest import config_hash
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
    import shutil

    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.experiments.manifest import write_manifest

    out, res = pathlib.Path(out_dir), pathlib.Path(results_dir)
    res.mkdir(parents=True, exist_ok=True)
    shutil.copy2(out / "competence.csv", res / "competence.csv")
    shutil.copy2(out / "episodes.csv", res / "episodes.csv")
    agents = sorted({r["agent"] for r in rows})
    for r in rows:
        name = f"{r['agent']}-seed{r['seed']}"
        (res / "runs" / name).mkdir(parents=True, exist_ok=True)
        # the snapshot load_agent reads (best.pt when the run validated) for the spot checks, and the
        # final checkpoint a chapter reuses the run from
        keep = sorted({checkpoint_file(out / name).name, "checkpoint.pt"}) if int(r["seed"]) in keep_seeds else []
        files = ["config.json", "metrics.csv", "validation.csv", "tiebreak.csv"] + keep
        for f in files:
            if (out / name / f).is_file():
                shutil.copy2(out / name / f, res / "runs" / name / f)
    configs = _configs_of_rows(out, rows)
    write_manifest(res / "manifest.json", command="python -m trustnav_core.experiments.competence " + " ".join(argv),
                   configs=configs, wall_s=wall_s,
                   extra={"criterion": {"driving_fraction": CRITERION, "min_distance_m": MIN_DISTANCE_M,
                                        "episodes": EPISODES, "max_steps": MAX_STEPS, "stream": "test"},
                          "workers": workers, "units": len(rows)},
                   threads=1)  # every unit runs single-threaded (train() and the engine's workers set it)


if __name__ == "__main__":
    raise SystemExit(main())
