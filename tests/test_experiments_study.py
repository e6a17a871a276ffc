"""``trustnav study`` end to end at smoke size: gate, anchor, sweep, export, manifest."""

import json

import pandas as pd
import pytest

from trustnav_core.experiments.study import ARMS, STUDY_SWEEP, export_study, run_study


def test_study_smoke_end_to_end(tmp_path):
    config = STUDY_SWEEP.replace(preset="smoke", episodes=2, max_steps=15, seeds=(1,), gaussian_levels=(0.2,),
                                 fgsm_levels=(0.05,), fgsm_common_levels=(0.05,), pgd_common_levels=(0.05,), chunk=10)
    runs, res = tmp_path / "runs", tmp_path / "results"
    run_study(runs, res, arms=ARMS, workers=1, engine="serial", progress=False, config=config, gate=(2, 30))
    export_study(runs, res, ["--test"], 1.0, 1)
    gate = pd.read_csv(res / "competence.csv")
    assert sorted(zip(gate.agent, gate.seed)) == sorted((a, 1) for a in ARMS)
    rows = pd.read_csv(res / "sweep" / "results.csv")
    assert len(rows) == len(ARMS) * 1 * len(config.conditions()) * 2
    assert set(rows.perturbation) == {"none", "gaussian", "fgsm", "fgsm-common", "pgd-common"}
    # Det-Nav's own objective is log π = log μ_a: its FGSM and common-objective FGSM rows coincide
    det = rows[rows.agent == "det-nav"].set_index(["train_seed", "episode", "perturbation"])["reward"]
    assert (det.xs("fgsm", level="perturbation") == det.xs("fgsm-common", level="perturbation")).all()
    # only Trust-Nav propagates a variance
    var = rows.groupby("agent")["mean_action_variance"].max()
    assert var["trust-nav"] > 0 and var["det-nav"] == 0 and var["det-nav-gauss"] == 0
    anchors = json.loads((res / "anchors.json").read_text())
    assert anchors["max_steps"] == 15 and anchors["reference_return"] == 15.0 and anchors["episodes"] == 2
    manifest = json.loads((res / "manifest.json").read_text())
    assert manifest["arms"] == sorted(ARMS) and manifest["units"] == 3 and "platform" in manifest
    for arm in ARMS:  # the spot-check seed's snapshot is exported for every arm
        assert {p.name for p in (res / "runs" / f"{arm}-seed1").iterdir()} >= {"config.json", "metrics.csv"}
        assert any((res / "runs" / f"{arm}-seed1" / f).is_file() for f in ("best.pt", "checkpoint.pt"))
    # resumable: a second call finds everything done and changes nothing
    before = (res / "sweep" / "results.csv").read_text()
    run_study(runs, res, arms=ARMS, workers=1, engine="serial", progress=False, config=config, gate=(2, 30))
    assert (res / "sweep" / "results.csv").read_text() == before


def test_committed_study_unit_reproduces():
    """One committed (arm, seed, condition) unit re-run from its committed snapshot: bit for bit on the
    platform the manifest records, else inside the unit's own spread (chapter 9's spot check)."""
    import pathlib

    from trustnav_core.experiments import study as sa
    from trustnav_core.experiments.study import spot_check

    study = sa.load_study(pathlib.Path(__file__).resolve().parents[1] / "results" / "study")
    assert not study.synthetic
    for agent, kind, level in (("trust-nav", "none", 0.0), ("det-nav", "gaussian", 0.2)):
        r = spot_check(study, agent, 1, kind, level, episodes=3)
        assert r["n"] == 3
        if r["same_platform"]:
            assert r["all_identical"], r
        else:
            assert abs(r["z"]) <= 4, r


def test_study_train_overrides_reproduce_the_committed_runs_configs():
    """Each committed run of the study is described by its command: preset + its overrides equals every
    committed run's config.json, field by field, and the manifest records those configs (not today's
    preset)."""
    from results_fixtures import RESULTS, committed_runs
    from trustnav_core.agents.runfiles import config_diff, resolve_config
    from trustnav_core.experiments import study

    values, folder = study.TRAIN_OVERRIDES, "study"
    manifest = json.loads((RESULTS / folder / "manifest.json").read_text())
    runs = committed_runs(folder)
    assert {arm for arm, *_ in runs} == set(ARMS)
    for arm in ARMS:
        want = resolve_config(arm, STUDY_SWEEP.preset, values).to_dict()
        assert config_diff(manifest["configs"][arm], want) == [], arm
        for run_arm, seed, _, config in runs:
            if run_arm == arm:
                assert config_diff(config, want) == [], (arm, seed)


def test_study_gate_equals_the_competence_study():
    """The study's Trust-Nav and Det-Nav units at seeds 0–19 are the runs of the competence study
    (chapter 7b) trained again, the study keeping best.pt by validation reward and the competence study
    (today's preset) by the share of validation episodes that drive. Training is deterministic and
    the rule only reads it, so the runs' last states score the same everywhere, and where both rules
    kept the same snapshot every competence number must be equal, apart from wall times."""
    from results_fixtures import RESULTS

    study = pd.read_csv(RESULTS / "study" / "competence.csv").set_index(["agent", "seed"]).sort_index()
    gate = pd.read_csv(RESULTS / "competence-teaching" / "competence.csv").set_index(["agent", "seed"]).sort_index()
    study = study.loc[gate.index]
    assert len(gate) == 40
    for column in ("train_env_steps", "last_driving", "last_collision_free"):
        assert (study[column] == gate[column]).all(), column
    same = study["best_val_env_steps"] == gate["best_val_env_steps"]
    assert same.sum() >= 20  # the rules disagree on a minority of runs (chapter 7b counts them)
    for column in set(gate.columns) - {"train_wall_s", "eval_s"}:
        assert (study.loc[same, column] == gate.loc[same, column]).all(), column
