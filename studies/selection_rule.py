"""Does the snapshot-selection rule decide competence? (book chapter 7b, "Which snapshot training keeps")

Each (agent, seed) trains at the teaching preset exactly as the library does (the only addition: every
validated snapshot is also written to snapshots/<env_steps>.pt; saving touches no RNG, so best.pt and
every training file are those of a plain run). Then three snapshots are gated by the competence
criterion on the same 20 test episodes:

- reward: the library's rule when this test ran, best.pt (highest mean validation reward, ties to the
          later); the runs train with select_on="reward" (TRAIN below) so that best.pt is still it;
- cf:     highest validation collision-free fraction, ties by reward, then the later;
- drive:  highest fraction of validation episodes that drive as the criterion asks (no collision,
          at least 30 m), then reward, then the later — the rule the teaching preset has adopted
          since (select_on="driving"): a second phase re-runs each kept snapshot's validation
          episodes, since validation.csv recorded collisions but not distance when this ran;
- last:   the last state.

Resumable: finished (agent, seed) rows in OUT/selection.csv are skipped; training resumes from
checkpoint.pt. Book chapter 7b reads the committed result, ``results/selection-rule/``:

    python studies/selection_rule.py runs/selection-rule 40-59 2          # train and gate (2 workers)
    python studies/selection_rule.py runs/selection-rule 40-59 2 --drive  # then the "drive" rule
    python studies/selection_rule.py runs/selection-rule --export results/selection-rule WALL_S

Seeds 40-59 are fresh: no decision of the teaching preset, nor the idea of this rule, saw them (the
rule was suggested by the validation rows of seeds 0-39). ``SEL_PRESET`` and ``SEL_OVERRIDES`` (JSON)
replace the teaching preset in smoke tests.
"""

import concurrent.futures
import csv
import json
import os
import multiprocessing as mp
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))  # trustnav_core from this checkout

COLUMNS = ("agent", "seed", "rule", "snapshot_env_steps", "val_reward", "val_collision_free", "same_as_reward",
           "driving", "collision_free", "distance_mean", "reward_mean", "competent", "train_wall_s", "eval_s")


# The tools that retrain runs of the teaching preset as it was before the tie-break (tiebreak_episodes=10,
# the teaching-preset appendix, "The tie-break") train without it: these overrides, and TRAIN's below.
NO_TIEBREAK = {"tiebreak_episodes": 0}
# best.pt by mean validation reward: the library's rule when this test ran (the teaching preset has
# since adopted select_on="driving", the "drive" rule below, from this test's result)
TRAIN = {**NO_TIEBREAK, "select_on": "reward"}


def pick(val, rule: str):
    """The row of ``validation.csv`` (a DataFrame) that ``rule`` keeps: "reward" (the library's: highest
    mean validation reward, ties to the later), "cf" (highest collision-free fraction, then reward,
    then the later) or "drive" (highest fraction of validation episodes that drive as the criterion
    asks — no collision and at least 30 m — then reward, then the later; needs ``val_driving``)."""
    keys = {"reward": ["val_reward", "order"], "cf": ["val_collision_free", "val_reward", "order"],
            "drive": ["val_driving", "val_reward", "order"]}[rule]
    return val.reset_index(drop=True).assign(order=lambda d: range(len(d))).sort_values(keys).iloc[-1]


def _gate(agent_name: str, seed: int, rule: str, agent, steps: int, val_reward, val_cf, same_as_reward: bool,
          train_wall) -> dict:
    """One row of selection.csv: ``agent`` (the snapshot ``rule`` keeps) gated by the criterion."""
    from trustnav_core.experiments.study import evaluate_competence, test_episodes

    t1 = time.perf_counter()
    c = evaluate_competence(agent, seed, rows=test_episodes(agent, seed))
    return {"agent": agent_name, "seed": seed, "rule": rule, "snapshot_env_steps": steps, "val_reward": val_reward,
            "val_collision_free": val_cf, "same_as_reward": int(same_as_reward), "driving": c["driving"],
            "collision_free": c["collision_free"], "distance_mean": c["distance_mean"], "reward_mean": c["reward_mean"],
            "competent": c["competent"], "train_wall_s": train_wall, "eval_s": round(time.perf_counter() - t1, 1)}


def _snapshot(run: pathlib.Path, env_steps):
    from trustnav_core.agents.checkpoint import load_agent

    return load_agent(run / "snapshots" / str(int(env_steps)) / "best.pt")


def train_keeping_snapshots(agent_name: str, seed: int, run: pathlib.Path, preset: str, overrides: dict) -> float:
    """Train (or resume, or find finished) the run ``run`` exactly as ``trustnav train`` would, with
    every validated snapshot also written to ``run/snapshots/<env_steps>/best.pt``; its wall time [s]."""
    import torch

    from trustnav_core.agents import training
    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.runfiles import save_best

    torch.set_num_threads(1)
    orig = training._Run._validate

    def _validate(self, val_envs):
        orig(self, val_envs)
        row = self.validations[-1]
        snap = self.out / "snapshots" / str(row["env_steps"])
        snap.mkdir(parents=True, exist_ok=True)
        save_best(snap, self.agent, self.cfg, self.seed, {"reward": row["val_reward"], "driving": row["val_driving"], "env_steps": row["env_steps"]})

    ckpt = run / "checkpoint.pt"
    if not (ckpt.exists() and load_checkpoint(ckpt).get("finished")):
        training._Run._validate = _validate
        try:
            training.train(agent_name, preset, seed, run, resume=ckpt.exists(), progress=False, overrides=overrides)
        finally:
            training._Run._validate = orig
    return float(load_checkpoint(ckpt)["wall_s"])


def unit(task):
    agent_name, seed, out = task
    import pandas as pd

    from trustnav_core.agents.checkpoint import load_agent, load_checkpoint

    run = pathlib.Path(out) / f"{agent_name}-seed{seed}"
    ckpt = run / "checkpoint.pt"
    train_wall = train_keeping_snapshots(agent_name, seed, run, os.environ.get("SEL_PRESET", "teaching"),
                                         {**TRAIN, **json.loads(os.environ.get("SEL_OVERRIDES", "{}"))})
    val = pd.read_csv(run / "validation.csv")
    best_reward, best_cf = pick(val, "reward"), pick(val, "cf")
    best_pt = load_checkpoint(run / "best.pt")["validation"]["env_steps"]
    assert int(best_reward.env_steps) == int(best_pt), (agent_name, seed, best_reward.env_steps, best_pt)
    wall = round(train_wall, 1)
    kept = _gate(agent_name, seed, "reward", _snapshot(run, best_reward.env_steps), int(best_reward.env_steps),
                 float(best_reward.val_reward), float(best_reward.val_collision_free), True, wall)
    if int(best_cf.env_steps) == int(best_reward.env_steps):
        cf = {**kept, "rule": "cf"}  # the same snapshot: the same test episodes
    else:
        cf = _gate(agent_name, seed, "cf", _snapshot(run, best_cf.env_steps), int(best_cf.env_steps),
                   float(best_cf.val_reward), float(best_cf.val_collision_free), False, wall)
    last = _gate(agent_name, seed, "last", load_agent(run, which="last"), int(load_checkpoint(ckpt)["env_steps"]),
                 "", "", False, wall)
    return [kept, cf, last]


def drive_unit(task):
    """The "drive" rule for a finished run: every kept snapshot's validation episodes re-run (the same
    episodes as in training: their mean reward must equal validation.csv's, bit for bit) to learn how
    far each episode drove, then the chosen snapshot gated like the others. One row."""
    agent_name, seed, out = task
    import numpy as np
    import pandas as pd
    import torch

    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.presets import TrainConfig
    from trustnav_core.agents.training import validate
    from trustnav_core.runtime.episodes import drives

    torch.set_num_threads(1)
    run = pathlib.Path(out) / f"{agent_name}-seed{seed}"
    cfg = TrainConfig.from_dict(load_checkpoint(run / "checkpoint.pt")["config"])  # the config the run trained with
    val = pd.read_csv(run / "validation.csv")
    driving = []
    for steps, reward in zip(val["env_steps"], val["val_reward"]):
        rows = validate(_snapshot(run, steps), cfg, seed, results=True)
        again = float(np.mean([r["reward"] for r in rows]))
        assert again == reward, (agent_name, seed, int(steps), again, reward)
        driving.append(float(np.mean([drives(r) for r in rows])))
    val["val_driving"] = driving
    val.to_csv(run / "validation_driving.csv", index=False)
    sel = pick(val, "drive")
    return [_gate(agent_name, seed, "drive", _snapshot(run, sel.env_steps), int(sel.env_steps), float(sel.val_reward),
                  float(sel.val_collision_free), int(sel.env_steps) == int(pick(val, "reward").env_steps), "")]


def export(runs: pathlib.Path, results: pathlib.Path, wall_s: float) -> None:
    """The committed result: every rule's gate row, every run's validation rows, and a manifest."""
    import pandas as pd

    from trustnav_core.agents.runfiles import resolve_config
    from trustnav_core.manifest import write_manifest

    results.mkdir(parents=True, exist_ok=True)
    parts = [pd.read_csv(runs / name) for name in ("selection.csv", "drive.csv") if (runs / name).exists()]
    table = pd.concat(parts).sort_values(["agent", "seed", "rule"])
    table.to_csv(results / "selection.csv", index=False)
    val = [pd.read_csv(next(runs / f"{a}-seed{s}" / name for name in ("validation_driving.csv", "validation.csv")
                            if (runs / f"{a}-seed{s}" / name).exists())).assign(agent=a, seed=s)
           for a, s in sorted(set(zip(table.agent, table.seed)))]
    pd.concat(val).to_csv(results / "validation.csv", index=False)
    agents = sorted(set(table.agent))
    seeds = sorted(set(int(s) for s in table.seed))
    write_manifest(results / "manifest.json", command=f"python studies/selection_rule.py {runs} {seeds[0]}-{seeds[-1]} 2"
                   f" && python studies/selection_rule.py {runs} {seeds[0]}-{seeds[-1]} 2 --drive"
                   f" && python studies/selection_rule.py {runs} --export {results} {wall_s:.0f}",
                   configs={a: resolve_config(a, "teaching", TRAIN).to_dict() for a in agents}, wall_s=wall_s,
                   threads=1, extra={"seeds": seeds, "rules": sorted(set(table["rule"])), "workers": 2})


def run_units(fn, path: pathlib.Path, tasks: list, workers: int, describe, columns=None) -> None:
    """Run ``fn`` on every task in ``workers`` spawned processes and append each one's rows to the CSV
    ``path`` as it finishes (a header when the file is new: ``columns``, else the first rows' keys);
    ``describe(rows)`` is printed beside the task's (agent, seed). The three snapshot studies share it."""
    new = not path.exists()
    with path.open("a", newline="") as f, concurrent.futures.ProcessPoolExecutor(
            workers, mp_context=mp.get_context("spawn")) as pool:
        writer = None
        futures = {pool.submit(fn, t): t for t in tasks}
        for fut in concurrent.futures.as_completed(futures):
            rows = fut.result()
            if writer is None:
                writer = csv.DictWriter(f, list(columns or rows[0]))
                if new:
                    writer.writeheader()
            writer.writerows(rows)
            f.flush()
            print(time.strftime("%H:%M:%S"), futures[fut][:2], describe(rows), flush=True)


def _phase(fn, path: pathlib.Path, tasks: list, workers: int) -> None:
    """Run ``fn`` on every task in ``workers`` processes, appending its rows to ``path`` as they come."""
    print(f"{path.name}: {len(tasks)} units to run", flush=True)
    run_units(fn, path, tasks, workers, lambda rows: " ".join(f"{r['rule']}={r['driving']:.2f}" for r in rows), COLUMNS)


def done_units(path: pathlib.Path) -> set:
    """``{(agent, seed)}`` of the rows already in the CSV ``path`` (empty when there is none)."""
    if not path.exists():
        return set()
    with path.open() as f:
        return {(r["agent"], int(r["seed"])) for r in csv.DictReader(f)}


def main():
    if "--export" in sys.argv:
        runs, _, results, wall = sys.argv[1:5]
        export(pathlib.Path(runs), pathlib.Path(results), float(wall))
        return
    out, seeds, workers = pathlib.Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    lo, hi = (int(x) for x in seeds.split("-"))
    out.mkdir(parents=True, exist_ok=True)
    units = [(a, s) for s in range(lo, hi + 1) for a in ("trust-nav", "det-nav")]
    if "--drive" in sys.argv:  # the "drive" rule, for the runs the first phase finished
        trained, done = done_units(out / "selection.csv"), done_units(out / "drive.csv")
        _phase(drive_unit, out / "drive.csv", [(a, s, str(out)) for a, s in units if (a, s) in trained - done], workers)
    else:
        done = done_units(out / "selection.csv")
        _phase(unit, out / "selection.csv", [(a, s, str(out)) for a, s in units if (a, s) not in done], workers)


if __name__ == "__main__":
    main()
