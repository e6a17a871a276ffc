"""``reproduce``: train both agents, run the sweep, write every table and figure — one call.

Book chapter 9. ``reproduce("teaching", "DIR")`` (or ``trustnav reproduce --preset teaching --out DIR``):

1. **train** Trust-Nav and Det-Nav for every training seed of the sweep preset with
   :func:`~trustnav_core.agents.ensure_trained` into ``DIR/runs/<agent>-seed<k>/`` (a finished
   run is loaded, an interrupted one resumed), the trainings side by side on the engine;
2. **sweep** (:func:`~trustnav_core.experiments.sweep.run_sweep`) into ``DIR/sweep/results.csv``;
3. **tables** (:func:`~trustnav_core.experiments.tables.write_tables`) into ``DIR/tables/``;
4. **figures** (:func:`~trustnav_core.experiments.figures.write_figures`) into ``DIR/figures/``;
5. ``DIR/REPORT.md``: the sizes, the tables, the relative drops beside the paper's, the Wilcoxon
   results and the wall time of each stage (``DIR/timings.json``).

Every stage is resumable, so re-running the same command after a kill finishes the job and a
re-run of a finished job only rewrites the tables, figures and report.
"""

from __future__ import annotations

import json
import pathlib
import time

__all__ = ["reproduce", "train_task"]


def train_task(task: dict) -> str:
    """Engine task: ``ensure_trained(agent, preset, seed, out_dir)``; returns the checkpoint path."""
    from trustnav_core.experiments.runs import ensure_trained

    ensure_trained(task["agent"], task["preset"], task["seed"], task["out_dir"], progress=False,
                   on_mismatch=task.get("on_mismatch", "error"))
    return str(pathlib.Path(task["out_dir"]) / "checkpoint.pt")


def _finished(run: pathlib.Path) -> bool:
    from trustnav_core.agents import CheckpointError, load_checkpoint

    try:
        return bool(load_checkpoint(run / "checkpoint.pt").get("finished"))
    except (FileNotFoundError, CheckpointError):
        return False


def reproduce(preset: str = "teaching", out_dir="reproduce", *, seeds=None, episodes: int | None = None,
              max_steps: int | None = None, engine="local", workers: int | None = None, runs_dir=None,
              progress: bool = True, on_mismatch: str = "error", log=print) -> dict:
    """Train, sweep, tabulate, plot (see the module docstring). Returns a dict of output paths and
    ``timings`` (seconds per stage). ``seeds``/``episodes``/``max_steps`` override the sweep preset."""
    from tqdm import tqdm  # the text bar: tqdm.auto warns in kernels without ipywidgets

    from trustnav_core.agents import read_metrics
    from trustnav_core.experiments.engine import get_engine
    from trustnav_core.experiments.figures import write_figures
    from trustnav_core.experiments.sweep import checkpoint_paths, get_sweep_preset, run_sweep
    from trustnav_core.experiments.tables import first_significant, wilcoxon_variance, write_tables

    changes = {k: v for k, v in (("seeds", tuple(seeds) if seeds is not None else None), ("episodes", episodes),
                                 ("max_steps", max_steps)) if v is not None}
    config = get_sweep_preset(preset, **changes)
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = pathlib.Path(runs_dir) if runs_dir is not None else out / "runs"
    eng = get_engine(engine, workers)
    timings = {}
    log(f"reproduce --preset {preset}: {len(config.agents)} agents × {len(config.seeds)} training seeds "
        f"{list(config.seeds)}, {len(config.conditions())} conditions × {config.episodes} episodes "
        f"(max {config.max_steps or 1500} steps), engine {eng.name} with {eng.workers} worker(s) → {out}")

    # 1. train (the longer Trust-Nav runs first)
    t0 = time.perf_counter()
    tasks = [{"agent": a, "preset": config.preset, "seed": s, "out_dir": str(runs / f"{a}-seed{s}"),
              "on_mismatch": on_mismatch} for a in config.agents for s in config.seeds]
    todo = [t for t in tasks if not _finished(pathlib.Path(t["out_dir"]))]
    with tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc="training", unit="run", disable=not progress) as bar:
        for task, _ in eng.map(train_task, todo):
            bar.update(1)
            bar.set_postfix_str(f"{task['agent']} seed {task['seed']}")
    timings["train_s"] = time.perf_counter() - t0

    # 2. sweep
    t0 = time.perf_counter()
    df = run_sweep(config, checkpoint_paths(runs, config.agents, config.seeds), out / "sweep", engine=eng,
                   progress=progress, on_mismatch=on_mismatch)
    timings["sweep_s"] = time.perf_counter() - t0

    # 3–4. tables and figures
    t0 = time.perf_counter()
    tables = write_tables(df, out / "tables")
    metrics = {(a, s): read_metrics(runs / f"{a}-seed{s}") for a in config.agents for s in config.seeds}
    figures = write_figures(df, out / "figures", metrics)
    timings["tables_figures_s"] = time.perf_counter() - t0
    wx = wilcoxon_variance(df)
    report = out / "REPORT.md"
    report.write_text(_report(preset, config, tables, figures, first_significant(wx), timings, out))
    (out / "timings.json").write_text(json.dumps(timings, indent=2) + "\n")
    log(f"done in {sum(timings.values()):.0f} s (train {timings['train_s']:.0f} s, sweep {timings['sweep_s']:.0f} s, "
        f"tables and figures {timings['tables_figures_s']:.0f} s); report: {report}")
    return {"results": out / "sweep" / "results.csv", "tables": tables, "figures": figures, "report": report,
            "timings": timings, "runs": runs}


def _report(preset, config, tables, figures, first_sig, timings, out) -> str:
    rel = lambda p: pathlib.Path(p).relative_to(out).as_posix()  # noqa: E731
    lines = [f"# Robustness study, preset `{preset}`", "",
             f"Agents: {', '.join(config.agents)}; training preset `{config.preset}`, seeds {list(config.seeds)}; "
             f"{config.episodes} evaluation episodes per condition and seed (evaluation seed {config.eval_seed}, "
             f"episodes of at most {config.max_steps or 1500} steps); perturbed part of the state: `{config.part}`.", "",
             "Wall time [s]: " + ", ".join(f"{k[:-2]} {v:.0f}" for k, v in timings.items()), "",
             "## Table 3 (Gaussian noise; mean ± std over episodes)", "", pathlib.Path(tables["table3_md"]).read_text(),
             "## Table 4 (FGSM; mean ± std over episodes)", "", pathlib.Path(tables["table4_md"]).read_text(),
             "## Relative change of the reward from the lowest to the highest level", "",
             pathlib.Path(tables["drops_md"]).read_text(),
             "## Wilcoxon signed-rank test of the action variance against the clean condition", ""]
    for (agent, pert), level in sorted(first_sig.items()):
        lines.append(f"- {agent}, {pert}: first significant level (p < 0.01): {level if level is not None else 'none'}")
    lines += ["", pathlib.Path(tables["wilcoxon_md"]).read_text(), "## Figures", ""]
    lines += [f"- ![{name}]({rel(p)})" for name, p in figures.items()]
    return "\n".join(lines) + "\n"
