"""A synthetic study folder with the decisive study's schema — for tests and for the placeholder.

Book chapter 9 builds from ``results/study/``; until that folder is committed (and in the tests,
always) it builds on a folder written by :func:`write_synthetic_study`. **Nothing in it is a
result**: returns are drawn from a made-up model (per-seed clean score, a drop proportional to the
level's rank times an arm's made-up sensitivity, episode noise), and its manifest says
``"synthetic": true`` so the chapter can say so loudly. The schema is exactly the study's:
``competence.csv`` (:data:`~trustnav_core.experiments.competence.COLUMNS`), ``sweep/results.csv``
(:data:`~trustnav_core.experiments.sweep.RESULT_COLUMNS`), ``anchors.json``, ``manifest.json``.
"""

from __future__ import annotations

import csv
import json
import pathlib

import numpy as np

__all__ = ["PLANNED_LEVELS", "SENSITIVITY", "write_synthetic_study"]

# the study's planned levels (the analysis never uses these: it reads levels from the data)
PLANNED_LEVELS = {"gaussian": (0.01, 0.05, 0.1, 0.2, 0.3, 0.5), "fgsm": (0.001, 0.01, 0.03, 0.1),
                  "fgsm-common": (0.01, 0.03, 0.1), "pgd-common": (0.01, 0.03)}
SENSITIVITY = {"trust-nav": 0.25, "det-nav": 0.45, "det-nav-gauss": 0.27}  # made-up drop at the strongest level


def write_synthetic_study(path, seeds: dict | int = 6, episodes: int = 10, levels: dict | None = None,
                          sensitivity: dict | None = None, max_steps: int = 500, rng=0) -> pathlib.Path:
    """Write a synthetic study folder at ``path``; returns it. ``seeds``: seeds per arm (an int for
    every arm, or ``{agent: n}``: a partial study); ``sensitivity``: ``{agent: mean drop of the
    normalised score at a kind's strongest level}`` (default :data:`SENSITIVITY`)."""
    from trustnav_core.experiments.competence import COLUMNS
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
