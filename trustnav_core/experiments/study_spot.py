"""Spot check of a committed study: re-run one (arm, seed, condition) live and compare with its rows.

Book chapter 9. The sweep stores one row per episode; a finished work unit's rows all carry the
same ``wall_s`` (the unit's seconds over its episodes), which identifies the unit — the lockstep
batch — an episode ran in. Episodes are seeded one by one (:mod:`trustnav_core.runtime.seeding`),
so re-running a condition's episodes alone gives the same trajectories **up to the float32
round-off of the batched forward, which depends on the batch** (and can, rarely, flip a near-tie
greedy action). Hence two modes of :func:`spot_check`:

- ``whole_unit=True``: re-run every run of the stored unit in one lockstep — the same batches — and
  expect the stored rows **bit for bit** where the platform matches the manifest
  (:func:`~trustnav_core.experiments.manifest.same_platform`);
- ``whole_unit=False`` (the book's, ≤ 30 s): re-run the condition's episodes alone and check the
  mean return against the condition's own spread (|z| ≤ 4 with z = Δmean / (sd √(2/n))), reporting
  how many episodes are bit-identical.
"""

from __future__ import annotations

import pathlib

import numpy as np

__all__ = ["TRAJECTORY_COLUMNS", "stored_unit", "spot_check"]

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
    """Re-run stored episodes of ``study`` (a :class:`~.study_analysis.Study`) from the committed
    checkpoint ``runs/<agent>-seed<seed>`` and compare. ``episodes``: re-run only the first few of
    the condition (quick builds; ignored with ``whole_unit``). Returns a dict: ``mode``, ``n``,
    ``identical`` (episodes equal in every :data:`TRAJECTORY_COLUMNS`), ``all_identical``,
    ``stored_mean``, ``rerun_mean``, ``max_abs_diff``, ``sd``, ``z``, ``same_platform``, ``wall_s``."""
    import time

    import torch

    from trustnav_core.agents import load_agent
    from trustnav_core.agents.checkpoint import checkpoint_file
    from trustnav_core.attacks import Perturbation
    from trustnav_core.experiments.manifest import same_platform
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
    import json

    path = study.path / "sweep" / "sweep.json"
    s = json.loads(path.read_text()) if path.is_file() else {}
    return {"max_steps": s.get("max_steps", study.anchors.get("max_steps")), "part": s.get("part", "all"),
            "clip": bool(s.get("clip", True)), "env_id": s.get("env_id", "trustnav/TurtleBot-v0")}
