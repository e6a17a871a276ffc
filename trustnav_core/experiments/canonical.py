"""The canonical study (book chapter 9): five arms trained once, and the paper's claims decided on them.

The protocol — arms, seeds, evaluation, the claims C1–C7 with their tests and decision rules — was
written and committed before any of its agents was evaluated: ``results/canonical/PROTOCOL.md``.
This module is that protocol as data, and the commands that run it. Every phase is resumable and
skips what is done, so the study can be run, and committed, in parts:

1. **train** — every (arm, seed) of :data:`ARM_SEEDS` at the teaching preset (no overrides), then
   the competence gate (:func:`~trustnav_core.experiments.study.run_competence`), into a runs
   folder that is not committed;
2. **export** — each finished unit's policy file (the kept snapshot without its critic,
   :func:`~trustnav_core.agents.checkpoint.save_policy`), logs and gate rows into the results
   folder, with a manifest; the agents every later chapter reads are these files;
3. **pilot** — the control's seeds 0–4 on the band candidates (:data:`BAND_CANDIDATES`);
   :func:`band_levels` applies the pre-registered rule to its rows;
4. **anchor** — the uniform random policy on the sweep's clean episodes (the score's 0);
5. **sweep** — every exported unit under the primary conditions (:func:`primary_config`): LiDAR
   ranges only, zero-mean Gaussian noise, FGSM on each agent's own objective;
6. **secondary** — clipped noise on the ranges and clipped noise on the whole state
   (:data:`SECONDARY`) on the main arms' seeds 0–9;
7. **decomposition** — C4's mechanism on every exported Trust-Nav seed (:func:`run_decomposition`);
8. **audit** — exploratory, not a registered claim: chapter 10b's attack audit, FGSM against PGD,
   on every exported main-arm unit (:func:`run_audit`).

The sweeps evaluate the committed policy files themselves, so the checkpoint hashes their
``sweep.json`` records are those of the files in git.

``python -m trustnav_core.experiments.canonical --runs RUNS --results results/canonical --phases ...``
"""

from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys
import time

__all__ = ["committed_units", "rerun_differences", "SWEEPS", "EVAL_DIR", "expected_conditions", "export_sweeps", "MAIN_ARMS", "SAMPLING_ARMS", "ARM_SEEDS", "PRESET", "EPISODES", "EPISODE_STEPS", "TABLE2",
           "BAND_CANDIDATES", "BAND_RULE", "PILOT_ARM", "PILOT_SEEDS", "SECONDARY", "TRAINING_COMMIT",
           "pilot_config", "band_levels", "primary_config", "exported_units", "export_runs", "run_decomposition",
           "AUDIT_SETTINGS", "run_audit", "run_phases", "main"]

MAIN_ARMS = ("trust-nav", "det-nav", "det-nav-gauss")  # Trust-Nav, Det-Nav, the control
SAMPLING_ARMS = ("bbb", "mc-dropout")  # the sampling-based Bayesian baselines (C6)
ARM_SEEDS = {**{a: tuple(range(20)) for a in MAIN_ARMS}, **{a: tuple(range(10)) for a in SAMPLING_ARMS}}
PRESET = "teaching"  # chapter 7b's preset, no overrides
TRAINING_COMMIT = "cbafd73"  # the frozen code every unit trains with (PROTOCOL.md §1)
EPISODES = 20  # evaluation episodes per (arm, seed, condition): test starts of the evaluation seed
EPISODE_STEPS = 1500  # their length [steps] = the gate's (300 s at 5 Hz)
# Table 2's levels [normalised units]: Gaussian σ, FGSM ε
TABLE2 = {"gaussian": (1e-4, 1e-3, 0.1, 0.2, 0.3, 0.4, 0.5), "fgsm": (1e-4, 1e-3, 0.01, 0.05, 0.1)}
# levels where agents may still drive; a candidate joins when the pilot's control scores in BAND_RULE
BAND_CANDIDATES = {"gaussian": (0.01, 0.02, 0.05), "fgsm": (0.003, 0.02, 0.03)}
BAND_RULE = (0.2, 0.8)  # the control's median normalised score at the level must lie in [lo, hi]
PILOT_ARM, PILOT_SEEDS = "det-nav-gauss", tuple(range(5))
TRACE_MAX_LEVEL = 0.2  # C5's warning frames: clean and Gaussian σ ≤ 0.2


def _sweep(**changes):
    """A :class:`~trustnav_core.experiments.sweep.SweepConfig` with the study's episodes and
    perturbed part (the 360 ranges, zero-mean noise) and ``changes`` on top."""
    from trustnav_core.experiments.sweep import EVAL_SEED, SweepConfig

    base = dict(preset=PRESET, episodes=EPISODES, max_steps=EPISODE_STEPS, eval_seed=EVAL_SEED, part="ranges",
                clip=False, gaussian_levels=(), fgsm_levels=(), chunk=128)
    return SweepConfig(**{**base, **changes})


def pilot_config():
    """The pilot: the control's seeds 0–4, clean and at every band candidate (PROTOCOL.md §2)."""
    return _sweep(agents=(PILOT_ARM,), seeds=PILOT_SEEDS, gaussian_levels=BAND_CANDIDATES["gaussian"],
                  fgsm_levels=BAND_CANDIDATES["fgsm"])


def band_levels(pilot_dir, anchors: dict) -> dict[str, tuple[float, ...]]:
    """The rule applied to the pilot's rows: per kind, the candidates at which the control's median
    (over its pilot seeds) normalised score lies in :data:`BAND_RULE`. ``anchors``: the study's
    ``anchors.json`` (random and reference returns)."""
    import numpy as np

    from trustnav_core.experiments.sweep import read_results

    rows = read_results(pathlib.Path(pilot_dir) / "results.csv")
    lo, hi = anchors["random_return"], anchors["reference_return"]
    out = {}
    for kind, candidates in BAND_CANDIDATES.items():
        kept = []
        for level in candidates:
            per_seed = {}
            for r in rows:
                if r["perturbation"] == kind and np.isclose(r["level"], level):
                    per_seed.setdefault(r["train_seed"], []).append(r["reward"])
            if len(per_seed) != len(PILOT_SEEDS) or any(len(v) != EPISODES for v in per_seed.values()):
                raise ValueError(f"the pilot in {pilot_dir} is not complete at {kind} {level:g}: run the pilot phase")
            median = float(np.median([(np.mean(v) - lo) / (hi - lo) for v in per_seed.values()]))
            if BAND_RULE[0] <= median <= BAND_RULE[1]:
                kept.append(level)
        out[kind] = tuple(kept)
    return out


def primary_config(band: dict, arms=None, seeds=None):
    """The primary sweep: clean, Table 2's levels and the pilot's ``band`` levels of both kinds, on
    ``arms`` (default all five) × ``seeds`` (default each arm's; a sweep has one seed list, so the
    study runs one sweep per arm group). C5's frames are traced at clean and σ ≤ 0.2."""
    arms = tuple(arms or ARM_SEEDS)
    seeds = tuple(seeds if seeds is not None else sorted(set.intersection(*(set(ARM_SEEDS[a]) for a in arms))))
    gaussian = tuple(sorted(set(TABLE2["gaussian"]) | set(band.get("gaussian", ()))))
    fgsm = tuple(sorted(set(TABLE2["fgsm"]) | set(band.get("fgsm", ()))))
    trace = (("none", 0.0),) + tuple(("gaussian", x) for x in gaussian if x <= TRACE_MAX_LEVEL)
    return _sweep(agents=arms, seeds=seeds, gaussian_levels=gaussian, fgsm_levels=fgsm, trace_conditions=trace)


# secondary perturbations (PROTOCOL.md §2): the main arms' seeds 0–9, no clean rerun needed
SECONDARY = {
    "sweep-clip": dict(part="ranges", clip=True, gaussian_levels=(0.05, 0.1, 0.2, 0.5)),
    "sweep-all": dict(part="all", clip=True, gaussian_levels=(0.1, 0.5)),
}


def exported_units(results_dir) -> dict[str, tuple[int, ...]]:
    """``{arm: seeds}`` whose policy file the results folder holds."""
    from trustnav_core.agents.checkpoint import POLICY_FILE

    runs = pathlib.Path(results_dir) / "runs"
    out: dict[str, list[int]] = {}
    for arm, seeds in ARM_SEEDS.items():
        have = [s for s in seeds if (runs / f"{arm}-seed{s}" / POLICY_FILE).is_file()]
        if have:
            out[arm] = have
    return {a: tuple(s) for a, s in out.items()}


LOG_FILES = ("config.json", "run.json", "metrics.csv", "validation.csv", "tiebreak.csv")


def export_runs(runs_dir, results_dir, command: str, wall_s: float) -> list[str]:
    """Copy every gated unit of ``runs_dir`` into ``results_dir``: its policy file and logs
    (:data:`LOG_FILES`), the gate's rows (``competence.csv``, ``episodes.csv``) and a manifest of
    the training part (``manifest-training.json``). Refuses a unit that another code or config
    trained. Returns the units exported."""
    from trustnav_core.agents.checkpoint import save_policy
    from trustnav_core.manifest import write_manifest
    from trustnav_core.experiments.study import _configs_of_rows
    from trustnav_core.experiments.sweep import read_rows, write_rows
    from trustnav_core.records import RecordError, read_record

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    rows = [r for r in read_rows(runs / "competence.csv") if int(r["seed"]) in ARM_SEEDS.get(r["agent"], ())]
    codes = {r["source_sha256"] for r in rows}
    if len(codes) > 1:
        raise RecordError(f"{runs / 'competence.csv'} mixes rows of {len(codes)} codes ({sorted(codes)}): one study, one code")
    configs = _configs_of_rows(runs, rows)  # one config per arm, or refused
    names = []
    for r in rows:
        name = f"{r['agent']}-seed{r['seed']}"
        record = read_record(runs / name) or {}
        if record.get("source_sha256") not in codes or not record.get("reproducible"):
            raise RecordError(f"{runs / name / 'run.json'} was not trained by the study's code in the reproducibility mode ({record})")
        dest = res / "runs" / name
        dest.mkdir(parents=True, exist_ok=True)
        for f in LOG_FILES:
            if (runs / name / f).is_file():
                shutil.copy2(runs / name / f, dest / f)
        save_policy(runs / name, dest)
        names.append(name)
    episodes = [e for e in read_rows(runs / "episodes.csv") if f"{e['agent']}-seed{e['seed']}" in set(names)]
    for name, table in (("competence.csv", rows), ("episodes.csv", episodes)):
        if table:
            write_rows(res / name, list(table[0]), table)
    write_manifest(res / "manifest-training.json", command=command, configs=configs, wall_s=wall_s, threads=1,
                   extra={"training_commit": TRAINING_COMMIT, "trained_by": sorted(codes), "units": len(names),
                          # one core per unit: training plus the gate, as each unit's row measured it
                          "unit_wall_s": {a: sorted(float(r["eval_s"]) for r in rows if r["agent"] == a) for a in configs},
                          "arms": {a: sorted(int(r["seed"]) for r in rows if r["agent"] == a) for a in configs},
                          "protocol": "PROTOCOL.md"})
    return names


SWEEPS = ("pilot", "sweep", "sweep-clip", "sweep-all")  # the evaluation folders, under EVAL_DIR of the runs folder
EVAL_DIR = "evaluation"  # beside the trained runs: journals, frames and locks stay out of git


def expected_conditions(folder: str, band: dict | None) -> list[tuple[str, float]]:
    """The conditions every run of evaluation ``folder`` must have (``band``: the pilot's levels)."""
    if folder == "pilot":
        return pilot_config().conditions()
    if folder == "sweep":
        return primary_config(band or {}, MAIN_ARMS, (0,)).conditions()
    return _sweep(agents=MAIN_ARMS, seeds=(0,), clean=False, **SECONDARY[folder]).conditions()


def export_sweeps(eval_dir, results_dir, band: dict | None) -> dict[str, list[str]]:
    """Copy each evaluation folder's rows of the runs it has *finished* (every expected condition ×
    :data:`EPISODES` episodes) into ``results_dir/<folder>/results.csv`` with its ``sweep.json``
    (only those runs' checkpoint hashes), and C5's ``warning.csv`` from the main sweep's traces.
    A run still being evaluated is left out whole, so a committed part never holds half a run.
    Returns ``{folder: runs exported}``."""
    import numpy as np

    from trustnav_core.experiments.sweep import _write_all, complete_runs, read_results
    from trustnav_core.experiments.uncertainty import warning_table

    src, res = pathlib.Path(eval_dir), pathlib.Path(results_dir)
    out = {}
    for folder in SWEEPS:
        if not (src / folder / "results.csv").is_file() or (folder != "pilot" and band is None):
            continue
        want = {(k, float(x)) for k, x in expected_conditions(folder, band)}
        rows = read_results(src / folder / "results.csv")
        run_of = lambda r: f"{r['agent']}-seed{r['train_seed']}"  # noqa: E731
        wanted = [r for r in rows if (r["perturbation"], float(r["level"])) in want and r["episode"] < EPISODES]
        done = complete_runs(wanted, want, EPISODES)
        kept = [r for r in wanted if run_of(r) in set(done)]
        meta = json.loads((src / folder / "sweep.json").read_text())
        meta["checkpoints"] = {run: meta["checkpoints"][run] for run in done}
        (res / folder).mkdir(parents=True, exist_ok=True)
        _write_all(res / folder / "results.csv", sorted(kept, key=lambda r: (r["agent"], r["train_seed"], r["perturbation"],
                                                                                r["level"], r["episode"])))
        (res / folder / "sweep.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        out[folder] = done
        if folder == "sweep" and done:  # what load_study checks the rows against: these runs, every condition
            _write_study_manifest(res, meta, sorted(want, key=lambda c: (c[0] != "none", c)), done)
        if folder == "sweep" and (src / folder / "frames").is_dir():
            table = warning_table(src / folder, rows=kept)
            table = table[[f"{a}-seed{s}" in set(done) for a, s in zip(table["agent"], table["train_seed"])]]
            table.to_csv(res / "warning.csv", index=False, float_format=lambda x: repr(float(x)) if np.isfinite(x) else "nan")
    return out


def _write_study_manifest(res: pathlib.Path, meta: dict, conditions: list, runs: list[str]) -> None:
    """``manifest.json`` of the study folder as :func:`~trustnav_core.experiments.study.load_study`
    reads it: the training manifest's provenance plus the primary sweep's runs, conditions and episodes."""
    training = json.loads((res / "manifest-training.json").read_text())
    manifest = {**training, "sweep": {"checkpoints": {r: meta["checkpoints"][r] for r in runs}, "conditions": [list(c) for c in conditions],
                                      "episodes": EPISODES, "max_steps": meta.get("max_steps"), "eval_seed": meta.get("eval_seed"),
                                      "part": meta.get("part"), "clip": meta.get("clip"),
                                      "evaluated_by": meta.get("source_sha256")}}
    (res / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def run_decomposition(results_dir, seeds=None) -> pathlib.Path:
    """C4's mechanism on every exported Trust-Nav seed (PROTOCOL.md §3, C4): 200 clean states from
    the seed's greedy test episodes at the evaluation seed (every 10th frame), 8 draws per state at
    every Gaussian level of the primary sweep, the quantities of
    :func:`~trustnav_core.experiments.uncertainty.variance_decomposition`. Writes and returns
    ``decomposition.csv`` (rows of seeds already there are kept; a seed is added whole)."""
    import pandas as pd

    from trustnav_core.agents.checkpoint import load_agent
    from trustnav_core.experiments.evaluate import collect_states, default_env_kwargs
    from trustnav_core.experiments.sweep import EVAL_SEED
    from trustnav_core.experiments.uncertainty import (DECOMPOSITION_COLUMNS, DECOMPOSITION_EVERY,
                                                       DECOMPOSITION_STATES, variance_decomposition)

    res = pathlib.Path(results_dir)
    path = res / "decomposition.csv"
    old = pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=list(DECOMPOSITION_COLUMNS))
    levels = tuple(sorted(set(TABLE2["gaussian"]) | set(BAND_CANDIDATES["gaussian"])))
    frames = [old]
    for seed in (seeds if seeds is not None else exported_units(res).get("trust-nav", ())):
        if int(seed) in set(old["train_seed"].astype(int)):
            continue
        agent = load_agent(res / "runs" / f"trust-nav-seed{seed}")
        states = collect_states(agent, DECOMPOSITION_STATES, seed=EVAL_SEED, every=DECOMPOSITION_EVERY,
                                env_kwargs={"max_episode_steps": EPISODE_STEPS, **default_env_kwargs(agent)})
        frames.append(pd.DataFrame(variance_decomposition(agent, states, levels, draws=8, rng=int(seed), train_seed=int(seed))))
    out = pd.concat([f for f in frames if len(f)], ignore_index=True).sort_values(["train_seed", "level", "quantity"])
    tmp = path.with_suffix(".tmp")
    out.to_csv(tmp, index=False)
    tmp.replace(path)
    return path


def committed_units(results_dir, folder: str = "sweep") -> list[dict]:
    """The work units of a committed evaluation folder, rebuilt from its rows: every row of one unit
    carries that unit's ``wall_s`` (its seconds over its episodes), so the rows of an (arm, seed)
    grouped by it are the unit's runs, in the sweep's plan order (FGSM, then Gaussian, then clean;
    by level, then episode). Rows folded in from a killed unit's journal carry a wall time each and
    are not rebuilt. Each is a :func:`~trustnav_core.experiments.sweep.run_unit` task with
    its rows under ``"rows"`` and its env steps under ``"steps"``, cheapest first."""
    from trustnav_core.experiments.sweep import PLAN_ORDER, read_results

    res = pathlib.Path(results_dir)
    meta = json.loads((res / folder / "sweep.json").read_text())
    groups: dict[tuple, list[dict]] = {}
    for r in read_results(res / folder / "results.csv"):
        groups.setdefault((r["agent"], r["train_seed"], r["wall_s"]), []).append(r)
    units = []
    for (agent, seed, _), rows in groups.items():
        if len(rows) < 2:  # rows folded from a killed unit's journal: each has a wall time of its own
            continue
        rows.sort(key=lambda r: (PLAN_ORDER[r["perturbation"]], r["level"], r["episode"]))
        task = {"agent": agent, "train_seed": seed, "checkpoint": str(res / "runs" / f"{agent}-seed{seed}" / "policy.pt"),
                "part": meta["part"], "clip": meta.get("clip", True), "eval_seed": meta["eval_seed"],
                "max_steps": meta["max_steps"], "env_id": meta["env_id"], "eot_samples": meta.get("eot_samples", 1),
                "runs": [(r["perturbation"], float(r["level"]), r["episode"]) for r in rows],
                "rows": rows, "steps": sum(r["steps"] for r in rows)}
        units.append(task)
    return sorted(units, key=lambda u: u["steps"])


def rerun_differences(unit: dict) -> list[str]:
    """Evaluate a :func:`committed_units` unit again with the code running now and list the
    (perturbation, level, episode, column) cells that differ from the committed rows (every column
    but ``wall_s``); empty: bit for bit."""
    from trustnav_core.experiments.sweep import RESULT_COLUMNS, run_unit

    task = {k: v for k, v in unit.items() if k not in ("rows", "steps")}
    now = {(r["perturbation"], float(r["level"]), r["episode"]): r for r in run_unit(task)}
    diffs = []
    for old in unit["rows"]:
        key = (old["perturbation"], float(old["level"]), old["episode"])
        new = now.get(key)
        for c in RESULT_COLUMNS:
            if c == "wall_s":
                continue
            a, b = old[c], (new or {}).get(c)
            same = a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)  # NaN == NaN
            if not same:
                diffs.append(f"{key} {c}: {a!r} committed, {b!r} now")
    return diffs


AUDIT_SETTINGS = dict(frames=16, eps_values=(0.01, 0.03, 0.1), steps=10)  # chapter 10b's audit; the main arms sample nothing


def run_audit(results_dir, arms=MAIN_ARMS) -> pathlib.Path:
    """The attack audit of chapter 10b (:func:`~trustnav_core.experiments.evaluate.attack_audit`: FGSM
    against 10-step PGD at :data:`AUDIT_SETTINGS`) on every exported unit of ``arms``, on 16 states its
    greedy policy visits in the evaluation seed's episodes of :data:`EPISODE_STEPS` steps (every 5th
    frame). Exploratory, not a registered claim: it says whether FGSM, the attack of C2, is weak on
    these agents. Writes and returns ``audit.csv`` (one row per unit, attack and ε; units already
    there are kept, a unit is added whole)."""
    import pandas as pd

    from trustnav_core.agents.checkpoint import load_agent
    from trustnav_core.experiments.evaluate import audit_agents
    from trustnav_core.experiments.sweep import EVAL_SEED

    res = pathlib.Path(results_dir)
    path = res / "audit.csv"
    old = pd.read_csv(path) if path.is_file() else pd.DataFrame()
    done = set(zip(old["agent"], old["train_seed"].astype(int))) if len(old) else set()
    frames, have = [old], exported_units(res)
    for arm in arms:
        for seed in have.get(arm, ()):
            if (arm, int(seed)) in done:
                continue
            agent = {arm: load_agent(res / "runs" / f"{arm}-seed{seed}")}
            rows = audit_agents(agent, **AUDIT_SETTINGS, frame_seed=EVAL_SEED, every=5, max_episode_steps=EPISODE_STEPS)
            frames.append(rows.assign(train_seed=int(seed)))
    out = pd.concat([f for f in frames if len(f)], ignore_index=True).sort_values(["agent", "train_seed", "eps", "attack"])
    tmp = path.with_suffix(".tmp")
    out.to_csv(tmp, index=False, float_format="%.17g")
    tmp.replace(path)
    return path


def run_phases(runs_dir, results_dir, phases, *, workers: int = 2, engine: str = "local", progress: bool = True,
               argv=(), address: str | None = None) -> None:
    """Run the named phases in order (see the module docstring); each skips what is done. The
    evaluations run into ``runs_dir/evaluation/<folder>`` and ``export`` copies their finished runs."""
    from trustnav_core.experiments.study import run_competence, write_anchors
    from trustnav_core.experiments.sweep import checkpoint_paths, get_engine, run_sweep

    runs, res = pathlib.Path(runs_dir), pathlib.Path(results_dir)
    ev = runs / EVAL_DIR
    engine = get_engine(engine, workers, address)  # a Ray cluster at address, or local processes
    res.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    command = "python -m trustnav_core.experiments.canonical " + " ".join(argv)
    if "train" in phases:
        for arms, seeds in ((MAIN_ARMS, ARM_SEEDS[MAIN_ARMS[0]]), (SAMPLING_ARMS, ARM_SEEDS[SAMPLING_ARMS[0]])):
            run_competence(list(arms), list(seeds), runs, PRESET, None, workers, engine, progress)
    if "export" in phases:
        export_runs(runs, res, command, time.perf_counter() - t0)
    have = exported_units(res)
    anchors_path = res / "anchors.json"
    if "anchor" in phases:
        write_anchors(res, _sweep(agents=(PILOT_ARM,), seeds=(0,)))
    sweep = lambda cfg, folder: run_sweep(cfg, checkpoint_paths(res / "runs", cfg.agents, cfg.seeds), ev / folder,  # noqa: E731
                                          engine=engine, workers=workers, progress=progress)
    if "pilot" in phases:
        seeds = tuple(s for s in PILOT_SEEDS if s in have.get(PILOT_ARM, ()))  # those exported so far
        if seeds:
            sweep(pilot_config().replace(seeds=seeds), "pilot")
    pilot_done = set(PILOT_SEEDS) <= set(have.get(PILOT_ARM, ()))
    band = None
    if pilot_done and ((ev / "pilot" / "results.csv").is_file() or (res / "pilot" / "results.csv").is_file()):
        band = band_levels(ev / "pilot" if (ev / "pilot" / "results.csv").is_file() else res / "pilot",
                           json.loads(anchors_path.read_text()))
    if "sweep" in phases:
        if band is None:
            raise FileNotFoundError("the band levels need the pilot first (--phases pilot)")
        for arms in (MAIN_ARMS, SAMPLING_ARMS):
            # seed by seed: a seed's arms finish before the next seed starts (the sweep runs its
            # costliest units first), so a study stopped early holds whole seeds
            for seed in sorted(set.intersection(*(set(have.get(a, ())) for a in arms))):
                # one folder: both groups share conditions and episodes (PROTOCOL.md, amendment 2)
                sweep(primary_config(band, arms, (seed,)), "sweep")
    if "secondary" in phases:
        seeds = sorted(set.intersection(*(set(have.get(a, ())) for a in MAIN_ARMS)) & set(range(10)))
        for folder, changes in SECONDARY.items():
            if seeds:
                sweep(_sweep(agents=MAIN_ARMS, seeds=tuple(seeds), clean=False, **changes), folder)
    if "export" in phases and ev.is_dir():
        export_sweeps(ev, res, band)
        if band is not None:  # the rule's outcome, beside the pilot rows it follows from
            (res / "band.json").write_text(json.dumps({"rule": f"control's median normalised score over seeds "
                                                       f"{PILOT_SEEDS[0]}-{PILOT_SEEDS[-1]} in {list(BAND_RULE)}",
                                                       "candidates": BAND_CANDIDATES, "kept": band}, indent=2) + "\n")
    if "decomposition" in phases:
        run_decomposition(res)
    if "audit" in phases:
        run_audit(res)


PHASES = ("train", "export", "anchor", "pilot", "sweep", "secondary", "decomposition", "audit")


def main(argv: list[str] | None = None) -> int:
    from trustnav_core.cli_types import positive_int

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m trustnav_core.experiments.canonical", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="runs/canonical", help="where the agents train (not committed)")
    parser.add_argument("--results", default="results/canonical", help="the folder to commit")
    parser.add_argument("--phases", nargs="+", default=list(PHASES), choices=PHASES)
    parser.add_argument("--workers", type=positive_int, default=2)
    parser.add_argument("--engine", default="local", choices=("local", "serial", "ray"))
    parser.add_argument("--address", default=None, help="a running Ray cluster for --engine ray (HOST:6379, auto, "
                        "ray://HOST:10001); without it Ray starts locally")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    try:
        run_phases(args.runs, args.results, args.phases, workers=args.workers, engine=args.engine,
                   progress=not args.quiet, argv=argv, address=args.address)
    except (ValueError, FileNotFoundError) as err:
        print(f"canonical study: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
