"""studies/selection_rule.py (book chapter 7b, "Which snapshot?"): each rule keeps the snapshot it says,
and keeping every validated snapshot leaves the training run unchanged, bit for bit."""

from __future__ import annotations

import json

import pandas as pd
from book_fixtures import load_tool

SMOKE = {"eval_every": 16, "eval_episodes": 2, "eval_max_steps": 30}


def test_each_rule_keeps_its_snapshot_and_the_run_is_a_plain_run(tmp_path, monkeypatch):
    from trustnav_core.agents import training
    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.runfiles import run_differences

    monkeypatch.setenv("SEL_PRESET", "smoke")
    monkeypatch.setenv("SEL_OVERRIDES", json.dumps(SMOKE))
    original = training._Run._validate
    try:
        rows = {r["rule"]: r for r in load_tool("selection_rule").unit(("det-nav", 3, str(tmp_path / "sel")))}
    finally:
        training._Run._validate = original  # the tool patches the class for its own process
    run = tmp_path / "sel" / "det-nav-seed3"
    val = pd.read_csv(run / "validation.csv")
    assert len(val) >= 3 and sorted(rows) == ["cf", "last", "reward"]
    assert sorted(int(p.name) for p in (run / "snapshots").iterdir()) == sorted(val["env_steps"])
    # reward: the library's best.pt; cf: a snapshot with the highest collision-free fraction; last: the end
    assert rows["reward"]["snapshot_env_steps"] == load_checkpoint(run / "best.pt")["validation"]["env_steps"]
    assert rows["cf"]["val_collision_free"] == val["val_collision_free"].max()
    top = val[val["val_collision_free"] == val["val_collision_free"].max()]
    assert rows["cf"]["val_reward"] == top["val_reward"].max()
    assert rows["last"]["snapshot_env_steps"] == load_checkpoint(run / "checkpoint.pt")["env_steps"]
    for rule in ("reward", "cf", "last"):
        assert 0.0 <= rows[rule]["driving"] <= 1.0 and rows[rule]["competent"] == int(rows[rule]["driving"] >= 0.8)
    # the same seed trained by the library alone: every file equal
    training.train("det-nav", "smoke", 3, tmp_path / "plain", progress=False, overrides=SMOKE)
    assert run_differences(run, tmp_path / "plain") == []


def test_pick_follows_each_rule_and_its_ties():
    pick = load_tool("selection_rule").pick
    val = pd.DataFrame({"env_steps": [10, 20, 30, 40, 50],
                        "val_reward": [900.0, 1200.0, 800.0, 1200.0, 1000.0],
                        "val_collision_free": [1.0, 0.5, 1.0, 0.5, 1.0]})
    assert pick(val, "reward")["env_steps"] == 40  # highest reward, the later of a tie
    assert pick(val, "cf")["env_steps"] == 50  # most collision-free, then the highest reward among them
    assert pick(val.assign(val_reward=[1.0] * 5), "cf")["env_steps"] == 50  # then the later
    assert pick(val.iloc[[0, 2]], "cf")["env_steps"] == 10  # 900 beats 800 at equal collision-free fraction


def test_snapshot_oracle_gates_every_snapshot_of_a_plain_run(tmp_path):
    """studies/snapshot_oracle.py: one row per validated snapshot, the kept one is best.pt's, the run is a
    plain run (checked as its own reference), and the summary's best is the highest test score."""
    from trustnav_core.agents import training
    from trustnav_core.agents.checkpoint import load_checkpoint

    oracle = load_tool("snapshot_oracle")
    overrides = {**SMOKE, "select_on": "reward"}
    training.train("det-nav", "smoke", 2, tmp_path / "ref" / "runs" / "det-nav-seed2", progress=False, overrides=overrides)
    original = training._Run._validate
    rows = oracle.unit(("det-nav", 2, str(tmp_path / "oracle"), str(tmp_path / "ref"), "smoke", overrides, 2, 30))
    assert training._Run._validate is original  # the patch does not outlive the training
    run = tmp_path / "oracle" / "det-nav-seed2"
    val = pd.read_csv(run / "validation.csv")
    assert [r["snapshot_env_steps"] for r in rows] == list(val["env_steps"])
    assert [r["snapshot_env_steps"] for r in rows if r["kept"]] == [load_checkpoint(run / "best.pt")["validation"]["env_steps"]]
    assert all(r["reproduces_reference_run"] == 1 for r in rows)
    summary = oracle.summarise(pd.DataFrame(rows)).iloc[0]
    assert summary["best_driving"] == max(r["driving"] for r in rows) and summary["snapshots"] == len(rows)
    assert summary["competent_snapshots"] == sum(r["driving"] >= 0.8 for r in rows)
