"""studies/validation_sample.py (book chapter 7b, "A larger validation sample"): every rule keeps the
snapshot it says, the pruning skips only snapshots that cannot win, and the run is a plain run."""

from __future__ import annotations

import math

import pandas as pd
import pytest
from book_fixtures import load_tool

DRIVE_M = 0.3
EXTRA = 3  # extra validation episodes (the study: 10), few enough for the bound to prune
SMOKE = {"eval_every": 16, "eval_episodes": 3, "eval_max_steps": 30, "select_on": "driving"}


@pytest.mark.parametrize("seed", [3, 5])  # 3: tie16 keeps another snapshot than the library; 5: the bound prunes
def test_rules_keep_what_they_say_on_exact_sixteen_episode_counts(tmp_path, monkeypatch, seed):
    from trustnav_core.agents import training
    from trustnav_core.agents.checkpoint import load_agent, load_checkpoint
    from trustnav_core.agents.presets import TrainConfig
    from trustnav_core.agents.runfiles import run_differences
    from trustnav_core.runtime.episodes import drives

    from trustnav_core.agents import presets
    from trustnav_core.runtime import episodes

    # 30-step smoke episodes never cover 30 m: a shorter "drive" so that the snapshots' counts differ
    monkeypatch.setattr(episodes, "MIN_DISTANCE_M", DRIVE_M)
    monkeypatch.setattr(presets, "MIN_DISTANCE_M", DRIVE_M)
    tool = load_tool("validation_sample")
    monkeypatch.setattr(tool, "EXTRA", EXTRA)
    original = training._Run._validate
    try:
        rows = {r["rule"]: r for r in tool.unit(("det-nav", seed, str(tmp_path / "vs"), "smoke", SMOKE, 3, 30))}
    finally:
        training._Run._validate = original
    run = tmp_path / "vs" / f"det-nav-seed{seed}"
    table = pd.read_csv(run / "validation_extended.csv")
    assert sorted(rows) == sorted(tool.RULES) and len(table) >= 3
    assert rows["kept"]["snapshot_env_steps"] == load_checkpoint(run / "best.pt")["validation"]["env_steps"]
    cfg = TrainConfig.from_dict(load_checkpoint(run / "checkpoint.pt")["config"])
    # every snapshot's 3 + EXTRA episodes, recomputed here without pruning
    full = {}
    for steps in table["env_steps"]:
        agent = load_agent(run / "snapshots" / str(steps) / "best.pt")
        own = tool.validation_rows(agent, cfg, seed, range(3))
        extra = tool.validation_rows(agent, cfg, seed, range(3, 3 + EXTRA))
        full[steps] = (sum(drives(r) for r in own + extra), sum(r["reward"] for r in own + extra) / (3 + EXTRA))
    ext = table[table["extended"] == 1]
    for steps, n16, r16 in zip(ext["env_steps"], ext["driven16"], ext["reward16"]):
        assert n16 == full[steps][0] and math.isclose(r16, full[steps][1], rel_tol=1e-12)  # summation order
    best = max(n for n, _ in full.values())
    # a pruned snapshot could not have reached the best count
    for steps, d in zip(table.loc[table["extended"] == 0, "env_steps"], table.loc[table["extended"] == 0, "val_driving"]):
        assert full[steps][0] < best and round(d * 3) + EXTRA < best
    # drive16 keeps the most-driven of 3 + EXTRA (ties: reward, then the later); tie16 does so among the top tier
    order = list(table["env_steps"])
    key = lambda s: (full[s][0], full[s][1], order.index(s))  # noqa: E731
    assert rows["drive16"]["snapshot_env_steps"] == max(full, key=key)
    top = table.loc[table["val_driving"] == table["val_driving"].max(), "env_steps"]
    assert rows["tie16"]["snapshot_env_steps"] == max(top, key=key)
    # the scenario exercises what the parameter says
    if seed == 3:
        assert rows["tie16"]["snapshot_env_steps"] != rows["kept"]["snapshot_env_steps"]
    else:
        assert (table["extended"] == 0).any()
    for r in rows.values():
        assert r["competent"] == int(r["driving"] >= 0.8)
    summary = tool.summarise(pd.DataFrame(list(rows.values())))
    assert set(summary["rule"]) == set(tool.RULES) and (summary["runs"] == 1).all()
    training.train("det-nav", "smoke", seed, tmp_path / "plain", progress=False, overrides=SMOKE)
    assert run_differences(run, tmp_path / "plain") == []
