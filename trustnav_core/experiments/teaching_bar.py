"""The teaching bar: train both agents over several seeds and evaluate them greedily (chapter 7).

``python -m trustnav_core.experiments.teaching_bar --seeds 0 1 2 --out DIR [--episodes 10] [--set KEY=VALUE]``

For each agent and seed: :func:`~trustnav_core.agents.ensure_trained` into ``DIR/<agent>-seed<k>``
(loads a finished run, resumes an interrupted one), then ``episodes`` greedy episodes of the full
1,500 steps on the default map (:func:`~trustnav_core.experiments.evaluate.evaluate_agent`, seed
1000 + k). A uniformly random policy is evaluated on the same episode seeds. Writes
``DIR/teaching_bar.csv`` (one row per agent and seed) and prints the summary table: greedy reward
mean ± std over seeds, the random policy's reward, the collision-free fraction, training wall time.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np

__all__ = ["run_teaching_bar", "summary_table", "main"]

EVAL_SEED = 1000  # evaluation seeds are EVAL_SEED + training seed


def run_teaching_bar(seeds=(0, 1, 2), out_dir="runs/teaching_bar", preset: str = "teaching", episodes: int = 10,
                     agents=("trust-nav", "det-nav"), overrides: dict | None = None, progress: bool = True):
    """Rows (list of dicts): one per agent and seed, plus one per seed for the random policy."""
    from trustnav_core.agents import RandomAgent, ensure_trained, read_metrics
    from trustnav_core.experiments.evaluate import evaluate_agent, summarise

    out = pathlib.Path(out_dir)
    rows = []
    for agent in agents:
        for seed in seeds:
            run_dir = out / f"{agent}-seed{seed}"
            t0 = time.perf_counter()
            trained = ensure_trained(agent, preset, seed, run_dir, overrides=overrides, progress=progress,
                                     on_mismatch="retrain")
            metrics = read_metrics(run_dir)
            ev = summarise(evaluate_agent(trained, episodes=episodes, seed=EVAL_SEED + seed))
            rows.append({"agent": agent, "seed": seed, "train_wall_s": float(metrics["wall_s"].iloc[-1]),
                         "train_steps": int(metrics["env_steps"].iloc[-1]), "train_episodes": len(metrics),
                         "eval_s": time.perf_counter() - t0, **ev})
            zeta = trained.config.zeta
    for seed in seeds:
        ev = summarise(evaluate_agent(RandomAgent(), episodes=episodes, seed=EVAL_SEED + seed,
                                      env_kwargs={"zeta": zeta}))
        rows.append({"agent": "random", "seed": seed, "train_wall_s": 0.0, "train_steps": 0, "train_episodes": 0,
                     "eval_s": 0.0, **ev})
    return rows


def summary_table(rows) -> "pandas.DataFrame":
    """Per agent: mean ± std over seeds of the per-seed mean greedy reward, steps, collision-free
    fraction and training wall time."""
    import pandas as pd

    df = pd.DataFrame(rows)
    out = []
    for agent, g in df.groupby("agent", sort=False):
        def ms(col, fmt="{:.1f}"):
            v = g[col].to_numpy(dtype=float)
            sd = v.std(ddof=1) if len(v) > 1 else 0.0
            return f"{fmt.format(v.mean())} ± {fmt.format(sd)}"

        out.append({"agent": agent, "seeds": len(g), "greedy reward": ms("reward_mean"),
                    "episode steps": ms("steps_mean", "{:.0f}"),
                    "collision-free fraction": ms("collision_free_fraction", "{:.2f}"),
                    "forward fraction": ms("forward_fraction_mean", "{:.2f}"),
                    "training wall time [s]": ms("train_wall_s", "{:.0f}")})
    return pd.DataFrame(out).set_index("agent")


def main(argv: list[str] | None = None) -> int:
    from trustnav_core.agents.presets import parse_overrides

    parser = argparse.ArgumentParser(prog="python -m trustnav_core.experiments.teaching_bar", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", required=True)
    parser.add_argument("--preset", default="teaching", choices=["smoke", "teaching", "paper"])
    parser.add_argument("--episodes", type=int, default=10, help="greedy evaluation episodes per seed")
    parser.add_argument("--agents", nargs="+", default=["trust-nav", "det-nav"], choices=["trust-nav", "det-nav"])
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    import pandas as pd

    rows = run_teaching_bar(args.seeds, args.out, args.preset, args.episodes, tuple(args.agents),
                            parse_overrides(args.overrides) or None)
    pd.DataFrame(rows).to_csv(pathlib.Path(args.out) / "teaching_bar.csv", index=False)
    print(summary_table(rows).to_markdown() if _has_tabulate() else summary_table(rows).to_string())
    return 0


def _has_tabulate() -> bool:
    import importlib.util

    return importlib.util.find_spec("tabulate") is not None


if __name__ == "__main__":
    raise SystemExit(main())
