"""The canonical study's design and export (``trustnav_core.experiments.canonical``): the
pre-registered band rule applied to pilot rows, and the export of gated units as policy files."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest

from trustnav_core.experiments import canonical as cs

ANCHORS = {"random_return": -100.0, "reference_return": 1500.0}


def _pilot_rows(score_of_level):
    """Pilot rows: every pilot seed × 20 episodes at every candidate, each episode's return set so
    that the seed's normalised score is ``score_of_level(kind, level) + 0.01 * seed``."""
    from trustnav_core.experiments.sweep import RESULT_COLUMNS

    rows = []
    lo, hi = ANCHORS["random_return"], ANCHORS["reference_return"]
    for kind, levels in cs.BAND_CANDIDATES.items():
        for level in levels:
            for seed in cs.PILOT_SEEDS:
                s = score_of_level(kind, level) + 0.01 * seed
                for ep in range(cs.EPISODES):
                    row = {c: 0 for c in RESULT_COLUMNS}
                    row.update(agent=cs.PILOT_ARM, train_seed=seed, perturbation=kind, level=float(level), episode=ep,
                               reward=lo + s * (hi - lo), max_reward=0.0, max_step_reward=1.0, distance=0.0,
                               forward_fraction=1.0, mean_action_variance=0.0, mean_snr_db=20.0,
                               mean_snr_db_nominal=20.0, action_flip_fraction=float("nan"), mean_f_d=0.0, wall_s=0.0)
                    rows.append(row)
    return rows


def test_band_rule_keeps_the_levels_where_the_control_still_partly_drives(tmp_path):
    from trustnav_core.experiments.sweep import _write_all

    scores = {("gaussian", 0.01): 0.9, ("gaussian", 0.02): 0.75, ("gaussian", 0.05): 0.3,
              ("fgsm", 0.003): 0.85, ("fgsm", 0.02): 0.19, ("fgsm", 0.03): 0.05}
    _write_all(tmp_path / "results.csv", _pilot_rows(lambda k, x: scores[(k, x)]))
    # medians over seeds 0-4 are score + 0.02: 0.92, 0.77, 0.32 | 0.87, 0.21, 0.07
    assert cs.band_levels(tmp_path, ANCHORS) == {"gaussian": (0.02, 0.05), "fgsm": (0.02,)}


def test_band_rule_refuses_an_incomplete_pilot(tmp_path):
    from trustnav_core.experiments.sweep import _write_all

    rows = [r for r in _pilot_rows(lambda k, x: 0.5) if not (r["train_seed"] == 4 and r["level"] == 0.02)]
    _write_all(tmp_path / "results.csv", rows)
    with pytest.raises(ValueError, match="not complete"):
        cs.band_levels(tmp_path, ANCHORS)


def test_design_is_the_protocols():
    """The numbers of PROTOCOL.md §1–2, as the module holds them (a change shows up here)."""
    assert {a: len(s) for a, s in cs.ARM_SEEDS.items()} == {"trust-nav": 20, "det-nav": 20, "det-nav-gauss": 20,
                                                             "bbb": 10, "mc-dropout": 10}
    assert cs.TABLE2["gaussian"] == (1e-4, 1e-3, 0.1, 0.2, 0.3, 0.4, 0.5)
    assert cs.TABLE2["fgsm"] == (1e-4, 1e-3, 0.01, 0.05, 0.1)
    assert cs.BAND_RULE == (0.2, 0.8) and cs.EPISODES == 20 and cs.EPISODE_STEPS == 1500
    protocol = (pathlib.Path(__file__).resolve().parents[1] / "results" / "canonical" / "PROTOCOL.md").read_text()
    for text in ("{0.01, 0.02, 0.05}", "{0.003, 0.02, 0.03}", "[0.2, 0.8]", "1,500 steps", "seeds 0–4"):
        assert text in protocol, text


def _gated_runs(tmp_path, reproducible=True):
    """A runs folder holding the committed seed-1 Trust-Nav run with a gate row, as training leaves it."""
    import csv
    import shutil

    from results_fixtures import committed_book_run

    src = committed_book_run("trust-nav")
    runs = tmp_path / "runs"
    shutil.copytree(src, runs / "trust-nav-seed1")
    record = json.loads((runs / "trust-nav-seed1" / "run.json").read_text())
    record["reproducible"] = reproducible
    (runs / "trust-nav-seed1" / "run.json").write_text(json.dumps(record))
    row = {"agent": "trust-nav", "seed": "1", "preset": "teaching", "config_sha256": record["config_sha256"],
           "source_sha256": record["source_sha256"], "competent": "1", "driving": "0.9", "eval_s": "300.0"}
    for name, rows in (("competence.csv", [row]), ("episodes.csv", [{"agent": "trust-nav", "seed": "1", "episode": "0"}])):
        with open(runs / name, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return runs, src


def test_export_writes_policy_files_that_act_as_the_kept_snapshot(tmp_path):
    import torch

    from trustnav_core.agents.checkpoint import load_agent

    runs, src = _gated_runs(tmp_path)
    res = tmp_path / "results"
    assert cs.export_runs(runs, res, "test", 1.0) == ["trust-nav-seed1"]
    assert cs.exported_units(res) == {"trust-nav": (1,)}
    assert not (res / "runs" / "trust-nav-seed1" / "best.pt").exists()
    obs = np.random.default_rng(1).uniform(0, 1, (8, 363)).astype(np.float32)
    a, b = load_agent(src).action_distribution(obs), load_agent(res / "runs" / "trust-nav-seed1").action_distribution(obs)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.cov, b.cov)
    manifest = json.loads((res / "manifest-training.json").read_text())
    assert manifest["units"] == 1 and manifest["arms"] == {"trust-nav": [1]} and manifest["unit_wall_s"] == {"trust-nav": [300.0]}


def test_export_refuses_a_unit_trained_outside_the_mode(tmp_path):
    from trustnav_core.records import RecordError

    runs, _ = _gated_runs(tmp_path, reproducible=False)
    with pytest.raises(RecordError, match="reproducibility mode"):
        cs.export_runs(runs, tmp_path / "results", "test", 1.0)


def test_one_committed_evaluation_unit_reruns_bit_for_bit():
    """The study's live spot check: the cheapest committed work unit of the primary sweep, evaluated
    again by the code running now from the committed policy file, gives the committed rows exactly
    (every column but the wall time)."""
    res = pathlib.Path(__file__).resolve().parents[1] / "results" / "canonical"
    if not (res / "sweep" / "results.csv").is_file():
        pytest.skip("no committed primary sweep yet")
    units = cs.committed_units(res)
    if not units:
        pytest.skip("the committed primary sweep holds no finished run yet")
    unit = units[0]
    assert len(unit["runs"]) >= 1 and unit["steps"] > 0
    assert cs.rerun_differences(unit) == []


@pytest.mark.parametrize("arm", ["trust-nav", "det-nav"])
def test_the_books_seed_1_agents_are_the_canonical_seed_1(arm):
    """Chapters 7b and 8's case-study seed is a seed of the canonical set: the same kept actor,
    bit for bit, and the same validation rows."""
    import torch

    from trustnav_core.agents.checkpoint import load_checkpoint

    results = pathlib.Path(__file__).resolve().parents[1] / "results"
    book, canon = results / "book-agents" / "runs" / f"{arm}-seed1", results / "canonical" / "runs" / f"{arm}-seed1"
    if not (book / "best.pt").is_file() or not (canon / "policy.pt").is_file():
        pytest.skip("committed runs not present")
    a, b = load_checkpoint(book / "best.pt")["actor"], load_checkpoint(canon / "policy.pt")["actor"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert (book / "validation.csv").read_bytes() == (canon / "validation.csv").read_bytes()


def test_the_committed_audit_covers_every_exported_main_unit():
    """``audit.csv`` (chapter 10b) holds FGSM and PGD at every ε for each exported unit of the main
    arms, and nothing else; recomputing one Det-Nav unit here gives its rows bit for bit."""
    import shutil
    import tempfile

    import pandas as pd

    res = pathlib.Path(__file__).resolve().parents[1] / "results" / "canonical"
    if not (res / "audit.csv").is_file():
        pytest.skip("no committed audit yet")
    audit = pd.read_csv(res / "audit.csv")
    have = cs.exported_units(res)
    want = {(arm, int(s)) for arm in cs.MAIN_ARMS for s in have.get(arm, ())}
    assert set(zip(audit["agent"], audit["train_seed"].astype(int))) == want
    per_unit = audit.groupby(["agent", "train_seed"]).apply(lambda g: sorted(zip(g["attack"], g["eps"])), include_groups=False)
    expected = sorted((a, e) for a in ("fgsm", "pgd") for e in cs.AUDIT_SETTINGS["eps_values"])
    assert all(rows == expected for rows in per_unit)
    seed = min(s for arm, s in want if arm == "det-nav")
    kept = audit[(audit["agent"] == "det-nav") & (audit["train_seed"] == seed)].reset_index(drop=True)
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(res / "runs" / f"det-nav-seed{seed}", pathlib.Path(tmp) / "runs" / f"det-nav-seed{seed}")
        again = pd.read_csv(cs.run_audit(tmp, arms=("det-nav",)))
    pd.testing.assert_frame_equal(again.reset_index(drop=True), kept, check_exact=True)
