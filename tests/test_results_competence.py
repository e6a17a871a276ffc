"""The committed twenty-seed competence study (results/competence-teaching, book chapter 7b) is what
its files say: every run trained with the teaching preset as the code defines it now, twenty seeds per
agent, and each competence row recomputed from its own episode rows."""

from __future__ import annotations

import json

import pandas as pd
from results_fixtures import RESULTS, committed_runs

from trustnav_core.agents.runfiles import config_diff, resolve_config
from trustnav_core.experiments import competence

RES = RESULTS / "competence-teaching"


def test_every_committed_run_trained_with_todays_teaching_preset():
    runs = committed_runs("competence-teaching")
    assert len(runs) == 40
    for agent, seed, config_seed, config in runs:
        assert config_seed == seed
        assert config_diff(config, resolve_config(agent, "teaching", None).to_dict()) == [], (agent, seed)
    manifest = json.loads((RES / "manifest.json").read_text())
    for agent, cfg in manifest["configs"].items():
        assert config_diff(cfg, resolve_config(agent, "teaching", None).to_dict()) == [], agent


def test_competence_rows_follow_from_their_episodes():
    table = pd.read_csv(RES / "competence.csv")
    episodes = pd.read_csv(RES / "episodes.csv")
    assert sorted(table.groupby("agent")["seed"].apply(sorted).tolist()) == [list(range(20))] * 2
    for row in table.itertuples():
        for snapshot, column in (("best", "driving"), ("last", "last_driving")):
            ep = episodes[(episodes.agent == row.agent) & (episodes.seed == row.seed) & (episodes.snapshot == snapshot)]
            assert len(ep) == competence.EPISODES
            drives = (ep["collisions"] == 0) & (ep["distance"] >= competence.MIN_DISTANCE_M)
            assert (ep["drives"] == drives.astype(int)).all()
            assert abs(drives.mean() - getattr(row, column)) < 1e-12, (row.agent, row.seed, snapshot)
        assert row.competent == int(row.driving >= competence.CRITERION)
