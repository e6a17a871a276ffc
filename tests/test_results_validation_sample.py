"""results/validation-sample is what its files say: fresh seeds, the teaching preset, three rules per
run, each rule's snapshot the one its definition picks from the committed validation table (16-episode
counts where the bound let the tool look, and the bound held where it did not), and summary.csv
recomputed from rules.csv."""

from __future__ import annotations

import json

import pandas as pd
from book_fixtures import load_tool
from results_fixtures import RESULTS

from trustnav_core.agents.presets import get_preset
from trustnav_core.agents.runfiles import config_diff, resolve_config
from trustnav_core.experiments.study import CRITERION

FOLDER = RESULTS / "validation-sample"


def test_fresh_seeds_at_the_teaching_preset_three_rules_a_run():
    manifest = json.loads((FOLDER / "manifest.json").read_text())
    rules = pd.read_csv(FOLDER / "rules.csv")
    tool = load_tool("validation_sample")
    assert sorted(set(rules.seed)) == manifest["seeds"] and min(manifest["seeds"]) >= 55  # 0-54: earlier studies
    assert manifest["extra_episodes"] == tool.EXTRA
    for agent, cfg in manifest["configs"].items():
        # the teaching preset of its time: it tested the tie-break the preset adopted afterwards
        assert config_diff(cfg, resolve_config(agent, "teaching", {"tiebreak_episodes": 0}).to_dict()) == [], agent
    for (agent, seed), g in rules.groupby(["agent", "seed"]):
        assert sorted(g["rule"]) == sorted(tool.RULES), (agent, seed)
    assert ((rules["driving"] >= CRITERION).astype(int) == rules["competent"]).all()
    # a snapshot two rules share was gated once: the same test numbers
    for (agent, seed, steps), g in rules.groupby(["agent", "seed", "snapshot_env_steps"]):
        assert g["driving"].nunique() == 1 and g["collision_free"].nunique() == 1, (agent, seed, steps)
    again = tool.summarise(rules)
    pd.testing.assert_frame_equal(again.reset_index(drop=True), pd.read_csv(FOLDER / "summary.csv"), check_dtype=False)


def test_each_rule_keeps_what_its_definition_picks_from_the_validation_table():
    tool = load_tool("validation_sample")
    rules = pd.read_csv(FOLDER / "rules.csv").set_index(["agent", "seed", "rule"])
    val = pd.read_csv(FOLDER / "validation.csv")
    preset = get_preset("teaching", "det-nav")
    n_own = preset.eval_episodes
    for (agent, seed), g in val.groupby(["agent", "seed"]):
        g = g.reset_index(drop=True)
        assert list(g["env_steps"]) == [preset.eval_every * (i + 1) for i in range(preset.total_steps // preset.eval_every)]
        own = (g["val_driving"] * n_own).round().astype(int)
        ext = g["extended"] == 1
        assert ((g.loc[ext, "driven16"] >= own[ext]) & (g.loc[ext, "driven16"] <= own[ext] + tool.EXTRA)).all()
        best = g.loc[ext, "driven16"].max()
        assert (own[~ext] + tool.EXTRA < best).all(), (agent, seed, "a pruned snapshot could have won")
        assert ext[g["val_driving"] == g["val_driving"].max()].all(), (agent, seed, "the top tier is always validated")
        table = g.assign(order=range(len(g)))
        kept = int(rules.loc[(agent, seed, "kept"), "snapshot_env_steps"])
        for rule in tool.RULES:
            row = rules.loc[(agent, seed, rule)]
            assert int(tool.choose(table, rule)["env_steps"]) == int(row["snapshot_env_steps"]), (agent, seed, rule)
            assert int(row["same_as_kept"]) == int(int(row["snapshot_env_steps"]) == kept)
