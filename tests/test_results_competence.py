"""The committed competence studies (book chapter 7b) are what their files say: every run trained
with the teaching preset as the code defines it now (competence-confirm: as it was, best.pt by
validation reward), twenty seeds per agent, and each competence row recomputed from its own episode rows.

- ``results/competence-teaching``: seeds 0–19, the seeds the preset's last decisions were taken on;
- ``results/competence-confirm``: seeds 20–39, trained after the preset was fixed (no decision saw
  them) — the untouched estimate of the same rate, under the selection rule of its time;
- ``results/competence-amd``: competence-teaching's seeds 0–19 retrained with the same code on
  another CPU (chapter 7b, "The same seeds on another CPU");
- ``results/competence-tiebreak``: seeds 0–19 on competence-amd's CPU, trained by the code with the
  tie-break (chapter 7b, "Adopted: the tie-break"): the runs the book reuses.
"""

from __future__ import annotations

import json

import pandas as pd
import pytest
from results_fixtures import RESULTS, committed_runs

from trustnav_core.agents.runfiles import config_diff, resolve_config
from trustnav_core.experiments import study as competence

STUDIES = {"competence-teaching": range(0, 20), "competence-confirm": range(20, 40), "competence-amd": range(0, 20),
           "competence-tiebreak": range(0, 20)}
# what each study changes of today's teaching preset: competence-confirm ran before the preset
# adopted select_on="driving" (chapter 7b, "Which snapshot?"), and all three before it adopted the
# tie-break (chapter 7b, "A larger validation sample")
OVERRIDES = {"competence-teaching": {"tiebreak_episodes": 0},
             "competence-confirm": {"select_on": "reward", "tiebreak_episodes": 0},
             "competence-amd": {"tiebreak_episodes": 0}, "competence-tiebreak": None}


@pytest.mark.parametrize("study", STUDIES)
def test_every_committed_run_trained_with_todays_teaching_preset(study):
    runs = committed_runs(study)
    assert len(runs) == 40
    for agent, seed, config_seed, config in runs:
        assert config_seed == seed
        assert config_diff(config, resolve_config(agent, "teaching", OVERRIDES[study]).to_dict()) == [], (agent, seed)
    manifest = json.loads((RESULTS / study / "manifest.json").read_text())
    for agent, cfg in manifest["configs"].items():
        assert config_diff(cfg, resolve_config(agent, "teaching", OVERRIDES[study]).to_dict()) == [], agent


@pytest.mark.parametrize("study", STUDIES)
def test_competence_rows_follow_from_their_episodes(study):
    table = pd.read_csv(RESULTS / study / "competence.csv")
    episodes = pd.read_csv(RESULTS / study / "episodes.csv")
    assert sorted(table.groupby("agent")["seed"].apply(sorted).tolist()) == [list(STUDIES[study])] * 2
    for row in table.itertuples():
        for snapshot, column in (("best", "driving"), ("last", "last_driving")):
            ep = episodes[(episodes.agent == row.agent) & (episodes.seed == row.seed) & (episodes.snapshot == snapshot)]
            assert len(ep) == competence.EPISODES
            drives = (ep["collisions"] == 0) & (ep["distance"] >= competence.MIN_DISTANCE_M)
            assert (ep["drives"] == drives.astype(int)).all()
            assert abs(drives.mean() - getattr(row, column)) < 1e-12, (row.agent, row.seed, snapshot)
        assert row.competent == int(row.driving >= competence.CRITERION)


def test_platform_replicate_is_the_study_on_another_cpu():
    """``results/competence-amd`` ran competence-teaching's code (source hash) and configs on another
    CPU; its runs and rows are held to today's preset and to their episodes by the tests above."""
    manifest = json.loads((RESULTS / "competence-amd" / "manifest.json").read_text())
    ref = json.loads((RESULTS / "competence-teaching" / "manifest.json").read_text())
    assert manifest["source_sha256"] == ref["source_sha256"] and manifest["config_hashes"] == ref["config_hashes"]
    assert manifest["platform"]["cpu_flags_sha256"] != ref["platform"]["cpu_flags_sha256"]


def test_tiebreak_study_is_the_amd_study_with_the_tie_broken():
    """``results/competence-tiebreak`` trained competence-amd's seeds on its CPU with the code that
    breaks ties: every run's training log and validation rows equal competence-amd's (the tie-break
    changes no training); a run has ``tiebreak.csv`` exactly when snapshots tie at the top of its
    validations, and then keeps the candidate that drives most of all episodes, then rewards most,
    then the later; a run without a tie keeps competence-amd's snapshot."""
    from trustnav_core.agents.checkpoint import load_checkpoint
    from trustnav_core.agents.runfiles import read_validation, run_differences

    tb_dir, amd_dir = RESULTS / "competence-tiebreak", RESULTS / "competence-amd"
    manifest = json.loads((tb_dir / "manifest.json").read_text())
    assert manifest["platform"]["cpu_flags_sha256"] == json.loads((amd_dir / "manifest.json").read_text())["platform"]["cpu_flags_sha256"]
    tb = pd.read_csv(tb_dir / "competence.csv").set_index(["agent", "seed"]).sort_index()
    amd = pd.read_csv(amd_dir / "competence.csv").set_index(["agent", "seed"]).sort_index()
    assert list(tb.index) == list(amd.index)
    broken = 0
    for agent, seed in tb.index:
        run = tb_dir / "runs" / f"{agent}-seed{seed}"
        assert run_differences(run, amd_dir / "runs" / f"{agent}-seed{seed}") == [], (agent, seed)
        val = read_validation(run)
        tied = val[val["val_driving"] == val["val_driving"].max()]
        kept = int(tb.loc[(agent, seed), "best_val_env_steps"])
        if len(tied) == 1:
            assert not (run / "tiebreak.csv").exists()
            assert kept == int(tied["env_steps"].iloc[0]) == int(amd.loc[(agent, seed), "best_val_env_steps"]), (agent, seed)
            continue
        broken += 1
        tie = pd.read_csv(run / "tiebreak.csv")
        assert list(tie["env_steps"]) == list(tied["env_steps"]), (agent, seed, "the candidates are the tied snapshots")
        config = json.loads((run / "config.json").read_text())
        n, m = config["eval_episodes"], config["tiebreak_episodes"]
        assert (tie["driven"] == (tie["val_driving"] * n).round() + (tie["tiebreak_driving"] * m).round()).all()
        choice = tie.sort_values(["driven", "reward", "env_steps"]).iloc[-1]
        assert int(choice["env_steps"]) == kept and int(tie["kept"].sum()) == 1 and int(choice["kept"]) == 1, (agent, seed)
        if (run / "best.pt").is_file():
            assert int(load_checkpoint(run / "best.pt")["validation"]["env_steps"]) == kept
    assert broken > 0, "no run tied: the tie-break was never tested"


def test_confirmation_seeds_are_disjoint_from_the_decision_seeds():
    """The untouched estimate is untouched only if none of its seeds is a seed the preset was tuned on."""
    seen = set(pd.read_csv(RESULTS / "competence-teaching" / "competence.csv")["seed"])
    seen |= set(pd.read_csv(RESULTS / "tuning" / "pilots.csv")["seed"])
    for tuning in (RESULTS / "tuning").glob("*/competence.csv"):  # the studies of earlier presets
        seen |= set(pd.read_csv(tuning)["seed"])
    fresh = set(pd.read_csv(RESULTS / "competence-confirm" / "competence.csv")["seed"])
    assert fresh and not fresh & seen


@pytest.mark.parametrize("agent", ["trust-nav", "det-nav"])
def test_paper_preset_runs_ran_to_their_end_and_rows_follow(agent):
    """``results/paper-preset``: Table 1's preset as the code defines it now, trained to its 200
    episodes, and the competence row recomputed from its 20 test episodes and its training metrics."""
    from trustnav_core.agents.runfiles import read_metrics

    study = RESULTS / "paper-preset"
    run = study / "runs" / f"{agent}-seed0"
    config = json.loads((run / "config.json").read_text())
    assert config.pop("seed") == 0
    assert config_diff(config, resolve_config(agent, "paper", None).to_dict()) == []
    metrics = read_metrics(run)
    assert len(metrics) == config["episodes"] == 200
    assert (metrics["steps"] <= config["max_steps"]).all()
    assert int(metrics["steps"].sum()) == int(metrics["env_steps"].iloc[-1])
    row = pd.read_csv(study / "competence.csv").set_index("agent").loc[agent]
    assert row.train_env_steps == metrics["env_steps"].iloc[-1]
    ep = pd.read_csv(study / "episodes.csv").query("agent == @agent and snapshot == 'best'")  # best = last here: no validation
    assert len(ep) == competence.EPISODES
    drives = (ep["collisions"] == 0) & (ep["distance"] >= competence.MIN_DISTANCE_M)
    assert abs(drives.mean() - row.driving) < 1e-12 and row.competent == int(row.driving >= competence.CRITERION)


def test_chapter_10b_agents_are_what_the_chapter_asks_for():
    """``results/ch10b-agents``: the four runs chapter 10b reuses (ensure_trained(..., committed=...))
    are finished runs with exactly the config the chapter requests, so a change of the preset cannot
    leave the chapter silently reusing (it would train instead, and this test says why)."""
    from trustnav_core.agents.checkpoint import load_checkpoint

    runs = sorted((RESULTS / "ch10b-agents" / "runs").iterdir())
    assert [r.name for r in runs] == ["bbb-seed0", "det-nav-seed0", "mc-dropout-seed0", "trust-nav-seed0"]
    for run in runs:
        ckpt = load_checkpoint(run / "checkpoint.pt")
        want = resolve_config(ckpt["agent"], "teaching", {"total_steps": 10_000, "eval_every": 0}).to_dict()
        assert ckpt["finished"] and ckpt["seed"] == 0 and config_diff(ckpt["config"], want) == [], run.name


def test_chapter_10b_sweep_is_over_the_committed_agents_and_their_code():
    """``results/ch10b-agents/sweep``: the sweep chapter 10b reads is keyed on these four checkpoints
    and on the code the runs' manifest records, and holds every row its config asks for — so a
    stamp of the runs alone (the sweep left on older code) fails here instead of leaving the
    chapter to evaluate the sweep again in every build."""
    from trustnav_core.experiments.sweep import SweepConfig, file_sha256, read_results

    folder = RESULTS / "ch10b-agents"
    config = SweepConfig(**json.loads((folder / "sweep" / "config.json").read_text()))
    meta = json.loads((folder / "sweep" / "sweep.json").read_text())
    manifest = json.loads((folder / "manifest.json").read_text())
    assert meta["source_sha256"] == manifest["source_sha256"], \
        "the sweep's code hash is not the runs': python tools/verify_committed_runs.py ch10b-agents --sweeps-only --stamp"
    assert meta["checkpoints"] == {f"{a}-seed0": file_sha256(folder / "runs" / f"{a}-seed0" / "checkpoint.pt")
                                   for a in config.agents}
    assert (meta["max_steps"], meta["eval_seed"], meta.get("eot_samples", 1)) == (config.max_steps, config.eval_seed,
                                                                                  config.eot_samples)
    rows = read_results(folder / "sweep" / "results.csv")
    keys = {(r["agent"], r["perturbation"], r["level"], r["episode"]) for r in rows}
    assert len(rows) == len(keys) == config.n_rows()
    assert keys == {(a, k, float(x), e) for a in config.agents for k, x in config.conditions() for e in range(config.episodes)}


def test_paper_preset_beta0_diagnostic_is_the_same_run_without_the_kl():
    """``results/paper-preset/runs/trust-nav-beta0-seed0``: Table 1's Trust-Nav preset and seed with
    β = 0 and a 41,000-step budget, and nothing else changed — what chapter 7b's comparison needs."""
    from trustnav_core.agents.checkpoint import load_checkpoint

    ckpt = load_checkpoint(RESULTS / "paper-preset" / "runs" / "trust-nav-beta0-seed0" / "checkpoint.pt")
    want = resolve_config("trust-nav", "paper", {"beta": 0.0, "total_steps": 41_000}).to_dict()
    assert ckpt["seed"] == 0 and ckpt["finished"] and config_diff(ckpt["config"], want) == []
    assert ckpt["env_steps"] == 41_000
