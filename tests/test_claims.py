"""The claims analysis of the canonical study (trustnav_core.experiments.claims, results/canonical/
PROTOCOL.md §3) on small synthetic study folders written to tmp_path: each verdict where it must come
out (reproduced, refuted, not resolvable), partial studies and absent inputs, and the computations
checked against independent ones (scipy's paired bootstrap, an exact permutation enumeration, the
Wilcoxon test on hand-computed frame-weighted differences). Never the real results."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from trustnav_core.experiments import claims as cl
from trustnav_core.experiments import statistics as st
from trustnav_core.experiments import study as sa

LEVELS = {"gaussian": cl.TABLE2["gaussian"], "fgsm": cl.TABLE2["fgsm"]}


# --------------------------------------------------------------------------------- a study we control
def _strength(kind, level):
    """0 at clean, 1 at a kind's strongest Table 2 level, linear in the level in between."""
    return 0.0 if kind == "none" else level / max(LEVELS[kind])


def make_study(tmp_path, name, seeds, ret, var=None, levels=LEVELS, episodes=2, cond_sd=0.0, rng=0):
    """A study folder in load_study's format whose returns we set: ``ret(agent, seed_effect, kind,
    level) -> mean return``, plus a draw of SD ``cond_sd`` per (seed, condition), and a seed's episodes
    scatter ±1 around that; ``var(kind, level) -> tr Σ_a`` of Trust-Nav (others 0). The schema,
    manifest and anchors come from write_synthetic_study."""
    from trustnav_core.experiments.study import write_synthetic_study
    from trustnav_core.experiments.sweep import RESULT_COLUMNS

    path = write_synthetic_study(tmp_path / name, seeds=seeds, episodes=episodes, levels=levels,
                                 sensitivity={a: 0.3 for a in seeds}, max_steps=1000, rng=rng)
    g = np.random.default_rng(rng)
    r = pd.read_csv(path / "sweep" / "results.csv")
    effect = {(a, s): g.normal(0, 10) for a, s in sorted(set(zip(r["agent"], r["train_seed"])))}
    keys = list(zip(r["agent"], r["train_seed"], r["perturbation"], r["level"]))
    cond = {key: g.normal(0, cond_sd) for key in sorted(set(keys))}
    r["reward"] = [ret(a, effect[(a, s)], k, lv) + cond[(a, s, k, lv)] + g.normal(0, 1) for a, s, k, lv in keys]
    r["max_reward"] = r["reward"] + 5.0
    if var is not None:
        r["mean_action_variance"] = [var(k, lv) * g.lognormal(0, 0.1) if a == "trust-nav" else 0.0
                                     for a, k, lv in zip(r["agent"], r["perturbation"], r["level"])]
    if "mean_logit_variance" in r:  # a sweep without the logit readings (as before they were recorded)
        r["mean_logit_variance"] = np.nan
    r[list(RESULT_COLUMNS)].to_csv(path / "sweep" / "results.csv", index=False, na_rep="nan", lineterminator="\n")
    return path


def write_warning(path, auroc: dict, seeds: dict, positives=20, rng=0):
    """warning.csv with each arm's primary score at k = 10 (and k = 5, which C5 must ignore)."""
    g = np.random.default_rng(rng)
    rows = [{"agent": a, "train_seed": s, "k": k, "score": cl.WARNING_SCORE[a],
             "auroc": float(np.clip(auroc[a] + g.normal(0, 0.02) + (0.3 if k == 5 else 0), 0, 1)),
             "positives": positives, "frames": 3000} for a in auroc for s in range(seeds[a]) for k in (5, 10)]
    pd.DataFrame(rows).to_csv(path / "warning.csv", index=False)


SEEDS = {"trust-nav": 10, "det-nav": 10, "det-nav-gauss": 3, "bbb": 6, "mc-dropout": 6}


def paper_holds(agent, effect, kind, level):
    """Trust-Nav flat at ~900; the others drop by 30 % (Gaussian) / 25 % (FGSM) at the strongest level."""
    base = {"trust-nav": 900.0}.get(agent, 800.0)
    drop = 0.0 if agent == "trust-nav" else {"none": 0.0, "gaussian": 0.30, "fgsm": 0.25}[kind] * _strength(kind, level)
    return (base + effect) * (1 - drop)


def paper_fails(agent, effect, kind, level):
    """Trust-Nav drops by 40 % at the strongest level and is below Det-Nav; Det-Nav drops 10 %; BBB flat."""
    base = {"trust-nav": 700.0, "bbb": 800.0}.get(agent, 900.0)
    frac = {"trust-nav": 0.40, "bbb": 0.0}.get(agent, 0.10)
    return (base + effect) * (1 - frac * _strength(kind, level))


TIMING_OK = {"moment": {"1": [100.0, 102.0, 104.0], "32": [300.0, 310.0, 320.0]},
             "deterministic": {"1": [98.0, 99.0, 100.0], "32": [290.0, 300.0, 305.0]},
             "sampled_k10": {"1": [900.0, 950.0, 1000.0]}, "sampled_equal_accuracy": {"1": [5000.0, 5100.0]}}
TIMING_BAD = {"moment": {1: [250.0, 260.0, 270.0], 32: [300.0, 330.0, 360.0]},
              "deterministic": {1: [98.0, 99.0, 100.0], 32: [290.0, 300.0, 305.0]},
              "sampled_k10": {1: [200.0, 210.0]}, "sampled_equal_accuracy": {1: [240.0, 250.0]}}


@pytest.fixture(scope="module")
def holds(tmp_path_factory):
    path = make_study(tmp_path_factory.mktemp("claims"), "holds", SEEDS, paper_holds,
                      var=lambda k, lv: 1e-3 * (1 + 3 * _strength(k, lv)))
    write_warning(path, {"trust-nav": 0.8, "det-nav": 0.6, "det-nav-gauss": 0.6, "bbb": 0.6, "mc-dropout": 0.6}, SEEDS)
    return path, cl.claims_table(path, timing=TIMING_OK).set_index("id")


@pytest.fixture(scope="module")
def fails(tmp_path_factory):
    seeds = {"trust-nav": 10, "det-nav": 10, "bbb": 6}
    path = make_study(tmp_path_factory.mktemp("claims"), "fails", seeds, paper_fails,
                      var=lambda k, lv: 1e-3 * (1 - 0.8 * _strength(k, lv)))
    write_warning(path, {"trust-nav": 0.4, "det-nav": 0.6, "bbb": 0.7}, seeds)
    return path, cl.claims_table(path, timing=TIMING_BAD).set_index("id")


# --------------------------------------------------------------------------------- the claims as data
def test_claims_data_agree_with_the_paper_and_the_protocol():
    from trustnav_core.experiments.paper import TEXT_DROPS, paper_drops
    from trustnav_core.experiments.sweep import FGSM_LEVELS, GAUSSIAN_LEVELS
    from results_fixtures import RESULTS

    ids = [c.id for c in cl.CLAIMS]
    assert len(ids) == len(set(ids))
    protocol = (RESULTS / "canonical" / "PROTOCOL.md").read_text()
    for base in ("C1a", "C1b", "C2a", "C2b", "C3", "C4", "C5a", "C5b", "C6a", "C6b", "C6c", "C7"):
        assert f"**{base}" in protocol or f"### {base}" in protocol, base
        assert any(i.startswith(base) for i in ids), base
    # the paper's smaller gap (text against table) in points of drop, as the protocol states it
    d = paper_drops().set_index(["perturbation", "agent"])["avg_reward_change_pct"]
    for kind, relative in (("gaussian", "C1b"), ("fgsm", "C2b")):
        table = d[(kind, "trust-nav")] - d[(kind, "det-nav")]
        text = TEXT_DROPS[(kind, "trust-nav")] - TEXT_DROPS[(kind, "det-nav")]
        assert cl.claim(relative).bound == pytest.approx(min(table, text), abs=0.05)
    assert cl.claim("C1a").bound == 10 * abs(TEXT_DROPS[("gaussian", "trust-nav")])  # ten times the claimed drop
    assert cl.claim("C2a").bound == abs(TEXT_DROPS[("fgsm", "trust-nav")]) + cl.C1A_MARGIN
    assert cl.claim("C4-gaussian").alpha == 0.01 and cl.claim("C1b").alpha == 0.05
    assert cl.TABLE2 == {"gaussian": GAUSSIAN_LEVELS, "fgsm": FGSM_LEVELS}
    assert [c.family for c in cl.CLAIMS if c.id.startswith(("C6a-E1", "C6a-E2"))] == ["C6a"] * 4
    assert cl.claim("C1b").family == cl.claim("C2b").family
    with pytest.raises(KeyError, match="C1a"):
        cl.claim("C9")


def test_relative_drop_is_a_ratio_of_means():
    pairs = np.array([[100.0, 90.0], [1.0, -9.0]])  # seed 2's own ratio would be −1000 %
    assert cl.relative_drop(pairs) == pytest.approx(100 * (40.5 - 50.5) / 50.5)
    assert cl.relative_drop(np.stack([pairs, pairs[::-1] * 2])).shape == (2,)


# --------------------------------------------------------------------------------- each verdict
def test_the_paper_holding_is_reproduced(holds):
    _, t = holds
    for cid in ("C1a", "C1b", "C2a", "C2b", "C3", "C4-gaussian", "C4-fgsm", "C5a", "C5b", "C6a-E1-bbb",
                "C6a-E2-mc-dropout", "C6b-bbb", "C6c", "C6", "C7a-b1", "C7a-b32", "C7b"):
        assert t.loc[cid, "verdict"] == cl.REPRODUCED, (cid, t.loc[cid, "reason"])
    assert t.loc["C1a", "ci_level"] == 0.90 and -5 < t.loc["C1a", "ci_lo"] < t.loc["C1a", "ci_hi"] < 5
    assert t.loc["C1b", "estimate"] == pytest.approx(30.0, abs=3)  # Det-Nav drops 30 %, Trust-Nav 0
    assert t.loc["C2a", "estimate"] == pytest.approx(0.0, abs=2)
    assert t.loc["C5a", "estimate"] == pytest.approx(0.8, abs=0.02)  # k = 10 only, not k = 5's +0.3
    # Holm within each family
    fam = t[t["family"] == "C1b/C2b"]
    np.testing.assert_allclose(fam["p_holm"], st.holm(fam["p"]))
    c6a = t[t["family"] == "C6a"]
    assert len(c6a) == 4 and np.allclose(c6a["p_holm"], st.holm(c6a["p"]))
    assert t.loc["C6a-clean-bbb", "verdict"] == cl.REPRODUCED  # Trust-Nav's clean return is higher here
    assert t.loc["C4-gaussian-logit", "verdict"] == cl.OPEN and "mean_logit_variance" in t.loc["C4-gaussian-logit", "reason"]
    assert "partial study" in t.loc["C1b", "reason"]  # 10 of 20 seeds
    assert set(t["verdict"]) <= set(cl.VERDICTS) and t["reason"].str.len().min() > 0


def test_the_paper_failing_is_refuted(fails):
    _, t = fails
    for cid in ("C1a", "C1b", "C2a", "C2b", "C3", "C4-gaussian", "C4-fgsm", "C5a", "C5b", "C6a-E1-bbb", "C6",
                "C6c", "C7a-b1"):
        assert t.loc[cid, "verdict"] == cl.REFUTED, (cid, t.loc[cid, "reason"])
    assert t.loc["C1a", "estimate"] == pytest.approx(-40.0, abs=3)
    assert t.loc["C1b", "ci_hi"] < 0  # Trust-Nav drops more: a reversal lies below the paper's gap too
    assert "Det-Nav significantly higher" in t.loc["C3", "reason"]
    assert "falls" in t.loc["C4-gaussian", "reason"]
    # no refutation rule is registered for C7b: a slower moment pass leaves it open
    assert t.loc["C7b", "verdict"] == cl.OPEN and "no refutation rule" in t.loc["C7b", "reason"]
    assert pd.isna(t.loc["C7a-b32", "seeds_needed"])
    # mc-dropout is not in this study: named, not invented
    for cid in ("C6a-E1-mc-dropout", "C6b-mc-dropout"):
        assert t.loc[cid, "verdict"] == cl.OPEN and np.isnan(t.loc[cid, "estimate"]) and "mc-dropout" in t.loc[cid, "reason"]


def test_a_partial_noisy_study_is_not_resolvable_and_says_why(tmp_path):
    levels = {"gaussian": LEVELS["gaussian"], "fgsm": LEVELS["fgsm"][:-1]}  # FGSM 0.1 not yet run

    def noisy(agent, effect, kind, level):
        return 600 + 8 * effect - 60 * _strength(kind, level) * (agent == "det-nav")

    path = make_study(tmp_path, "partial", {"trust-nav": 4, "det-nav": 3}, noisy, levels=levels, cond_sd=40.0)
    t = cl.claims_table(path, reps=2000).set_index("id")
    assert (t["verdict"] == cl.OPEN).all(), t.loc[t["verdict"] != cl.OPEN, "reason"]
    assert "fgsm 0.1" in t.loc["C2a", "reason"] and np.isnan(t.loc["C2a", "estimate"])
    assert "fgsm 0.1" in t.loc["C3", "reason"]  # reproduction needs every cell
    assert "warning.csv" in t.loc["C5a", "reason"] and "timing" in t.loc["C7a-b1", "reason"]
    assert "partial study: trust-nav 4 of 20 seeds, det-nav 3 of 20 seeds" in t.loc["C1b", "reason"]
    assert t.loc["C1b", "n_per_arm"] == "trust-nav 4, det-nav 3"
    # an open claim with data names the seeds that would resolve it; one without data does not
    assert t.loc["C1b", "seeds_needed"] > 4 and t.loc["C1a", "seeds_needed"] > 4
    assert pd.isna(t.loc["C2a", "seeds_needed"]) and pd.isna(t.loc["C5a", "seeds_needed"])


def test_seeds_needed_follows_the_registered_formulas(tmp_path):
    """C1b's seeds from n = 2 (z_.975 + z_.8)² σ² / Δ² with Δ = 13.5 and σ from the bootstrap; C4's
    from the paired t approximation of the observed differences."""
    def flat(agent, effect, kind, level):
        return 600 + 8 * effect

    path = make_study(tmp_path, "flat", {"trust-nav": 5, "det-nav": 5}, flat, cond_sd=80.0,
                      var=lambda k, lv: 1e-3 * (1 + 0.05 * _strength(k, lv)))
    study = sa.load_study(path)
    rows = {r["id"]: r for r in cl.c1_c2_rows(sa.seed_scores(study), reps=4000)}
    # an interval holding both 0 and the paper's gap, whatever this draw gave
    r = cl._decide_drop_difference({**rows["C1b"], "ci_lo": -5.0, "ci_hi": 20.0, "p_holm": 0.5})
    assert r["verdict"] == cl.OPEN
    z = sps.norm.ppf(0.975) + sps.norm.ppf(0.8)
    assert r["seeds_needed"] == math.ceil(2 * (z * r["_sd"] / 13.5) ** 2)


# --------------------------------------------------------------------------------- against independent computations
def test_drop_intervals_agree_with_scipys_paired_bootstrap(holds):
    """The table's C1a interval (90 %, of Δ%) and C2a interval (95 %, of the drop −Δ%), seeds resampled
    with their two levels together, against scipy.stats.bootstrap(paired=True, method="percentile").
    Both bootstraps draw 10,000 resamples from the same distribution, so their quantiles share one
    Monte Carlo SE, estimated from scipy's draws by their order statistics; the tolerance is 4 of
    them for the difference of two such quantiles."""
    from stat_fixtures import quantile_se

    path, t = holds
    scores = sa.seed_scores(sa.load_study(path))
    for cid, kind, sign, level in (("C1a", "gaussian", 1, 0.90), ("C2a", "fgsm", -1, 0.95)):
        pairs, _ = cl.drop_pairs(scores, "trust-nav", kind)
        ref = sps.bootstrap((pairs[:, 0], pairs[:, 1]),
                            lambda lo, hi, axis=-1: sign * 100 * (hi.mean(axis) - lo.mean(axis)) / lo.mean(axis),
                            paired=True, vectorized=True, n_resamples=cl.REPS, method="percentile",
                            confidence_level=level, random_state=np.random.default_rng(2))
        assert t.loc[cid, "ci_level"] == level
        for q, ours, theirs in (((1 - level) / 2, t.loc[cid, "ci_lo"], ref.confidence_interval.low),
                                ((1 + level) / 2, t.loc[cid, "ci_hi"], ref.confidence_interval.high)):
            tol = 4 * math.sqrt(2) * quantile_se(ref.bootstrap_distribution, q)
            assert abs(ours - theirs) <= tol, (cid, q, ours, theirs, tol)
            # a 5-point error of level (90 % for 95 %, or 85 % for 90 %) would be caught
            wrong = np.quantile(ref.bootstrap_distribution, q + (0.025 if q < 0.5 else -0.025))
            assert abs(wrong - theirs) > tol
    # an unpaired resampling (each level on its own) would widen the interval: pairing matters here
    pairs, _ = cl.drop_pairs(scores, "det-nav", "gaussian")
    paired = cl.relative_drop(st.resample_rows(pairs, 4000, rng=1))
    unpaired = cl.relative_drop(np.stack([st.resample_rows(pairs[:, 0], 4000, 3), st.resample_rows(pairs[:, 1], 4000, 4)], -1))
    assert np.subtract(*np.quantile(unpaired, [0.975, 0.025])) > 1.5 * np.subtract(*np.quantile(paired, [0.975, 0.025]))


def test_drop_difference_permutation_p_agrees_with_exact_enumeration():
    """C1b's permutation test of the difference of ratio-of-means drops, 5 + 5 seeds: every one of
    the C(10, 5) = 252 splits enumerated by hand gives the exact p; ours is Monte Carlo, within 4
    binomial standard errors."""
    g = np.random.default_rng(5)
    tn = np.column_stack([g.normal(900, 30, 5), g.normal(880, 30, 5)])
    dn = np.column_stack([g.normal(850, 30, 5), g.normal(780, 30, 5)])
    pooled = np.concatenate([tn, dn])
    t_obs = abs(cl.relative_drop(tn) - cl.relative_drop(dn))
    splits = [(list(a), [i for i in range(10) if i not in a]) for a in itertools.combinations(range(10), 5)]
    exact = np.mean([abs(cl.relative_drop(pooled[a]) - cl.relative_drop(pooled[b])) >= t_obs * (1 - 1e-12) for a, b in splits])
    n_perm = 20_000
    ours = st.permutation_test(tn, dn, cl._drop_stat, n_perm=n_perm, rng=0)["p"]
    assert 0.005 < exact < 0.5  # a p the test can resolve either way
    assert abs(ours - exact) <= 4 * math.sqrt(exact * (1 - exact) / n_perm) + 1 / n_perm


def test_c4_is_the_wilcoxon_test_of_frame_weighted_differences(tmp_path):
    """The C4 p-value equals scipy.stats.wilcoxon on v_low − v_high computed here by hand from the
    episode rows, frames weighted by each episode's steps (an unweighted mean gives other
    differences), and scipy's exact p equals the sign-flip enumeration over 2^n."""
    path = make_study(tmp_path, "c4", {"trust-nav": 9}, lambda a, e, k, lv: 800.0,
                      var=lambda k, lv: 1e-3 * (1 + 2 * _strength(k, lv)), episodes=3, rng=3)
    r = pd.read_csv(path / "sweep" / "results.csv")
    g = np.random.default_rng(4)
    r["steps"] = g.integers(50, 1000, len(r))  # unequal episodes: weighting matters
    r["mean_action_variance"] *= g.lognormal(0, 0.5, len(r))
    r.to_csv(path / "sweep" / "results.csv", index=False, na_rep="nan", lineterminator="\n")
    study = sa.load_study(path)
    row = {x["id"]: x for x in cl.c4_rows(study, reps=500)}["C4-gaussian"]
    tn = study.results[study.results["agent"] == "trust-nav"]
    low = [lv for lv in LEVELS["gaussian"] if 20 - 10 * np.log10(lv * 1e3) < 20]  # the synthetic SNR model
    d_w, d_u = [], []
    for _, s in tn.groupby("train_seed"):
        def fw(kind, lv):
            e = s[(s["perturbation"] == kind) & np.isclose(s["level"], lv)]
            return np.sum(e["steps"] * e["mean_action_variance"]) / np.sum(e["steps"]), e["mean_action_variance"].mean()
        hi_w, hi_u = fw("none", 0.0)
        lows = [fw("gaussian", lv) for lv in low]
        d_w.append(np.mean([w for w, _ in lows]) - hi_w)
        d_u.append(np.mean([u for _, u in lows]) - hi_u)
    assert row["p"] == sps.wilcoxon(d_w).pvalue  # exact (9 distinct nonzero differences)
    assert row["estimate"] == pytest.approx(np.median(d_w), rel=1e-12)
    assert abs(np.median(d_u) - np.median(d_w)) > 1e-3 * abs(np.median(d_w))  # the weights changed something
    ranks = sps.rankdata(np.abs(d_w))
    w = ranks[np.array(d_w) > 0].sum()
    flips = np.array([ranks[np.array(signs)].sum() for signs in itertools.product([False, True], repeat=9)])
    assert row["p"] == pytest.approx(min(1.0, 2 * min((flips <= w).mean(), (flips >= w).mean())), rel=1e-12)


def test_c4_kind_without_low_snr_is_untestable(tmp_path):
    levels = {"gaussian": (1e-4, 1e-3), "fgsm": (1e-4,)}  # the synthetic SNR is ≥ 20 dB at these
    path = make_study(tmp_path, "hi-snr", {"trust-nav": 4}, lambda a, e, k, lv: 800.0, levels=levels,
                      var=lambda k, lv: 1e-3)
    rows = {r["id"]: r for r in cl.c4_rows(sa.load_study(path), reps=200)}
    for kind in ("gaussian", "fgsm"):
        assert rows[f"C4-{kind}"]["verdict"] == cl.OPEN and "untestable" in rows[f"C4-{kind}"]["reason"]


# --------------------------------------------------------------------------------- inputs, files, entry point
def test_warning_rules_and_files(tmp_path, holds):
    path, _ = holds
    w = cl.read_warning(path)
    w.loc[(w["agent"] == "trust-nav") & (w["train_seed"] < 3), "positives"] = 4  # < 5 positives: dropped
    aur, why = cl.c5_auroc(w, "trust-nav")
    assert len(aur) == 7 and "3 of 10 seeds dropped" in why
    assert "scores: ['x']" in cl.c5_auroc(w.assign(score="x"), "det-nav")[1]
    from trustnav_core.records import RecordError

    pd.concat([w, w.iloc[:1]]).to_csv(tmp_path / "warning.csv", index=False)
    with pytest.raises(RecordError, match="more than one row"):
        cl.read_warning(tmp_path)
    w.drop(columns="auroc").to_csv(tmp_path / "warning.csv", index=False)
    with pytest.raises(RecordError, match="auroc"):
        cl.read_warning(tmp_path)


def test_decomposition_is_descriptive(holds):
    d = pd.DataFrame([{"agent": "trust-nav", "train_seed": s, "level": 0.1, "quantity": q, "clean": 1.0,
                       "value": v, "ratio": v} for s in range(3) for q, v in (("trace_sigma_a", 0.5 + s), ("jacobian", 2.0))])
    summ = cl.decomposition_summary(d).set_index("quantity")
    assert summ.loc["trace_sigma_a", "median"] == 1.5 and summ.loc["jacobian", "seeds"] == 3
    path, t = holds
    with_d = cl.claims_table(path, decomposition=d, timing=TIMING_OK).set_index("id")
    assert "decomposition.csv" in with_d.loc["C4-gaussian", "reason"]
    pd.testing.assert_frame_equal(with_d.drop(columns="reason"), t.drop(columns="reason"))  # the same rng: same numbers


def test_entry_point_writes_claims_csv(holds, tmp_path, capsys):
    path, t = holds
    (tmp_path / "timing.json").write_text(json.dumps(TIMING_OK))
    out = tmp_path / "claims.csv"
    assert cl.main([str(path), "--timing", str(tmp_path / "timing.json"), "--out", str(out)]) == 0
    written = pd.read_csv(out)
    assert list(written.columns) == list(cl.COLUMNS) and len(written) == len(cl.CLAIMS)
    assert (written.set_index("id")["verdict"] == t["verdict"]).all()  # the same default rng
    assert "C1a" in capsys.readouterr().out
    # the default place is beside the results
    assert cl.write_claims_csv(path, reps=500) == path / "claims.csv" and (path / "claims.csv").is_file()
