"""Could another snapshot have made a failing run competent? Every validated snapshot of a run, gated.

Chapter 7b finds that the runs missing the competence criterion mostly kept a snapshot that drove in
all of its validation episodes, then drove in only 0.65–0.75 of the 20 test episodes. It names a
larger validation sample as the lever left in selection. That lever can only help if a run *has* a
competent snapshot. This tool measures whether it does: each (agent, seed) trains at the teaching
preset exactly as ``trustnav train`` does, keeping every validated snapshot
(``selection_rule.train_keeping_snapshots``: saving draws no random number, so the run is the plain
run), and every snapshot is then gated by the criterion on the same 20 test episodes. The result is
the best a selector could do on that run (the oracle), next to what the library's rule kept.

``--reference DIR`` (a committed study of the same preset, e.g. ``results/competence-amd``) checks
each retrained run against that study's run: metrics and validation rows equal bit for bit (only on
the study's platform and code), and the kept snapshot's test equal to the study's row. The tool
records both checks.

    python studies/snapshot_oracle.py runs/oracle det-nav:0 det-nav:12 det-nav:19 --workers 2 --reference results/competence-amd
    python studies/snapshot_oracle.py runs/oracle --export results/snapshot-oracle --reference results/competence-amd

Resumable: runs already in OUT/oracle.csv are skipped; an interrupted training resumes.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # trustnav_core from this checkout
sys.path.insert(0, str(ROOT / "studies"))  # selection_rule
from selection_rule import NO_TIEBREAK as TRAIN, done_units, run_units  # noqa: E402  (competence-teaching's failing runs, as they ran)


def unit(task: tuple) -> list[dict]:
    """Train one (agent, seed) keeping its snapshots and gate every one; one row per snapshot."""
    agent_name, seed, out, reference, preset, overrides, *gate = task  # gate: (episodes, max_steps) for smoke tests
    import pandas as pd

    from selection_rule import _snapshot, train_keeping_snapshots
    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.runfiles import run_differences
    from trustnav_core.experiments.study import evaluate_competence

    run = pathlib.Path(out) / f"{agent_name}-seed{seed}"
    wall = train_keeping_snapshots(agent_name, seed, run, preset, overrides)
    kept = int(load_checkpoint(run / "best.pt")["validation"]["env_steps"])
    same_run = ""
    if reference:
        ref = pathlib.Path(reference) / "runs" / run.name
        same_run = int(run_differences(run, ref) == []) if ref.is_dir() else ""
    rows = []
    for _, v in pd.read_csv(run / "validation.csv").iterrows():
        t0 = time.perf_counter()
        c = evaluate_competence(_snapshot(run, v["env_steps"]), seed, *gate)
        rows.append({"agent": agent_name, "seed": seed, "snapshot_env_steps": int(v["env_steps"]),
                     "kept": int(int(v["env_steps"]) == kept), "val_reward": float(v["val_reward"]),
                     "val_driving": float(v["val_driving"]), "val_collision_free": float(v["val_collision_free"]),
                     "driving": c["driving"], "collision_free": c["collision_free"], "competent": c["competent"],
                     "train_wall_s": round(wall, 1), "eval_s": round(time.perf_counter() - t0, 1),
                     "reproduces_reference_run": same_run})
    return rows


def export(out: pathlib.Path, results: pathlib.Path, reference: str | None, wall_s: float, workers: int) -> None:
    """``oracle.csv`` (every snapshot's gate), ``runs.csv`` (per run: kept against best), a manifest."""
    import pandas as pd

    from trustnav_core.agents.runfiles import resolve_config
    from trustnav_core.manifest import write_manifest

    table = pd.read_csv(out / "oracle.csv").sort_values(["agent", "seed", "snapshot_env_steps"])
    results.mkdir(parents=True, exist_ok=True)
    table.to_csv(results / "oracle.csv", index=False)
    runs = summarise(table, reference)
    runs.to_csv(results / "runs.csv", index=False)
    pairs = " ".join(f"{a}:{s}" for a, s in zip(runs.agent, runs.seed))
    write_manifest(results / "manifest.json",
                   command=f"python studies/snapshot_oracle.py {out} {pairs} --workers {workers}"
                           + (f" --reference {reference}" if reference else "")
                           + f" && python studies/snapshot_oracle.py {out} --export {results}"
                           + (f" --reference {reference}" if reference else ""),
                   configs={a: resolve_config(a, "teaching", TRAIN).to_dict() for a in sorted(set(runs.agent))},
                   wall_s=wall_s, threads=1, extra={"runs": pairs.split(), "reference": reference, "workers": workers})


def summarise(table, reference: str | None = None):
    """Per run: the kept snapshot's test, the best snapshot's, how many snapshots are competent, and
    (with ``reference``) whether the kept test equals the reference study's row."""
    import pandas as pd

    rows = []
    ref = pd.read_csv(pathlib.Path(reference) / "competence.csv").set_index(["agent", "seed"]) if reference else None
    for (agent, seed), g in table.groupby(["agent", "seed"]):
        kept = g[g["kept"] == 1].iloc[0]
        best = g.sort_values(["driving", "snapshot_env_steps"]).iloc[-1]
        row = {"agent": agent, "seed": int(seed), "snapshots": len(g), "kept_env_steps": int(kept["snapshot_env_steps"]),
               "kept_val_driving": kept["val_driving"], "kept_driving": kept["driving"],
               "best_env_steps": int(best["snapshot_env_steps"]), "best_driving": best["driving"],
               "competent_snapshots": int(g["competent"].sum()),
               "competent_and_val_drive_1": int(((g["competent"] == 1) & (g["val_driving"] == 1.0)).sum()),
               "val_drive_1": int((g["val_driving"] == 1.0).sum()),
               "reproduces_reference_run": kept["reproduces_reference_run"]}
        if ref is not None and (agent, seed) in ref.index:
            r = ref.loc[(agent, seed)]
            row["reference_driving"] = float(r["driving"])
            row["kept_equals_reference"] = int(int(r["best_val_env_steps"]) == row["kept_env_steps"]
                                               and float(r["driving"]) == float(kept["driving"]))
        rows.append(row)
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("runs", nargs="*", help="AGENT:SEED")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--reference", default=None)
    parser.add_argument("--export", default=None, metavar="RESULTS")
    parser.add_argument("--wall", type=float, default=0.0, help="with --export: the measured wall time [s]")
    parser.add_argument("--preset", default="teaching", help="(smoke tests) the preset the runs train with")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    if args.export:
        export(out, pathlib.Path(args.export), args.reference, args.wall, args.workers)
        return 0
    out.mkdir(parents=True, exist_ok=True)
    path = out / "oracle.csv"
    done = done_units(path)
    tasks = []
    for item in args.runs:
        agent, seed = item.split(":")
        if (agent, int(seed)) not in done:
            tasks.append((agent, int(seed), str(out), args.reference, args.preset, TRAIN))
    print(f"{len(tasks)} runs to train and gate snapshot by snapshot", flush=True)

    def describe(rows):
        kept = next(r for r in rows if r["kept"])
        return (f"kept {kept['driving']:.2f}, best {max(r['driving'] for r in rows):.2f}, "
                f"competent snapshots {sum(r['competent'] for r in rows)}/{len(rows)}")

    run_units(unit, path, tasks, args.workers, describe)
    return 0


if __name__ == "__main__":
    sys.exit(main())
