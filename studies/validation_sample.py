"""Does a larger validation sample keep a competent snapshot? Two selection rules on fresh seeds.

Chapter 7b's snapshot oracle (``results/snapshot-oracle``) found that every failing Det-Nav run had
competent snapshots that had also driven all 6 validation episodes: the library's rule
(``select_on="driving"``: most validation episodes driven, then the mean reward) then kept a tied one
by reward, and it drove 0.55–0.75 of the 20 test episodes. Six episodes cannot tell 0.75 from 0.95.
This tool tests, on seeds that no decision so far has seen, whether more validation episodes can:

- ``kept``:   the library's rule on the run's own 6 validation episodes (``best.pt``);
- ``tie16``:  among the snapshots tied at the top of that rule (the most of the 6 episodes driven),
              the one that drives most of 16 validation episodes (the 6 plus episodes 6–15 of the
              same ``"validation"`` stream), then the higher 16-episode mean reward, then the later.
              In training this costs 10 more episodes per tied snapshot, once, at the end;
- ``drive16``: over every snapshot, the most of the 16 episodes driven, then reward, then the later:
              what ``eval_episodes=16`` would keep (episodes 0–5 in a batch of 6, 6–15 in one of 10;
              the batch size can, rarely, flip a near-tie greedy action: ``runtime.seeding``).

Each (agent, seed) trains at the teaching preset exactly as ``trustnav train`` does, keeping every
validated snapshot (``selection_rule.train_keeping_snapshots``: the run is the plain run). Episodes
6–15 are run only for snapshots that could still win ``drive16`` (6·d₆ + 10 ≥ the best count found so
far, d₆ the share of the 6 driven; the top tier always), so every rule's choice is exact. Each chosen
snapshot is then gated by the competence criterion (the 20 ``"test"`` episodes of the seed); a
snapshot two rules share is gated once. The validation episodes of the kept snapshot are re-run and
must reproduce its stored mean reward bit for bit.

    python studies/validation_sample.py runs/valsample 60-79 --workers 2
    python studies/validation_sample.py runs/valsample --export results/validation-sample --wall 6000

Resumable: (agent, seed) pairs in OUT/rules.csv are skipped, an interrupted training resumes. Seeds are
queued seed by seed, Trust-Nav then Det-Nav, so a stopped study has (nearly) as many seeds of each.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # trustnav_core from this checkout
sys.path.insert(0, str(ROOT / "studies"))  # selection_rule

EXTRA = 10  # validation episodes added to the run's own (episodes 6-15 of stream "validation")
RULES = ("kept", "tie16", "drive16")
# the runs keep the driving rule's snapshot, which the rules are compared with (the preset has since
# adopted tie16 as tiebreak_episodes=10)
from selection_rule import NO_TIEBREAK as TRAIN, done_units, run_units  # noqa: E402


def validation_rows(agent, cfg, seed: int, ks) -> list[dict]:
    """Greedy validation episodes ``ks`` of ``seed``, run as the training loop's ``validate`` runs them
    (the run's env settings, ``cfg.eval_max_steps`` steps, one lockstep batch of ``len(ks)``)."""
    import torch

    from trustnav_core.agents.training import training_env
    from trustnav_core.runtime import LockstepEnvs, episode_specs, greedy_decider, run_episodes

    envs = LockstepEnvs(lambda: training_env(cfg, cfg.eval_max_steps), len(ks))
    try:
        with torch.no_grad():
            return run_episodes(envs, greedy_decider(agent, with_variance=False), episode_specs(seed, "validation", ks))
    finally:
        envs.close()


def extend(val, driven_extra: dict, reward_extra: dict, n_own: int):
    """``val`` (validation.csv) with the 16-episode columns for the snapshots in ``driven_extra``
    (env_steps → episodes driven of the extra ones) and ``reward_extra`` (→ their summed reward)."""
    val = val.reset_index(drop=True).assign(order=lambda d: range(len(d)))
    own_driven = (val["val_driving"] * n_own).round().astype(int)
    val["extended"] = val["env_steps"].isin(driven_extra).astype(int)
    val["driven16"] = [own + driven_extra[s] if s in driven_extra else -1 for own, s in zip(own_driven, val["env_steps"])]
    val["reward16"] = [(r * n_own + reward_extra[s]) / (n_own + EXTRA) if s in reward_extra else float("nan")
                       for r, s in zip(val["val_reward"], val["env_steps"])]
    return val


def choose(val, rule: str):
    """The row of an :func:`extend`-ed validation table that ``rule`` keeps (see the module docstring)."""
    if rule == "kept":
        return val.sort_values(["val_driving", "val_reward", "order"]).iloc[-1]
    pool = val[val["val_driving"] == val["val_driving"].max()] if rule == "tie16" else val[val["extended"] == 1]
    return pool.sort_values(["driven16", "reward16", "order"]).iloc[-1]


def unit(task: tuple) -> list[dict]:
    """Train one (agent, seed) keeping its snapshots, extend the validation where a rule needs it,
    gate each rule's snapshot; one row per rule, and the run's extended validation table."""
    agent_name, seed, out, preset, overrides, *gate = task  # gate: (episodes, max_steps) for smoke tests
    import numpy as np
    import pandas as pd
    import torch

    from selection_rule import _snapshot, train_keeping_snapshots
    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.presets import TrainConfig
    from trustnav_core.experiments.study import evaluate_competence
    from trustnav_core.runtime.episodes import drives

    torch.set_num_threads(1)
    run = pathlib.Path(out) / f"{agent_name}-seed{seed}"
    train_wall = train_keeping_snapshots(agent_name, seed, run, preset, overrides)
    cfg = TrainConfig.from_dict(load_checkpoint(run / "checkpoint.pt")["config"])
    n_own = cfg.eval_episodes
    val = pd.read_csv(run / "validation.csv")
    kept_steps = int(load_checkpoint(run / "best.pt")["validation"]["env_steps"])
    base = extend(val, {}, {}, n_own)
    assert int(choose(base, "kept")["env_steps"]) == kept_steps, (agent_name, seed, kept_steps)

    t0 = time.perf_counter()
    again = validation_rows(_snapshot(run, kept_steps), cfg, seed, range(n_own))  # the kept snapshot's own episodes
    stored = float(base.loc[base["env_steps"] == kept_steps, "val_reward"].iloc[0])
    assert float(np.mean([r["reward"] for r in again])) == stored, (agent_name, seed, "validation does not reproduce")
    driven, rewards, best = {}, {}, -1
    top = base["val_driving"].max()
    for _, v in base.sort_values(["val_driving", "order"], ascending=False).iterrows():
        own = int(round(v["val_driving"] * n_own))
        if v["val_driving"] < top and own + EXTRA < best:
            continue  # cannot reach the best 16-episode count: drive16 cannot keep it, tie16 never looks
        rows = validation_rows(_snapshot(run, v["env_steps"]), cfg, seed, range(n_own, n_own + EXTRA))
        driven[v["env_steps"]] = int(sum(drives(r) for r in rows))
        rewards[v["env_steps"]] = float(sum(r["reward"] for r in rows))
        best = max(best, own + driven[v["env_steps"]])
    extra_s = time.perf_counter() - t0
    table = extend(val, driven, rewards, n_own).drop(columns="order")
    table.to_csv(run / "validation_extended.csv", index=False)
    table = table.assign(order=range(len(table)))

    gates, out_rows = {}, []
    for rule in RULES:
        v = choose(table, rule)
        steps = int(v["env_steps"])
        if steps not in gates:
            t1 = time.perf_counter()
            gates[steps] = (evaluate_competence(_snapshot(run, steps), seed, *gate), time.perf_counter() - t1)
        c, gate_s = gates[steps]
        out_rows.append({"agent": agent_name, "seed": seed, "rule": rule, "snapshot_env_steps": steps,
                         "same_as_kept": int(steps == kept_steps), "val_driving": float(v["val_driving"]),
                         "val_reward": float(v["val_reward"]), "driven16": int(v["driven16"]),
                         "reward16": float(v["reward16"]), "tied_at_top": int((table["val_driving"] == top).sum()),
                         "extended": int(table["extended"].sum()), "snapshots": len(table),
                         "driving": c["driving"], "collision_free": c["collision_free"], "competent": c["competent"],
                         "train_wall_s": round(train_wall, 1), "extra_validation_s": round(extra_s, 1),
                         "gate_s": round(gate_s, 1)})
    return out_rows


def summarise(rules):
    """Per agent and rule: competent runs of n (Wilson 95 %), runs whose snapshot the rule changed,
    and how those changed runs went (became competent / stopped being competent)."""
    import pandas as pd

    from trustnav_core.experiments.study import wilson_interval

    kept = rules[rules["rule"] == "kept"].set_index(["agent", "seed"])["competent"]
    out = []
    for (agent, rule), g in rules.groupby(["agent", "rule"], sort=False):
        g = g.set_index(["agent", "seed"])
        n, k = len(g), int(g["competent"].sum())
        lo, hi = wilson_interval(k, n)
        changed = g[g["same_as_kept"] == 0]
        out.append({"agent": agent, "rule": rule, "runs": n, "competent": k, "wilson_lo": lo, "wilson_hi": hi,
                    "changed": len(changed),
                    "gained": int(((changed["competent"] == 1) & (kept.loc[changed.index] == 0)).sum()),
                    "lost": int(((changed["competent"] == 0) & (kept.loc[changed.index] == 1)).sum()),
                    "driving_mean": float(g["driving"].mean())})
    return pd.DataFrame(out)


def export(out: pathlib.Path, results: pathlib.Path, wall_s: float, workers: int) -> None:
    """``rules.csv`` (every rule's gate), ``validation.csv`` (every run's extended validation),
    ``summary.csv`` and a manifest."""
    import pandas as pd

    from trustnav_core.agents.runfiles import resolve_config
    from trustnav_core.manifest import write_manifest

    rules = pd.read_csv(out / "rules.csv")
    rules["rule"] = pd.Categorical(rules["rule"], RULES)
    rules = rules.sort_values(["agent", "seed", "rule"]).astype({"rule": str})
    results.mkdir(parents=True, exist_ok=True)
    rules.to_csv(results / "rules.csv", index=False)
    pd.concat([pd.read_csv(out / f"{a}-seed{s}" / "validation_extended.csv").assign(agent=a, seed=s)
               for a, s in sorted(set(zip(rules.agent, rules.seed)))]).to_csv(results / "validation.csv", index=False)
    summarise(rules).to_csv(results / "summary.csv", index=False)
    seeds = sorted(set(int(s) for s in rules.seed))
    write_manifest(results / "manifest.json",
                   command=f"python studies/validation_sample.py {out} {seeds[0]}-{seeds[-1]} --workers {workers}"
                           f" && python studies/validation_sample.py {out} --export {results} --wall {wall_s:.0f}",
                   configs={a: resolve_config(a, "teaching", TRAIN).to_dict() for a in sorted(set(rules.agent))},
                   wall_s=wall_s, threads=1, extra={"seeds": seeds, "rules": list(RULES), "extra_episodes": EXTRA,
                                                     "workers": workers})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("seeds", nargs="?", help="LO-HI, both agents")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--export", default=None, metavar="RESULTS")
    parser.add_argument("--wall", type=float, default=0.0, help="with --export: the measured wall time [s]")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    if args.export:
        export(out, pathlib.Path(args.export), args.wall, args.workers)
        return 0
    lo, hi = (int(x) for x in args.seeds.split("-"))
    out.mkdir(parents=True, exist_ok=True)
    path = out / "rules.csv"
    done = done_units(path)
    tasks = [(a, s, str(out), "teaching", TRAIN) for s in range(lo, hi + 1) for a in ("trust-nav", "det-nav")
             if (a, s) not in done]
    print(f"{len(tasks)} runs to train, validate further and gate", flush=True)
    run_units(unit, path, tasks, args.workers,
              lambda rows: " ".join(f"{r['rule']}={r['driving']:.2f}@{r['snapshot_env_steps']}" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
