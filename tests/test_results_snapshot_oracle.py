"""results/snapshot-oracle is what its files say: failing runs of results/competence-amd (the runs its
manifest lists, no passing one), each reproduced bit for bit on that study's CPU with its kept
snapshot testing as the study's row, every validated snapshot gated once, and runs.csv recomputed
from oracle.csv."""

from __future__ import annotations

import json

import pandas as pd
from book_fixtures import load_tool
from results_fixtures import RESULTS

from trustnav_core.agents.runfiles import config_diff, resolve_config
from trustnav_core.agents.presets import get_preset
from trustnav_core.experiments.study import CRITERION

FOLDER = RESULTS / "snapshot-oracle"


def test_the_oracle_covers_the_failing_runs_of_its_reference_and_reproduces_them():
    manifest = json.loads((FOLDER / "manifest.json").read_text())
    reference = RESULTS.parent / manifest["reference"]
    ref = pd.read_csv(reference / "competence.csv")
    ref_manifest = json.loads((reference / "manifest.json").read_text())
    runs = pd.read_csv(FOLDER / "runs.csv")
    failing = set(zip(ref.loc[ref["competent"] == 0, "agent"], ref.loc[ref["competent"] == 0, "seed"]))
    listed = sorted((a, int(s)) for a, s in (r.split(":") for r in manifest["runs"]))
    assert sorted(zip(runs.agent, runs.seed)) == listed and set(listed) <= failing
    assert manifest["platform"]["cpu_flags_sha256"] == ref_manifest["platform"]["cpu_flags_sha256"]
    assert (runs["reproduces_reference_run"] == 1).all() and (runs["kept_equals_reference"] == 1).all()
    for agent, cfg in manifest["configs"].items():
        # the teaching preset of its time: the tie-break came after (chapter 7b)
        assert config_diff(cfg, resolve_config(agent, "teaching", {"tiebreak_episodes": 0}).to_dict()) == [], agent


def test_every_snapshot_is_gated_once_and_the_summary_follows_from_the_rows():
    oracle = pd.read_csv(FOLDER / "oracle.csv")
    runs = pd.read_csv(FOLDER / "runs.csv")
    preset = get_preset("teaching", "det-nav")
    n_validations = preset.total_steps // preset.eval_every
    for (agent, seed), g in oracle.groupby(["agent", "seed"]):
        assert list(g["snapshot_env_steps"]) == [preset.eval_every * (i + 1) for i in range(n_validations)], (agent, seed)
        assert int(g["kept"].sum()) == 1
        assert ((g["driving"] >= CRITERION).astype(int) == g["competent"]).all()
    again = load_tool("snapshot_oracle").summarise(oracle, str(RESULTS.parent / json.loads((FOLDER / "manifest.json").read_text())["reference"]))
    pd.testing.assert_frame_equal(again.reset_index(drop=True), runs, check_dtype=False)
